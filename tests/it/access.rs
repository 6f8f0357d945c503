//! Access control and pipeline-safe writes: the role matrix over every documented operation,
//! revoked tokens, idempotent retries (sequential and concurrent), and the first-start token.
//! That no token value reaches the log is checked in `tests/token_log.rs`, a binary of its own.

use serde_json::{Value, json};

use crate::harness::{TestApp, operations, pendulum_csv};

#[tokio::test]
async fn every_route_answers_401_403_or_success_by_role() {
    // Servers of their own in this module: the matrix registers the standard ids, the retry
    // test counts rows, and the first-start test reads the first start's token.
    let app = TestApp::spawn().await;
    operations::run_matrix(&app).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn retries_with_one_idempotency_key_store_one_trace() {
    let app = TestApp::spawn().await;
    app.seed_register().await;
    let csv = pendulum_csv(300);
    let post = |key: &'static str, body: String| {
        app.client
            .post(app.url("/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1"))
            .header("content-type", "text/csv")
            .header("idempotency-key", key)
            .body(body)
            .send()
    };
    let first = post("run-0042", csv.clone()).await.expect("first");
    assert_eq!(first.status(), 201);
    let first_body: Value = first.json().await.expect("json");
    let again = post("run-0042", csv.clone()).await.expect("retry");
    assert_eq!(again.status(), 201, "the retry gets the original status");
    assert_eq!(
        again
            .headers()
            .get("idempotent-replayed")
            .and_then(|v| v.to_str().ok()),
        Some("true")
    );
    let again_body: Value = again.json().await.expect("json");
    assert_eq!(
        again_body["trace"]["trace_id"], first_body["trace"]["trace_id"],
        "same ids"
    );
    assert_eq!(app.stored_rows().await, [1, 1, 1]);

    let other = post("run-0042", pendulum_csv(301))
        .await
        .expect("other body");
    assert_eq!(other.status(), 422);
    let problem: Value = other.json().await.expect("json");
    assert!(
        problem["detail"]
            .as_str()
            .unwrap_or_default()
            .contains("different request")
    );
    assert_eq!(app.stored_rows().await, [1, 1, 1]);

    // Eight concurrent retries of a new request: one trace.
    let csv2 = pendulum_csv(250);
    let mut tasks = Vec::new();
    for _ in 0..8 {
        let (client, url, body) = (
            app.client.clone(),
            app.url("/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1"),
            csv2.clone(),
        );
        tasks.push(tokio::spawn(async move {
            let response = client
                .post(url)
                .header("content-type", "text/csv")
                .header("idempotency-key", "run-0043")
                .body(body)
                .send()
                .await
                .expect("request");
            assert_eq!(response.status(), 201);
            response.json::<Value>().await.expect("json")
        }));
    }
    let mut ids = std::collections::BTreeSet::new();
    for task in tasks {
        ids.insert(task.await.expect("task")["trace"]["trace_id"].to_string());
    }
    assert_eq!(
        ids.len(),
        1,
        "every concurrent retry names the same trace: {ids:?}"
    );
    assert_eq!(app.stored_rows().await, [2, 2, 2]);

    // Fits take keys too.
    let trace_id = first_body["trace"]["trace_id"].as_i64().unwrap_or_default();
    let fit = |key: &'static str| {
        app.client
            .post(app.url("/api/v1/fits"))
            .header("idempotency-key", key)
            .json(&json!({"trace_ids": [trace_id], "options": {"contact_patch_m": 0.22}}))
            .send()
    };
    let a = fit("fit-1").await.expect("fit");
    let b = fit("fit-1").await.expect("fit");
    assert_eq!(a.status(), 422, "this trace cannot be fitted");
    assert_eq!(
        b.status(),
        a.status(),
        "a refused fit is refused the same way on retry"
    );
    assert_eq!(
        b.headers()
            .get("idempotent-replayed")
            .and_then(|v| v.to_str().ok()),
        Some("true"),
        "the retry is the stored answer, not a second attempt"
    );
}

