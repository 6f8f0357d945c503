//! Migrations on a database that already holds data: the content key of older fits, and the
//! rebuild of the tyre table (for class
//! `other`) keeps every row and every reference, and foreign keys still hold afterwards.

use sqlx::Row;
use sqlx::migrate::Migrator;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};

/// A new database at `path` with the migrations up to `version` applied, as an older rrlab
/// left it.
async fn schema_at(path: &std::path::Path, version: i64) -> sqlx::SqlitePool {
    let options = SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(true)
        .foreign_keys(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await
        .expect("open");
    let migrations =
        std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/migrations/sqlite"));
    let migrator = Migrator::new(migrations).await.expect("migrations");
    migrator
        .run_to(version, &pool)
        .await
        .expect("the older migrations");
    pool
}

#[tokio::test]
async fn the_tyre_rebuild_keeps_rows_and_references() {
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("lab.sqlite");
    // The schema as it was before the rebuild, with a tyre and a result that refers to it.
    let pool = schema_at(&path, 5).await;
    sqlx::query(
        "insert into tyre (tyre_id, designation, class, load_index, created_by)
         values ('T-OLD', '315/80R22.5', 'C3', 156, 'lab')",
    )
    .execute(&pool)
    .await
    .expect("tyre");
    sqlx::query(
        "insert into result (tyre_id, method, cr, cr_se, source_system, measured_at)
         values ('T-OLD', 'other', 0.005, 0.0001, 'drum 2', '2026-12-01T00:00:00.000Z')",
    )
    .execute(&pool)
    .await
    .expect("result");
    pool.close().await;

    // The server's own start brings it up to date.
    let config = rrlab::config::Config::for_database(&path);
    let db = rrlab::db::open(&config).await.expect("migrated");
    let pool = db.as_sqlite().expect("a SQLite file").clone();
    let row =
        sqlx::query("select designation, class, load_index, created_by, created_at from tyre")
            .fetch_one(&pool)
            .await
            .expect("the tyre is still there");
    assert_eq!(row.get::<String, _>("designation"), "315/80R22.5");
    assert_eq!(row.get::<String, _>("class"), "C3");
    assert_eq!(row.get::<i64, _>("load_index"), 156);
    assert_eq!(row.get::<String, _>("created_by"), "lab");
    assert!(row.get::<String, _>("created_at").starts_with("20"));
    let results: i64 = sqlx::query_scalar("select count(*) from result join tyre using (tyre_id)")
        .fetch_one(&pool)
        .await
        .expect("count");
    assert_eq!(results, 1, "the result still refers to its tyre");
    let problems = sqlx::query("pragma foreign_key_check")
        .fetch_all(&pool)
        .await
        .expect("check");
    assert!(problems.is_empty(), "no dangling reference");
    sqlx::query("insert into tyre (tyre_id, class) values ('BIKE', 'other')")
        .execute(&pool)
        .await
        .expect("class other is accepted");
    let orphan = sqlx::query(
        "insert into result (tyre_id, method, cr, cr_se, source_system, measured_at)
         values ('NO-SUCH-TYRE', 'other', 0.005, 0.0001, 'x', '2026-12-01T00:00:00.000Z')",
    )
    .execute(&pool)
    .await;
    assert!(orphan.is_err(), "foreign keys are enforced again");
    db.close().await;
}

/// Fits stored before their content key existed get it from their traces' SHA-256, so two
/// uploads of one file count once from the first start on.
#[tokio::test]
async fn fits_stored_before_the_content_key_get_it_from_their_traces() {
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("lab.sqlite");
    let pool = schema_at(&path, 6).await;
    for statement in [
        "insert into tyre (tyre_id, class) values ('T', 'C1')",
        "insert into rig (rig_id, name, kind, calibration) values ('D', 'drum', 'drum', '{}')",
    ] {
        sqlx::query(statement)
            .execute(&pool)
            .await
            .expect(statement);
    }
    // Trace 1 and 2 hold the same bytes (sha 'bb'), trace 3 other bytes ('aa').
    for (id, sha) in [(1, "bb"), (2, "bb"), (3, "aa")] {
        sqlx::query(
            "insert into trace (trace_id, kind, tyre_id, rig_id, upload_format, content_type,
                 source_columns, sample_count, t_start_s, duration_s, sample_rate_hz, raw_sha256, raw_bytes)
             values (?, 'coastdown', 'T', 'D', 'csv', 'text/csv', '{}', 10, 0, 1, 10, ?, 100)",
        )
        .bind(id)
        .bind(sha)
        .execute(&pool)
        .await
        .expect("trace");
    }
    for (fit, traces) in [(1, vec![1, 3]), (2, vec![3, 2])] {
        let key = traces
            .iter()
            .map(i64::to_string)
            .collect::<Vec<_>>()
            .join(",");
        sqlx::query(
            "insert into fit (fit_id, model, model_version, tyre_id, rig_id, trace_key, measured_at, warnings)
             values (?, 'drum_coastdown', 'v', 'T', 'D', ?, '2026-12-01T00:00:00.000Z', '[]')",
        )
        .bind(fit)
        .bind(key)
        .execute(&pool)
        .await
        .expect("fit");
        for (position, trace) in traces.iter().enumerate() {
            sqlx::query("insert into fit_trace (fit_id, trace_id, position) values (?, ?, ?)")
                .bind(fit)
                .bind(trace)
                .bind(position as i64)
                .execute(&pool)
                .await
                .expect("fit_trace");
        }
    }
    // Fit 1 has a GUM budget in its standards, fit 2 standards without one.
    for (fit, standards) in [
        (1, r#"{"uncertainty_budget": {"combined": 2.5e-5}}"#),
        (2, r#"{"cr_n_per_kn": 5.0}"#),
    ] {
        sqlx::query(
            "insert into fit_detail (fit_id, options, rig_snapshot, report, standards)
             values (?, '{}', '{}', '{}', ?)",
        )
        .bind(fit)
        .bind(standards)
        .execute(&pool)
        .await
        .expect("fit_detail");
    }
    pool.close().await;

    let config = rrlab::config::Config::for_database(&path);
    let db = rrlab::db::open(&config).await.expect("migrated");
    let pool = db.as_sqlite().expect("a SQLite file").clone();
    let combined: Vec<Option<f64>> =
        sqlx::query_scalar("select cr_steady_uc from fit order by fit_id")
            .fetch_all(&pool)
            .await
            .expect("combined uncertainties");
    assert_eq!(
        combined,
        [Some(2.5e-5), None],
        "filled from the stored budgets (schema 16)"
    );
    let keys: Vec<String> = sqlx::query_scalar("select content_key from fit order by fit_id")
        .fetch_all(&pool)
        .await
        .expect("keys");
    assert_eq!(
        keys,
        ["aa,bb", "aa,bb"],
        "sorted hashes, whatever the trace order"
    );
    db.close().await;
}

#[tokio::test]
async fn the_run_set_lookup_searches_its_whole_index() {
    // Each stored fit looks up its run set (tyre, model, content). A search by tyre and model
    // alone reads every fit of the tyre, and the cost of storing grows with the history.
    let dir = tempfile::tempdir().expect("dir");
    let config = rrlab::config::Config::for_database(dir.path().join("lab.sqlite"));
    let db = rrlab::db::open(&config).await.expect("migrated");
    let pool = db.as_sqlite().expect("a SQLite file").clone();
    let sql = format!("explain query plan {}", rrlab::db::summary::run_set_sql());
    let plan: Vec<String> = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind("T1")
        .bind("pendulum")
        .bind("abc")
        .bind("")
        .fetch_all(&pool)
        .await
        .expect("plan")
        .iter()
        .map(|row| row.get::<String, _>("detail"))
        .collect();
    let searches: Vec<&String> = plan
        .iter()
        .filter(|d| d.starts_with("SEARCH fit ") || d.starts_with("SCAN fit"))
        .collect();
    assert_eq!(searches.len(), 2, "one search per branch: {plan:#?}");
    assert!(
        searches
            .iter()
            .any(|d| d.contains("fit_by_content") && d.contains("content_key=?")),
        "by content key: {plan:#?}"
    );
    assert!(
        searches
            .iter()
            .any(|d| d.contains("fit_by_run") && d.contains("trace_key=?")),
        "by trace key: {plan:#?}"
    );
}
