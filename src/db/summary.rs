//! A tyre's history summary, kept up to date (`history_run`, `history_sum`, `history_count`;
//! schema 11) so that reading it costs a few rows, not two passes over the tyre's fits.
//!
//! Every write that changes what the summary counts changes the summary in its own
//! transaction: a fit stored ([`fit_added`]), a fit deleted ([`fit_deleted`]), a trace deleted
//! ([`trace_deleted`]), an external result stored ([`result_added`]). A run set (a tyre, a model
//! and the runs' content) counts once, by its newest live fit with a steady value; each change
//! to a run set recomputes that set alone from its fits (an index lookup), takes the old newest
//! fit's terms out of the sums and puts the new one's in.
//!
//! Each run set is kept in two scopes: over all rigs (`scope` ''), as the unfiltered history
//! counts it, and over its own rig, as a history filtered by that rig counts it (the same file
//! run on two rigs is one run set overall, one on each rig).
//!
//! The terms of the sums are, with the steady coefficient `Cr` and its standard error `SE`,
//! x = 1000·Cr and s = 1000·SE (N/kN), w = 1/s²: `n`, Σw, Σw·x, Σx, Σx² and the repeats (trace
//! sets beyond the first of one content). [`crate::estimate::summary`] turns them into the
//! weighted mean and its errors.
//!
//! On PostgreSQL, where writers run side by side, a run set's row is locked
//! (`for update`) before it is recomputed, so that two fits of one run set stored at once are
//! counted one after the other. SQLite has one writer at a time.

use super::history::{HistoryFilter, MethodTotals};
use super::{Db, DbResult, DbRow, Tx, on_db, on_tx};
use crate::estimate::constants::N_PER_KN_PER_CR;

/// A fit's traces are all live (none soft-deleted).
const TRACES_LIVE: &str =
    "not exists (select 1 from fit_trace ft join trace t on t.trace_id = ft.trace_id
    where ft.fit_id = fit.fit_id and t.deleted_at is not null)";

/// A fit was re-analysed: a live fit names it as `reanalysis_of`. The history shows the
/// re-analysis instead, so the fit is not among its entries (`history_count`).
const SUPERSEDED: &str = "exists (select 1 from fit r where r.reanalysis_of = fit.fit_id
    and r.deleted_at is null)";

/// Whether fit `$1` is an entry of its tyre's history when fit `$2` is left aside: live, its
/// traces live, and no live re-analysis of it but (perhaps) `$2`.
const COUNTED_EXCEPT: &str = "select count(*) from fit where fit_id = $1 and deleted_at is null
    and {traces_live} and not exists (select 1 from fit r where r.reanalysis_of = fit.fit_id
    and r.deleted_at is null and r.fit_id <> $2)";

/// One run's terms in the sums.
#[derive(Debug, Clone, Copy)]
struct Terms {
    w: f64,
    x: f64,
}

impl Terms {
    fn of(cr: f64, se: f64) -> Self {
        let (x, s) = (N_PER_KN_PER_CR * cr, N_PER_KN_PER_CR * se);
        Self {
            w: 1.0 / (s * s),
            x,
        }
    }
}

/// Adds `sign` × one run's terms (and `repeats`) to a row of `history_sum`, removing the row
/// when it counts no run any more.
#[expect(
    clippy::too_many_arguments,
    reason = "the key of the row and its terms"
)]
async fn add_terms(
    tx: &mut Tx,
    tyre_id: &str,
    method: &str,
    external: bool,
    coefficient: &str,
    scope: &str,
    rig_id: &str,
    sign: i64,
    terms: Terms,
    repeats: i64,
) -> DbResult<()> {
    let s = sign as f64;
    on_tx!(tx, conn => {
        sqlx::query(
            "insert into history_sum (tyre_id, method, external, coefficient, scope, rig_id, n,
                                      sum_w, sum_wx, sum_x, sum_xx, repeats)
             values ($1, $2, $3, $4, $12, $5, $6, $7, $8, $9, $10, $11)
             on conflict (tyre_id, method, external, coefficient, scope, rig_id) do update
                set n = history_sum.n + excluded.n,
                    sum_w = history_sum.sum_w + excluded.sum_w,
                    sum_wx = history_sum.sum_wx + excluded.sum_wx,
                    sum_x = history_sum.sum_x + excluded.sum_x,
                    sum_xx = history_sum.sum_xx + excluded.sum_xx,
                    repeats = history_sum.repeats + excluded.repeats",
        )
        .bind(tyre_id)
        .bind(method)
        .bind(i64::from(external))
        .bind(coefficient)
        .bind(rig_id)
        .bind(sign)
        .bind(s * terms.w)
        .bind(s * terms.w * terms.x)
        .bind(s * terms.x)
        .bind(s * terms.x * terms.x)
        .bind(sign * repeats)
        .bind(scope)
        .execute(&mut *conn)
        .await?;
        // Only taking a run out can leave the row counting none.
        if sign < 0 {
            sqlx::query(
                "delete from history_sum where tyre_id = $1 and method = $2 and external = $3
                    and coefficient = $4 and scope = $6 and rig_id = $5 and n = 0",
            )
            .bind(tyre_id)
            .bind(method)
            .bind(i64::from(external))
            .bind(coefficient)
            .bind(rig_id)
            .bind(scope)
            .execute(&mut *conn)
            .await?;
        }
    });
    Ok(())
}