/// A client that gives up mid-request (its timeout) leaves no stuck key: a retry without a
/// timeout is answered within about one lease (it was 409 after 120 s), and one trace is stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_its_client_abandons_leaves_no_stuck_key() {
    let app = TestApp::spawn_with(|c| c.idempotency_lease_s = 4).await;
    app.seed_register().await;
    let token = app.token("technician", "impatient-daq").await;
    let impatient = reqwest::Client::builder()
        .default_headers(
            [(
                reqwest::header::AUTHORIZATION,
                format!("Bearer {token}").parse().expect("header"),
            )]
            .into_iter()
            .collect(),
        )
        .timeout(std::time::Duration::from_millis(150))
        .build()
        .expect("client");
    let patient = crate::harness::client_with_token(&token);
    let csv = pendulum_csv(120_000);
    let url = app.url("/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1&contact_patch_m=0.22");
    let gave_up = impatient
        .post(&url)
        .header("content-type", "text/csv")
        .header("idempotency-key", "abandoned-1")
        .body(csv.clone())
        .send()
        .await;
    assert!(
        gave_up.is_err(),
        "the first request must be abandoned for this test to mean anything"
    );
    let started = std::time::Instant::now();
    let retry = patient
        .post(&url)
        .header("content-type", "text/csv")
        .header("idempotency-key", "abandoned-1")
        .body(csv)
        .send()
        .await
        .expect("retry");
    let waited = started.elapsed();
    assert_eq!(retry.status(), 201);
    assert!(
        waited < std::time::Duration::from_secs(3 * 4),
        "the retry waited {waited:?}"
    );
    let answer: Value = retry.json().await.expect("json");
    assert!(answer["trace"]["trace_id"].is_i64(), "{answer}");
    assert_eq!(app.stored_rows().await, [1, 1, 1], "one trace for the key");
}

#[tokio::test]
async fn first_start_writes_an_owner_only_token_and_refuses_open_binds_without_one() {
    let app = TestApp::spawn().await;
    let file = app.admin_token_file.clone();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&file)
            .expect("token file")
            .permissions()
            .mode()
            & 0o777;
        assert_eq!(mode, 0o600, "owner-only");
    }
    let (status, tokens) = app.get_json("/api/v1/tokens").await;
    assert_eq!(status, 200);
    assert_eq!(tokens[0]["name"], "bootstrap admin");
    assert!(
        tokens.to_string().find(&app.admin_token).is_none(),
        "listings never show token values"
    );

    let dir = tempfile::tempdir().expect("dir");
    let mut open = rrlab::config::Config::for_database(dir.path().join("open.sqlite"));
    open.bind = "0.0.0.0:0".parse().expect("addr");
    let refused = rrlab::app::prepare(&open)
        .await
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        refused.contains("refusing to listen on 0.0.0.0"),
        "{refused}"
    );
    assert!(!rrlab::app::admin_token_file(&open).exists());
}

/// After sign-in only a same-origin path is followed: every trick that resolves to another
/// host, and every value a `Location` header cannot carry, lands on `/`, never on a 500.
#[tokio::test]
async fn sign_in_redirects_only_to_same_origin_paths() {
    let app = TestApp::spawn().await;
    let client = reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .expect("client");
    for (next, want) in [
        ("/tyres", "/tyres"),
        ("//evil.example", "/"),
        ("/\\evil.example", "/"),
        ("/\t/evil.example", "/"),
        ("/\n/evil.example", "/"),
        ("/ü", "/"),
        ("https://evil.example/", "/"),
    ] {
        let response = client
            .post(app.url("/signin"))
            .form(&[("token", app.admin_token.as_str()), ("next", next)])
            .send()
            .await
            .expect("sign in");
        assert_eq!(response.status().as_u16(), 303, "{next:?}");
        let location = response
            .headers()
            .get("location")
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default();
        assert_eq!(location, want, "next = {next:?}");
    }
}

