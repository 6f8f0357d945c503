//! A tyre's history: its fits and the external results posted for it, in one time order.
//! Queries on `fit` (its headline columns, never the report JSON) and `result`.

use super::{Db, DbRow, on_db, on_tx};
use serde::Serialize;
use utoipa::ToSchema;

use super::{DbResult, json_column};
use crate::domain::ValidResult;
use crate::estimate::report::{Parameter, Warning};
use crate::estimate::summary::RunTotals;

/// Where a history entry comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum EntrySource {
    /// A fit made by rrlab from stored traces.
    Fit,
    /// A result measured elsewhere and posted to rrlab.
    External,
}

/// One entry of a tyre's history.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct HistoryEntry {
    /// Fit or external result.
    pub source: EntrySource,
    /// The fit, for `source = fit`.
    pub fit_id: Option<i64>,
    /// The result, for `source = external`.
    pub result_id: Option<i64>,
    /// Method: `pendulum`, `drum_coastdown`, `vehicle_coastdown` (or `other` for external).
    pub method: String,
    /// When the runs were made (UTC).
    pub measured_at: crate::timestamp::Timestamp,
    /// The traces (for an external result, the one it names, if any).
    pub trace_ids: Vec<i64>,
    /// Load, N.
    pub load_n: Option<f64>,
    /// Inflation pressure, kPa.
    pub pressure_kpa: Option<f64>,
    /// Ambient temperature, °C.
    pub ambient_c: Option<f64>,
    /// Test speed, km/h (external results).
    pub speed_kmh: Option<f64>,
    /// The steady-state coefficient (`cr1`, `cr_at_reference_speed`, `cr_upper_bound`, or `cr`
    /// for external results), dimensionless, with SE and 95 % interval.
    pub steady: Option<Parameter>,
    /// The transient term (`cr2` or `d`), when identified.
    pub transient: Option<Parameter>,
    /// The fit's warnings.
    pub warnings: Vec<Warning>,
    /// The system an external result came from.
    pub source_system: Option<String>,
    /// The rig of a fit.
    pub rig_id: Option<String>,
    /// When this fit's traces hold the same bytes (SHA-256) as an earlier fit's traces of
    /// the same tyre and method: that fit. The same file uploaded again is not a new run, so
    /// the summaries count the content once.
    pub duplicate_of_fit_id: Option<i64>,
    /// The model version of a fit (external results have none).
    pub model_version: Option<String>,
    /// The earlier fit this fit re-analysed, if it did.
    pub reanalysis_of: Option<i64>,
    /// The steady coefficient's combined standard uncertainty u_c (GUM: the fit's standard
    /// error and the rig's calibration uncertainties), dimensionless; absent when the rig
    /// states no uncertainties.
    pub steady_combined_uncertainty: Option<f64>,
}

/// Filters of a history query; ranges are inclusive.
#[derive(Debug, Clone, Default)]
pub struct HistoryFilter {
    /// Only this method.
    pub method: Option<String>,
    /// Measured at or after (stored UTC form).
    pub from: Option<crate::timestamp::Timestamp>,
    /// Measured at or before (stored UTC form).
    pub to: Option<crate::timestamp::Timestamp>,
    /// Load range, N.
    pub load_n: [Option<f64>; 2],
    /// Pressure range, kPa.
    pub pressure_kpa: [Option<f64>; 2],
    /// Only fits made on this rig (external results have no rig and are left out).
    pub rig_id: Option<String>,
    /// Only fits of this model version (`pendulum-energy/1`, …); external results, which have
    /// none, are left out. Without it each set of runs is shown by its newest fit.
    pub model_version: Option<String>,
    /// Weight the summaries' runs by their combined standard uncertainty (GUM budget) where
    /// they have one, instead of the fit's own standard error.
    pub combined_uncertainty: bool,
}

