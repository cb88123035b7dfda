//! Shared machinery: the embedded font, writing one figure to SVG + PNG + CSV, axis ranges
//! (padding, equal aspect), mesh, legend and tick formatting.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::{ComposedElement, DashedPathElement};
use plotters::prelude::*;

use super::csv::write_csv;
use super::{palette, Axes, FigureError, FigureFiles, LegendPosition};

/// DejaVu Sans (Bitstream Vera licence, see `assets/DejaVuSans-LICENSE.txt`).
static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
/// Family name the font is registered under; plotters' `FontFamily::SansSerif` maps to it.
pub(crate) const FONT_FAMILY: &str = "sans-serif";

/// Font sizes (px).
pub(crate) const TITLE_FONT: u32 = 28;
pub(crate) const PANEL_TITLE_FONT: u32 = 22;
const AXIS_DESC_FONT: u32 = 20;
const TICK_FONT: u32 = 16;
const LEGEND_FONT: u32 = 16;
/// Layout (px): blank margin around each chart, height of the x tick + label area, width of
/// the y tick + label area.
const MARGIN: u32 = 20;
const X_LABEL_AREA: u32 = 60;
const Y_LABEL_AREA: u32 = 95;
/// Fraction of the data span added on each side of a linear axis.
const PAD: f64 = 0.05;
/// Smallest accepted image side (px).
const MIN_SIDE: u32 = 200;

/// Result of drawing: a message on failure (the caller adds the path).
pub(crate) type DrawResult<T = ()> = Result<T, String>;

/// Converts a plotters error to a one-line message.
pub(crate) fn draw_err<E: std::fmt::Display>(e: E) -> String {
    format!("drawing failed: {e}")
}

/// A figure that can draw itself on any backend (drawn once to SVG, once to PNG).
pub(crate) trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult;
}

/// Registers the embedded font once per process.
fn ensure_font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT)
                .map_err(|_| "the embedded font DejaVuSans.ttf could not be parsed".to_string())
        })
        .clone()
}

/// `<dir>/<stem>`: where an input error is reported.
pub(crate) fn figure_path(dir: &Path, stem: &str) -> PathBuf {
    dir.join(stem)
}

/// Writes `<dir>/<stem>.{csv,svg,png}`: the CSV from `header` + `rows`, the images by
/// drawing `figure` on a white `size` canvas. Creates `dir` if missing.
pub(crate) fn render(
    dir: &Path,
    stem: &str,
    size: (u32, u32),
    header: &[&str],
    rows: &[Vec<String>],
    figure: &impl Figure,
) -> Result<FigureFiles, FigureError> {
    if stem.is_empty() || stem.contains(['/', '\\']) || stem == "." || stem == ".." {
        return Err(FigureError::new(
            figure_path(dir, stem),
            format!("invalid file stem {stem:?}: must be a non-empty name without separators"),
        ));
    }
    if size.0 < MIN_SIDE || size.1 < MIN_SIDE {
        return Err(FigureError::new(
            figure_path(dir, stem),
            format!(
                "image size {}×{} px is below the minimum {MIN_SIDE}×{MIN_SIDE}",
                size.0, size.1
            ),
        ));
    }
    ensure_font().map_err(|m| FigureError::new(figure_path(dir, stem), m))?;
    std::fs::create_dir_all(dir)
        .map_err(|e| FigureError::new(dir, format!("cannot create directory: {e}")))?;
    let files = FigureFiles {
        svg: dir.join(format!("{stem}.svg")),
        png: dir.join(format!("{stem}.png")),
        csv: dir.join(format!("{stem}.csv")),
    };
    write_csv(&files.csv, header, rows)?;

    {
        let root = SVGBackend::new(&files.svg, size).into_drawing_area();
        draw_on(&root, figure).map_err(|m| FigureError::new(&files.svg, m))?;
    }
    {
        let root = BitMapBackend::new(&files.png, size).into_drawing_area();
        draw_on(&root, figure).map_err(|m| FigureError::new(&files.png, m))?;
    }
    Ok(files)
}

fn draw_on<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, figure: &impl Figure) -> DrawResult {
    root.fill(&WHITE).map_err(draw_err)?;
    figure.draw(root)?;
    root.present()
        .map_err(|e| format!("cannot write image: {e}"))
}

/// Palette colour `i` as a plotters colour.
pub(crate) fn colour(i: usize) -> RGBColor {
    let (r, g, b) = palette(i);
    RGBColor(r, g, b)
}

/// Grey used for the truss and other context geometry.
pub(crate) const CONTEXT_GREY: RGBColor = RGBColor(140, 140, 140);

/// Font of size `px` in the embedded family.
pub(crate) fn font(px: u32) -> FontDesc<'static> {
    (FONT_FAMILY, px).into_font()
}

