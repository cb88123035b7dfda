//! Traced paths: mean path ± 1σ band per series, against a dashed reference polyline.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::csv::num;
use super::render::{
    band_swatch, bounds, colour, dashed_swatch, draw_err, draw_legend, draw_mesh, figure_path,
    linear_chart, pad_linear, render, titled, DrawResult, Figure, Ranges, TITLE_FONT,
};
use super::{Axes, FigureError, FigureFiles};

/// One traced path: the mean over runs and its spread.
#[derive(Debug, Clone, PartialEq)]
pub struct PathSeries {
    /// Legend label.
    pub label: String,
    /// Mean path, points (x, y) in axis units (m), in order; drawn open, so repeat the
    /// first point at the end to close a loop.
    pub mean: Vec<(f64, f64)>,
    /// Standard deviation of the distance from the mean path at each point (m), measured
    /// along the path normal; same length as `mean`. The band is drawn ±1 std wide.
    pub std: Vec<f64>,
}

impl PathSeries {
    /// A series labelled `label`; `std` must have one entry per `mean` point.
    pub fn new(label: impl Into<String>, mean: Vec<(f64, f64)>, std: Vec<f64>) -> Self {
        Self {
            label: label.into(),
            mean,
            std,
        }
    }
}

/// Draws traced paths as mean lines inside translucent ±1σ bands, over `reference` (a closed
/// polyline, e.g. the commanded square, drawn black dashed and closed back to its first
/// point). Use `axes.equal_aspect` for geometry.
///
/// The band is the polygon through `mean[i] ± std[i] n_i`, with `n_i` the unit normal of the
/// mean path at point i (central difference of neighbours). Points with a non-finite
/// coordinate or std are skipped in the drawing.
///
/// CSV `<stem>.csv`: `kind,label,point,x,y,std` with one row per reference point
/// (`kind = reference`, empty std) then one per mean point of each series (`kind = mean`).
///
/// Errors: a series whose `std` and `mean` lengths differ, or any I/O or drawing failure.
pub fn paths_with_band(
    dir: &Path,
    stem: &str,
    title: &str,
    reference: &[(f64, f64)],
    series: &[PathSeries],
    axes: &Axes,
) -> Result<FigureFiles, FigureError> {
    if let Some(s) = series.iter().find(|s| s.std.len() != s.mean.len()) {
        return Err(FigureError::new(
            figure_path(dir, stem),
            format!(
                "series {:?}: {} mean points but {} std values",
                s.label,
                s.mean.len(),
                s.std.len()
            ),
        ));
    }
    let bands: Vec<Vec<(f64, f64)>> = series.iter().map(band_polygon).collect();

    let mut rows = Vec::new();
    for (i, &(x, y)) in reference.iter().enumerate() {
        rows.push(vec![
            "reference".into(),
            "reference".into(),
            i.to_string(),
            num(x),
            num(y),
            String::new(),
        ]);
    }
    for s in series {
        for (i, (&(x, y), &sd)) in s.mean.iter().zip(&s.std).enumerate() {
            rows.push(vec![
                "mean".into(),
                s.label.clone(),
                i.to_string(),
                num(x),
                num(y),
                num(sd),
            ]);
        }
    }
    let figure = PathsFigure {
        title,
        reference,
        series,
        bands: &bands,
        axes,
    };
    render(
        dir,
        stem,
        axes.size,
        &["kind", "label", "point", "x", "y", "std"],
        &rows,
        &figure,
    )
}

/// The ±1σ band around `s.mean` as one polygon: the left offsets forward, then the right
/// offsets backward. For a closed loop this is an annulus, filled correctly under both the
/// even–odd and the non-zero rule.
fn band_polygon(s: &PathSeries) -> Vec<(f64, f64)> {
    let pts: Vec<((f64, f64), f64)> = s
        .mean
        .iter()
        .zip(&s.std)
        .filter(|((x, y), sd)| x.is_finite() && y.is_finite() && sd.is_finite())
        .map(|(&p, &sd)| (p, sd.abs()))
        .collect();
    let n = pts.len();
    if n < 2 {
        return Vec::new();
    }
    let mut normal = (0.0, 1.0);
    let mut left = Vec::with_capacity(n);
    let mut right = Vec::with_capacity(n);
    for i in 0..n {
        let (a, b) = (pts[i.saturating_sub(1)].0, pts[(i + 1).min(n - 1)].0);
        let (tx, ty) = (b.0 - a.0, b.1 - a.1);
        let len = tx.hypot(ty);
        if len > 0.0 {
            normal = (-ty / len, tx / len);
        }
        let ((x, y), sd) = pts[i];
        left.push((x + sd * normal.0, y + sd * normal.1));
        right.push((x - sd * normal.0, y - sd * normal.1));
    }
    left.extend(right.into_iter().rev());
    left
}

struct PathsFigure<'a> {
    title: &'a str,
    reference: &'a [(f64, f64)],
    series: &'a [PathSeries],
    bands: &'a [Vec<(f64, f64)>],
    axes: &'a Axes,
}

impl Figure for PathsFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let area = titled(root, self.title, TITLE_FONT)?;
        let all = self
            .reference
            .iter()
            .chain(self.series.iter().flat_map(|s| s.mean.iter()))
            .chain(self.bands.iter().flatten())
            .copied();
        let b = bounds(all);
        let ranges = Ranges {
            x: pad_linear(b.map(|r| r.x)),
            y: pad_linear(b.map(|r| r.y)),
        };
        let mut chart = linear_chart(&area, ranges, self.axes.equal_aspect)?;
        draw_mesh(&mut chart, self.axes)?;

        for (i, (s, band)) in self.series.iter().zip(self.bands).enumerate() {
            let c = colour(i);
            let fill = c.mix(0.22).filled();
            let line = c.stroke_width(2);
            if !band.is_empty() {
                chart
                    .draw_series(std::iter::once(Polygon::new(band.clone(), fill)))
                    .map_err(draw_err)?;
            }
            let finite = s
                .mean
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite());
            chart
                .draw_series(LineSeries::new(finite, line))
                .map_err(draw_err)?
                .label(format!("{} (mean ± 1σ)", s.label))
                .legend(band_swatch(fill, line));
        }
        if !self.reference.is_empty() {
            let style = BLACK.stroke_width(2);
            let closed: Vec<(f64, f64)> = self
                .reference
                .iter()
                .chain(self.reference.first())
                .copied()
                .collect();
            chart
                .draw_series(DashedLineSeries::new(closed, 10, 6, style))
                .map_err(draw_err)?
                .label("reference")
                .legend(dashed_swatch(style));
        }
        draw_legend(&mut chart, self.axes.legend)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_of_a_straight_path_is_offset_along_the_normal() {
        let s = PathSeries::new("a", vec![(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)], vec![0.1; 3]);
        let band = band_polygon(&s);
        assert_eq!(band.len(), 6);
        assert_eq!(band[0], (0.0, 0.1));
        assert_eq!(band[2], (2.0, 0.1));
        assert_eq!(band[3], (2.0, -0.1));
        assert_eq!(band[5], (0.0, -0.1));
    }
}