const ENTRY_COLUMNS: &str = "
    select 'fit' as source, fit_id as id, model as method, measured_at, trace_key,
           load_n, pressure_kpa, ambient_c, cast(null as double precision) as speed_kmh,
           steady_name, cr_steady, cr_steady_se, cr_steady_lo, cr_steady_hi,
           transient_name, transient, transient_se, transient_lo, transient_hi,
           warnings, cast(null as text) as source_system, rig_id, model_version, reanalysis_of,
           cr_steady_uc,
           (select min(d.fit_id) from fit d
             where d.tyre_id = fit.tyre_id and d.model = fit.model and d.content_key = fit.content_key
               and d.trace_key <> fit.trace_key and d.deleted_at is null
               and d.fit_id < (select min(e.fit_id) from fit e
                                where e.tyre_id = fit.tyre_id and e.model = fit.model
                                  and e.trace_key = fit.trace_key)) as duplicate_of_fit_id
      from fit where tyre_id = $1 and deleted_at is null and {fit_filter} and ($9 is null or rig_id = $9)
       and {traces_live} and {not_superseded} {fit_order}
    union all
    select 'external', result_id, method, measured_at, coalesce(cast(trace_id as text), ''),
           load_n, pressure_kpa, ambient_c, speed_kmh,
           'cr', cr, cr_se, cr - {z} * cr_se, cr + {z} * cr_se,
           cast(null as text), cast(null as double precision), cast(null as double precision),
           cast(null as double precision), cast(null as double precision),
           '[]', source_system, cast(null as text), cast(null as text), cast(null as bigint),
           cast(null as double precision), cast(null as bigint)
      from result where tyre_id = $1 and {filter} and $9 is null and $10 is null {result_order}";

/// Fills the placeholders of [`ENTRY_COLUMNS`]: the filter, and for `newest` the newest `$13`
/// rows of each side, which the index on (tyre, time) serves directly without a sort.
fn entry_sql(filter: &str, newest: bool) -> String {
    let (fit_order, result_order) = if newest {
        (
            "order by measured_at desc, fit_id desc limit $13",
            "order by measured_at desc, result_id desc limit $13",
        )
    } else {
        ("", "")
    };
    let sides = ENTRY_COLUMNS
        // The method is the fit's `model` column (PostgreSQL does not read select aliases
        // in `where`).
        .replace(
            "{fit_filter}",
            &format!(
                "{} and ($10 is null or model_version = $10)",
                filter.replace("method = $2", "model = $2")
            ),
        )
        .replace("{filter}", filter)
        .replace("{traces_live}", TRACES_LIVE)
        .replace("{not_superseded}", NOT_SUPERSEDED)
        // An external result's interval is normal: the one 95 % point, as a literal.
        .replace("{z}", &crate::estimate::constants::Z_975.to_string())
        .replace("{fit_order}", fit_order)
        .replace("{result_order}", result_order);
    match (newest, sides.split_once("union all")) {
        // Each side as its own subquery, so its ORDER BY … LIMIT applies before the union.
        (true, Some((fits, results))) => {
            format!("select * from ({fits}) as f union all select * from ({results}) as r")
        }
        _ => sides,
    }
}

/// A fit counts only while every trace it used is live: deleting a trace takes its fits out
/// of the history and the summaries (they stay readable by id).
const TRACES_LIVE: &str = "not exists (select 1 from fit_trace ft join trace t using (trace_id)
    where ft.fit_id = fit.fit_id and t.deleted_at is not null)";

/// A fit that was re-analysed (a live fit of the version asked for, or of any version, names
/// it as `reanalysis_of`) is shown by its re-analysis: the history lists each set of runs by
/// its newest answer, and a `model_version` filter shows that version's.
const NOT_SUPERSEDED: &str = "not exists (select 1 from fit r where r.reanalysis_of = fit.fit_id
    and r.deleted_at is null and ($10 is null or r.model_version = $10))";

const FILTER: &str = "($2 is null or method = $2) and ($3 is null or measured_at >= $3)
    and ($4 is null or measured_at <= $4) and ($5 is null or load_n >= $5) and ($6 is null or load_n <= $6)
    and ($7 is null or pressure_kpa >= $7) and ($8 is null or pressure_kpa <= $8)";

/// The fit side's filter: [`FILTER`] on the fit's `model` column, and its version (`$10`).
fn fit_filter() -> String {
    format!(
        "{} and ($10 is null or model_version = $10)",
        FILTER.replace("method = $2", "model = $2")
    )
}