/// The first-start token goes only to its owner-only file: a redirected stdout (a log file)
/// shows the file's path, never the token. An existing token file readable by others, or a
/// link at its path, stops the server before it serves anything.
#[tokio::test]
async fn the_bootstrap_token_stays_in_its_owner_only_file() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().expect("dir");
    let database = dir.path().join("lab.sqlite");
    let printed = run_once(&database, "info", "/api/v1/health").await;
    let file = rrlab::app::admin_token_file(&rrlab::config::Config::for_database(&database));
    let token = std::fs::read_to_string(&file).expect("token file");
    assert!(printed.contains(&file.display().to_string()), "{printed}");
    assert!(
        !printed.contains(token.trim()),
        "the token went to a non-terminal stdout"
    );

    // Loosened permissions: the next start refuses, naming the fix.
    std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o644)).expect("chmod");
    let refused = rrlab::app::prepare(&rrlab::config::Config::for_database(&database))
        .await
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(refused.contains("readable by others"), "{refused}");
    assert!(refused.contains("chmod 600"), "{refused}");

    // A link planted at the token path of a new database is never followed.
    let target = dir.path().join("elsewhere");
    let fresh = dir.path().join("fresh.sqlite");
    let link = rrlab::app::admin_token_file(&rrlab::config::Config::for_database(&fresh));
    std::os::unix::fs::symlink(&target, &link).expect("symlink");
    let refused = rrlab::app::prepare(&rrlab::config::Config::for_database(&fresh))
        .await
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(refused.contains("symbolic link"), "{refused}");
    assert!(!target.exists(), "nothing was written through the link");
}

/// Sign-in and the page forms take a few KiB: a large body is refused as a 413 problem
/// before the server buffers it, and a body of another media type is a 415 problem.
#[tokio::test]
async fn page_forms_refuse_large_and_foreign_bodies_as_problems() {
    let app = TestApp::spawn().await;
    let client = reqwest::Client::new();
    let big = format!("token={}", "a".repeat(2 * 1024 * 1024));
    for (body, content_type, want) in [
        (big, "application/x-www-form-urlencoded", 413),
        ("token=x".to_owned(), "application/json", 415),
    ] {
        let response = client
            .post(app.url("/signin"))
            .header("content-type", content_type)
            .body(body)
            .send()
            .await
            .expect("post");
        assert_eq!(response.status().as_u16(), want);
        let media = crate::harness::content_type(&response);
        assert!(media.starts_with("application/problem+json"), "{media}");
    }
}

/// Pages carry a policy that runs no script and forbids framing; every answer says not to
/// sniff its media type.
#[tokio::test]
async fn pages_carry_security_headers() {
    let app = TestApp::spawn().await;
    let page = reqwest::get(app.url("/signin")).await.expect("page");
    let header = |r: &reqwest::Response, name: &str| {
        r.headers()
            .get(name)
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_owned()
    };
    let csp = header(&page, "content-security-policy");
    assert!(csp.contains("default-src 'none'"), "{csp}");
    assert!(csp.contains("frame-ancestors 'none'"), "{csp}");
    assert!(!csp.contains("script-src"), "no script is allowed: {csp}");
    assert_eq!(header(&page, "x-frame-options"), "DENY");
    assert_eq!(header(&page, "x-content-type-options"), "nosniff");
    let api = app
        .client
        .get(app.url("/api/v1/health"))
        .send()
        .await
        .expect("health");
    assert_eq!(header(&api, "x-content-type-options"), "nosniff");
}

