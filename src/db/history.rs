//! A tyre's history: its fits and the external results posted for it, in one time order.
//! Queries on `fit` (its headline columns, never the report JSON) and `result`.

use serde::Serialize;
use sqlx::{Row, SqlitePool, sqlite::SqliteRow};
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
}

/// Filters of a history query; ranges are inclusive.
#[derive(Debug, Clone, Default)]
pub struct HistoryFilter {
    /// Only this method.
    pub method: Option<String>,
    /// Measured at or after (stored UTC form).
    pub from: Option<String>,
    /// Measured at or before (stored UTC form).
    pub to: Option<String>,
    /// Load range, N.
    pub load_n: [Option<f64>; 2],
    /// Pressure range, kPa.
    pub pressure_kpa: [Option<f64>; 2],
    /// Only fits made on this rig (external results have no rig and are left out).
    pub rig_id: Option<String>,
}

const ENTRY_COLUMNS: &str = "
    select 'fit' as source, fit_id as id, model as method, measured_at, trace_key,
           load_n, pressure_kpa, ambient_c, null as speed_kmh,
           steady_name, cr_steady, cr_steady_se, cr_steady_lo, cr_steady_hi,
           transient_name, transient, transient_se, transient_lo, transient_hi,
           warnings, null as source_system, rig_id,
           (select min(d.fit_id) from fit d
             where d.tyre_id = fit.tyre_id and d.model = fit.model and d.content_key = fit.content_key
               and d.trace_key <> fit.trace_key and d.deleted_at is null
               and d.fit_id < (select min(e.fit_id) from fit e
                                where e.tyre_id = fit.tyre_id and e.model = fit.model
                                  and e.trace_key = fit.trace_key)) as duplicate_of_fit_id
      from fit where tyre_id = ?1 and deleted_at is null and {filter} and (?9 is null or rig_id = ?9)
       and {traces_live} {fit_order}
    union all
    select 'external', result_id, method, measured_at, coalesce(cast(trace_id as text), ''),
           load_n, pressure_kpa, ambient_c, speed_kmh,
           'cr', cr, cr_se, cr - {z} * cr_se, cr + {z} * cr_se,
           null, null, null, null, null,
           '[]', source_system, null, null
      from result where tyre_id = ?1 and {filter} and ?9 is null {result_order}";

/// Fills the placeholders of [`ENTRY_COLUMNS`]: the filter, and for `newest` the newest `?12`
/// rows of each side, which the index on (tyre, time) serves directly without a sort.
fn entry_sql(filter: &str, newest: bool) -> String {
    let (fit_order, result_order) = if newest {
        (
            "order by measured_at desc, fit_id desc limit ?12",
            "order by measured_at desc, result_id desc limit ?12",
        )
    } else {
        ("", "")
    };
    let sides = ENTRY_COLUMNS
        .replace("{filter}", filter)
        .replace("{traces_live}", TRACES_LIVE)
        // An external result's interval is normal: the one 95 % point, as a literal.
        .replace("{z}", &crate::estimate::constants::Z_975.to_string())
        .replace("{fit_order}", fit_order)
        .replace("{result_order}", result_order);
    match (newest, sides.split_once("union all")) {
        // Each side as its own subquery, so its ORDER BY … LIMIT applies before the union.
        (true, Some((fits, results))) => {
            format!("select * from ({fits}) union all select * from ({results})")
        }
        _ => sides,
    }
}

/// A fit counts only while every trace it used is live: deleting a trace takes its fits out
/// of the history and the summaries (they stay readable by id).
const TRACES_LIVE: &str = "not exists (select 1 from fit_trace ft join trace t using (trace_id)
    where ft.fit_id = fit.fit_id and t.deleted_at is not null)";

const FILTER: &str = "(?2 is null or method = ?2) and (?3 is null or measured_at >= ?3)
    and (?4 is null or measured_at <= ?4) and (?5 is null or load_n >= ?5) and (?6 is null or load_n <= ?6)
    and (?7 is null or pressure_kpa >= ?7) and (?8 is null or pressure_kpa <= ?8)";

