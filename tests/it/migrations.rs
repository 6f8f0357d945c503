//! Migrations on a database that already holds data: the rebuild of the tyre table (for class
//! `other`) keeps every row and every reference, and foreign keys still hold afterwards.

use sqlx::Row;
use sqlx::migrate::Migrator;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};

#[tokio::test]
async fn the_tyre_rebuild_keeps_rows_and_references() {
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("lab.sqlite");
    let options = SqliteConnectOptions::new()
        .filename(&path)
        .create_if_missing(true)
        .foreign_keys(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await
        .expect("open");
    let migrations = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/migrations"));
    let migrator = Migrator::new(migrations).await.expect("migrations");
    // The schema as it was before the rebuild, with a tyre and a result that refers to it.
    migrator.run_to(5, &pool).await.expect("migrations 1–5");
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
    let row =
        sqlx::query("select designation, class, load_index, created_by, created_at from tyre")
            .fetch_one(&db)
            .await
            .expect("the tyre is still there");
    assert_eq!(row.get::<String, _>("designation"), "315/80R22.5");
    assert_eq!(row.get::<String, _>("class"), "C3");
    assert_eq!(row.get::<i64, _>("load_index"), 156);
    assert_eq!(row.get::<String, _>("created_by"), "lab");
    assert!(row.get::<String, _>("created_at").starts_with("20"));
    let results: i64 = sqlx::query_scalar("select count(*) from result join tyre using (tyre_id)")
        .fetch_one(&db)
        .await
        .expect("count");
    assert_eq!(results, 1, "the result still refers to its tyre");
    let problems = sqlx::query("pragma foreign_key_check")
        .fetch_all(&db)
        .await
        .expect("check");
    assert!(problems.is_empty(), "no dangling reference");
    sqlx::query("insert into tyre (tyre_id, class) values ('BIKE', 'other')")
        .execute(&db)
        .await
        .expect("class other is accepted");
    let orphan = sqlx::query(
        "insert into result (tyre_id, method, cr, cr_se, source_system, measured_at)
         values ('NO-SUCH-TYRE', 'other', 0.005, 0.0001, 'x', '2026-12-01T00:00:00.000Z')",
    )
    .execute(&db)
    .await;
    assert!(orphan.is_err(), "foreign keys are enforced again");
    db.close().await;
}