/// Behind a TLS proxy `--secure-cookies` marks the session cookie `Secure`; without it the
/// cookie works over plain HTTP. Each sign-in sweeps the sessions that have expired.
#[tokio::test]
async fn session_cookies_can_be_secure_and_expired_sessions_are_purged() {
    let no_redirect = || {
        reqwest::Client::builder()
            .redirect(reqwest::redirect::Policy::none())
            .build()
            .expect("client")
    };
    let cookie_of = |r: &reqwest::Response| {
        r.headers()
            .get("set-cookie")
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_owned()
    };
    let plain = TestApp::spawn().await;
    let response = no_redirect()
        .post(plain.url("/signin"))
        .form(&[("token", plain.admin_token.as_str()), ("next", "/")])
        .send()
        .await
        .expect("sign in");
    assert!(!cookie_of(&response).contains("Secure"));

    let secure = TestApp::spawn_with(|c| c.secure_cookies = true).await;
    let records = secure.records().await;
    records
        .execute(
            "insert into session (session_hash, token_id, csrf, expires_at)
             values ('stale', (select min(token_id) from token), 'x', '2020-01-01T00:00:00.000Z')",
        )
        .await;
    let response = no_redirect()
        .post(secure.url("/signin"))
        .form(&[("token", secure.admin_token.as_str()), ("next", "/")])
        .send()
        .await
        .expect("sign in");
    assert_eq!(response.status().as_u16(), 303);
    assert!(
        cookie_of(&response).contains("; Secure"),
        "{}",
        cookie_of(&response)
    );
    let (stale, live) = records
        .pair("select count(*) filter (where session_hash = 'stale'), count(*) from session")
        .await;
    assert_eq!(
        (stale, live),
        (0, 1),
        "the expired session is gone, the new one kept"
    );
}

/// A request that outlives `--request-timeout-s` (here a body that stops arriving) is
/// abandoned with a 408 problem, and nothing of it is stored.
#[tokio::test]
async fn a_stalled_request_times_out_as_a_problem() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let app = TestApp::spawn_with(|c| c.request_timeout_s = 1).await;
    let address = app.base.trim_start_matches("http://").to_owned();
    let mut socket = tokio::net::TcpStream::connect(&address)
        .await
        .expect("connect");
    let head = format!(
        "POST /api/v1/traces?kind=pendulum&tyre_id=T&rig_id=R HTTP/1.1\r\nHost: {address}\r\n\
         Authorization: Bearer {}\r\nContent-Type: text/csv\r\nContent-Length: 100000\r\n\r\nt_s,angle_rad\n0,0.5\n",
        app.admin_token
    );
    socket.write_all(head.as_bytes()).await.expect("send");
    let mut answer = Vec::new();
    let read = tokio::time::timeout(
        std::time::Duration::from_secs(20),
        socket.read_to_end(&mut answer),
    )
    .await;
    assert!(read.is_ok(), "the server answered and closed");
    let text = String::from_utf8_lossy(&answer);
    assert!(text.starts_with("HTTP/1.1 408"), "{text}");
    assert!(text.contains("application/problem+json"), "{text}");
    assert!(text.contains("urn:rrlab:problem:timeout"), "{text}");
    assert_eq!(app.stored_rows().await, [0, 0, 0]);
}

/// A body declared larger than the upload limit is refused as a 413 problem at once, before
/// the client sends it.
#[tokio::test]
async fn a_declared_oversized_body_is_refused_up_front() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let app = TestApp::spawn_with(|c| c.max_upload_bytes = 1024 * 1024).await;
    let address = app.base.trim_start_matches("http://").to_owned();
    let mut socket = tokio::net::TcpStream::connect(&address)
        .await
        .expect("connect");
    let head = format!(
        "POST /api/v1/traces?kind=pendulum&tyre_id=T&rig_id=R HTTP/1.1\r\nHost: {address}\r\n\
         Authorization: Bearer {}\r\nContent-Type: text/csv\r\nContent-Length: 1000000000\r\n\r\n",
        app.admin_token
    );
    socket.write_all(head.as_bytes()).await.expect("send");
    let mut answer = vec![0u8; 4096];
    let n = tokio::time::timeout(std::time::Duration::from_secs(10), socket.read(&mut answer))
        .await
        .expect("answered without waiting for the body")
        .expect("read");
    let text = String::from_utf8_lossy(&answer[..n]);
    assert!(text.starts_with("HTTP/1.1 413"), "{text}");
    assert!(text.contains("application/problem+json"), "{text}");
}