/// Adds `delta` entries to a tyre's count for `method` and `rig_id`.
async fn add_entries(
    tx: &mut Tx,
    tyre_id: &str,
    method: &str,
    rig_id: &str,
    delta: i64,
) -> DbResult<()> {
    on_tx!(tx, conn => {
        sqlx::query(
            "insert into history_count (tyre_id, method, rig_id, entries) values ($1, $2, $3, $4)
             on conflict (tyre_id, method, rig_id) do update
                set entries = history_count.entries + excluded.entries",
        )
        .bind(tyre_id)
        .bind(method)
        .bind(rig_id)
        .bind(delta)
        .execute(&mut *conn)
        .await?;
    });
    Ok(())
}

/// A fit's headline, as the summary reads it.
struct FitHead {
    tyre_id: String,
    model: String,
    rig_id: String,
    run_key: String,
    steady_name: Option<String>,
    cr: Option<f64>,
    se: Option<f64>,
    live: bool,
    reanalysis_of: Option<i64>,
}

async fn fit_head(tx: &mut Tx, fit_id: i64) -> DbResult<Option<FitHead>> {
    // Built from constants only.
    let sql = format!(
        "select tyre_id, model, rig_id, coalesce(content_key, trace_key) as run_key,
                steady_name, cr_steady, cr_steady_se, reanalysis_of,
                case when deleted_at is null and {TRACES_LIVE} and not {SUPERSEDED}
                     then 1 else 0 end as live
           from fit where fit_id = $1"
    );
    Ok(on_tx!(tx, conn => {
        let row = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(fit_id)
            .fetch_optional(&mut *conn)
            .await?;
        match row {
            None => None,
            Some(row) => Some(FitHead {
                tyre_id: row.col("tyre_id")?,
                model: row.col("model")?,
                rig_id: row.col("rig_id")?,
                run_key: row.col("run_key")?,
                steady_name: row.col("steady_name")?,
                cr: row.col("cr_steady")?,
                se: row.col("cr_steady_se")?,
                live: row.col::<i32>("live")? == 1,
                reanalysis_of: row.col("reanalysis_of")?,
            }),
        }
    }))
}

