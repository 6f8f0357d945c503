//! Drawing SVG figures: pure functions from reports, traces and histories to SVG text.
pub use crate::web::figures::*;
pub use crate::web::plots::PlotError;
