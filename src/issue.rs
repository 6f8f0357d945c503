//! The one shape every validation problem takes, whichever layer finds it.
//!
//! A CSV cell, a query parameter and a JSON field all fail the same way for the client: a
//! location (line and column of a file, or a field name) and a sentence that says what to do.
//! Keeping it in one small type lets the trace parser, the register validation and the fits
//! report problems without knowing anything about HTTP.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// One problem found in a client's input, with where it is and what to do about it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Issue {
    /// The request field (query parameter, form field, JSON member) the problem is in.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// 1-based line of the uploaded file, counting every physical line (comments included).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub line: Option<u64>,
    /// 1-based column of the uploaded file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub column: Option<u64>,
    /// A stable reason code, when the problem is one a program may want to act on
    /// (e.g. `too_few_swings`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub code: Option<String>,
    /// What is wrong and how to fix it, in plain words.
    pub message: String,
}

impl Issue {
    /// A problem with a named request field.
    pub fn field(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: Some(field.into()),
            line: None,
            column: None,
            code: None,
            message: message.into(),
        }
    }

    /// A problem at a line (and optionally a column) of an uploaded file.
    pub fn at(line: u64, column: Option<u64>, message: impl Into<String>) -> Self {
        Self {
            field: None,
            line: Some(line),
            column,
            code: None,
            message: message.into(),
        }
    }

    /// A problem with the input as a whole.
    pub fn general(message: impl Into<String>) -> Self {
        Self {
            field: None,
            line: None,
            column: None,
            code: None,
            message: message.into(),
        }
    }

    /// A problem with a reason code.
    pub fn coded(code: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            code: Some(code.into()),
            ..Self::general(message)
        }
    }
}

/// Collects issues while validating a whole input, so the client hears about all of them at once.
#[derive(Debug, Default)]
pub struct Issues(Vec<Issue>);

impl Issues {
    /// An empty collection.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records one issue.
    pub fn push(&mut self, issue: Issue) {
        self.0.push(issue);
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// `Ok(value)` when nothing was recorded, otherwise every recorded issue.
    pub fn finish<T>(self, value: T) -> Result<T, Vec<Issue>> {
        if self.0.is_empty() {
            Ok(value)
        } else {
            Err(self.0)
        }
    }

    /// The recorded issues.
    pub fn into_vec(self) -> Vec<Issue> {
        self.0
    }
}
