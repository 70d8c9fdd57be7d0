//! Line plots rendered to PNG bytes with plotters' bitmap backend and an embedded DejaVu Sans font
//! (no system fonts needed); the same data always gives the same bytes.

use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::PlotError;

/// DejaVu Sans 2.37 (Bitstream Vera licence, see `fonts/LICENSE-DejaVu.txt`).
const FONT_BYTES: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");
/// Family name the embedded font is registered under; private so no other crate's font shadows it.
const FONT_FAMILY: &str = "rp-eval-dejavu-sans";

/// Default size of a plot in pixels.
pub const DEFAULT_SIZE: (u32, u32) = (900, 600);
const MIN_SIDE: u32 = 200;
const MAX_SIDE: u32 = 8000;

const TITLE_PX: u32 = 20;
const AXIS_TITLE_PX: u32 = 16;
const TICK_PX: u32 = 13;
const LEGEND_MAX_PX: u32 = 14;
const LEGEND_MIN_PX: u32 = 9;
const LINE_WIDTH_PX: u32 = 2;
/// Series with at most this many points get a marker on every point; longer ones one marker per
/// `MARKER_SPACING_PX` of drawn length.
const MARK_EVERY_POINT_UP_TO: usize = 30;
const MARKER_SPACING_PX: f64 = 90.0;
const MARKER_PX: i32 = 4;
/// Legend sample: line from x = 8 to 44 px, text from 52 px.
const LEGEND_SAMPLE: (i32, i32, i32) = (8, 44, 52);

/// A named line of (x, y) points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

impl Series {
    pub fn new(name: &str, points: Vec<(f64, f64)>) -> Self {
        Series { name: name.to_string(), points }
    }
}

/// One chart: its lines, titles and optionally fixed axis ranges (otherwise fitted to the data).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Fixed axis ranges; lines are not clipped to them, so they should hold the data.
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
}

/// Ten well-separated colours (matplotlib's "tab10"); series `i` uses `PALETTE[i % 10]`.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
/// Dash patterns in pixels (on, off, …); series `i` uses `DASHES[i % 4]`, so the two series that
/// share a colour in a set of 20 (i and i + 10) differ in dash and marker.
const DASHES: [&[f64]; 4] = [&[], &[10.0, 5.0], &[2.5, 4.0], &[10.0, 4.0, 2.5, 4.0]];
#[derive(Clone, Copy)]
enum Marker {
    Circle,
    Triangle,
    Square,
}
const MARKERS: [Marker; 3] = [Marker::Circle, Marker::Triangle, Marker::Square];

fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok =
        *REGISTERED.get_or_init(|| plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES).is_ok());
    if ok { Ok(()) } else { Err(PlotError::Draw("the embedded font could not be loaded".into())) }
}

fn font(px: u32) -> TextStyle<'static> {
    (FONT_FAMILY, px).into_font().color(&BLACK)
}

fn draw_err<E: std::fmt::Display>(e: E) -> PlotError {
    PlotError::Draw(e.to_string())
}

/// A single-panel line plot of 900×600 pixels as PNG bytes, axes fitted to the data.
pub fn line_plot(series: &[Series], x_label: &str, y_label: &str, title: &str) -> Result<Vec<u8>, PlotError> {
    let panel = Panel {
        title: title.to_string(),
        x_label: x_label.to_string(),
        y_label: y_label.to_string(),
        series: series.to_vec(),
        ..Panel::default()
    };
    panels_plot(&[panel], DEFAULT_SIZE)
}

/// Panels stacked top to bottom in one PNG of `size` pixels (e.g. loss above accuracy per epoch),
/// each with its own axes and a legend to the right of its plot area.
pub fn panels_plot(panels: &[Panel], size: (u32, u32)) -> Result<Vec<u8>, PlotError> {
    let (width, height) = size;
    if !(MIN_SIDE..=MAX_SIDE).contains(&width) || !(MIN_SIDE..=MAX_SIDE).contains(&height) {
        return Err(PlotError::Size { width, height, min: MIN_SIDE, max: MAX_SIDE });
    }
    if panels.is_empty() || panels.iter().all(|p| p.series.iter().all(|s| s.points.is_empty())) {
        return Err(PlotError::Empty);
    }
    for s in panels.iter().flat_map(|p| &p.series) {
        if s.points.iter().any(|(x, y)| !x.is_finite() || !y.is_finite()) {
            return Err(PlotError::NonFinite { series: s.name.clone() });
        }
    }
    for p in panels {
        for r in [p.x_range, p.y_range].into_iter().flatten() {
            if !r.0.is_finite() || !r.1.is_finite() || r.0 >= r.1 {
                return Err(PlotError::Draw(format!("axis range {r:?} of panel {:?} is empty or not finite", p.title)));
            }
        }
    }
    ensure_font()?;
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let areas = root.split_evenly((panels.len(), 1));
        // One legend width for all panels, so that stacked plot areas line up.
        let mut legend_w = 0;
        for (panel, area) in panels.iter().zip(&areas) {
            legend_w = legend_w.max(legend_layout(area, panel)?.2);
        }
        for (panel, area) in panels.iter().zip(&areas) {
            draw_panel(area, panel, legend_w)?;
        }
        root.present().map_err(draw_err)?;
    }
    encode_png(&buf, width, height)
}

