//! Why a plot could not be rendered, and the one input check every plot makes.

use plotters::drawing::DrawingAreaErrorKind;

/// Why a plot could not be rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// Two columns that must pair up value by value have different lengths.
    #[error("{series}: `{field}` has {found} values but `{reference}` has {expected}")]
    LengthMismatch {
        /// Which plot and series (e.g. `coast-down speed, run "warm 1"`).
        series: String,
        /// The column whose length is wrong.
        field: &'static str,
        /// The column it must match.
        reference: &'static str,
        /// Length of `reference`.
        expected: usize,
        /// Length of `field`.
        found: usize,
    },
    /// The drawing library reported an error.
    #[error("drawing the plot failed: {0}")]
    Drawing(String),
    /// The drawing library panicked (a bug; the input is echoed nowhere).
    #[error("internal error while drawing the plot: {0}")]
    Internal(String),
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        PlotError::Drawing(e.to_string())
    }
}

/// [`PlotError::LengthMismatch`] unless column `field` has as many values (`found`) as column
/// `reference` (`expected`).
pub(super) fn check_len(
    series: &str,
    field: &'static str,
    found: usize,
    reference: &'static str,
    expected: usize,
) -> Result<(), PlotError> {
    if found == expected {
        Ok(())
    } else {
        Err(PlotError::LengthMismatch {
            series: series.to_string(),
            field,
            reference,
            expected,
            found,
        })
    }
}