/// Even at debug level the log names a request's path, never its query string, where a
/// careless client may put a token.
#[tokio::test]
async fn the_log_never_shows_a_query_string() {
    let dir = tempfile::tempdir().expect("dir");
    let log = run_once(
        &dir.path().join("lab.sqlite"),
        "debug",
        "/api/v1/health?access_token=rrlab_SECRET123",
    )
    .await;
    assert!(log.contains("/api/v1/health"), "the path is logged: {log}");
    assert!(
        !log.contains("SECRET123"),
        "the query string leaked into the log"
    );
}

/// After a few unknown tokens from one address the server makes it wait (429 with
/// Retry-After, no lookup), doubling each time; a valid token afterwards clears the address.
#[tokio::test]
async fn unknown_tokens_from_one_address_meet_a_back_off() {
    let app = TestApp::spawn().await;
    let wrong = crate::harness::client_with_token("rrlab_0000");
    let url = app.url("/api/v1/tyres");
    let mut statuses = Vec::new();
    for _ in 0..7 {
        let response = wrong.get(&url).send().await.expect("request");
        statuses.push(response.status().as_u16());
        if response.status().as_u16() == 429 {
            let retry: u64 = response
                .headers()
                .get("retry-after")
                .and_then(|v| v.to_str().ok())
                .and_then(|v| v.parse().ok())
                .unwrap_or_default();
            assert!((1..=60).contains(&retry), "Retry-After {retry}");
        }
    }
    assert_eq!(statuses, [401, 401, 401, 401, 401, 401, 429]);
    tokio::time::sleep(std::time::Duration::from_millis(1100)).await;
    let (status, _) = app.get_json("/api/v1/tyres").await;
    assert_eq!(status, 200, "a valid token after the wait");
    let status = wrong.get(&url).send().await.expect("request").status();
    assert_eq!(status.as_u16(), 401, "the success cleared the address");
}

/// Runs the real binary on `database` with `RUST_LOG=log_level`, stdout and stderr to files
/// (not a terminal), until `path` answers; stops it and returns all it wrote.
async fn run_once(database: &std::path::Path, log_level: &str, path: &str) -> String {
    let dir = database.parent().expect("a directory");
    let (out, err) = (dir.join("stdout.log"), dir.join("stderr.log"));
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("port");
    let mut child = tokio::process::Command::new(env!("CARGO_BIN_EXE_rrlab"))
        .arg("--database")
        .arg(database)
        .arg("--bind")
        .arg(format!("127.0.0.1:{port}"))
        .env("RUST_LOG", log_level)
        .stdout(std::fs::File::create(&out).expect("stdout file"))
        .stderr(std::fs::File::create(&err).expect("stderr file"))
        .kill_on_drop(true)
        .spawn()
        .expect("start rrlab");
    let url = format!("http://127.0.0.1:{port}{path}");
    crate::harness::wait_until(
        "the server answers",
        std::time::Duration::from_secs(30),
        || {
            let url = url.clone();
            async move {
                reqwest::get(&url)
                    .await
                    .ok()
                    .filter(|r| r.status().is_success())
                    .map(|_| ())
            }
        },
    )
    .await;
    child.kill().await.expect("stop");
    std::fs::read_to_string(&out).expect("stdout") + &std::fs::read_to_string(&err).expect("stderr")
}

/// Signs in at `/signin` with `token` and returns the session cookie (`name=value`).
async fn session_cookie(app: &TestApp, token: &str) -> String {
    let client = reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .expect("client");
    let response = client
        .post(app.url("/signin"))
        .form(&[("token", token), ("next", "/")])
        .send()
        .await
        .expect("sign in");
    assert_eq!(response.status(), 303);
    response
        .headers()
        .get("set-cookie")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .expect("a session cookie")
        .to_owned()
}