fn parameter(row: &impl DbRow, name: &str, prefix: &str) -> Result<Option<Parameter>, sqlx::Error> {
    let Some(label) = row.col::<Option<String>>(name)? else {
        return Ok(None);
    };
    let get = |suffix: &str| row.col::<Option<f64>>(format!("{prefix}{suffix}").as_str());
    let (Some(value), Some(se), Some(lo), Some(hi)) =
        (get("")?, get("_se")?, get("_lo")?, get("_hi")?)
    else {
        return Ok(None);
    };
    Ok(Some(Parameter {
        name: label,
        value,
        std_error: se,
        ci95: [lo, hi],
        unit: "1".into(),
    }))
}

fn from_row(row: &impl DbRow) -> Result<HistoryEntry, sqlx::Error> {
    let source: String = row.col("source")?;
    let id: i64 = row.col("id")?;
    let key: String = row.col("trace_key")?;
    let external = source == "external";
    // `fit` columns are named cr_steady*/transient*: the method column already fits.
    Ok(HistoryEntry {
        source: if external {
            EntrySource::External
        } else {
            EntrySource::Fit
        },
        fit_id: (!external).then_some(id),
        result_id: external.then_some(id),
        method: row.col("method")?,
        measured_at: row.col("measured_at")?,
        trace_ids: key.split(',').filter_map(|id| id.parse().ok()).collect(),
        load_n: row.col("load_n")?,
        pressure_kpa: row.col("pressure_kpa")?,
        ambient_c: row.col("ambient_c")?,
        speed_kmh: row.col("speed_kmh")?,
        steady: parameter(row, "steady_name", "cr_steady")?,
        transient: parameter(row, "transient_name", "transient")?,
        warnings: json_column(row, "warnings")?,
        source_system: row.col("source_system")?,
        rig_id: row.col("rig_id")?,
        duplicate_of_fit_id: row.col("duplicate_of_fit_id")?,
        model_version: row.col("model_version")?,
        reanalysis_of: row.col("reanalysis_of")?,
        steady_combined_uncertainty: row.col("cr_steady_uc")?,
    })
}

/// Binds `$1`–`$10` of the filter to `$query` (a query or a scalar query of either engine).
macro_rules! bind_filter {
    ($query:expr, $tyre_id:expr, $filter:expr $(,)?) => {{
        let filter: &HistoryFilter = $filter;
        $query
            .bind($tyre_id)
            .bind(filter.method.as_deref())
            .bind(filter.from)
            .bind(filter.to)
            .bind(filter.load_n[0])
            .bind(filter.load_n[1])
            .bind(filter.pressure_kpa[0])
            .bind(filter.pressure_kpa[1])
            .bind(filter.rig_id.as_deref())
            .bind(filter.model_version.as_deref())
    }};
}

/// The tyre's history, newest first: `limit` entries after skipping `offset`, or all of them
/// with `limit = None`.
pub async fn entries(
    db: &Db,
    tyre_id: &str,
    filter: &HistoryFilter,
    limit: Option<u32>,
    offset: u64,
) -> DbResult<Vec<HistoryEntry>> {
    on_db!(db, pool => {
        let sql = format!(
            "select * from ({}) as e order by measured_at desc, source desc, id desc limit $11 offset $12",
            entry_sql(FILTER, true)
        );
        let rows = bind_filter!(sqlx::query(sqlx::AssertSqlSafe(sql)), tyre_id, filter)
            // No limit is the largest one (PostgreSQL takes no negative limit).
        .bind(limit.map_or(i64::MAX, i64::from))
            .bind(i64::try_from(offset).unwrap_or(i64::MAX))
            .bind(limit.map_or(i64::MAX, |l| {
                i64::from(l).saturating_add(i64::try_from(offset).unwrap_or(i64::MAX))
            }))
            .fetch_all(pool)
            .await?;
        Ok(rows.iter().map(from_row).collect::<Result<_, _>>()?)
    })
}