/// Recomputes one run set of a tyre and model, in `scope` ('' for all rigs, or one rig), from
/// its fits, and moves the sums from its old newest fit to its new one.
async fn refresh_run(
    tx: &mut Tx,
    tyre_id: &str,
    model: &str,
    scope: &str,
    run_key: &str,
) -> DbResult<()> {
    // The run set's row, made if new and then locked: a second writer of the same run set
    // waits here until the first commits, and then reads what it wrote (PostgreSQL; on SQLite
    // the transaction holds the one write lock already).
    let old: (Option<i64>, i64) = on_tx!(&mut *tx, conn, backend => {
        sqlx::query(
            "insert into history_run (tyre_id, model, scope, run_key, newest_fit_id, trace_keys)
             values ($1, $2, $4, $3, null, 0)
             on conflict (tyre_id, model, scope, run_key) do nothing",
        )
        .bind(tyre_id)
        .bind(model)
        .bind(run_key)
        .bind(scope)
        .execute(&mut *conn)
        .await?;
        let sql = backend.pick(
            "select newest_fit_id, trace_keys from history_run
              where tyre_id = $1 and model = $2 and run_key = $3 and scope = $4",
            "select newest_fit_id, trace_keys from history_run
              where tyre_id = $1 and model = $2 and run_key = $3 and scope = $4 for update",
        );
        sqlx::query_as(sql)
            .bind(tyre_id)
            .bind(model)
            .bind(run_key)
            .bind(scope)
            .fetch_one(&mut *conn)
            .await?
    });
    let old = old.0.map(|id| (id, old.1));
    // Built from constants only.
    let sql = run_set_sql();
    let (newest, keys): (Option<i64>, i64) = on_tx!(&mut *tx, conn => {
        sqlx::query_as(sqlx::AssertSqlSafe(sql))
            .bind(tyre_id)
            .bind(model)
            .bind(run_key)
            .bind(scope)
            .fetch_one(&mut *conn)
            .await?
    });
    let new = newest.map(|id| (id, keys));
    if old != new {
        for (sign, run) in [(-1_i64, old), (1, new)] {
            let Some((fit_id, keys)) = run else { continue };
            let head = fit_head(tx, fit_id).await?;
            let Some(FitHead {
                steady_name: Some(name),
                cr: Some(cr),
                se: Some(se),
                rig_id,
                ..
            }) = head
            else {
                continue;
            };
            let terms = Terms::of(cr, se);
            add_terms(
                tx,
                tyre_id,
                model,
                false,
                &name,
                scope,
                &rig_id,
                sign,
                terms,
                keys - 1,
            )
            .await?;
        }
    }
    on_tx!(tx, conn => {
        match new {
            Some((fit_id, keys)) => {
                sqlx::query(
                    "insert into history_run (tyre_id, model, scope, run_key, newest_fit_id,
                                              trace_keys)
                     values ($1, $2, $6, $3, $4, $5)
                     on conflict (tyre_id, model, scope, run_key) do update
                        set newest_fit_id = excluded.newest_fit_id,
                            trace_keys = excluded.trace_keys",
                )
                .bind(tyre_id)
                .bind(model)
                .bind(run_key)
                .bind(fit_id)
                .bind(keys)
                .bind(scope)
                .execute(&mut *conn)
                .await?;
            }
            None => {
                sqlx::query(
                    "delete from history_run
                      where tyre_id = $1 and model = $2 and run_key = $3 and scope = $4",
                )
                .bind(tyre_id)
                .bind(model)
                .bind(run_key)
                .bind(scope)
                .execute(&mut *conn)
                .await?;
            }
        }
    });
    Ok(())
}

/// The newest counted fit of a run set and its number of trace keys, with `$1` the tyre,
/// `$2` the model, `$3` the run key and `$4` the scope ('' or a rig). Public so that a test can
/// check its plan.
///
/// The run set's fits are found by content key, and those stored before content keys by trace
/// key: two index searches (`fit_by_content`, `fit_by_run`). Written as one `or`, SQLite's
/// planner searched by tyre and model alone and read every fit of the tyre.
pub fn run_set_sql() -> String {
    let live = format!(
        "($4 = '' or rig_id = $4) and deleted_at is null and cr_steady is not null
         and cr_steady_se > 0 and {TRACES_LIVE}"
    );
    format!(
        "select max(fit_id), count(distinct trace_key) from (
             select fit_id, trace_key from fit
              where tyre_id = $1 and model = $2 and content_key = $3 and {live}
             union all
             select fit_id, trace_key from fit
              where tyre_id = $1 and model = $2 and content_key is null and trace_key = $3
                and {live}) as run_fits"
    )
}

/// Recomputes a fit's run set in both its scopes: over all rigs and over its rig.
async fn refresh_both(tx: &mut Tx, head: &FitHead) -> DbResult<()> {
    refresh_run(tx, &head.tyre_id, &head.model, "", &head.run_key).await?;
    refresh_run(tx, &head.tyre_id, &head.model, &head.rig_id, &head.run_key).await
}

/// In the transaction that stored fit `fit_id` (its traces and content key written): counts
/// it in its tyre's summary.
pub(crate) async fn fit_added(tx: &mut Tx, fit_id: i64) -> DbResult<()> {
    let Some(head) = fit_head(tx, fit_id).await? else {
        return Ok(());
    };
    let mut entries = i64::from(head.live);
    // A re-analysis takes the place of the fit it re-analysed (same tyre, model and rig: the
    // same traces), if that one was an entry until now.
    if let Some(source) = head.reanalysis_of
        && counted_except(tx, source, fit_id).await?
    {
        entries -= 1;
    }
    if entries != 0 {
        add_entries(tx, &head.tyre_id, &head.model, &head.rig_id, entries).await?;
    }
    refresh_both(tx, &head).await
}

