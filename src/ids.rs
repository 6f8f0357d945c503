//! Identifiers of stored records. A trace or fit id is a positive integer; anything else in
//! its place in a URL names nothing, so it is a 404, never a 400 or a 500.

use serde::{Deserialize, Serialize};

macro_rules! record_id {
    ($(#[$doc:meta])* $name:ident, $what:literal, $param:literal) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        #[serde(transparent)]
        pub struct $name(pub i64);

        impl $name {
            /// What the id names, for messages (`"trace"`).
            pub const WHAT: &'static str = $what;
            /// The route parameter that carries it (`"trace_id"`).
            pub const PARAM: &'static str = $param;

            /// Reads an id from its text in a URL; `None` when it cannot name a record.
            pub fn parse(text: &str) -> Option<Self> {
                text.parse::<i64>().ok().filter(|id| *id > 0).map(Self)
            }

            /// The number as stored.
            pub fn get(self) -> i64 {
                self.0
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                self.0.fmt(f)
            }
        }
    };
}

record_id!(
    /// A stored trace.
    TraceId,
    "trace",
    "trace_id"
);
record_id!(
    /// A stored fit.
    FitId,
    "fit",
    "fit_id"
);
record_id!(
    /// A queued job (a batch of fits).
    JobId,
    "job",
    "job_id"
);
record_id!(
    /// An access token (its record, never its value).
    TokenId,
    "active token",
    "token_id"
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_positive_integers_name_records() {
        assert_eq!(TraceId::parse("17"), Some(TraceId(17)));
        for text in ["0", "-3", "abc", "1.5", "", " 2", "99999999999999999999"] {
            assert_eq!(TraceId::parse(text), None, "{text:?}");
        }
    }
}
