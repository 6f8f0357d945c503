//! The frame every plot shares: title, notes, axes with grid and labels, the "no data" note,
//! the legend, and the finished SVG document with its accessible title.

use std::fmt::Write as _;
use std::panic::{AssertUnwindSafe, catch_unwind};

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::error::PlotError;
use super::scale::{Axis, TickRange};
use super::style::{
    DESC_SIZE, GRID, LEGEND_BORDER, LEGEND_SIZE, NOTE, NOTE_SIZE, S, SF, SU, TICK_SIZE, TITLE_SIZE,
};
use super::{HEIGHT_PX, WIDTH_PX};

/// The chart a plot draws its data on: plotters' SVG backend with our tick coordinates.
pub(super) type Chart<'a> = ChartContext<'a, SVGBackend<'a>, Cartesian2d<TickRange, TickRange>>;

/// What the frame of a plot shows.
pub(super) struct Spec<'a> {
    /// The heading, also the SVG's `<title>`.
    pub(super) title: &'a str,
    /// x-axis description with its unit.
    pub(super) x_desc: &'a str,
    /// y-axis description with its unit.
    pub(super) y_desc: &'a str,
    pub(super) x: Axis,
    pub(super) y: Axis,
    /// A grey note at the top right (e.g. how many values were left out).
    pub(super) notes: Option<String>,
    /// Lines of a grey subtitle under the title (e.g. that the series are not directly
    /// comparable); each line must fit the width (≈ 100 characters).
    pub(super) subtitle: Vec<String>,
    /// Nothing to draw: show "no data" instead of calling the drawing code.
    pub(super) empty: bool,
    /// How many entries the legend has (0: no legend). The legend goes in a band reserved for
    /// it at the top of the plotting area, sized for this many rows: the y range is extended
    /// over the band (without ticks or grid there), and data clipped to `y` never reaches it,
    /// so the legend can never hide data. Every series drawn with a label counts one row.
    pub(super) legend_rows: usize,
}

/// Pixels of the legend band for `rows` entries: plotters' legend box (rows × 1.25 line
/// heights of the legend font, 8 px margins), its 5 px offset from the top of the plotting
/// area, and a gap below it.
pub(super) fn legend_band_px(rows: usize) -> f64 {
    if rows == 0 {
        return 0.0;
    }
    let line = LEGEND_SIZE / SF * 1.25;
    let box_h = (rows as f64 - 1.0) * line + LEGEND_SIZE / SF + 2.0 * LEGEND_MARGIN_PX;
    box_h + 5.0 + LEGEND_GAP_PX
}

/// The legend's inner margin, pixels.
const LEGEND_MARGIN_PX: f64 = 8.0;
/// Room between the legend box and the data below it, pixels.
const LEGEND_GAP_PX: f64 = 8.0;
/// Chart margins and the x label area (pixels), as [`draw_axes`] builds the chart.
const MARGIN_TOP_PX: u32 = 4;
const MARGIN_BOTTOM_PX: u32 = 8;
const X_LABEL_AREA_PX: u32 = 46;

