//! S3 for tests: the endpoint and bucket that `RRLAB_TEST_S3_ENDPOINT` and
//! `RRLAB_TEST_S3_BUCKET` name, with the credentials of `AWS_ACCESS_KEY_ID`,
//! `AWS_SECRET_ACCESS_KEY` and `AWS_REGION` (default `us-east-1`). `source .ci/services.sh`
//! starts an S3 server (moto) with the bucket `rrlab-test` and sets them all.
//!
//! ```ignore
//! let Some(s3) = harness::s3::s3_settings() else { return };
//! let store = s3.store();
//! let prefix = harness::s3::unique_prefix("upload");
//! ```
//!
//! The tests share one bucket: each works under a [`unique_prefix`] of its own. Without
//! `RRLAB_TEST_S3_ENDPOINT`, [`s3_settings`] prints [`SKIP_MESSAGE`] and returns `None`, so the
//! test passes as skipped; with `RRLAB_REQUIRE_S3=1` (set by `.ci/services.sh`, so in CI) it
//! panics instead. An endpoint without a bucket or credentials is a mistake, never a skip.

use std::io::Write;
use std::sync::atomic::{AtomicU32, Ordering};

use object_store::aws::{AmazonS3, AmazonS3Builder};

/// The variable that names the endpoint, e.g. `http://127.0.0.1:9010`.
pub const ENDPOINT_VAR: &str = "RRLAB_TEST_S3_ENDPOINT";
/// The variable that names the bucket (which must exist).
pub const BUCKET_VAR: &str = "RRLAB_TEST_S3_BUCKET";
/// With this set to `1`, a missing [`ENDPOINT_VAR`] is a failure, not a skip.
pub const REQUIRE_VAR: &str = "RRLAB_REQUIRE_S3";
/// What a test prints when it skips.
pub const SKIP_MESSAGE: &str = "skipped: RRLAB_TEST_S3_ENDPOINT is not set (see README)";

/// Where the tests' objects go, and the credentials to put them there.
#[derive(Clone)]
pub struct S3Settings {
    pub endpoint: String,
    pub bucket: String,
    pub access_key_id: String,
    pub secret_access_key: String,
    pub region: String,
}

/// Without the secret key, so that a panic message never shows it.
impl std::fmt::Debug for S3Settings {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("S3Settings")
            .field("endpoint", &self.endpoint)
            .field("bucket", &self.bucket)
            .field("access_key_id", &self.access_key_id)
            .field("region", &self.region)
            .finish_non_exhaustive()
    }
}

impl S3Settings {
    /// A client for the bucket (path-style requests; plain HTTP allowed for an `http://`
    /// endpoint).
    pub fn store(&self) -> AmazonS3 {
        AmazonS3Builder::new()
            .with_endpoint(&self.endpoint)
            .with_allow_http(self.endpoint.starts_with("http://"))
            .with_bucket_name(&self.bucket)
            .with_access_key_id(&self.access_key_id)
            .with_secret_access_key(&self.secret_access_key)
            .with_region(&self.region)
            .build()
            .unwrap_or_else(|e| panic!("s3: client for {self:?}: {e}"))
    }
}

/// The settings from the environment, or `None` (after printing why) where
/// `RRLAB_TEST_S3_ENDPOINT` is not set. Panics instead when `RRLAB_REQUIRE_S3=1`, and when the
/// endpoint is set but the bucket or a credential is not.
pub fn s3_settings() -> Option<S3Settings> {
    s3_settings_with_env(|key| std::env::var(key).ok())
}

/// [`s3_settings`], reading the variables through `var` instead of the process environment.
pub fn s3_settings_with_env(var: impl Fn(&str) -> Option<String>) -> Option<S3Settings> {
    let get = |key: &str| var(key).filter(|v| !v.trim().is_empty());
    let Some(endpoint) = get(ENDPOINT_VAR) else {
        if get(REQUIRE_VAR).is_some_and(|v| v == "1") {
            panic!("{ENDPOINT_VAR} is not set (see README); {REQUIRE_VAR}=1, so this is a failure");
        }
        // Straight to the stderr handle: libtest captures `eprintln!` of passing tests.
        let _ = writeln!(std::io::stderr(), "{SKIP_MESSAGE}");
        return None;
    };
    let missing: Vec<&str> = [BUCKET_VAR, "AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY"]
        .into_iter()
        .filter(|key| get(key).is_none())
        .collect();
    assert!(
        missing.is_empty(),
        "s3: {ENDPOINT_VAR} is set but {} not (see README)",
        missing.join(", ")
    );
    let required = |key: &str| get(key).unwrap_or_default();
    Some(S3Settings {
        endpoint,
        bucket: required(BUCKET_VAR),
        access_key_id: required("AWS_ACCESS_KEY_ID"),
        secret_access_key: required("AWS_SECRET_ACCESS_KEY"),
        region: get("AWS_REGION").unwrap_or_else(|| "us-east-1".to_owned()),
    })
}