fn parameter(row: &SqliteRow, name: &str, prefix: &str) -> Result<Option<Parameter>, sqlx::Error> {
    let Some(label) = row.try_get::<Option<String>, _>(name)? else {
        return Ok(None);
    };
    let get = |suffix: &str| row.try_get::<Option<f64>, _>(format!("{prefix}{suffix}").as_str());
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

fn from_row(row: &SqliteRow) -> Result<HistoryEntry, sqlx::Error> {
    let source: String = row.try_get("source")?;
    let id: i64 = row.try_get("id")?;
    let key: String = row.try_get("trace_key")?;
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
        method: row.try_get("method")?,
        measured_at: row.try_get("measured_at")?,
        trace_ids: key.split(',').filter_map(|id| id.parse().ok()).collect(),
        load_n: row.try_get("load_n")?,
        pressure_kpa: row.try_get("pressure_kpa")?,
        ambient_c: row.try_get("ambient_c")?,
        speed_kmh: row.try_get("speed_kmh")?,
        steady: parameter(row, "steady_name", "cr_steady")?,
        transient: parameter(row, "transient_name", "transient")?,
        warnings: json_column(row, "warnings")?,
        source_system: row.try_get("source_system")?,
        rig_id: row.try_get("rig_id")?,
        duplicate_of_fit_id: row.try_get("duplicate_of_fit_id")?,
    })
}

/// Binds the tyre (`?1`), the filters (`?2`–`?8`) of [`FILTER`] and the rig (`?9`).
fn bind_filter<'q, Q: Bindable<'q>>(query: Q, tyre_id: &'q str, filter: &'q HistoryFilter) -> Q {
    query
        .bind_text(tyre_id)
        .bind_opt_text(filter.method.as_deref())
        .bind_opt_text(filter.from.as_deref())
        .bind_opt_text(filter.to.as_deref())
        .bind_opt_real(filter.load_n[0])
        .bind_opt_real(filter.load_n[1])
        .bind_opt_real(filter.pressure_kpa[0])
        .bind_opt_real(filter.pressure_kpa[1])
        .bind_opt_text(filter.rig_id.as_deref())
}

/// The bind calls [`bind_filter`] needs, for both row and scalar queries.
trait Bindable<'q>: Sized {
    fn bind_text(self, value: &'q str) -> Self;
    fn bind_opt_text(self, value: Option<&'q str>) -> Self;
    fn bind_opt_real(self, value: Option<f64>) -> Self;
}

impl<'q> Bindable<'q> for sqlx::query::Query<'q, sqlx::Sqlite, sqlx::sqlite::SqliteArguments> {
    fn bind_text(self, value: &'q str) -> Self {
        self.bind(value)
    }
    fn bind_opt_text(self, value: Option<&'q str>) -> Self {
        self.bind(value)
    }
    fn bind_opt_real(self, value: Option<f64>) -> Self {
        self.bind(value)
    }
}

impl<'q, O> Bindable<'q>
    for sqlx::query::QueryScalar<'q, sqlx::Sqlite, O, sqlx::sqlite::SqliteArguments>
{
    fn bind_text(self, value: &'q str) -> Self {
        self.bind(value)
    }
    fn bind_opt_text(self, value: Option<&'q str>) -> Self {
        self.bind(value)
    }
    fn bind_opt_real(self, value: Option<f64>) -> Self {
        self.bind(value)
    }
}

/// The tyre's history, newest first: `limit` entries after skipping `offset`, or all of them
/// with `limit = None`.
pub async fn entries(
    db: &SqlitePool,
    tyre_id: &str,
    filter: &HistoryFilter,
    limit: Option<u32>,
    offset: u64,
) -> DbResult<Vec<HistoryEntry>> {
    let sql = format!(
        "select * from ({}) order by measured_at desc, source desc, id desc limit ?10 offset ?11",
        entry_sql(FILTER, true)
    );
    let rows = bind_filter(sqlx::query(sqlx::AssertSqlSafe(sql)), tyre_id, filter)
        .bind(limit.map_or(-1, i64::from))
        .bind(i64::try_from(offset).unwrap_or(i64::MAX))
        .bind(limit.map_or(-1, |l| {
            i64::from(l).saturating_add(i64::try_from(offset).unwrap_or(i64::MAX))
        }))
        .fetch_all(db)
        .await?;
    Ok(rows.iter().map(from_row).collect::<Result<_, _>>()?)
}

