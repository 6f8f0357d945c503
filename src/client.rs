//! The binary's client commands: `rrlab fit FILE…` (the server's estimator on this machine,
//! nothing stored) and `rrlab upload FILE` (to a server, as a pipeline would, retried safely).

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{Value, json};
use sha2::{Digest, Sha256};

use crate::domain::fit::FitRefusal;
use crate::domain::fit::{FitOptions, Model};
use crate::domain::{NewRig, NewTyre, Rig, Tyre};
use crate::issue::Issue;
use crate::service::analysis::{self, FitInput, FitTrace};
use crate::timestamp::Timestamp;

/// Why a client command failed: its message for a person, and the process exit code
/// (1 the user's input, 2 a refusal by the estimator or the server, 3 the connection).
#[derive(Debug)]
pub struct ClientError {
    /// What went wrong and what to do.
    pub message: String,
    /// The exit code.
    pub code: i32,
}

impl ClientError {
    fn input(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            code: 1,
        }
    }
}

fn issues_text(issues: &[Issue]) -> String {
    issues
        .iter()
        .map(|i| {
            let place = match (&i.field, i.line, i.column) {
                (_, Some(line), Some(column)) => format!("line {line}, column {column}: "),
                (Some(field), _, _) => format!("{field}: "),
                _ => String::new(),
            };
            let code = i
                .code
                .as_ref()
                .map(|c| format!("[{c}] "))
                .unwrap_or_default();
            format!("  - {code}{place}{}", i.message)
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T, ClientError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| ClientError::input(format!("{what} {}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| {
        ClientError::input(format!(
            "{what} {}: line {}, column {}: {e}",
            path.display(),
            e.line(),
            e.column()
        ))
    })
}

/// What `rrlab fit` was given.
#[derive(Debug, Clone)]
pub struct OfflineFit {
    /// Trace files: CSV (metadata from `meta`) or JSON uploads (metadata inside).
    pub files: Vec<PathBuf>,
    /// The rig, as registered with `POST /api/v1/rigs`.
    pub rig_json: PathBuf,
    /// The tyre, as registered with `POST /api/v1/tyres`; class `other` without it.
    pub tyre_json: Option<PathBuf>,
    /// Metadata of the CSV files, `key=value`.
    pub meta: Vec<(String, String)>,
    /// The model; the traces' default without it.
    pub model: Option<String>,
    /// The options as JSON text.
    pub options: Option<String>,
}

/// Fits trace files with the server's own reading and estimation code and returns what the
/// server would store as the fit: model, options used, report, standards. Nothing is stored
/// and no server is needed.
pub fn fit_offline(request: &OfflineFit) -> Result<Value, ClientError> {
    let new_rig: NewRig = read_json(&request.rig_json, "the rig")?;
    let rig = new_rig.validate().map_err(|issues| {
        ClientError::input(format!("the rig is not valid:\n{}", issues_text(&issues)))
    })?;
    let rig = Rig {
        rig_id: rig.rig_id,
        name: rig.name,
        calibration: rig.calibration,
        created_at: Timestamp::now(),
        created_by: None,
    };
    let new_tyre: NewTyre = match &request.tyre_json {
        Some(path) => read_json(path, "the tyre")?,
        None => serde_json::from_value(json!({"tyre_id": "offline", "class": "other"}))
            .map_err(|e| ClientError::input(e.to_string()))?,
    };
    let tyre = new_tyre.validate().map_err(|issues| {
        ClientError::input(format!("the tyre is not valid:\n{}", issues_text(&issues)))
    })?;
    let tyre = Tyre {
        tyre_id: tyre.tyre_id,
        designation: tyre.designation,
        class: tyre.class,
        load_index: tyre.load_index,
        manufacturer: tyre.manufacturer,
        model: tyre.model,
        created_at: Timestamp::now(),
        created_by: None,
    };
    let mut traces = Vec::with_capacity(request.files.len());
    for (i, path) in request.files.iter().enumerate() {
        let raw = std::fs::read(path)
            .map_err(|e| ClientError::input(format!("{}: {e}", path.display())))?;
        let json = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("json"));
        // The ids the server would need are filled in: this trace is on this tyre and rig.
        let mut pairs = request.meta.clone();
        if !json {
            for (key, value) in [("tyre_id", &tyre.tyre_id), ("rig_id", &rig.rig_id)] {
                if !pairs.iter().any(|(k, _)| k == key) {
                    pairs.push((key.to_owned(), value.clone()));
                }
            }
        }
        let (mut summary, trace) =
            crate::service::traces::read_offline(raw, json, if json { &[] } else { &pairs }, &rig)
                .map_err(|issues| {
                    ClientError::input(format!(
                        "{} cannot be read:\n{}",
                        path.display(),
                        issues_text(&issues)
                    ))
                })?;
        summary.trace_id = i as i64 + 1;
        summary.file_name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        traces.push(FitTrace { summary, trace });
    }
    let first = traces
        .first()
        .ok_or_else(|| ClientError::input("give at least one trace file"))?;
    let model = match &request.model {
        Some(text) => Model::parse(text).ok_or_else(|| {
            ClientError::input(format!(
                "'{text}' is not a model: use pendulum, drum_coastdown or vehicle_coastdown"
            ))
        })?,
        None => crate::service::fits::default_model(first.summary.meta.kind, &rig.calibration)
            .ok_or_else(|| ClientError::input("no model fits these traces on this rig"))?,
    };
    let sent: Option<Value> = request
        .options
        .as_deref()
        .map(serde_json::from_str)
        .transpose()
        .map_err(|e| ClientError::input(format!("--options is not JSON: {e}")))?;
    let options = FitOptions::parse(model, sent.as_ref()).map_err(|issues| {
        ClientError::input(format!(
            "the options are not {} options:\n{}",
            model.as_str(),
            issues_text(&issues)
        ))
    })?;
    let outcome = analysis::run(&FitInput {
        traces: &traces,
        rig: &rig,
        tyre: &tyre,
        options: &options,
        parasitic: None,
    });
    match outcome {
        Ok(outcome) => Ok(json!({
            "model": model,
            "model_version": outcome.report.model_version,
            "tyre_id": tyre.tyre_id,
            "rig_id": rig.rig_id,
            "files": request.files,
            "options": outcome.options,
            "rig_snapshot": rig.calibration,
            "report": outcome.report,
            "standards": outcome.standards,
        })),
        Err(FitRefusal::Request(issues)) => Err(ClientError {
            message: format!("the fit request is not valid:\n{}", issues_text(&issues)),
            code: 1,
        }),
        Err(FitRefusal::Data(reasons)) => Err(ClientError {
            message: format!(
                "the data cannot support this fit:\n{}",
                reasons
                    .iter()
                    .map(|w| format!("  - [{}] {}", w.code, w.message))
                    .collect::<Vec<_>>()
                    .join("\n")
            ),
            code: 2,
        }),
    }
}

/// What `rrlab upload` was given.
#[derive(Debug, Clone)]
pub struct UploadRequest {
    /// The trace file: CSV, or a JSON upload carrying its own metadata.
    pub file: PathBuf,
    /// The server's base URL, `http://host:port`.
    pub server: String,
    /// The bearer token.
    pub token: String,
    /// Trace kind; read from the rig when absent.
    pub kind: Option<String>,
    /// The tyre (CSV files).
    pub tyre: Option<String>,
    /// The rig (CSV files).
    pub rig: Option<String>,
    /// Further metadata of a CSV file.
    pub meta: Vec<(String, String)>,
    /// Also fit the trace when its upload made no default fit.
    pub fit: bool,
    /// The fit's options as JSON text.
    pub options: Option<String>,
    /// Attempts per request (connection errors, 5xx, 503, 409 key-in-use).
    pub attempts: u32,
}

/// An answer, read whole.
struct Answered {
    status: reqwest::StatusCode,
    replayed: bool,
    body: bytes::Bytes,
}

/// One request, retried with the same `Idempotency-Key` and body while the answer is a
/// transient failure: no connection, a 5xx (503 with its `Retry-After`), or a 409 saying the
/// first request with the key still runs.
async fn send_retried(
    build: impl Fn() -> reqwest::RequestBuilder,
    attempts: u32,
) -> Result<Answered, ClientError> {
    let attempts = attempts.max(1);
    let mut wait = Duration::from_millis(500);
    let mut last = String::new();
    for attempt in 1..=attempts {
        match build().send().await {
            Ok(response) => {
                let status = response.status();
                let replayed = response.headers().contains_key("idempotent-replayed");
                let retry_after = response
                    .headers()
                    .get("retry-after")
                    .and_then(|v| v.to_str().ok())
                    .and_then(|v| v.parse::<u64>().ok());
                let body = response.bytes().await.unwrap_or_default();
                let key_in_use = status == reqwest::StatusCode::CONFLICT
                    && String::from_utf8_lossy(&body).contains("urn:rrlab:problem:key-in-use");
                if !(status.is_server_error() || key_in_use) || attempt == attempts {
                    return Ok(Answered {
                        status,
                        replayed,
                        body,
                    });
                }
                if let Some(seconds) = retry_after {
                    wait = Duration::from_secs(seconds.min(60));
                }
                last = format!("answered {status}");
            }
            Err(err) if attempt < attempts => last = err.to_string(),
            Err(err) => {
                return Err(ClientError {
                    message: format!("the server did not answer: {err}"),
                    code: 3,
                });
            }
        }
        eprintln!("attempt {attempt}: {last}; retrying in {wait:?} with the same key");
        tokio::time::sleep(wait).await;
        wait = (wait * 2).min(Duration::from_secs(10));
    }
    Err(ClientError {
        message: format!("gave up: {last}"),
        code: 3,
    })
}

/// The answer's JSON, or the problem it reports as a [`ClientError`].
fn answer(answered: &Answered, what: &str) -> Result<Value, ClientError> {
    let status = answered.status;
    let body: Value = serde_json::from_slice(&answered.body).map_err(|e| ClientError {
        message: format!("{what}: {status}, and the answer is not JSON: {e}"),
        code: 3,
    })?;
    if status.is_success() {
        return Ok(body);
    }
    let issues: Vec<Issue> = serde_json::from_value(body["errors"].clone()).unwrap_or_default();
    Err(ClientError {
        message: format!(
            "{what}: {status}: {}\n{}",
            body["detail"].as_str().unwrap_or_default(),
            issues_text(&issues)
        ),
        code: if status.is_client_error() { 2 } else { 3 },
    })
}

fn key_for(parts: &[&[u8]]) -> String {
    let mut digest = Sha256::new();
    for part in parts {
        digest.update(part);
        digest.update([0]);
    }
    format!("rrlab-cli-{}", &hex::encode(digest.finalize())[..32])
}

/// Uploads a trace file (and fits it with `fit`), and returns the server's answers. The
/// `Idempotency-Key` is derived from the URL and the bytes sent, so a retried or repeated
/// command with the same file and metadata stores one trace while the server remembers the
/// key (24 h by default); the answer then says it was replayed.
pub async fn upload(request: &UploadRequest) -> Result<Value, ClientError> {
    let server = request.server.trim_end_matches('/');
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(600))
        .build()
        .map_err(|e| ClientError::input(e.to_string()))?;
    let bearer = format!("Bearer {}", request.token.trim());
    let raw = std::fs::read(&request.file)
        .map_err(|e| ClientError::input(format!("{}: {e}", request.file.display())))?;
    let json = request
        .file
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"));
    let (url, content_type) = if json {
        (format!("{server}/api/v1/traces"), "application/json")
    } else {
        let (Some(tyre), Some(rig)) = (&request.tyre, &request.rig) else {
            return Err(ClientError::input(
                "a CSV file needs --tyre and --rig (a JSON upload carries them itself)",
            ));
        };
        let kind = match &request.kind {
            Some(kind) => kind.clone(),
            None => {
                let rig_url = format!("{server}/api/v1/rigs/{rig}");
                let response = send_retried(
                    || client.get(&rig_url).header("authorization", &bearer),
                    request.attempts,
                )
                .await?;
                let rig = answer(&response, "reading the rig")?;
                match rig["kind"].as_str() {
                    Some("pendulum") => "pendulum".to_owned(),
                    _ => "coastdown".to_owned(),
                }
            }
        };
        let mut query = vec![
            ("kind".to_owned(), kind),
            ("tyre_id".to_owned(), tyre.clone()),
            ("rig_id".to_owned(), rig.clone()),
        ];
        query.extend(request.meta.iter().cloned());
        let encoded: String = query
            .iter()
            .map(|(k, v)| format!("{}={}", encode(k), encode(v)))
            .collect::<Vec<_>>()
            .join("&");
        (format!("{server}/api/v1/traces?{encoded}"), "text/csv")
    };
    let key = key_for(&[url.as_bytes(), &raw]);
    let response = send_retried(
        || {
            client
                .post(&url)
                .header("authorization", &bearer)
                .header("content-type", content_type)
                .header("idempotency-key", &key)
                .body(raw.clone())
        },
        request.attempts,
    )
    .await?;
    let mut stored = answer(&response, "the upload")?;
    if response.replayed {
        eprintln!(
            "this file with this metadata was uploaded before (trace {}): the server answered with that upload",
            stored["trace"]["trace_id"]
        );
    }
    if request.fit && stored["fit"].is_null() {
        let trace_id = stored["trace"]["trace_id"].clone();
        let options: Option<Value> = request
            .options
            .as_deref()
            .map(serde_json::from_str)
            .transpose()
            .map_err(|e| ClientError::input(format!("--options is not JSON: {e}")))?;
        let body = json!({"trace_ids": [trace_id], "options": options});
        let text = body.to_string();
        let fit_key = key_for(&[b"fit", text.as_bytes()]);
        let fits_url = format!("{server}/api/v1/fits");
        let response = send_retried(
            || {
                client
                    .post(&fits_url)
                    .header("authorization", &bearer)
                    .header("content-type", "application/json")
                    .header("idempotency-key", &fit_key)
                    .body(text.clone())
            },
            request.attempts,
        )
        .await?;
        let fit = answer(&response, "the fit")?;
        stored["fit"] = fit;
    }
    Ok(stored)
}

/// Percent-encodes a query component (RFC 3986 unreserved characters stay).
fn encode(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for byte in text.bytes() {
        match byte {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'.' | b'_' | b'~' => {
                out.push(byte as char);
            }
            _ => out.push_str(&format!("%{byte:02X}")),
        }
    }
    out
}
