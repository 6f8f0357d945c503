//! Colours, font sizes and the drawing scale shared by every plot.

use plotters::style::RGBColor;

/// Okabe–Ito (colour-blind safe), without yellow (too pale on white), black last.
const PALETTE: [RGBColor; 7] = [
    RGBColor(0x00, 0x72, 0xB2), // blue
    RGBColor(0xD5, 0x5E, 0x00), // vermillion
    RGBColor(0x00, 0x9E, 0x73), // bluish green
    RGBColor(0xCC, 0x79, 0xA7), // reddish purple
    RGBColor(0xE6, 0x9F, 0x00), // orange
    RGBColor(0x56, 0xB4, 0xE9), // sky blue
    RGBColor(0x00, 0x00, 0x00), // black
];
/// Grid lines.
pub(super) const GRID: RGBColor = RGBColor(0xDD, 0xDD, 0xDD);
/// Notes ("no data", skipped values).
pub(super) const NOTE: RGBColor = RGBColor(0x55, 0x55, 0x55);
/// Regions where a model does not hold.
pub(super) const GREY_SHADE: RGBColor = RGBColor(0xEE, 0xEE, 0xEE);
/// The legend's border.
pub(super) const LEGEND_BORDER: RGBColor = RGBColor(0xAA, 0xAA, 0xAA);

/// Font sizes as plotters takes them (the SVG gets `font-size` = size / 1.24), in drawing units.
pub(super) const TITLE_SIZE: f64 = 17.0 * 1.24 * SF;
pub(super) const DESC_SIZE: f64 = 14.0 * 1.24 * SF;
pub(super) const TICK_SIZE: f64 = 12.5 * 1.24 * SF;
pub(super) const LEGEND_SIZE: f64 = 12.5 * 1.24 * SF;
pub(super) const NOTE_SIZE: f64 = 12.0 * 1.24 * SF;

/// Drawing units per pixel. plotters' SVG backend writes integer coordinates; drawing at 4×
/// and scaling back with the `viewBox` gives quarter-pixel precision (smooth on hi-DPI screens).
pub(super) const S: i32 = 4;
/// [`S`] as a stroke width or area size.
pub(super) const SU: u32 = S as u32;
/// [`S`] as a font size factor.
pub(super) const SF: f64 = S as f64;

/// The colour of the `i`-th series (the palette repeats after seven).
pub(super) fn palette(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}