/// Whether fit `fit_id` is an entry of its history with fit `aside` left aside (see
/// [`COUNTED_EXCEPT`]).
async fn counted_except(tx: &mut Tx, fit_id: i64, aside: i64) -> DbResult<bool> {
    let sql = COUNTED_EXCEPT.replace("{traces_live}", TRACES_LIVE);
    Ok(on_tx!(&mut *tx, conn => {
        // Built from constants only.
        sqlx::query_scalar::<_, i64>(sqlx::AssertSqlSafe(sql))
            .bind(fit_id)
            .bind(aside)
            .fetch_one(&mut *conn)
            .await?
            == 1
    }))
}

/// In the transaction that soft-deleted fit `fit_id` (live until then): takes it out.
pub(crate) async fn fit_deleted(tx: &mut Tx, fit_id: i64) -> DbResult<()> {
    let Some(head) = fit_head(tx, fit_id).await? else {
        return Ok(());
    };
    // Counted while its traces were all live and nothing had re-analysed it.
    let traces_live: bool = on_tx!(&mut *tx, conn => {
        // Built from constants only.
        let sql = format!(
            "select count(*) from fit where fit_id = $1 and {TRACES_LIVE} and not {SUPERSEDED}"
        );
        sqlx::query_scalar::<_, i64>(sqlx::AssertSqlSafe(sql))
            .bind(fit_id)
            .fetch_one(&mut *conn)
            .await?
            == 1
    });
    if traces_live {
        add_entries(tx, &head.tyre_id, &head.model, &head.rig_id, -1).await?;
    }
    // A deleted re-analysis gives its place back to the fit it re-analysed.
    if let Some(source) = head.reanalysis_of
        && counted_except(tx, source, fit_id).await?
    {
        add_entries(tx, &head.tyre_id, &head.model, &head.rig_id, 1).await?;
    }
    refresh_both(tx, &head).await
}

/// In the transaction that soft-deleted trace `trace_id` (live until then): takes the fits
/// that used it out of their tyres' summaries.
pub(crate) async fn trace_deleted(tx: &mut Tx, trace_id: i64) -> DbResult<()> {
    // The fits of the trace that counted until now: not deleted, and no other trace of theirs
    // deleted.
    // (`case … then 1`: an int4 in PostgreSQL.)
    let fits: Vec<(i64, i32)> = on_tx!(&mut *tx, conn => {
        sqlx::query_as(
            "select f.fit_id, case when not exists (
                        select 1 from fit_trace o join trace t on t.trace_id = o.trace_id
                         where o.fit_id = f.fit_id and o.trace_id <> $1
                           and t.deleted_at is not null)
                    and not exists (select 1 from fit r where r.reanalysis_of = f.fit_id
                                     and r.deleted_at is null) then 1 else 0 end
               from fit_trace ft join fit f on f.fit_id = ft.fit_id
              where ft.trace_id = $1 and f.deleted_at is null
              order by f.fit_id",
        )
        .bind(trace_id)
        .fetch_all(&mut *conn)
        .await?
    });
    let mut runs = std::collections::BTreeSet::new();
    for (fit_id, counted) in fits {
        let Some(head) = fit_head(tx, fit_id).await? else {
            continue;
        };
        if counted == 1 {
            add_entries(tx, &head.tyre_id, &head.model, &head.rig_id, -1).await?;
        }
        runs.insert((head.tyre_id, head.model, head.rig_id, head.run_key));
    }
    for (tyre_id, model, rig_id, run_key) in runs {
        refresh_run(tx, &tyre_id, &model, "", &run_key).await?;
        refresh_run(tx, &tyre_id, &model, &rig_id, &run_key).await?;
    }
    Ok(())
}

/// In the transaction that stored an external result: counts it.
pub(crate) async fn result_added(
    tx: &mut Tx,
    tyre_id: &str,
    method: &str,
    cr: f64,
    cr_se: f64,
) -> DbResult<()> {
    add_entries(tx, tyre_id, method, "", 1).await?;
    add_terms(
        tx,
        tyre_id,
        method,
        true,
        "cr",
        "",
        "",
        1,
        Terms::of(cr, cr_se),
        0,
    )
    .await
}

