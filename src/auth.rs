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
