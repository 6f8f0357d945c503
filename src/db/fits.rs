//! Queries on `fit` and `fit_trace`.

use super::{Db, DbRow, on_db, on_tx};
use serde::Serialize;
use utoipa::ToSchema;

use super::idempotency::AnswerWith;
use super::{DbResult, Page, json_column, to_json};
use crate::domain::RigCalibration;
use crate::domain::fit::{FitOutcome, Model, StandardsSummary};
use crate::estimate::report::FitReport;

/// A stored fit.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Fit {
    /// Identifier.
    pub fit_id: i64,
    /// Model used.
    pub model: Model,
    /// Version of the model implementation.
    pub model_version: String,
    /// The tyre.
    pub tyre_id: String,
    /// The rig.
    pub rig_id: String,
    /// The traces fitted, in the order given.
    pub trace_ids: Vec<i64>,
    /// Those of `trace_ids` that were deleted since: the fit stays readable, but it has left
    /// the tyre's history and summaries.
    pub deleted_trace_ids: Vec<i64>,
    /// The options used, with every default filled in.
    #[schema(value_type = Object)]
    pub options: serde_json::Value,
    /// The rig's calibration values as they were when the fit ran.
    pub rig_snapshot: RigCalibration,
    /// Parameters, covariance, diagnostics, warnings and model details.
    pub report: FitReport,
    /// The steady-state value against the standards, when one was identified.
    pub standards: Option<StandardsSummary>,
    /// When the fit ran (UTC, RFC 3339).
    pub created_at: crate::timestamp::Timestamp,
    /// The token name that ran it (audit trail).
    pub created_by: Option<String>,
    /// The earlier fit this one re-analysed (the same traces, options and rig calibration,
    /// fitted again by this version of the estimator); absent for a fit made on request.
    pub reanalysis_of: Option<i64>,
}

/// What is stored for a new fit.
pub struct NewFit<'a> {
    /// The fit's result.
    pub outcome: &'a FitOutcome,
    /// Model used.
    pub model: Model,
    /// The tyre.
    pub tyre_id: &'a str,
    /// The rig.
    pub rig_id: &'a str,
    /// The rig's calibration at fit time.
    pub rig_snapshot: &'a RigCalibration,
    /// The traces fitted.
    pub trace_ids: &'a [i64],
    /// The window each trace was cut to, in trace order (empty: all whole).
    pub windows: &'a [Option<[f64; 2]>],
    /// Test conditions of the first trace: load N, pressure kPa, ambient °C.
    pub conditions: [Option<f64>; 3],
    /// When the runs were made (the newest trace's upload time).
    pub measured_at: &'a crate::timestamp::Timestamp,
    /// The token name running it.
    pub created_by: &'a str,
    /// The earlier fit this one re-analyses, if it does.
    pub reanalysis_of: Option<i64>,
}

/// The `model` column as a [`Model`].
fn model_column(row: &impl DbRow) -> Result<Model, sqlx::Error> {
    let model: String = row.col("model")?;
    Model::parse(&model).ok_or_else(|| sqlx::Error::Decode(format!("model {model}").into()))
}

fn from_row(
    row: &impl DbRow,
    trace_ids: Vec<i64>,
    deleted_trace_ids: Vec<i64>,
) -> Result<Fit, sqlx::Error> {
    Ok(Fit {
        fit_id: row.col("fit_id")?,
        model: model_column(row)?,
        model_version: row.col("model_version")?,
        tyre_id: row.col("tyre_id")?,
        rig_id: row.col("rig_id")?,
        trace_ids,
        deleted_trace_ids,
        options: json_column(row, "options")?,
        rig_snapshot: json_column(row, "rig_snapshot")?,
        report: json_column(row, "report")?,
        standards: json_column(row, "standards")?,
        created_at: row.col("created_at")?,
        created_by: row.col("created_by")?,
        reanalysis_of: row.col("reanalysis_of")?,
    })
}