/// `tests/<hint>-<pid>-<n>-<time>`: a key prefix (no trailing `/`) that no other test of
/// this run, or of another run on the same bucket, uses. Objects go under `<prefix>/…`.
pub fn unique_prefix(hint: &str) -> String {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let hint: String = hint
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect();
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    format!(
        "tests/{hint}-{}-{}-{nanos}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

#[cfg(test)]
mod tests {
    use object_store::path::Path;
    use object_store::{ObjectStore, ObjectStoreExt, PutPayload};

    use super::*;

    #[test]
    fn a_missing_endpoint_skips_and_fails_when_required() {
        assert!(s3_settings_with_env(|_| None).is_none());
        let required = std::panic::catch_unwind(|| {
            s3_settings_with_env(|key| (key == REQUIRE_VAR).then(|| "1".to_owned()))
        });
        let message = required.expect_err("RRLAB_REQUIRE_S3=1 without an endpoint must fail");
        let message = message
            .downcast_ref::<String>()
            .expect("a formatted panic message");
        assert!(message.contains("RRLAB_REQUIRE_S3=1"), "{message}");
    }

    #[test]
    fn an_endpoint_without_credentials_is_a_mistake() {
        let only_endpoint = |key: &str| (key == ENDPOINT_VAR).then(|| "http://x".to_owned());
        let result = std::panic::catch_unwind(|| s3_settings_with_env(only_endpoint));
        let message = result.expect_err("an endpoint alone must fail");
        let message = message.downcast_ref::<String>().expect("a panic message");
        assert!(
            message.contains("RRLAB_TEST_S3_BUCKET, AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY"),
            "{message}"
        );
        assert_ne!(unique_prefix("a b"), unique_prefix("a b"));
        assert!(unique_prefix("a b/c").starts_with("tests/a-b-c-"));
    }

    /// Writes an object, reads it back byte for byte, finds it under its prefix, deletes it.
    #[tokio::test]
    async fn s3_smoke_put_get_list_delete() {
        let Some(settings) = s3_settings() else {
            return;
        };
        let store = settings.store();
        let prefix = unique_prefix("smoke");
        let path = Path::from(format!("{prefix}/object.bin"));
        let bytes: Vec<u8> = (0..=255u8).cycle().take(70_000).collect();
        store
            .put(&path, PutPayload::from(bytes.clone()))
            .await
            .unwrap_or_else(|e| panic!("s3: put {path} in {settings:?}: {e}"));
        let read = store
            .get(&path)
            .await
            .unwrap_or_else(|e| panic!("s3: get {path}: {e}"))
            .bytes()
            .await
            .unwrap_or_else(|e| panic!("s3: read {path}: {e}"));
        assert_eq!(read.as_ref(), bytes.as_slice(), "s3: {path} read back");
        let listed = store
            .list_with_delimiter(Some(&Path::from(prefix.clone())))
            .await
            .unwrap_or_else(|e| panic!("s3: list {prefix}: {e}"));
        let names: Vec<String> = listed
            .objects
            .iter()
            .map(|o| o.location.to_string())
            .collect();
        assert_eq!(
            names,
            vec![path.to_string()],
            "s3: the objects under {prefix}"
        );
        assert_eq!(listed.objects[0].size, bytes.len() as u64);
        store
            .delete(&path)
            .await
            .unwrap_or_else(|e| panic!("s3: delete {path}: {e}"));
        let gone = store.get(&path).await;
        assert!(
            matches!(gone, Err(object_store::Error::NotFound { .. })),
            "s3: {path} is still there after delete: {gone:?}",
        );
    }
}