/// The area below a `title` line drawn at the top of `area`.
pub(crate) fn titled<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    px: u32,
) -> DrawResult<DrawingArea<DB, Shift>> {
    // Shrink the font until the title fits the width (long failure-set titles), not below
    // 60 % of the requested size.
    let width = area.dim_in_pixel().0.saturating_sub(24);
    let mut size = px;
    while size > px * 3 / 5 {
        match area.estimate_text_size(title, &font(size).into()) {
            Ok((w, _)) if w > width => size = size * 9 / 10,
            _ => break,
        }
    }
    area.titled(title, font(size).color(&BLACK))
        .map_err(draw_err)
}

/// A 2-D chart with x coordinates `X` and y coordinates `Y`.
pub(crate) type Chart<'a, DB, X, Y> = ChartContext<'a, DB, Cartesian2d<X, Y>>;

/// Data ranges of a chart: (min, max) along x and along y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Ranges {
    pub x: (f64, f64),
    pub y: (f64, f64),
}

/// Smallest box holding the finite points, or `None` if there is none.
pub(crate) fn bounds(points: impl IntoIterator<Item = (f64, f64)>) -> Option<Ranges> {
    points
        .into_iter()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .fold(None, |acc: Option<Ranges>, (x, y)| {
            Some(match acc {
                None => Ranges {
                    x: (x, x),
                    y: (y, y),
                },
                Some(r) => Ranges {
                    x: (r.x.0.min(x), r.x.1.max(x)),
                    y: (r.y.0.min(y), r.y.1.max(y)),
                },
            })
        })
}

/// A linear axis range: `span` widened by [`PAD`] on each side; a single value becomes a
/// unit-wide (or 10 %-wide) interval around it; `None` becomes (0, 1).
pub(crate) fn pad_linear(span: Option<(f64, f64)>) -> (f64, f64) {
    match span {
        None => (0.0, 1.0),
        Some((lo, hi)) if hi > lo => {
            let d = (hi - lo) * PAD;
            (lo - d, hi + d)
        }
        Some((v, _)) => {
            let d = if v == 0.0 { 0.5 } else { 0.05 * v.abs() };
            (v - d, v + d)
        }
    }
}

/// A log axis range over positive values: widened by a factor (hi/lo)^PAD on each side; a
/// single value becomes (v/2, 2v); `None` becomes (0.1, 10).
pub(crate) fn pad_log(span: Option<(f64, f64)>) -> (f64, f64) {
    match span {
        None => (0.1, 10.0),
        Some((lo, hi)) if hi > lo => {
            let f = (hi / lo).powf(PAD);
            (lo / f, hi * f)
        }
        Some((v, _)) => (v / 2.0, v * 2.0),
    }
}

/// Widens the shorter of `ranges` so that one unit has the same length in pixels along x and
/// y on a plotting area of `px` = (width, height) pixels, keeping each range's centre.
pub(crate) fn equalise(ranges: Ranges, px: (u32, u32)) -> Ranges {
    let (w, h) = (f64::from(px.0.max(1)), f64::from(px.1.max(1)));
    let (dx, dy) = (ranges.x.1 - ranges.x.0, ranges.y.1 - ranges.y.0);
    let scale = (dx / w).max(dy / h);
    let widen = |(lo, hi): (f64, f64), len: f64| {
        let c = 0.5 * (lo + hi);
        (c - 0.5 * len, c + 0.5 * len)
    };
    Ranges {
        x: widen(ranges.x, scale * w),
        y: widen(ranges.y, scale * h),
    }
}

fn chart_builder<'a, 'b, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
) -> ChartBuilder<'a, 'b, DB> {
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA);
    builder
}

/// A chart with linear axes over `ranges` (already padded) filling `area`; with
/// `equal_aspect` the ranges are widened to make a data unit equally long on both axes.
pub(crate) fn linear_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    ranges: Ranges,
    equal_aspect: bool,
) -> DrawResult<ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>> {
    let ranges = if equal_aspect {
        let probe = chart_builder(area)
            .build_cartesian_2d(0.0..1.0, 0.0..1.0)
            .map_err(draw_err)?;
        equalise(ranges, probe.plotting_area().dim_in_pixel())
    } else {
        ranges
    };
    chart_builder(area)
        .build_cartesian_2d(ranges.x.0..ranges.x.1, ranges.y.0..ranges.y.1)
        .map_err(draw_err)
}

/// A chart with any coordinate kinds (e.g. log axes) filling `area`.
pub(crate) fn chart<'a, DB, X, Y>(
    area: &'a DrawingArea<DB, Shift>,
    x: X,
    y: Y,
) -> DrawResult<Chart<'a, DB, X::CoordDescType, Y::CoordDescType>>
where
    DB: DrawingBackend,
    X: AsRangedCoord,
    Y: AsRangedCoord,
{
    chart_builder(area)
        .build_cartesian_2d(x, y)
        .map_err(draw_err)
}

