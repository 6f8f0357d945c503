//! Server-rendered SVG plots for rrlab.
//!
//! Every public function here is a pure function from plain input structs to a complete,
//! self-contained SVG document (`<svg …>…</svg>`, [`WIDTH_PX`] × [`HEIGHT_PX`] with a `viewBox`,
//! an accessible `<title>` and `role="img"`). They never panic: non-finite or absurdly large
//! values (|v| > 1e100) are left out and counted in a grey note at the top right, an input with
//! nothing left to draw gives a framed plot with a "no data" note, and mismatched column lengths
//! give a [`PlotError::LengthMismatch`]. As a last line of defence, a panic inside the drawing
//! library is caught and returned as [`PlotError::Internal`] (with `panic = "unwind"`).
//!
//! Text: plotters is built without its `ttf` / `ab_glyph` features, so it measures text with its
//! built-in *naive* estimate (≈ 0.57 × font size per byte of UTF-8, 1 × font size high), which
//! needs no font files or fontconfig at run time. The SVG backend writes real `<text>` elements
//! with `text-anchor`, so the viewer's own `sans-serif` font draws them and the estimate only
//! sizes the legend box and the label areas. Do not enable plotters' `ttf` feature anywhere in
//! the dependency tree (it would load system fonts through font-kit/fontconfig).
//!
//! Big traces are reduced before drawing: lines keep the minimum and the maximum of every pixel
//! column (so peaks survive), marker series keep the minimum and maximum of every 4-pixel
//! column. A 1,000,000-sample pendulum trace renders to ≈ 20 KB.
//!
//! Colours are the Okabe–Ito colour-blind-safe palette (yellow left out: too pale on white).
//!
//! Legends never hide data: each goes in a band reserved for it at the top of the plotting
//! area (the y range runs on over the band, without ticks or grid there, and the data stay
//! below it), sized for the figure's number of entries.
//!
//! The parts, in the order a plot uses them: `inputs` (what callers fill in), `data`
//! (filtering, ranges, reduction), `scale` and `time_axis` (ticks and labels; calendar
//! arithmetic by jiff), `chart` (frame, axes, legend, SVG document) with `style`, then one
//! module per figure kind: `pendulum`, `residuals` (a pendulum fit's per swing, a coast-down fit's
//! per sample), `coastdown`, `history`.

mod chart;
mod coastdown;
mod data;
mod error;
mod history;
mod inputs;
mod pendulum;
mod residuals;
mod scale;
mod style;
mod time_axis;

#[cfg(test)]
mod tests;

pub use coastdown::{coastdown_force, coastdown_speed};
pub use error::PlotError;
pub use history::history;
pub use inputs::{
    CrCurve, ForceCurve, HistoryPoint, HistorySeries, ResidualRun, SpeedRun, Surface, SwingPoint,
};
pub use pendulum::{pendulum_apparent_cr, pendulum_trace};
pub use residuals::{coastdown_residuals, residuals};

/// Width of every plot in pixels (the SVG also carries a `viewBox`, so it scales).
pub const WIDTH_PX: u32 = 720;
/// Height of every plot in pixels.
pub const HEIGHT_PX: u32 = 420;