fn encode_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, PlotError> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(rgb, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| PlotError::Png(e.to_string()))?;
    Ok(out)
}

/// Data range of one axis, padded by 5 % (a degenerate range is widened to a unit interval).
fn fitted_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo <= f64::EPSILON * lo.abs().max(1.0) {
        let half = (lo.abs() * 0.05).max(0.5);
        return (lo - half, hi + half);
    }
    let pad = (hi - lo) * 0.05;
    (lo - pad, hi + pad)
}

fn tick_label(v: f64, step_hint: f64) -> String {
    // Enough decimals to tell neighbouring ticks apart, no more.
    let decimals = if step_hint >= 1.0 { 0 } else { (-step_hint.log10()).ceil().clamp(0.0, 6.0) as usize };
    let s = format!("{v:.decimals$}");
    if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') { s[1..].to_string() } else { s }
}

/// Legend entry height, font size and width (0 without named series) of a panel's legend; entries
/// and font shrink when many series must fit beside the plot.
fn legend_layout(area: &DrawingArea<BitMapBackend<'_>, Shift>, panel: &Panel) -> Result<(u32, u32, u32), PlotError> {
    let (w, h) = area.dim_in_pixel();
    let named = panel.series.iter().filter(|s| !s.name.is_empty());
    let legend_rows = named.clone().count().max(1) as u32;
    let line_h = (h.saturating_sub(60) / legend_rows).clamp(LEGEND_MIN_PX + 3, LEGEND_MAX_PX + 6);
    let legend_px = (line_h - 5).clamp(LEGEND_MIN_PX, LEGEND_MAX_PX);
    let mut text_w = None;
    for s in named {
        let tw = area.estimate_text_size(&s.name, &font(legend_px)).map_err(draw_err)?.0;
        text_w = Some(text_w.unwrap_or(0).max(tw));
    }
    let legend_w = text_w.map_or(0, |tw| (tw + LEGEND_SAMPLE.2 as u32 + 12).min(w * 9 / 20));
    Ok((line_h, legend_px, legend_w))
}

fn draw_panel(area: &DrawingArea<BitMapBackend<'_>, Shift>, panel: &Panel, legend_w: u32) -> Result<(), PlotError> {
    let (w, _) = area.dim_in_pixel();
    let (line_h, legend_px, own_legend_w) = legend_layout(area, panel)?;
    let (chart_area, legend_area) = area.split_horizontally(w - legend_w);

    let x_range =
        panel.x_range.unwrap_or_else(|| fitted_range(panel.series.iter().flat_map(|s| s.points.iter().map(|p| p.0))));
    let y_range =
        panel.y_range.unwrap_or_else(|| fitted_range(panel.series.iter().flat_map(|s| s.points.iter().map(|p| p.1))));
    let mut builder = ChartBuilder::on(&chart_area);
    builder.margin(12).margin_right(16).x_label_area_size(48).y_label_area_size(64);
    if !panel.title.is_empty() {
        builder.caption(&panel.title, font(TITLE_PX));
    }
    let mut chart = builder.build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1).map_err(draw_err)?;
    let x_step = (x_range.1 - x_range.0) / 10.0;
    let y_step = (y_range.1 - y_range.0) / 10.0;
    let x_fmt = |v: &f64| tick_label(*v, x_step);
    let y_fmt = |v: &f64| tick_label(*v, y_step);
    chart
        .configure_mesh()
        .x_labels(11)
        .y_labels(11)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style(font(TICK_PX))
        .axis_desc_style(font(AXIS_TITLE_PX))
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .bold_line_style(RGBColor(215, 215, 215))
        .light_line_style(RGBColor(242, 242, 242))
        .max_light_lines(4)
        .axis_style(BLACK.stroke_width(1))
        .draw()
        .map_err(draw_err)?;

    // Lines are dashed in pixel space so that dash lengths do not depend on the data's density.
    let plot = chart.plotting_area();
    let base = plot.get_base_pixel();
    let pixels = plot.strip_coord_spec();
    for (i, s) in panel.series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let px: Vec<(f64, f64)> = s
            .points
            .iter()
            .map(|p| {
                let (x, y) = plot.map_coordinate(p);
                ((x - base.0) as f64, (y - base.1) as f64)
            })
            .collect();
        draw_styled_line(&pixels, &px, i, colour)?;
        let marks: Vec<(f64, f64)> = if px.len() <= MARK_EVERY_POINT_UP_TO {
            px.clone()
        } else {
            // Stagger the first marker by series so that overlapping curves still show each marker.
            let offset = MARKER_SPACING_PX * ((i * 7) % 13) as f64 / 13.0;
            points_along(&px, offset, MARKER_SPACING_PX)
        };
        for m in marks {
            draw_marker(&pixels, (m.0.round() as i32, m.1.round() as i32), i, colour)?;
        }
    }

    if own_legend_w > 0 {
        draw_legend(&legend_area, &panel.series, line_h, &font(legend_px))?;
    }
    Ok(())
}