/// Draws grid, ticks and the axis labels of `axes`.
pub(crate) fn draw_mesh<DB, X, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, Y>>,
    axes: &Axes,
) -> DrawResult
where
    DB: DrawingBackend,
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let (xs, ys) = (chart.x_range(), chart.y_range());
    let x_zero = zero_snap(xs.start, xs.end);
    let y_zero = zero_snap(ys.start, ys.end);
    let x_fmt = move |v: &f64| tick_label(if v.abs() < x_zero { 0.0 } else { *v });
    let y_fmt = move |v: &f64| tick_label(if v.abs() < y_zero { 0.0 } else { *v });
    chart
        .configure_mesh()
        .x_desc(axes.x_label.as_str())
        .y_desc(axes.y_label.as_str())
        .axis_desc_style(font(AXIS_DESC_FONT))
        .label_style(font(TICK_FONT))
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(BLACK.mix(0.04))
        .draw()
        .map_err(draw_err)
}

/// Tick values below this magnitude are rounding noise around an axis zero and are shown
/// as 0: 1e-9 of the span when the range (lo, hi) straddles 0 (never for log axes).
fn zero_snap(lo: f64, hi: f64) -> f64 {
    if lo < 0.0 && hi > 0.0 {
        1e-9 * (hi - lo)
    } else {
        0.0
    }
}

/// Draws the legend box (call once every labelled series is drawn).
pub(crate) fn draw_legend<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    position: LegendPosition,
) -> DrawResult
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let position = match position {
        LegendPosition::UpperLeft => SeriesLabelPosition::UpperLeft,
        LegendPosition::UpperRight => SeriesLabelPosition::UpperRight,
        LegendPosition::LowerLeft => SeriesLabelPosition::LowerLeft,
        LegendPosition::LowerRight => SeriesLabelPosition::LowerRight,
    };
    chart
        .configure_series_labels()
        .position(position)
        .margin(12)
        .legend_area_size(28)
        .label_font(font(LEGEND_FONT))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.6))
        .draw()
        .map_err(draw_err)
}

/// Legend swatch for a solid line of `style`.
pub(crate) fn line_swatch(style: ShapeStyle) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style)
}

/// Legend swatch for a dashed line of `style`.
pub(crate) fn dashed_swatch(
    style: ShapeStyle,
) -> impl Fn((i32, i32)) -> DashedPathElement<std::vec::IntoIter<(i32, i32)>, i32> {
    move |(x, y)| DashedPathElement::new(vec![(x, y), (x + 24, y)], 6, 4, style)
}

/// Legend element drawn by [`band_swatch`].
pub(crate) type BandSwatch<DB> =
    ComposedElement<(i32, i32), DB, Rectangle<(i32, i32)>, PathElement<(i32, i32)>>;

/// Legend swatch: a translucent `fill` box crossed by a line of `line` (band or region).
pub(crate) fn band_swatch<DB: DrawingBackend>(
    fill: ShapeStyle,
    line: ShapeStyle,
) -> impl Fn((i32, i32)) -> BandSwatch<DB> {
    move |(x, y)| {
        EmptyElement::at((x, y))
            + Rectangle::new([(0, -7), (24, 7)], fill)
            + PathElement::new(vec![(0, 0), (24, 0)], line)
    }
}

/// A short tick label: at most 6 significant digits, trailing zeros dropped, scientific
/// notation outside 1e-3 ≤ |v| < 1e4.
pub(crate) fn tick_label(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    if !(1e-3..1e4).contains(&a) {
        let s = format!("{v:.3e}");
        return match s.split_once('e') {
            Some((mantissa, exp)) => format!("{}e{exp}", trim_zeros(mantissa)),
            None => s,
        };
    }
    let decimals = (5 - a.log10().floor() as i32).clamp(0, 8) as usize;
    trim_zeros(&format!("{v:.decimals$}")).to_string()
}

fn trim_zeros(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(0.30000000000000004), "0.3");
        assert_eq!(tick_label(1234.5), "1234.5");
        assert_eq!(tick_label(-2.0), "-2");
        assert_eq!(tick_label(1e-5), "1e-5");
        assert_eq!(tick_label(2.5e7), "2.5e7");
        assert_eq!(tick_label(0.0), "0");
    }

    #[test]
    fn equalise_makes_units_per_pixel_equal() {
        let r = equalise(
            Ranges {
                x: (0.0, 2.0),
                y: (0.0, 1.0),
            },
            (400, 400),
        );
        assert_eq!(r.x, (0.0, 2.0));
        assert_eq!(r.y, (-0.5, 1.5));
    }

    #[test]
    fn padding_handles_degenerate_spans() {
        assert_eq!(pad_linear(None), (0.0, 1.0));
        assert_eq!(pad_linear(Some((0.0, 0.0))), (-0.5, 0.5));
        assert_eq!(pad_log(Some((4.0, 4.0))), (2.0, 8.0));
    }
}