/// A signed-in browser reads the API with its session (the pages' download links), with its
/// token's role; it cannot write with the cookie alone, and a stale cookie is a 401.
#[tokio::test]
async fn a_browser_session_reads_the_api_with_its_role_but_cannot_write() {
    let app = TestApp::spawn().await;
    let seed = app.seed_register().await;
    let (status, _, _) = app
        .upload_csv(&seed.pendulum_query(), pendulum_csv(300))
        .await;
    assert_eq!(status, 201);
    let reader = app.token("reader", "designer").await;
    let cookie = session_cookie(&app, &reader).await;
    let plain = reqwest::Client::new();
    let get = |path: &str| {
        plain
            .get(app.url(path))
            .header("cookie", cookie.clone())
            .send()
    };
    for path in [
        "/api/v1/traces",
        "/api/v1/fits",
        "/api/v1/tyres/T1/history?format=csv",
    ] {
        let response = get(path).await.expect("get");
        assert_eq!(response.status(), 200, "{path} with a reader's session");
    }
    let trace_id = get("/api/v1/traces")
        .await
        .expect("list")
        .json::<Value>()
        .await
        .expect("json")["items"][0]["trace_id"]
        .as_i64()
        .expect("a trace");
    let raw = get(&format!("/api/v1/traces/{trace_id}/raw"))
        .await
        .expect("raw");
    assert_eq!(raw.status(), 200);
    assert_eq!(
        raw.text().await.expect("text"),
        pendulum_csv(300),
        "the raw bytes"
    );
    let tokens = get("/api/v1/tokens").await.expect("tokens");
    assert_eq!(tokens.status(), 403, "a reader's session is a reader");
    let write = plain
        .post(app.url("/api/v1/tyres"))
        .header("cookie", cookie.clone())
        .json(&json!({"tyre_id": "VIA-COOKIE", "class": "C1"}))
        .send()
        .await
        .expect("post");
    assert_eq!(write.status(), 401, "writes need a bearer token");
    let stale = plain
        .get(app.url("/api/v1/traces"))
        .header("cookie", "rrlab_session=not-a-session")
        .send()
        .await
        .expect("get");
    assert_eq!(stale.status(), 401);
}

/// A form the session's role may not send is answered 403 with the form again, its entries
/// kept and the reason shown (it was a bare "403: forbidden" that lost them).
#[tokio::test]
async fn a_refused_form_keeps_its_entries() {
    let app = TestApp::spawn().await;
    let technician = app.token("technician", "bench tablet").await;
    let cookie = session_cookie(&app, &technician).await;
    let plain = reqwest::Client::new();
    let upload_page = plain
        .get(app.url("/upload"))
        .header("cookie", cookie.clone())
        .send()
        .await
        .expect("page")
        .text()
        .await
        .expect("html");
    let csrf = upload_page
        .split("name=\"csrf\" value=\"")
        .nth(1)
        .and_then(|rest| rest.split('"').next())
        .expect("the page's CSRF value")
        .to_owned();
    let refused = plain
        .post(app.url("/rigs/new"))
        .header("cookie", cookie)
        .form(&[
            ("csrf", csrf.as_str()),
            ("rig_id", "DRUM-KEEP-ME"),
            ("kind", "drum"),
            ("drum_radius_m", "1.0"),
            ("drum_inertia_kg_m2", "1000"),
        ])
        .send()
        .await
        .expect("post");
    assert_eq!(refused.status(), 403);
    let html = refused.text().await.expect("html");
    assert!(
        html.contains("value=\"DRUM-KEEP-ME\""),
        "the entries are kept"
    );
    assert!(
        html.contains("needs the admin role"),
        "and the reason is shown"
    );
    let (status, _) = app.get_json("/api/v1/rigs/DRUM-KEEP-ME").await;
    assert_eq!(status, 404, "nothing was stored");
}