/// The fit `$fit_id` read on the connection `$conn` (inside a transaction, the fit it is
/// storing), as a `DbResult<Option<Fit>>`. A macro, so that it is compiled for each engine's
/// connection.
macro_rules! fetch_fit {
    ($conn:ident, $fit_id:expr) => {
        async {
            let fit_id: i64 = $fit_id;
            let Some(row) = sqlx::query(
                "select * from fit join fit_detail using (fit_id) where fit_id = $1 and deleted_at is null",
            )
            .bind(fit_id)
            .fetch_optional(&mut *$conn)
            .await?
            else {
                return Ok(None);
            };
            let traces: Vec<(i64, bool)> = sqlx::query_as(
                "select trace_id, deleted_at is not null from fit_trace join trace using (trace_id)
                  where fit_id = $1 order by position",
            )
            .bind(fit_id)
            .fetch_all(&mut *$conn)
            .await?;
            let deleted = traces.iter().filter(|t| t.1).map(|t| t.0).collect();
            let trace_ids = traces.into_iter().map(|t| t.0).collect();
            DbResult::Ok(Some(from_row(&row, trace_ids, deleted)?))
        }
        .await
    };
}

/// The options stored with a fit: those used, and `window_s` (by trace id) when traces were
/// cut to windows.
fn stored_options(new: &NewFit<'_>) -> super::DbResult<serde_json::Value> {
    let mut options = serde_json::to_value(&new.outcome.options)
        .map_err(|err| super::DbError::Other(sqlx::Error::Encode(err.into())))?;
    let windows: serde_json::Map<String, serde_json::Value> = new
        .trace_ids
        .iter()
        .zip(new.windows)
        .filter_map(|(id, window)| Some((id.to_string(), serde_json::json!(window.as_ref()?))))
        .collect();
    if let (false, Some(object)) = (windows.is_empty(), options.as_object_mut()) {
        object.insert("window_s".into(), windows.into());
    }
    Ok(options)
}

/// The sorted trace ids as text, `1,4,7`: the identity of a set of runs.
pub fn trace_key(trace_ids: &[i64]) -> String {
    let mut ids = trace_ids.to_vec();
    ids.sort_unstable();
    ids.iter().map(i64::to_string).collect::<Vec<_>>().join(",")
}

/// Stores a fit and the traces it used, in one transaction; with `answer`, the request's
/// idempotent answer is written in that same transaction, and with `step`, the outcome of a
/// queued job's fit request (which fails the whole write unless the worker still holds the job).
pub async fn insert(
    db: &Db,
    new: NewFit<'_>,
    answer: Option<AnswerWith<'_, Fit>>,
    step: Option<super::jobs::JobStep<'_>>,
) -> DbResult<Fit> {
    let mut tx = db.begin().await?;
    let fit_id = write(&mut tx, &new).await?;
    let fit = on_tx!(&mut tx, conn => {
        fetch_fit!(conn, fit_id)?
            .ok_or_else(|| super::DbError::Other(sqlx::Error::RowNotFound))?
    });
    if let Some(answer) = answer {
        answer.write(&mut tx, &fit).await?;
    }
    if let Some(step) = step {
        super::jobs::record_in(&mut tx, step, Some(fit_id), None).await?;
    }
    tx.commit().await?;
    Ok(fit)
}

/// Stores several fits of a queued job, each the outcome of its fit request at `step`, in one
/// transaction (one commit for all: a re-analysis stores its fits in batches); returns their
/// ids in order. Nothing is written unless every one is, and the worker still holds the job.
pub async fn insert_in_job(
    db: &Db,
    fits: &[(NewFit<'_>, super::jobs::JobStep<'_>)],
) -> DbResult<Vec<i64>> {
    let mut tx = db.begin().await?;
    let mut ids = Vec::with_capacity(fits.len());
    for (new, step) in fits {
        let fit_id = write(&mut tx, new).await?;
        super::jobs::record_in(&mut tx, *step, Some(fit_id), None).await?;
        ids.push(fit_id);
    }
    tx.commit().await?;
    Ok(ids)
}