/// Whether the summary answers `filter`: by method and rig it does; by time, load or
/// pressure the fits must be read.
pub(crate) fn serves(filter: &HistoryFilter) -> bool {
    filter.from.is_none()
        && filter.to.is_none()
        && filter.model_version.is_none()
        && filter.load_n == [None, None]
        && filter.pressure_kpa == [None, None]
}

/// The summary of a tyre's history under `filter` (one that [`serves`] answers), from the
/// maintained sums.
pub(crate) async fn totals(
    db: &Db,
    tyre_id: &str,
    filter: &HistoryFilter,
) -> DbResult<Vec<MethodTotals>> {
    let rows = on_db!(db, pool => {
        let rows = sqlx::query(
            "select method, external, coefficient, cast(sum(n) as bigint) as n,
                    sum(sum_w) as sum_w, sum(sum_wx) as sum_wx, sum(sum_x) as sum_x,
                    sum(sum_xx) as sum_xx,
                    coalesce(string_agg(case when rig_id <> '' then rig_id end, ','), '') as rigs,
                    cast(sum(repeats) as bigint) as repeats, cast(0 as bigint) as combined
               from history_sum
              where tyre_id = $1 and ($2 is null or method = $2)
                and scope = coalesce($3, '') and ($3 is null or external = 0)
              group by method, external, coefficient
              order by method, external, coefficient",
        )
        .bind(tyre_id)
        .bind(filter.method.as_deref())
        .bind(filter.rig_id.as_deref())
        .fetch_all(pool)
        .await?;
        rows.iter()
            .map(super::history::totals_from_row)
            .collect::<Result<Vec<_>, sqlx::Error>>()?
    });
    Ok(rows)
}

/// The entries of a tyre's history under `filter` (one that [`serves`] answers).
pub(crate) async fn count(db: &Db, tyre_id: &str, filter: &HistoryFilter) -> DbResult<u64> {
    let n: i64 = on_db!(db, pool => {
        sqlx::query_scalar(
            "select cast(coalesce(sum(entries), 0) as bigint) from history_count
              where tyre_id = $1 and ($2 is null or method = $2)
                and ($3 is null or rig_id = $3)",
        )
        .bind(tyre_id)
        .bind(filter.method.as_deref())
        .bind(filter.rig_id.as_deref())
        .fetch_one(pool)
        .await?
    });
    Ok(u64::try_from(n).unwrap_or(0))
}

/// Rebuilds every tyre's summary from what is stored, with the statements schema 11 first
/// filled it with, in one transaction: for records written behind the server's back (a bulk
/// load, the benchmarks' seeded fits).
pub async fn rebuild(db: &Db) -> DbResult<()> {
    let script = match db.backend() {
        super::Backend::Sqlite => include_str!("../../migrations/sqlite/0011_history_summary.sql"),
        super::Backend::Postgres => {
            include_str!("../../migrations/postgres/0011_history_summary.sql")
        }
    };
    // From the line after the marker comment to the end.
    let fill = script
        .split_once("-- Filled from what is stored")
        .and_then(|(_, rest)| rest.split_once('\n'))
        .map_or("", |(_, fill)| fill);
    let statements: Vec<String> = fill
        .split(';')
        .map(|statement| {
            statement
                .lines()
                .filter(|line| !line.trim_start().starts_with("--"))
                .collect::<Vec<_>>()
                .join("\n")
        })
        .filter(|statement| !statement.trim().is_empty())
        .collect();
    let mut tx = db.begin().await?;
    on_tx!(&mut tx, conn => {
        for table in ["history_count", "history_sum", "history_run"] {
            // Built from constant table names.
            sqlx::query(sqlx::AssertSqlSafe(format!("delete from {table}")))
                .execute(&mut *conn)
                .await?;
        }
        for statement in statements {
            // The schema's own statements.
            sqlx::query(sqlx::AssertSqlSafe(statement))
                .execute(&mut *conn)
                .await?;
        }
        // Schema 11 predates re-analysis: a re-analysed fit is not an entry (schema 14).
        sqlx::query(sqlx::AssertSqlSafe(format!(
            "update history_count set entries = entries - (
                 select count(*) from fit
                  where fit.tyre_id = history_count.tyre_id and fit.model = history_count.method
                    and fit.rig_id = history_count.rig_id and fit.deleted_at is null
                    and {TRACES_LIVE} and {SUPERSEDED})
              where rig_id <> ''"
        )))
        .execute(&mut *conn)
        .await?;
    });
    tx.commit().await
}
