//! `rrlab backup` while the server runs: the copy opens, holds every trace with identical raw
//! bytes, and passes SQLite's integrity check.

use crate::harness::{TestApp, pendulum_csv};
use sqlx::Row;

#[tokio::test]
async fn backup_of_a_running_server_restores_identically() {
    // A server of its own: the backup must hold exactly the traces stored before it.
    // A backup of the database file holds the bytes of traces when they are in it.
    let app = TestApp::spawn_sqlite_with(|config| {
        config.blob_store = rrlab::config::BlobLocation::Database;
    })
    .await;
    app.seed_register().await;
    for rows in [100, 200, 300] {
        let (status, _, _) = app
            .upload_csv("kind=pendulum&tyre_id=T1&rig_id=P1", pendulum_csv(rows))
            .await;
        assert_eq!(status, 201);
    }
    let dir = tempfile::tempdir().expect("dir");
    let copy = dir.path().join("backup.sqlite");
    // The real command, as an operator runs it, against the live database file.
    let output = tokio::process::Command::new(env!("CARGO_BIN_EXE_rrlab"))
        .arg("--database")
        .arg(&app.database)
        .arg("backup")
        .arg(&copy)
        .output()
        .await
        .expect("run rrlab backup");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    // The server still works after the backup.
    let (status, _, _) = app
        .upload_csv("kind=pendulum&tyre_id=T1&rig_id=P1", pendulum_csv(50))
        .await;
    assert_eq!(status, 201);

    let open = |path: &std::path::Path| {
        let url = format!("sqlite://{}?mode=ro", path.display());
        async move { sqlx::SqlitePool::connect(&url).await.expect("open") }
    };
    let (live, restored) = (open(&app.database).await, open(&copy).await);
    let check: String = sqlx::query_scalar("pragma integrity_check")
        .fetch_one(&restored)
        .await
        .expect("check");
    assert_eq!(check, "ok");
    let digest = |pool: sqlx::SqlitePool| async move {
        let rows = sqlx::query("select t.trace_id, t.raw_sha256, b.bytes from trace t join blob b on b.sha256 = t.raw_sha256 order by trace_id")
            .fetch_all(&pool)
            .await
            .expect("rows");
        rows.iter()
            .map(|row| {
                let bytes: Vec<u8> = row.get("bytes");
                (
                    row.get::<i64, _>("trace_id"),
                    row.get::<String, _>("raw_sha256"),
                    hex::encode(<sha2::Sha256 as sha2::Digest>::digest(&bytes)),
                )
            })
            .collect::<Vec<_>>()
    };
    let backed_up = digest(restored).await;
    let now = digest(live).await;
    assert_eq!(
        backed_up.len(),
        3,
        "the backup holds the three traces stored before it"
    );
    assert_eq!(&now[..3], &backed_up[..], "identical traces and raw bytes");
    assert!(
        backed_up.iter().all(|(_, stored, actual)| stored == actual),
        "raw bytes match their SHA-256"
    );
    let again = tokio::process::Command::new(env!("CARGO_BIN_EXE_rrlab"))
        .arg("--database")
        .arg(&app.database)
        .arg("backup")
        .arg(&copy)
        .output()
        .await
        .expect("run");
    assert!(
        !again.status.success(),
        "an existing file is never overwritten"
    );
}
