//! Blobs by content address: where the bytes live (the database, a directory), that a record
//! never points at a missing blob, that the same content is stored once, that the sweeper
//! removes only what no record refers to, and that traces stored before blobs had addresses
//! move into the store at start.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use serde_json::json;
use sha2::{Digest, Sha256};

use crate::harness::{TestApp, pendulum_csv, wait_until};

fn sha256(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

/// Where a directory store keeps the blob at `address`.
fn blob_file(dir: &Path, address: &str) -> PathBuf {
    dir.join("sha256").join(&address[..2]).join(address)
}

async fn open(database: &Path) -> sqlx::SqlitePool {
    sqlx::SqlitePool::connect(&format!("sqlite://{}", database.display()))
        .await
        .expect("open the test database")
}

/// A server on a directory blob store of its own (`<temp>/blobs`), with settings changed by
/// `adjust`, on a SQLite file (for tests that edit rows in SQLite's SQL); returns the folder
/// (kept while the test runs), the store and the server.
async fn on_directory(
    adjust: impl FnOnce(&mut rrlab::config::Config) + Send + 'static,
) -> (tempfile::TempDir, PathBuf, TestApp) {
    on_directory_with(true, adjust).await
}

/// [`on_directory`] on the suite's records database (SQLite, or PostgreSQL with
/// `RRLAB_TEST_DATABASE=postgres`), for tests whose SQL both engines read.
async fn on_directory_any_database(
    adjust: impl FnOnce(&mut rrlab::config::Config) + Send + 'static,
) -> (tempfile::TempDir, PathBuf, TestApp) {
    on_directory_with(false, adjust).await
}

async fn on_directory_with(
    sqlite: bool,
    adjust: impl FnOnce(&mut rrlab::config::Config) + Send + 'static,
) -> (tempfile::TempDir, PathBuf, TestApp) {
    let dir = tempfile::tempdir().expect("dir");
    let store = dir.path().join("blobs");
    let location = store.clone();
    let configure = move |config: &mut rrlab::config::Config| {
        config.blob_store = rrlab::db::blobs::BlobLocation::Directory(location);
        adjust(config);
    };
    let app = if sqlite {
        TestApp::spawn_sqlite_with(configure).await
    } else {
        TestApp::spawn_with(configure).await
    };
    (dir, store, app)
}

/// A time `seconds` ago as the records store it, quoted for SQL (a literal both engines read
/// as a time).
fn ago(seconds: i64) -> String {
    format!(
        "'{}'",
        rrlab::timestamp::Timestamp::now().plus_seconds(-seconds)
    )
}

/// Makes the rows of every blob a trace refers to three hours old, older than any grace time.
async fn age_referenced_rows(pool: &sqlx::SqlitePool) {
    sqlx::query(
        "update blob set created_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now', '-3 hours')
          where sha256 in (select raw_sha256 from trace union select samples_sha256 from trace)",
    )
    .execute(pool)
    .await
    .expect("age the referenced rows");
}

/// A trace's raw bytes as the server serves them (asserting a 200).
async fn raw_bytes(app: &TestApp, trace_id: impl std::fmt::Display) -> Vec<u8> {
    let answer = app
        .client
        .get(app.url(&format!("/api/v1/traces/{trace_id}/raw")))
        .send()
        .await
        .expect("raw");
    assert_eq!(answer.status(), 200, "raw bytes of trace {trace_id}");
    answer.bytes().await.expect("bytes").to_vec()
}

#[tokio::test]
async fn a_directory_store_holds_the_bytes_and_the_database_only_their_index() {
    let (_dir, store, app) = on_directory(|_| {}).await;
    let seed = app.seed_register().await;
    let csv = pendulum_csv(4000);
    let (status, _, body) = app.upload_csv(&seed.pendulum_query(), csv.clone()).await;
    assert_eq!(status, 201, "{body}");
    let trace_id = body["trace"]["trace_id"].as_i64().expect("trace id");
    let address = body["trace"]["raw_sha256"]
        .as_str()
        .expect("sha")
        .to_owned();
    assert_eq!(address, sha256(csv.as_bytes()));

    // The raw bytes are a file named by their address, byte for byte as uploaded.
    let on_disk = std::fs::read(blob_file(&store, &address)).expect("the raw blob's file");
    assert_eq!(on_disk, csv.as_bytes());
    // The database holds the index row, not the bytes.
    let pool = open(&app.database).await;
    let (size, has_bytes): (i64, bool) =
        sqlx::query_as("select size, bytes is not null from blob where sha256 = ?")
            .bind(&address)
            .fetch_one(&pool)
            .await
            .expect("the blob's index row");
    assert_eq!(size as usize, csv.len());
    assert!(
        !has_bytes,
        "a directory store keeps no bytes in the database"
    );
    let samples: String = sqlx::query_scalar("select samples_sha256 from trace where trace_id = ?")
        .bind(trace_id)
        .fetch_one(&pool)
        .await
        .expect("the samples' address");
    let samples_file = std::fs::read(blob_file(&store, &samples)).expect("the samples' file");
    assert_eq!(
        sha256(&samples_file),
        samples,
        "the samples' file is its address's content"
    );

    // Reads come from the store: the raw download, the samples and a fit.
    assert_eq!(raw_bytes(&app, trace_id).await, csv.as_bytes());
    let (status, fit) = app
        .post_json(
            "/api/v1/fits",
            &json!({"trace_ids": [trace_id], "options": {"contact_patch_m": 0.22}}),
        )
        .await;
    assert_eq!(status, 201, "{fit}");
    let (status, ready) = app.get_json("/api/v1/health/ready").await;
    assert_eq!(status, 200, "{ready}");
    app.stop().await;
}

#[tokio::test]
async fn the_same_content_uploaded_twice_is_stored_once_and_read_by_both() {
    let app = TestApp::spawn_sqlite_with(|_| {}).await;
    let seed = app.seed_register().await;
    let csv = pendulum_csv(3000);
    let mut ids = Vec::new();
    for _ in 0..2 {
        let (status, _, body) = app.upload_csv(&seed.pendulum_query(), csv.clone()).await;
        assert_eq!(status, 201, "{body}");
        ids.push(body["trace"]["trace_id"].as_i64().expect("id"));
    }
    assert_ne!(ids[0], ids[1], "two uploads are two traces");
    let pool = open(&app.database).await;
    let blobs: i64 = sqlx::query_scalar("select count(*) from blob")
        .fetch_one(&pool)
        .await
        .expect("count");
    assert_eq!(
        blobs, 2,
        "one raw blob and one samples blob for both traces"
    );
    for id in ids {
        assert_eq!(raw_bytes(&app, id).await, csv.as_bytes());
    }
    app.stop().await;
}

/// Sets a file's modification time `age` into the past, as if written then.
fn age_file(path: &Path, age: Duration) {
    let file = std::fs::File::options()
        .write(true)
        .open(path)
        .expect("open to age");
    file.set_modified(SystemTime::now() - age)
        .expect("set mtime");
}

/// Writes `bytes` into a directory store under their address, as an upload that failed
/// before its record committed would leave them (with their row, `age_s` seconds old, when
/// `row`).
async fn plant(store: &Path, app: &TestApp, bytes: &[u8], row: Option<i64>) -> PathBuf {
    let path = blob_file(store, &sha256(bytes));
    std::fs::create_dir_all(path.parent().expect("parent")).expect("dirs");
    std::fs::write(&path, bytes).expect("plant");
    if let Some(age_s) = row {
        let records = app.records().await;
        records
            .execute_built(format!(
                "insert into blob (sha256, size, created_at) values ('{}', {}, {})",
                sha256(bytes),
                bytes.len(),
                ago(age_s)
            ))
            .await;
        records.close().await;
    }
    path
}

#[tokio::test]
async fn the_sweeper_removes_old_blobs_no_record_refers_to_and_nothing_else() {
    let (_dir, store, app) = on_directory_any_database(|config| {
        config.request_timeout_s = 2;
        config.blob_grace_s = 60;
        config.sweep_interval_s = 1;
    })
    .await;
    let old_orphan = plant(&store, &app, b"an upload that failed", Some(7200)).await;
    let young_orphan = plant(&store, &app, b"an upload still running", Some(1)).await;
    // An object with no row is not this database's (another deployment's, or put there by
    // hand): never removed.
    let foreign = plant(&store, &app, b"not ours", None).await;
    age_file(&foreign, Duration::from_secs(7200));

    let seed = app.seed_register().await;
    let csv = pendulum_csv(3000);
    let (status, _, body) = app.upload_csv(&seed.pendulum_query(), csv.clone()).await;
    assert_eq!(status, 201, "{body}");
    let raw_address = body["trace"]["raw_sha256"]
        .as_str()
        .expect("sha")
        .to_owned();
    let referenced = blob_file(&store, &raw_address);
    // A referenced blob is kept however old its row is.
    let records = app.records().await;
    records
        .execute_built(format!(
            "update blob set created_at = {}
              where sha256 in (select raw_sha256 from trace union select samples_sha256 from trace)",
            ago(3 * 3600)
        ))
        .await;

    wait_until(
        "the sweeper removes the old orphan",
        Duration::from_secs(20),
        || async { (!old_orphan.exists()).then_some(()) },
    )
    .await;
    let old_row = records
        .count_built(format!(
            "select count(*) from blob where sha256 = '{}'",
            sha256(b"an upload that failed")
        ))
        .await;
    assert_eq!(old_row, 0, "its row goes with it");
    // Two more sweeps, to be sure the others are kept and not merely not reached yet.
    tokio::time::sleep(Duration::from_millis(2500)).await;
    assert!(
        young_orphan.exists(),
        "an orphan younger than the grace time is kept"
    );
    assert!(referenced.exists(), "a blob a record refers to is kept");
    assert!(foreign.exists(), "an object without a row is left alone");
    assert_eq!(
        raw_bytes(&app, &body["trace"]["trace_id"]).await,
        csv.as_bytes()
    );
    app.stop().await;
}

/// A row for the blob of `bytes`, two hours old, claimed by a sweeper `claimed` ago (an SQLite
/// time modifier), as a sweeper removing it leaves the row.
async fn claim(pool: &sqlx::SqlitePool, bytes: &[u8], claimed: &str) {
    sqlx::query(
        "insert into blob (sha256, size, created_at, sweeping_at)
         values (?, ?, strftime('%Y-%m-%dT%H:%M:%fZ', 'now', '-2 hours'),
                 strftime('%Y-%m-%dT%H:%M:%fZ', 'now', ?))",
    )
    .bind(sha256(bytes))
    .bind(bytes.len() as i64)
    .bind(claimed)
    .execute(pool)
    .await
    .expect("a sweeper's claim");
}

/// A sweeper's claim on a blob (it is removing the object) holds off an upload of the same
/// content until the claim is gone; a claim its sweeper left behind is cleared after a minute.
#[tokio::test]
async fn an_upload_waits_for_a_sweepers_claim_on_its_content() {
    let (_dir, store, app) = on_directory(|config| {
        config.sweep_interval_s = 0;
    })
    .await;
    let seed = app.seed_register().await;
    let csv = pendulum_csv(2500);
    let address = sha256(csv.as_bytes());
    let pool = open(&app.database).await;
    // A claim made just now, as a sweeper removing this content would hold it.
    claim(&pool, csv.as_bytes(), "-0 seconds").await;
    let upload = tokio::spawn({
        let (client, url) = (
            app.client.clone(),
            app.url(&format!("/api/v1/traces?{}", seed.pendulum_query())),
        );
        let csv = csv.clone();
        async move {
            client
                .post(url)
                .header("content-type", "text/csv")
                .body(csv)
                .send()
                .await
                .expect("upload")
                .status()
        }
    });
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert!(
        !upload.is_finished(),
        "the upload waits while the blob is claimed"
    );
    assert!(
        !blob_file(&store, &address).exists(),
        "and has not written it"
    );
    // The sweeper finishes: its row goes. The upload then writes the blob afresh.
    sqlx::query("delete from blob where sha256 = ?")
        .bind(&address)
        .execute(&pool)
        .await
        .expect("the sweeper's delete");
    let status = tokio::time::timeout(Duration::from_secs(20), upload)
        .await
        .expect("answered once the claim is gone")
        .expect("task");
    assert_eq!(status, 201);
    assert_eq!(
        std::fs::read(blob_file(&store, &address)).expect("written"),
        csv.as_bytes()
    );

    // A claim older than a minute was left by a sweeper that died: cleared, not waited for.
    let csv = pendulum_csv(2600);
    claim(&pool, csv.as_bytes(), "-5 minutes").await;
    let (status, _, body) = app.upload_csv(&seed.pendulum_query(), csv.clone()).await;
    // Held by a live claim, the upload would have given up with a 503 instead.
    assert_eq!(status, 201, "{body}");
    let claim: Option<String> = sqlx::query_scalar("select sweeping_at from blob where sha256 = ?")
        .bind(sha256(csv.as_bytes()))
        .fetch_one(&pool)
        .await
        .expect("the row");
    assert_eq!(claim, None, "the dead sweeper's claim is cleared");
    assert_eq!(
        raw_bytes(&app, &body["trace"]["trace_id"]).await,
        csv.as_bytes()
    );
    app.stop().await;
}

#[tokio::test]
async fn the_sweeper_of_the_database_store_keeps_referenced_rows() {
    let app = TestApp::spawn_sqlite_with(|config| {
        config.blob_store = rrlab::config::BlobLocation::Database;
        config.request_timeout_s = 2;
        config.blob_grace_s = 60;
        config.sweep_interval_s = 1;
    })
    .await;
    let seed = app.seed_register().await;
    let (status, _, body) = app
        .upload_csv(&seed.pendulum_query(), pendulum_csv(3000))
        .await;
    assert_eq!(status, 201, "{body}");
    let pool = open(&app.database).await;
    // An old orphan row, a young one, and the upload's own rows made old.
    for (content, age) in [("old orphan", "-2 hours"), ("young orphan", "-1 seconds")] {
        sqlx::query(
            "insert into blob (sha256, size, created_at, bytes)
             values (?, ?, strftime('%Y-%m-%dT%H:%M:%fZ', 'now', ?), ?)",
        )
        .bind(sha256(content.as_bytes()))
        .bind(content.len() as i64)
        .bind(age)
        .bind(content.as_bytes())
        .execute(&pool)
        .await
        .expect("plant a row");
    }
    age_referenced_rows(&pool).await;
    let old = sha256(b"old orphan");
    wait_until(
        "the sweeper removes the old orphan row",
        Duration::from_secs(20),
        || {
            let (pool, old) = (pool.clone(), old.clone());
            async move {
                let left: i64 = sqlx::query_scalar("select count(*) from blob where sha256 = ?")
                    .bind(old)
                    .fetch_one(&pool)
                    .await
                    .expect("count");
                (left == 0).then_some(())
            }
        },
    )
    .await;
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let left: Vec<String> = sqlx::query_scalar("select sha256 from blob order by sha256")
        .fetch_all(&pool)
        .await
        .expect("rows");
    assert_eq!(
        left.len(),
        3,
        "the young orphan and the trace's two blobs are kept: {left:?}"
    );
    assert!(left.contains(&sha256(b"young orphan")));
    let [traces, with_raw, with_samples] = app.stored_rows().await;
    assert_eq!([traces, with_raw, with_samples], [1, 1, 1]);
    app.stop().await;
}

#[tokio::test]
async fn a_grace_time_within_the_request_limit_is_refused_at_start() {
    let dir = tempfile::tempdir().expect("dir");
    let mut config = rrlab::config::Config::for_database(dir.path().join("x.sqlite"));
    config.request_timeout_s = 300;
    config.blob_grace_s = 300;
    let (db, _) = rrlab::app::prepare(&config).await.expect("prepare");
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let err = rrlab::app::run(listener, db, config, async {})
        .await
        .expect_err("a grace time the sweeper could race with is refused");
    assert!(err.to_string().contains("--blob-grace-s"), "{err}");
}

#[tokio::test]
async fn traces_stored_before_blobs_had_addresses_move_into_the_store_at_start() {
    // A database as schema 9 leaves one the previous version wrote: the trace's raw bytes and
    // samples in `trace_raw` and `trace_samples`, no samples address, no blob rows. Made here
    // from a real upload, whose bytes are put back where the previous version kept them.
    let dir = tempfile::tempdir().expect("dir");
    let database = dir.path().join("old.sqlite");
    let app = TestApp::spawn_on(database.clone(), |config| {
        config.blob_store = rrlab::config::BlobLocation::Database;
    })
    .await;
    let seed = app.seed_register().await;
    let csv = pendulum_csv(3000);
    let (status, _, body) = app.upload_csv(&seed.pendulum_query(), csv.clone()).await;
    assert_eq!(status, 201, "{body}");
    let trace_id = body["trace"]["trace_id"].as_i64().expect("id");
    let (_, samples_before) = app
        .get_json(&format!("/api/v1/traces/{trace_id}/samples"))
        .await;
    app.stop().await;
    let pool = open(&database).await;
    let samples_address: String =
        sqlx::query_scalar("select samples_sha256 from trace where trace_id = ?")
            .bind(trace_id)
            .fetch_one(&pool)
            .await
            .expect("address");
    for statement in [
        "insert into trace_raw (trace_id, bytes)
           select t.trace_id, b.bytes from trace t join blob b on b.sha256 = t.raw_sha256",
        "insert into trace_samples (trace_id, samples)
           select t.trace_id, b.bytes from trace t join blob b on b.sha256 = t.samples_sha256",
        "update trace set samples_sha256 = null",
        "delete from blob",
    ] {
        sqlx::query(statement)
            .execute(&pool)
            .await
            .expect(statement);
    }
    pool.close().await;

    let store = dir.path().join("blobs");
    let location = store.clone();
    let app = TestApp::spawn_on(database.clone(), move |config| {
        config.blob_store = rrlab::db::blobs::BlobLocation::Directory(location);
    })
    .await;
    assert_eq!(raw_bytes(&app, trace_id).await, csv.as_bytes());
    let (status, samples_after) = app
        .get_json(&format!("/api/v1/traces/{trace_id}/samples"))
        .await;
    assert_eq!(status, 200);
    assert_eq!(
        samples_after, samples_before,
        "the same samples, from the store"
    );
    assert_eq!(
        std::fs::read(blob_file(&store, &sha256(csv.as_bytes()))).expect("moved raw"),
        csv.as_bytes()
    );
    assert!(
        blob_file(&store, &samples_address).exists(),
        "moved samples, under the same address"
    );
    let pool = open(&database).await;
    let left: (i64, i64) = sqlx::query_as(
        "select (select count(*) from trace_raw), (select count(*) from trace_samples)",
    )
    .fetch_one(&pool)
    .await
    .expect("counts");
    assert_eq!(
        left,
        (0, 0),
        "the old tables are emptied once their bytes moved"
    );
    app.stop().await;
}

/// The server's environment for an S3 blob store at `s3`: the endpoint, plain HTTP and the
/// credentials, as an operator sets them.
fn s3_env(s3: &crate::harness::s3::S3Settings) -> Vec<(&'static str, String)> {
    vec![
        ("AWS_ENDPOINT", s3.endpoint.clone()),
        ("AWS_ALLOW_HTTP", "true".to_owned()),
        ("AWS_ACCESS_KEY_ID", s3.access_key_id.clone()),
        ("AWS_SECRET_ACCESS_KEY", s3.secret_access_key.clone()),
        ("AWS_REGION", s3.region.clone()),
    ]
}

/// Two server processes on one database and one bucket: uploads to the first are objects in
/// the bucket under their address, byte for byte, and the second reads and fits them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_s3_store_holds_uploads_that_another_instance_reads_and_fits() {
    use crate::harness::process::{pendulum_register, start_with_env};
    use object_store::ObjectStoreExt;
    let Some(s3) = crate::harness::s3::s3_settings() else {
        return;
    };
    let prefix = crate::harness::s3::unique_prefix("blobs");
    let dir = tempfile::tempdir().expect("dir");
    let database = dir.path().join("shared.sqlite");
    let location = format!("s3://{}/{prefix}", s3.bucket);
    let args = ["--blob-store", location.as_str()];
    let env = s3_env(&s3);
    let env: Vec<(&str, &str)> = env.iter().map(|(k, v)| (*k, v.as_str())).collect();
    let binary = env!("CARGO_BIN_EXE_rrlab");
    let first = start_with_env(binary, &database, &args, "warn", &env).await;
    first.register(&pendulum_register()).await;
    let second = start_with_env(binary, &database, &args, "warn", &env).await;

    let mut uploads = Vec::new();
    for rows in [2000, 3000, 4000] {
        let csv = pendulum_csv(rows);
        let answer: serde_json::Value = first
            .client
            .post(format!(
                "{}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1",
                first.base
            ))
            .header("content-type", "text/csv")
            .body(csv.clone())
            .send()
            .await
            .expect("upload")
            .json()
            .await
            .expect("json");
        let id = answer["trace"]["trace_id"]
            .as_i64()
            .unwrap_or_else(|| panic!("{answer}"));
        uploads.push((id, csv));
    }
    let bucket = s3.store();
    for (id, csv) in &uploads {
        let address = sha256(csv.as_bytes());
        let key =
            object_store::path::Path::from(format!("{prefix}/sha256/{}/{address}", &address[..2]));
        let object = bucket.get(&key).await.expect("the raw blob in the bucket");
        assert_eq!(
            object.bytes().await.expect("bytes").as_ref(),
            csv.as_bytes()
        );
        let raw = second
            .client
            .get(format!("{}/api/v1/traces/{id}/raw", second.base))
            .send()
            .await
            .expect("raw from the other instance");
        assert_eq!(raw.status(), 200);
        assert_eq!(raw.bytes().await.expect("bytes").as_ref(), csv.as_bytes());
    }
    let fit = second
        .client
        .post(format!("{}/api/v1/fits", second.base))
        .json(&json!({"trace_ids": [uploads[2].0], "options": {"contact_patch_m": 0.22}}))
        .send()
        .await
        .expect("fit");
    assert_eq!(
        fit.status(),
        201,
        "the other instance fits from the bucket's samples"
    );
    let ready = second
        .client
        .get(format!("{}/api/v1/health/ready", second.base))
        .send()
        .await
        .expect("ready");
    assert_eq!(ready.status(), 200);
    let pool = open(&database).await;
    let in_database: i64 = sqlx::query_scalar("select count(*) from blob where bytes is not null")
        .fetch_one(&pool)
        .await
        .expect("count");
    assert_eq!(
        in_database, 0,
        "no blob bytes in the database with an S3 store"
    );
}