/// Stores an external result.
pub async fn insert_result(db: &Db, valid: &ValidResult) -> DbResult<HistoryEntry> {
    let r = &valid.result;
    let mut tx = db.begin().await?;
    let result_id: i64 = on_tx!(&mut tx, conn => {
        let row = sqlx::query(
            "insert into result (tyre_id, method, cr, cr_se, load_n, pressure_kpa, ambient_c, speed_kmh,
             source_system, trace_id, measured_at, notes)
         values ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, coalesce($11, $13), $12)
         returning result_id",
        )
        .bind(&r.tyre_id)
        .bind(r.method.as_str())
        .bind(r.cr)
        .bind(r.cr_std_error)
        .bind(r.load_n)
        .bind(r.pressure_kpa)
        .bind(r.ambient_c)
        .bind(r.speed_kmh)
        .bind(&r.source_system)
        .bind(r.trace_id)
        // Checked and made canonical by the validation: parsed again, it binds as a time.
        .bind(r.measured_at.as_deref().and_then(crate::timestamp::Timestamp::parse))
        .bind(&r.notes)
        .bind(crate::timestamp::Timestamp::now())
        .fetch_one(&mut *conn)
        .await?;
        row.col("result_id")?
    });
    // Counted in the tyre's history summary in the same transaction.
    super::summary::result_added(&mut tx, &r.tyre_id, r.method.as_str(), r.cr, r.cr_std_error)
        .await?;
    tx.commit().await?;
    on_db!(db, pool => {
        let sql = format!(
            "select * from ({}) as e where source = 'external' and id = $11",
            entry_sql("true", false)
        );
        let row = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(&r.tyre_id)
            .bind(Option::<String>::None)
        .bind(Option::<crate::timestamp::Timestamp>::None)
        .bind(Option::<crate::timestamp::Timestamp>::None)
        .bind(Option::<f64>::None)
            .bind(Option::<f64>::None)
            .bind(Option::<f64>::None)
            .bind(Option::<f64>::None)
            .bind(Option::<String>::None)
            .bind(Option::<String>::None)
            .bind(result_id)
            .fetch_one(pool)
            .await?;
        Ok(from_row(&row)?)
    })
}

/// One method's totals for a summary: the sums, and what was pooled to get them.
#[derive(Debug, Clone)]
pub struct MethodTotals {
    /// Method.
    pub method: String,
    /// External results (never pooled with fits).
    pub external: bool,
    /// The steady coefficient summed.
    pub coefficient: String,
    /// The sums, in N/kN.
    pub totals: RunTotals,
    /// The rigs whose fits were pooled, sorted (empty for external results).
    pub rig_ids: Vec<String>,
    /// Sets of runs left out because their traces repeat the bytes of a set counted.
    pub duplicates_excluded: u64,
    /// Runs weighted by their combined standard uncertainty (only when the filter asks).
    pub combined: u64,
}