/// Stores an external result.
pub async fn insert_result(db: &SqlitePool, valid: &ValidResult) -> DbResult<HistoryEntry> {
    let r = &valid.result;
    let row = sqlx::query(
        "insert into result (tyre_id, method, cr, cr_se, load_n, pressure_kpa, ambient_c, speed_kmh,
             source_system, trace_id, measured_at, notes)
         values (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, coalesce(?, strftime('%Y-%m-%dT%H:%M:%fZ', 'now')), ?)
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
    .bind(&r.measured_at)
    .bind(&r.notes)
    .fetch_one(db)
    .await?;
    let result_id: i64 = row.try_get("result_id")?;
    let sql = format!(
        "select * from ({}) where source = 'external' and id = ?10",
        entry_sql("1", false)
    );
    let row = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(&r.tyre_id)
        .bind(Option::<String>::None)
        .bind(Option::<String>::None)
        .bind(Option::<String>::None)
        .bind(Option::<f64>::None)
        .bind(Option::<f64>::None)
        .bind(Option::<f64>::None)
        .bind(Option::<f64>::None)
        .bind(Option::<String>::None)
        .bind(result_id)
        .fetch_one(db)
        .await?;
    Ok(from_row(&row)?)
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
}

/// Per method (external results apart) and steady coefficient, the sums of the runs'
/// coefficients in N/kN, each content of runs (the sorted SHA-256 of its traces) counted
/// once with its newest fit: the same file uploaded twice is not a second run. Aggregated in
/// SQLite so a tyre with many thousands of fits costs one scan.
pub async fn totals(
    db: &SqlitePool,
    tyre_id: &str,
    filter: &HistoryFilter,
) -> DbResult<Vec<MethodTotals>> {
    let sql = format!(
        "with live as (
             select *, model as method from fit
              where tyre_id = ?1 and deleted_at is null and cr_steady is not null and cr_steady_se > 0
                and {filter} and (?9 is null or rig_id = ?9) and {traces_live}),
         newest as (
             select max(fit_id) as fit_id, count(distinct trace_key) - 1 as repeats
               from live group by model, coalesce(content_key, trace_key)),
         runs as (
             -- `newest` drives and each of its fits is found by its key: joined the other
             -- way, the materialised `live` has no index and the join was quadratic in the
             -- tyre's fits (160 ms at 500 fits, minutes at 50,000).
             select f.model as method, 0 as external, f.steady_name as coefficient,
                    {k} * f.cr_steady as x, {k} * f.cr_steady_se as s, f.rig_id, n.repeats
               from newest n cross join fit f on f.fit_id = n.fit_id
             union all
             select method, 1, 'cr', {k} * cr, {k} * cr_se, null, 0
               from result where tyre_id = ?1 and {filter} and ?9 is null)
         select method, external, coefficient, count(*) as n, sum(1.0 / (s * s)) as sum_w,
                sum(x / (s * s)) as sum_wx, sum(x) as sum_x, sum(x * x) as sum_xx,
                coalesce(group_concat(distinct rig_id), '') as rigs, sum(repeats) as repeats
           from runs group by method, external, coefficient order by method, external, coefficient",
        filter = FILTER,
        traces_live = TRACES_LIVE,
        // Summaries are in N/kN, the lab's unit: the one conversion factor, as a literal.
        k = crate::estimate::constants::N_PER_KN_PER_CR,
    );
    let rows = bind_filter(sqlx::query(sqlx::AssertSqlSafe(sql)), tyre_id, filter)
        .fetch_all(db)
        .await?;
    let mut out = Vec::with_capacity(rows.len());
    for row in &rows {
        let n: i64 = row.try_get("n")?;
        let rigs: String = row.try_get("rigs")?;
        let mut rig_ids: Vec<String> = rigs
            .split(',')
            .filter(|r| !r.is_empty())
            .map(str::to_owned)
            .collect();
        rig_ids.sort();
        out.push(MethodTotals {
            method: row.try_get("method")?,
            external: row.try_get::<i64, _>("external")? == 1,
            coefficient: row.try_get("coefficient")?,
            totals: RunTotals {
                n: usize::try_from(n).unwrap_or(0),
                sum_w: row.try_get("sum_w")?,
                sum_wx: row.try_get("sum_wx")?,
                sum_x: row.try_get("sum_x")?,
                sum_xx: row.try_get("sum_xx")?,
            },
            rig_ids,
            duplicates_excluded: u64::try_from(row.try_get::<i64, _>("repeats")?).unwrap_or(0),
        });
    }
    Ok(out)
}

/// How many entries match the filters.
pub async fn count(db: &SqlitePool, tyre_id: &str, filter: &HistoryFilter) -> DbResult<u64> {
    let sql = format!("select count(*) from ({})", entry_sql(FILTER, false));
    let n: i64 = bind_filter(
        sqlx::query_scalar(sqlx::AssertSqlSafe(sql)),
        tyre_id,
        filter,
    )
    .fetch_one(db)
    .await?;
    Ok(u64::try_from(n).unwrap_or(0))
}
