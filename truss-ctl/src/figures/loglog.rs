//! Scaling plots: data on log–log axes with a least-squares power law fitted per series.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::csv::num;
use super::render::{
    bounds, chart, colour, dashed_swatch, draw_err, draw_legend, draw_mesh, figure_path, pad_log,
    render, titled, DrawResult, Figure, TITLE_FONT,
};
use super::{Axes, FigureError, FigureFiles, Series};

/// A power law y = 10^intercept · x^slope, i.e. the line
/// log₁₀ y = slope · log₁₀ x + intercept fitted in log–log space.
#[derive(Debug, Clone, PartialEq)]
pub struct PowerLawFit {
    /// Label of the series it was fitted to.
    pub label: String,
    /// Exponent (dimensionless).
    pub slope: f64,
    /// log₁₀ of the prefactor, in log₁₀ of the y unit.
    pub intercept: f64,
}

impl PowerLawFit {
    /// The fitted y at `x`.
    pub fn eval(&self, x: f64) -> f64 {
        10f64.powf(self.intercept) * x.powf(self.slope)
    }
}

/// What [`loglog_fit`] wrote and fitted.
#[derive(Debug, Clone, PartialEq)]
pub struct LogLogFigure {
    /// The files written.
    pub files: FigureFiles,
    /// One fit per series, in the order given.
    pub fits: Vec<PowerLawFit>,
}

/// Least-squares line through (log₁₀ x, log₁₀ y) over the points with finite, positive x
/// and y: returns (slope, intercept), or `None` with fewer than two such points or all at
/// the same x.
pub fn fit_power_law(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let logs: Vec<(f64, f64)> = points
        .iter()
        .filter(|&&p| usable(p))
        .map(|&(x, y)| (x.log10(), y.log10()))
        .collect();
    if logs.len() < 2 {
        return None;
    }
    let n = logs.len() as f64;
    let (mu, mv) = logs
        .iter()
        .fold((0.0, 0.0), |(su, sv), &(u, v)| (su + u, sv + v));
    let (mu, mv) = (mu / n, mv / n);
    let (suu, suv) = logs.iter().fold((0.0, 0.0), |(suu, suv), &(u, v)| {
        (suu + (u - mu) * (u - mu), suv + (u - mu) * (v - mv))
    });
    if suu <= 0.0 {
        return None;
    }
    let slope = suv / suu;
    Some((slope, mv - slope * mu))
}

fn usable((x, y): (f64, f64)) -> bool {
    x.is_finite() && y.is_finite() && x > 0.0 && y > 0.0
}

/// Draws each series as markers joined by a thin line on log–log axes, with its fitted
/// power law as a dashed line of the same colour over the series' x span; the legend shows
/// each exponent. Points with x ≤ 0 or y ≤ 0 (or non-finite) cannot be shown on log axes:
/// they are left out of the drawing and the fit, but kept in the CSV.
///
/// CSV `<stem>.csv`: `label,x,y,y_fit,slope,intercept`, one row per point; `y_fit` is the
/// fitted value at x (empty where x ≤ 0), slope and intercept repeat the series' fit.
///
/// Errors: a series with fewer than two usable points, or with all of them at one x; any
/// I/O or drawing failure.
pub fn loglog_fit(
    dir: &Path,
    stem: &str,
    title: &str,
    series: &[Series],
    axes: &Axes,
) -> Result<LogLogFigure, FigureError> {
    let mut fits = Vec::with_capacity(series.len());
    for s in series {
        let (slope, intercept) = fit_power_law(&s.points).ok_or_else(|| {
            FigureError::new(
                figure_path(dir, stem),
                format!(
                    "series {:?}: cannot fit a power law, it needs at least two points \
                     with positive finite x and y at distinct x",
                    s.label
                ),
            )
        })?;
        fits.push(PowerLawFit {
            label: s.label.clone(),
            slope,
            intercept,
        });
    }
    let mut rows = Vec::new();
    for (s, fit) in series.iter().zip(&fits) {
        for &(x, y) in &s.points {
            let y_fit = if x > 0.0 {
                num(fit.eval(x))
            } else {
                String::new()
            };
            rows.push(vec![
                s.label.clone(),
                num(x),
                num(y),
                y_fit,
                num(fit.slope),
                num(fit.intercept),
            ]);
        }
    }
    let figure = LogLogDrawing {
        title,
        series,
        fits: &fits,
        axes,
    };
    let files = render(
        dir,
        stem,
        axes.size,
        &["label", "x", "y", "y_fit", "slope", "intercept"],
        &rows,
        &figure,
    )?;
    Ok(LogLogFigure { files, fits })
}

struct LogLogDrawing<'a> {
    title: &'a str,
    series: &'a [Series],
    fits: &'a [PowerLawFit],
    axes: &'a Axes,
}

impl Figure for LogLogDrawing<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let area = titled(root, self.title, TITLE_FONT)?;
        let usable_points = |s: &'_ Series| {
            s.points
                .iter()
                .copied()
                .filter(|&p| usable(p))
                .collect::<Vec<_>>()
        };
        let data: Vec<Vec<(f64, f64)>> = self.series.iter().map(usable_points).collect();
        let fit_lines: Vec<Vec<(f64, f64)>> = data
            .iter()
            .zip(self.fits)
            .map(|(pts, fit)| match bounds(pts.iter().copied()) {
                Some(r) => vec![(r.x.0, fit.eval(r.x.0)), (r.x.1, fit.eval(r.x.1))],
                None => Vec::new(),
            })
            .collect();
        let b = bounds(
            data.iter()
                .chain(&fit_lines)
                .flatten()
                .copied()
                .filter(|&p| usable(p)),
        );
        let (x, y) = (pad_log(b.map(|r| r.x)), pad_log(b.map(|r| r.y)));
        let mut chart = chart(&area, (x.0..x.1).log_scale(), (y.0..y.1).log_scale())?;
        draw_mesh(&mut chart, self.axes)?;

        for (i, ((s, pts), (fit, line))) in self
            .series
            .iter()
            .zip(&data)
            .zip(self.fits.iter().zip(&fit_lines))
            .enumerate()
        {
            let c = colour(i);
            let thin = c.stroke_width(1);
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), thin))
                .map_err(draw_err)?;
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 5, c.filled())))
                .map_err(draw_err)?
                .label(s.label.as_str())
                .legend(move |(x, y)| Circle::new((x + 12, y), 5, c.filled()));
            let style = c.stroke_width(2);
            chart
                .draw_series(DashedLineSeries::new(line.clone(), 10, 6, style))
                .map_err(draw_err)?
                .label(format!("{} fit: slope {:.3}", s.label, fit.slope))
                .legend(dashed_swatch(style));
        }
        draw_legend(&mut chart, self.axes.legend)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_recovers_exponent_and_prefactor() {
        let pts: Vec<(f64, f64)> = (1..=8)
            .map(|k| {
                let x = f64::from(k);
                (x, 0.5 * x.powf(-2.0))
            })
            .collect();
        let (slope, intercept) = fit_power_law(&pts).expect("fit");
        assert!((slope + 2.0).abs() < 1e-12);
        assert!((intercept - 0.5f64.log10()).abs() < 1e-12);
    }

    #[test]
    fn fit_needs_two_distinct_usable_x() {
        assert_eq!(fit_power_law(&[(1.0, 1.0), (-1.0, 2.0)]), None);
        assert_eq!(fit_power_law(&[(2.0, 1.0), (2.0, 3.0)]), None);
    }
}