/// Writes a fit in `tx`: its rows, its traces, its content key, and its place in its tyre's
/// history summary. Returns its id.
async fn write(tx: &mut super::Tx, new: &NewFit<'_>) -> DbResult<i64> {
    let report = to_json(&new.outcome.report)?;
    let standards = new.outcome.standards.as_ref().map(to_json).transpose()?;
    let options = to_json(&stored_options(new)?)?;
    let snapshot = to_json(new.rig_snapshot)?;
    let steady = new.outcome.steady.as_ref();
    let transient = new.outcome.transient.as_ref();
    let warnings = to_json(&new.outcome.report.warnings)?;
    let combined = new
        .outcome
        .standards
        .as_ref()
        .and_then(|s| s.uncertainty_budget.as_ref())
        .map(|b| b.combined);
    let fit_id = on_tx!(&mut *tx, conn => {
    let row = sqlx::query(
        "insert into fit (model, model_version, tyre_id, rig_id, trace_key, load_n, pressure_kpa, ambient_c, measured_at,
             steady_name, cr_steady, cr_steady_se, cr_steady_lo, cr_steady_hi,
             transient_name, transient, transient_se, transient_lo, transient_hi, warnings, created_by,
             reanalysis_of, cr_steady_uc)
         values ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19, $20, $21, $22, $23)
         returning fit_id",
    )
    .bind(new.model.as_str())
    .bind(&new.outcome.report.model_version)
    .bind(new.tyre_id)
    .bind(new.rig_id)
    .bind(trace_key(new.trace_ids))
    .bind(new.conditions[0])
    .bind(new.conditions[1])
    .bind(new.conditions[2])
    .bind(new.measured_at)
    .bind(steady.map(|p| p.name.as_str()))
    .bind(steady.map(|p| p.value))
    .bind(steady.map(|p| p.std_error))
    .bind(steady.map(|p| p.ci95[0]))
    .bind(steady.map(|p| p.ci95[1]))
    .bind(transient.map(|p| p.name.as_str()))
    .bind(transient.map(|p| p.value))
    .bind(transient.map(|p| p.std_error))
    .bind(transient.map(|p| p.ci95[0]))
    .bind(transient.map(|p| p.ci95[1]))
    .bind(&warnings)
    .bind(new.created_by)
    .bind(new.reanalysis_of)
    .bind(combined)
    .fetch_one(&mut *conn)
    .await?;
    let fit_id: i64 = row.col("fit_id")?;
    sqlx::query("insert into fit_detail (fit_id, options, rig_snapshot, report, standards) values ($1, $2, $3, $4, $5)")
        .bind(fit_id)
        .bind(options)
        .bind(snapshot)
        .bind(report)
        .bind(standards)
        .execute(&mut *conn)
        .await?;
    for (position, trace_id) in new.trace_ids.iter().enumerate() {
        sqlx::query("insert into fit_trace (fit_id, trace_id, position) values ($1, $2, $3)")
            .bind(fit_id)
            .bind(trace_id)
            .bind(position as i64)
            .execute(&mut *conn)
            .await?;
    }
    // The runs by content, so the same file uploaded twice counts once in a summary.
    sqlx::query(
        "update fit set content_key = (
             select string_agg(t.raw_sha256, ',' order by t.raw_sha256)
               from fit_trace ft join trace t using (trace_id) where ft.fit_id = $1)
          where fit_id = $1",
    )
    .bind(fit_id)
    .execute(&mut *conn)
    .await?;
    fit_id
    });
    super::summary::fit_added(tx, fit_id).await?;
    Ok(fit_id)
}

/// What a re-analysis needs of a stored fit: what it was made from, not what it found.
#[derive(Debug, Clone)]
pub struct ReplaySource {
    /// Model used.
    pub model: Model,
    /// The traces fitted, in the fit's order.
    pub trace_ids: Vec<i64>,
    /// The options used (with `window_s` when traces were cut to windows).
    pub options: serde_json::Value,
    /// The rig's calibration at fit time.
    pub rig_snapshot: RigCalibration,
}

/// A live fit's [`ReplaySource`]: its report, the largest part of a stored fit, is not read.
pub async fn replay_source(db: &Db, fit_id: i64) -> DbResult<Option<ReplaySource>> {
    on_db!(db, pool => {
        let mut conn = pool.acquire().await?;
        let Some(row) = sqlx::query(
            "select model, options, rig_snapshot from fit join fit_detail using (fit_id)
              where fit_id = $1 and deleted_at is null",
        )
        .bind(fit_id)
        .fetch_optional(&mut *conn)
        .await?
        else {
            return Ok(None);
        };
        let trace_ids: Vec<i64> = sqlx::query_scalar(
            "select trace_id from fit_trace where fit_id = $1 order by position",
        )
        .bind(fit_id)
        .fetch_all(&mut *conn)
        .await?;
        Ok(Some(ReplaySource {
            model: model_column(&row)?,
            trace_ids,
            options: json_column(&row, "options")?,
            rig_snapshot: json_column(&row, "rig_snapshot")?,
        }))
    })
}

/// One fit by id.
pub async fn get(db: &Db, fit_id: i64) -> DbResult<Option<Fit>> {
    on_db!(db, pool => {
        let mut conn = pool.acquire().await?;
        let conn = &mut *conn;
        fetch_fit!(conn, fit_id)
    })
}