fn draw_legend(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    series: &[Series],
    line_h: u32,
    legend_font: &TextStyle<'static>,
) -> Result<(), PlotError> {
    let top = 40i32;
    let style = legend_font.pos(Pos::new(HPos::Left, VPos::Center));
    for (row, (i, s)) in series.iter().enumerate().filter(|(_, s)| !s.name.is_empty()).enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let y = top + row as i32 * line_h as i32 + line_h as i32 / 2;
        let (x0, x1, tx) = LEGEND_SAMPLE;
        draw_styled_line(area, &[(x0 as f64, y as f64), (x1 as f64, y as f64)], i, colour)?;
        draw_marker(area, ((x0 + x1) / 2, y), i, colour)?;
        area.draw(&Text::new(s.name.clone(), (tx, y), style.clone())).map_err(draw_err)?;
    }
    Ok(())
}

fn draw_styled_line(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    px: &[(f64, f64)],
    i: usize,
    colour: RGBColor,
) -> Result<(), PlotError> {
    let style = colour.stroke_width(LINE_WIDTH_PX);
    for path in dashed(px, DASHES[i % DASHES.len()]) {
        area.draw(&PathElement::new(path, style)).map_err(draw_err)?;
    }
    Ok(())
}

fn draw_marker(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    at: (i32, i32),
    i: usize,
    colour: RGBColor,
) -> Result<(), PlotError> {
    let r = MARKER_PX;
    let filled = colour.filled();
    match MARKERS[i % MARKERS.len()] {
        Marker::Circle => area.draw(&Circle::new(at, r, filled)),
        Marker::Triangle => area.draw(&Polygon::new(
            vec![(at.0, at.1 - r - 1), (at.0 - r - 1, at.1 + r), (at.0 + r + 1, at.1 + r)],
            filled,
        )),
        Marker::Square => area.draw(&Rectangle::new([(at.0 - r, at.1 - r), (at.0 + r, at.1 + r)], filled)),
    }
    .map_err(draw_err)
}

/// Splits a polyline into the "on" pieces of a dash pattern (empty pattern: one solid piece); the
/// pattern continues across vertices.
fn dashed(px: &[(f64, f64)], pattern: &[f64]) -> Vec<Vec<(i32, i32)>> {
    let round = |p: (f64, f64)| (p.0.round() as i32, p.1.round() as i32);
    if pattern.is_empty() || px.len() < 2 {
        return vec![px.iter().copied().map(round).collect()];
    }
    let mut out = Vec::new();
    let mut current: Vec<(i32, i32)> = vec![round(px[0])];
    let (mut k, mut left) = (0usize, pattern[0]);
    for seg in px.windows(2) {
        let (a, b) = (seg[0], seg[1]);
        let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let mut t = 0.0;
        while len - t > left {
            t += left;
            let p = round((a.0 + (b.0 - a.0) * t / len, a.1 + (b.1 - a.1) * t / len));
            if k % 2 == 0 {
                current.push(p);
                out.push(std::mem::take(&mut current));
            } else {
                current = vec![p];
            }
            k = (k + 1) % pattern.len();
            left = pattern[k];
        }
        left -= len - t;
        if k % 2 == 0 {
            current.push(round(b));
        }
    }
    if k % 2 == 0 && current.len() > 1 {
        out.push(current);
    }
    out
}

/// Points every `spacing` pixels of arc length along a polyline, the first at `offset`.
fn points_along(px: &[(f64, f64)], offset: f64, spacing: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut next = offset;
    let mut travelled = 0.0;
    for seg in px.windows(2) {
        let (a, b) = (seg[0], seg[1]);
        let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        while len > 0.0 && next <= travelled + len {
            let t = (next - travelled) / len;
            out.push((a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t));
            next += spacing;
        }
        travelled += len;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dashes_continue_across_vertices() {
        // 28 px at 10 on / 5 off: on 0-10 (turning the corner at 8), off 10-15, on 15-25, off 25-28.
        let line = [(0.0, 0.0), (8.0, 0.0), (8.0, 20.0)];
        let pieces = dashed(&line, &[10.0, 5.0]);
        assert_eq!(pieces, vec![vec![(0, 0), (8, 0), (8, 2)], vec![(8, 7), (8, 17)]]);
        assert_eq!(dashed(&line, &[]), vec![vec![(0, 0), (8, 0), (8, 20)]]);
    }

    #[test]
    fn markers_spaced_along_the_line() {
        let pts = points_along(&[(0.0, 0.0), (100.0, 0.0)], 10.0, 40.0);
        assert_eq!(pts, vec![(10.0, 0.0), (50.0, 0.0), (90.0, 0.0)]);
    }

    #[test]
    fn tick_labels() {
        assert_eq!(tick_label(0.2, 0.2), "0.2");
        assert_eq!(tick_label(50.0, 10.0), "50");
        assert_eq!(tick_label(-0.0001, 0.05), "0.00");
        assert_eq!(fitted_range([3.0, 3.0].into_iter()), (2.5, 3.5));
    }
}
