//! rrlab: a server that turns raw tyre-lab traces into rolling-resistance coefficients.
//!
//! Crate map (layers go one way: `http → estimate | trace | db`):
//! - [`config`]: typed configuration from flags and environment;
//! - [`app`]: state, router, serving and graceful shutdown;
//! - [`error`]: the one API error type, rendered as problem+json;
//! - [`issue`]: the shape of a validation problem, shared by every layer;
//! - [`demo`]: `--demo` seeding with simulated runs;
//! - [`domain`]: tyres and rigs, validated at the edge;
//! - [`trace`]: parsing and validating uploaded traces;
//! - [`estimate`]: pure estimation maths (least squares, pendulum, standards);
//! - [`sim`]: simulators of the rigs, for tests, benchmarks and the demo;
//! - [`db`]: SQLite queries and migrations;
//! - [`http`]: one handler module per resource;
//! - [`web`]: HTML pages and SVG figures;
//! - [`openapi`]: the generated API document.

pub mod analysis;
pub mod app;
pub mod auth;
pub mod config;
pub mod db;
pub mod demo;
pub mod domain;
pub mod error;
pub mod estimate;
pub mod http;
pub mod issue;
pub mod openapi;
pub mod sim;
pub mod trace;
pub mod web;