/// A bucket that does not answer: readiness says so, an upload is 503 `blob-store-unavailable`
/// (the retries are bounded), and nothing is stored. Needs no S3 server: the endpoint is a closed port.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unreachable_bucket_is_503_and_stores_nothing() {
    use crate::harness::process::{pendulum_register, start_with_env};
    let closed = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let dir = tempfile::tempdir().expect("dir");
    let database = dir.path().join("down.sqlite");
    let endpoint = format!("http://127.0.0.1:{closed}");
    let env = [
        ("AWS_ENDPOINT", endpoint.as_str()),
        ("AWS_ALLOW_HTTP", "true"),
        ("AWS_ACCESS_KEY_ID", "test"),
        ("AWS_SECRET_ACCESS_KEY", "test"),
        ("AWS_REGION", "us-east-1"),
    ];
    let args = ["--blob-store", "s3://nowhere/rrlab"];
    let server = start_with_env(env!("CARGO_BIN_EXE_rrlab"), &database, &args, "warn", &env).await;
    server.register(&pendulum_register()).await;
    // Bounded retries are what let both requests answer: the test client gives up after 60 s,
    // and the `expect`s below would fail.
    let ready = server
        .client
        .get(format!("{}/api/v1/health/ready", server.base))
        .send()
        .await
        .expect("ready");
    assert_eq!(ready.status(), 503);
    let upload = server
        .client
        .post(format!(
            "{}/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1",
            server.base
        ))
        .header("content-type", "text/csv")
        .body(pendulum_csv(2000))
        .send()
        .await
        .expect("upload");
    assert_eq!(upload.status(), 503);
    assert!(upload.headers().contains_key("retry-after"));
    let problem: serde_json::Value = upload.json().await.expect("problem");
    assert_eq!(
        problem["type"], "urn:rrlab:problem:blob-store-unavailable",
        "{problem}"
    );
    let pool = open(&database).await;
    let traces: i64 = sqlx::query_scalar("select count(*) from trace")
        .fetch_one(&pool)
        .await
        .expect("count");
    assert_eq!(traces, 0, "nothing stored");
}