/// Per method (external results apart) and steady coefficient, the sums of the runs'
/// coefficients in N/kN, each content of runs (the sorted SHA-256 of its traces) counted
/// once with its newest fit: the same file uploaded twice is not a second run. Aggregated in
/// SQLite so a tyre with many thousands of fits costs one scan.
pub async fn totals(db: &Db, tyre_id: &str, filter: &HistoryFilter) -> DbResult<Vec<MethodTotals>> {
    // By method and rig the maintained summary answers; by time, load or pressure the fits
    // are read, and so they are to weight by the combined uncertainties (the kept sums
    // weight by the fits' own errors).
    if super::summary::serves(filter) && !filter.combined_uncertainty {
        return super::summary::totals(db, tyre_id, filter).await;
    }
    on_db!(db, pool, backend => {
        // A run without a budget keeps its fit's own error: it has no other.
        let (fit_se, fit_combined) = if filter.combined_uncertainty {
            (
                "coalesce(f.cr_steady_uc, f.cr_steady_se)",
                "case when f.cr_steady_uc is not null then 1 else 0 end",
            )
        } else {
            ("f.cr_steady_se", "0")
        };
        let sql = format!(
            "with live as (
             select *, model as method from fit
              where tyre_id = $1 and deleted_at is null and cr_steady is not null and cr_steady_se > 0
                and {fit_filter} and ($9 is null or rig_id = $9) and {traces_live}),
         newest as (
             select max(fit_id) as fit_id, count(distinct trace_key) - 1 as repeats
               from live group by model, coalesce(content_key, trace_key)),
         runs as (
             -- `newest` drives and each of its fits is found by its key: joined the other
             -- way, the materialised `live` has no index and the join was quadratic in the
             -- tyre's fits (160 ms at 500 fits, minutes at 50,000).
             select f.model as method, cast(0 as bigint) as external, f.steady_name as coefficient,
                    {k} * f.cr_steady as x, {k} * {fit_se} as s, f.rig_id, n.repeats,
                    {fit_combined} as combined
               from newest n {newest_join} fit f on f.fit_id = n.fit_id
             union all
             select method, cast(1 as bigint), 'cr', {k} * cr, {k} * cr_se, cast(null as text),
                    cast(0 as bigint), 0
               from result where tyre_id = $1 and {filter} and $9 is null and $10 is null)
         select method, external, coefficient, count(*) as n, sum(1.0 / (s * s)) as sum_w,
                sum(x / (s * s)) as sum_wx, sum(x) as sum_x, sum(x * x) as sum_xx,
                coalesce(string_agg(rig_id, ','), '') as rigs,
                cast(sum(repeats) as bigint) as repeats, cast(sum(combined) as bigint) as combined
           from runs group by method, external, coefficient order by method, external, coefficient",
            filter = FILTER,
        fit_filter = fit_filter(),
            // SQLite keeps the tables of a `cross join` in the order written; PostgreSQL
            // plans the join itself (and takes no `on` after `cross join`).
            newest_join = backend.pick("cross join", "join"),
        traces_live = TRACES_LIVE,
            // Summaries are in N/kN, the lab's unit: the one conversion factor, as a literal.
            k = crate::estimate::constants::N_PER_KN_PER_CR,
        );
        let rows = bind_filter!(sqlx::query(sqlx::AssertSqlSafe(sql)), tyre_id, filter)
            .fetch_all(pool)
            .await?;
        Ok(rows.iter().map(totals_from_row).collect::<Result<Vec<_>, _>>()?)
    })
}

/// One method's totals from a row of `method`, `external`, `coefficient`, `n`, the four sums,
/// `rigs` (comma-separated) and `repeats`: what the scan and the kept summary both select.
pub(crate) fn totals_from_row(row: &impl DbRow) -> Result<MethodTotals, sqlx::Error> {
    let n: i64 = row.col("n")?;
    let rigs: String = row.col("rigs")?;
    let mut rig_ids: Vec<String> = rigs
        .split(',')
        .filter(|r| !r.is_empty())
        .map(str::to_owned)
        .collect();
    rig_ids.sort();
    rig_ids.dedup();
    Ok(MethodTotals {
        method: row.col("method")?,
        external: row.col::<i64>("external")? == 1,
        coefficient: row.col("coefficient")?,
        totals: RunTotals {
            n: usize::try_from(n).unwrap_or(0),
            sum_w: row.col("sum_w")?,
            sum_wx: row.col("sum_wx")?,
            sum_x: row.col("sum_x")?,
            sum_xx: row.col("sum_xx")?,
        },
        rig_ids,
        duplicates_excluded: u64::try_from(row.col::<i64>("repeats")?).unwrap_or(0),
        combined: u64::try_from(row.col::<i64>("combined")?).unwrap_or(0),
    })
}

/// How many entries match the filters.
pub async fn count(db: &Db, tyre_id: &str, filter: &HistoryFilter) -> DbResult<u64> {
    if super::summary::serves(filter) {
        return super::summary::count(db, tyre_id, filter).await;
    }
    on_db!(db, pool => {
        let sql = format!("select count(*) from ({}) as e", entry_sql(FILTER, false));
        let n: i64 = bind_filter!(
            sqlx::query_scalar(sqlx::AssertSqlSafe(sql)),
            tyre_id,
            filter,
        )
        .fetch_one(pool)
        .await?;
        Ok(u64::try_from(n).unwrap_or(0))
    })
}
