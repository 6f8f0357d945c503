//! rrlab: a server that turns raw tyre-lab traces into rolling-resistance coefficients.
//!
//! Crate map (layers go one way: `http | web → service → db | estimate | trace`):
//! - [`config`]: typed configuration from flags and environment;
//! - [`state`]: what every handler reaches (database, configuration, fit workers);
//! - [`app`]: the router (one route list for serving and for the API document), first start,
//!   serving and graceful shutdown;
//! - [`error`]: the one API error type, rendered as problem+json;
//! - [`issue`]: the shape of a validation problem, shared by every layer;
//! - [`demo`]: `--demo` seeding with simulated runs;
//! - [`domain`]: tyres, rigs and fits (models, options, outcomes), validated at the edge;
//! - [`ids`]: record identifiers; [`timestamp`]: UTC instants as stored;
//! - [`extract`]: request reading that fails as problem+json, shared by the API and the pages;
//! - [`service`]: the use cases, called by the API and the pages alike;
//! - [`figures`]: SVG figures of traces, fits and histories;
//! - [`trace`]: parsing and validating uploaded traces;
//! - [`estimate`]: pure estimation maths (least squares, pendulum, standards);
//! - [`sim`]: simulators of the rigs, for tests, benchmarks and the demo;
//! - [`db`]: SQLite queries and migrations;
//! - [`http`]: one handler module per resource: extract, call one service function, answer;
//! - [`web`]: HTML pages;
//! - [`openapi`]: the generated API document (from the same route list as the router).

// Every public item of the library says what it is (the binary, tests and benches need not).
#![warn(missing_docs)]

pub mod app;
pub mod auth;
pub mod client;
pub mod config;
pub mod db;
pub mod demo;
pub mod domain;
pub mod error;
pub mod estimate;
pub mod extract;
pub mod figures;
pub mod http;
pub mod ids;
pub mod issue;
pub mod metrics;
pub mod service;
pub mod sim;
pub mod state;
pub mod timestamp;
pub mod trace;
pub mod web;

/// The generated API document (it lives with the routes it describes).
pub use http::openapi;
