//! Who may do what: roles, tokens, and the principal a request acts as.
//!
//! Tokens are `rrlab_` + 64 hex digits (256 random bits from the OS generator). The server keeps
//! only their SHA-256, so a leaked database does not leak usable tokens, and the token itself
//! never reaches a log.

use rand::RngCore;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use utoipa::ToSchema;

/// What a token may do. Each role includes the ones before it.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    ToSchema,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Designers: read everything.
    Reader,
    /// Technicians and pipelines: also upload traces, run fits, register tyres, post results.
    Technician,
    /// Lab administrators: also rigs and their calibration, tokens, deletion.
    Admin,
}

impl Role {
    /// The stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Reader => "reader",
            Self::Technician => "technician",
            Self::Admin => "admin",
        }
    }

    /// Parses the stored name.
    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "reader" => Some(Self::Reader),
            "technician" => Some(Self::Technician),
            "admin" => Some(Self::Admin),
            _ => None,
        }
    }
}

/// The identity a request acts as.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Principal {
    /// The token's id (0 for the server itself, e.g. the demo seeding).
    pub token_id: i64,
    /// The token's name, recorded as `created_by` on what it makes.
    pub name: String,
    /// Its role.
    pub role: Role,
}

impl Principal {
    /// The server acting on its own behalf (demo data), never reachable from the network.
    pub fn server(name: &str) -> Self {
        Self {
            token_id: 0,
            name: name.to_owned(),
            role: Role::Admin,
        }
    }
}

/// A new random secret with a prefix that says what it is (`rrlab_`, `rrlab_s_`).
pub fn new_secret(prefix: &str) -> String {
    let mut bytes = [0u8; 32];
    // ThreadRng is a ChaCha CSPRNG seeded from the operating system.
    rand::rng().fill_bytes(&mut bytes);
    format!("{prefix}{}", hex::encode(bytes))
}

/// A new token value.
pub fn new_token() -> String {
    new_secret("rrlab_")
}

/// The stored form of a token or session id.
pub fn hash_secret(secret: &str) -> String {
    hex::encode(Sha256::digest(secret.as_bytes()))
}

/// Failed token checks per client address, for a small back-off against guessing: the first
/// [`FailedTokens::FREE_FAILURES`] failures cost nothing; each further one blocks the address
/// for `2^(k − FREE)` seconds (at most [`FailedTokens::MAX_BLOCK_S`]), during which its token
/// attempts are answered 429 without a lookup. A success clears the address. Entries older
/// than [`FailedTokens::FORGET_AFTER_S`] are forgotten.
///
/// With 256-bit tokens guessing cannot succeed anyway; the back-off keeps a misconfigured or
/// hostile client from turning into a thousand database lookups a second.
#[derive(Debug, Default)]
pub struct FailedTokens {
    by_address: std::sync::Mutex<std::collections::HashMap<std::net::IpAddr, Failures>>,
}

#[derive(Debug, Clone, Copy)]
struct Failures {
    count: u32,
    last: std::time::Instant,
    blocked_until: Option<std::time::Instant>,
}

impl FailedTokens {
    /// Failures from one address before the back-off starts.
    pub const FREE_FAILURES: u32 = 5;
    /// Longest block, s.
    pub const MAX_BLOCK_S: u64 = 60;
    /// Quiet time after which an address's failures are forgotten, s.
    pub const FORGET_AFTER_S: u64 = 600;
    /// Most addresses remembered (a flood from many addresses cannot grow the map beyond).
    const MAX_ADDRESSES: usize = 10_000;

    /// Seconds `address` must still wait, if it is blocked now.
    pub fn blocked(&self, address: std::net::IpAddr) -> Option<u64> {
        let now = std::time::Instant::now();
        let map = self.by_address.lock().ok()?;
        let until = map.get(&address)?.blocked_until?;
        // Rounded up: a client told to wait 3 s when 3.9 s are left would be refused again.
        (until > now).then(|| until.duration_since(now).as_secs_f64().ceil().max(1.0) as u64)
    }

    /// Records a failed check from `address`.
    pub fn failed(&self, address: std::net::IpAddr) {
        let now = std::time::Instant::now();
        let Ok(mut map) = self.by_address.lock() else {
            return;
        };
        let forget = std::time::Duration::from_secs(Self::FORGET_AFTER_S);
        if map.len() >= Self::MAX_ADDRESSES {
            map.retain(|_, f| now.duration_since(f.last) < forget);
            if map.len() >= Self::MAX_ADDRESSES {
                map.clear();
            }
        }
        let entry = map.entry(address).or_insert(Failures {
            count: 0,
            last: now,
            blocked_until: None,
        });
        if now.duration_since(entry.last) >= forget {
            entry.count = 0;
        }
        entry.count += 1;
        entry.last = now;
        if entry.count > Self::FREE_FAILURES {
            let exponent = (entry.count - Self::FREE_FAILURES - 1).min(6);
            let seconds = (1u64 << exponent).min(Self::MAX_BLOCK_S);
            entry.blocked_until = Some(now + std::time::Duration::from_secs(seconds));
        }
    }

    /// Clears `address` after a successful check.
    pub fn succeeded(&self, address: std::net::IpAddr) {
        if let Ok(mut map) = self.by_address.lock() {
            map.remove(&address);
        }
    }
}

/// The cookie that carries a browser session id.
pub const SESSION_COOKIE: &str = "rrlab_session";

/// The browser session id a request's cookies carry, if any.
pub fn session_id(headers: &axum::http::HeaderMap) -> Option<String> {
    headers
        .get_all(axum::http::header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|pair| pair.trim().split_once('='))
        .find(|(name, _)| *name == SESSION_COOKIE)
        .map(|(_, value)| value.to_owned())
}

#[cfg(test)]
mod failed_token_tests {
    use super::FailedTokens;

    #[test]
    fn the_back_off_starts_after_the_free_failures_and_a_success_clears_it() {
        let failed = FailedTokens::default();
        let ip: std::net::IpAddr = [10, 0, 0, 7].into();
        let other: std::net::IpAddr = [10, 0, 0, 8].into();
        for _ in 0..FailedTokens::FREE_FAILURES {
            failed.failed(ip);
            assert_eq!(failed.blocked(ip), None);
        }
        failed.failed(ip);
        assert_eq!(failed.blocked(ip), Some(1));
        failed.failed(ip);
        failed.failed(ip);
        assert_eq!(failed.blocked(ip), Some(4), "doubling");
        assert_eq!(failed.blocked(other), None, "per address");
        failed.succeeded(ip);
        assert_eq!(failed.blocked(ip), None);
    }
}