/// Draw title, notes, frame, grid and labels, call `draw(chart, plot_width_px)` for the data,
/// then the legend (if `spec.legend`; every series drawn must then have a label), and return
/// the finished SVG document.
pub(super) fn render<F>(spec: Spec<'_>, draw: F) -> Result<String, PlotError>
where
    F: FnOnce(&mut Chart<'_>, usize) -> Result<(), PlotError>,
{
    let mut svg = String::new();
    let rows = if spec.empty { 0 } else { spec.legend_rows };
    {
        let root =
            SVGBackend::with_string(&mut svg, (WIDTH_PX * SU, HEIGHT_PX * SU)).into_drawing_area();
        root.fill(&WHITE)?;
        let (body, body_top_px) = draw_heading(&root, &spec)?;
        // The plotting area's height follows from the layout of `draw_axes`.
        let plot_h = f64::from(HEIGHT_PX - body_top_px - MARGIN_TOP_PX - MARGIN_BOTTOM_PX)
            - f64::from(X_LABEL_AREA_PX);
        let band = legend_band_px(rows).min(0.6 * plot_h);
        let y_top = spec.y.hi + (spec.y.hi - spec.y.lo) * band / (plot_h - band).max(1.0);
        let mut chart = draw_axes(&body, &spec, y_top)?;
        if spec.empty {
            draw_no_data(&chart, &spec)?;
        } else {
            let plot_w = (chart.plotting_area().dim_in_pixel().0 / SU) as usize;
            draw(&mut chart, plot_w)?;
            if rows > 0 {
                draw_legend(&mut chart)?;
            }
        }
        root.present()?;
    }
    Ok(finish_svg(svg, spec.title))
}

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// The title, the note and the subtitle on `root`; returns the area below them and its top
/// in pixels.
fn draw_heading<'a>(root: &Area<'a>, spec: &Spec<'_>) -> Result<(Area<'a>, u32), PlotError> {
    let title_font = FontDesc::new(FontFamily::SansSerif, TITLE_SIZE, FontStyle::Bold);
    root.draw(&Text::new(
        spec.title.to_string(),
        (14 * S, 10 * S),
        title_font
            .color(&BLACK)
            .pos(Pos::new(HPos::Left, VPos::Top)),
    ))?;
    if let Some(note) = &spec.notes {
        root.draw(&Text::new(
            note.clone(),
            ((WIDTH_PX as i32 - 14) * S, 34 * S),
            ("sans-serif", NOTE_SIZE)
                .into_font()
                .color(&NOTE)
                .pos(Pos::new(HPos::Right, VPos::Top)),
        ))?;
    }
    let mut y = 34;
    if spec.notes.is_some() {
        y += 18;
    }
    for line in &spec.subtitle {
        root.draw(&Text::new(
            line.clone(),
            (14 * S, y * S),
            ("sans-serif", NOTE_SIZE)
                .into_font()
                .color(&NOTE)
                .pos(Pos::new(HPos::Left, VPos::Top)),
        ))?;
        y += 16;
    }
    let body_top = y.max(38);
    let (_, body) = root.split_vertically(body_top * S);
    Ok((body, body_top as u32))
}

/// The frame, grid, ticks and axis descriptions on `body`; the y axis runs up to `y_top`
/// (above `spec.y.hi` by the legend band, which gets no ticks).
fn draw_axes<'a>(body: &Area<'a>, spec: &Spec<'_>, y_top: f64) -> Result<Chart<'a>, PlotError> {
    let x_fmt = spec.x.formatter();
    let y_fmt = spec.y.formatter();
    let widest_y = spec
        .y
        .ticks
        .iter()
        .map(|v| y_fmt(v).chars().count())
        .max()
        .unwrap_or(1);
    // ≈ 0.6 em per character of 12.5 px tick text, plus the rotated description.
    let y_area = (widest_y as f64 * 7.8 + 36.0).clamp(52.0, 160.0) as u32 * SU;
    let mut chart = ChartBuilder::on(body)
        .margin_top(MARGIN_TOP_PX * SU)
        .margin_right(22 * SU)
        .margin_bottom(MARGIN_BOTTOM_PX * SU)
        .margin_left(8 * SU)
        .x_label_area_size(X_LABEL_AREA_PX * SU)
        .y_label_area_size(y_area)
        .build_cartesian_2d(spec.x.range(), spec.y.range_up_to(y_top))?;
    chart
        .configure_mesh()
        .x_desc(spec.x_desc)
        .y_desc(spec.y_desc)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .bold_line_style(GRID.stroke_width(SU))
        .light_line_style(TRANSPARENT)
        .axis_style(BLACK.stroke_width(SU))
        .label_style(("sans-serif", TICK_SIZE).into_font())
        .axis_desc_style(("sans-serif", DESC_SIZE).into_font())
        .set_all_tick_mark_size(5 * S)
        .draw()?;
    Ok(chart)
}

/// "no data" in the middle of the plotting area.
fn draw_no_data(chart: &Chart<'_>, spec: &Spec<'_>) -> Result<(), PlotError> {
    chart.plotting_area().draw(&Text::new(
        "no data",
        ((spec.x.lo + spec.x.hi) / 2.0, (spec.y.lo + spec.y.hi) / 2.0),
        ("sans-serif", 30.0 * SF)
            .into_font()
            .color(&NOTE)
            .pos(Pos::new(HPos::Center, VPos::Center)),
    ))?;
    Ok(())
}

/// The legend of every labelled series, in the band reserved for it at the top left of the
/// plotting area, on a mostly opaque box.
fn draw_legend(chart: &mut Chart<'_>) -> Result<(), PlotError> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .margin(LEGEND_MARGIN_PX as u32 * SU)
        .legend_area_size(26 * SU)
        .background_style(WHITE.mix(0.88))
        .border_style(LEGEND_BORDER.stroke_width(SU))
        .label_font(("sans-serif", LEGEND_SIZE).into_font())
        .draw()?;
    Ok(())
}

/// Replace plotters' opening `<svg …>` tag by one that shows the 4× drawing at
/// [`WIDTH_PX`] × [`HEIGHT_PX`], with `role="img"` and a `<title>` (the plot's title). The
/// root `stroke-width` is inherited by the legend border, whose `<rect>` plotters writes
/// without one.
fn finish_svg(svg: String, title: &str) -> String {
    let Some(open_end) = svg.find('>') else {
        return svg;
    };
    let mut out = String::with_capacity(svg.len() + title.len() + 200);
    // Writing to a String cannot fail.
    let _ = write!(
        out,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" role=\"img\" width=\"{WIDTH_PX}\" \
         height=\"{HEIGHT_PX}\" viewBox=\"0 0 {} {}\" stroke-width=\"{}\">\n<title>{}</title>",
        WIDTH_PX * SU,
        HEIGHT_PX * SU,
        SU,
        xml_escape(title)
    );
    out.push_str(&svg[open_end + 1..]);
    out
}

/// `s` as XML text or attribute content.
pub(super) fn xml_escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c => o.push(c),
        }
    }
    o
}

/// Run the drawing code, turning a panic inside it into [`PlotError::Internal`].
pub(super) fn guarded<F: FnOnce() -> Result<String, PlotError>>(f: F) -> Result<String, PlotError> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(PlotError::Internal(msg))
        }
    }
}

/// The x range of `chart` as a pair.
pub(super) fn chart_x_range(chart: &Chart<'_>) -> (f64, f64) {
    let r = chart.x_range();
    (r.start, r.end)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panics_become_errors() {
        let e = guarded(|| panic!("boom")).unwrap_err();
        assert_eq!(e, PlotError::Internal("boom".into()));
        let e = guarded(|| panic!("{}", String::from("formatted"))).unwrap_err();
        assert_eq!(e, PlotError::Internal("formatted".into()));
    }

    #[test]
    fn escapes_markup() {
        assert_eq!(
            xml_escape(r#"<a href="x">&'</a>"#),
            "&lt;a href=&quot;x&quot;&gt;&amp;&apos;&lt;/a&gt;"
        );
    }
}