/// A fit as listed: its headline values, not its report.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct FitListItem {
    /// Identifier.
    pub fit_id: i64,
    /// Model used.
    pub model: Model,
    /// Version of the model implementation.
    pub model_version: String,
    /// The tyre.
    pub tyre_id: String,
    /// The rig.
    pub rig_id: String,
    /// The traces fitted, sorted.
    pub trace_ids: Vec<i64>,
    /// Name of the steady-state parameter (`cr1`, `cr_steady`, …), when one was identified.
    pub steady_name: Option<String>,
    /// Its value (dimensionless).
    pub cr_steady: Option<f64>,
    /// Its standard error.
    pub cr_steady_se: Option<f64>,
    /// Codes of the fit's warnings.
    pub warning_codes: Vec<String>,
    /// When the runs were made (the newest trace's upload).
    pub measured_at: crate::timestamp::Timestamp,
    /// When the fit ran.
    pub created_at: crate::timestamp::Timestamp,
    /// The token name that ran it.
    pub created_by: Option<String>,
}

/// Filters of the fit list.
#[derive(Debug, Clone, Default)]
pub struct FitFilter {
    /// Only this tyre's fits.
    pub tyre_id: Option<String>,
    /// Only this rig's.
    pub rig_id: Option<String>,
    /// Only this model's.
    pub model: Option<Model>,
    /// Only the fits that used this trace.
    pub trace_id: Option<i64>,
}

/// Fits that are not deleted, newest first, one page (`after` is the smallest id of the
/// previous page).
pub async fn list(db: &Db, filter: &FitFilter, page: &Page<i64>) -> DbResult<Vec<FitListItem>> {
    on_db!(db, pool => {
        let rows = sqlx::query(
            "select fit_id, model, model_version, tyre_id, rig_id, trace_key, steady_name, cr_steady,
                cr_steady_se, warnings, measured_at, created_at, created_by
           from fit
          where deleted_at is null
            and ($1 is null or tyre_id = $1) and ($2 is null or rig_id = $2)
            and ($3 is null or model = $3)
            and ($4 is null or fit_id in (select fit_id from fit_trace where trace_id = $4))
            and fit_id < $5
          order by fit_id desc limit $6",
        )
        .bind(&filter.tyre_id)
        .bind(&filter.rig_id)
        .bind(filter.model.map(Model::as_str))
        .bind(filter.trace_id)
        .bind(page.after.unwrap_or(i64::MAX))
        .bind(i64::from(page.limit))
        .fetch_all(pool)
        .await?;
        rows.iter()
            .map(|row| {
                let model: String = row.col("model")?;
                let key: String = row.col("trace_key")?;
                let warnings: Vec<crate::estimate::report::Warning> = json_column(row, "warnings")?;
                Ok(FitListItem {
                    fit_id: row.col("fit_id")?,
                    model: Model::parse(&model).ok_or_else(|| sqlx::Error::ColumnDecode {
                        index: "model".into(),
                        source: format!("unknown model '{model}'").into(),
                    })?,
                    model_version: row.col("model_version")?,
                    tyre_id: row.col("tyre_id")?,
                    rig_id: row.col("rig_id")?,
                    trace_ids: key.split(',').filter_map(|id| id.parse().ok()).collect(),
                    steady_name: row.col("steady_name")?,
                    cr_steady: row.col("cr_steady")?,
                    cr_steady_se: row.col("cr_steady_se")?,
                    warning_codes: warnings.into_iter().map(|w| w.code.to_string()).collect(),
                    measured_at: row.col("measured_at")?,
                    created_at: row.col("created_at")?,
                    created_by: row.col("created_by")?,
                })
            })
            .collect::<Result<_, sqlx::Error>>()
            .map_err(Into::into)
    })
}

/// The fits that used a trace, newest first.
pub async fn ids_for_trace(db: &Db, trace_id: i64) -> DbResult<Vec<i64>> {
    on_db!(db, pool => {
        Ok(
            sqlx::query_scalar("select fit_id from fit_trace where trace_id = $1 order by fit_id desc")
                .bind(trace_id)
                .fetch_all(pool)
                .await?,
        )
    })
}

/// Marks a fit deleted by `by` (soft: the row stays, it leaves lists and histories);
/// false when there is no such fit, or it is deleted already.
pub async fn soft_delete(db: &Db, fit_id: i64, by: &str) -> DbResult<bool> {
    super::soft_delete(db, super::SoftDeleted::Fit, fit_id, by).await
}
