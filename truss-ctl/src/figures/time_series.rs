//! Time series: y(t) curves with labelled horizontal threshold lines, linear or log y.

use std::path::Path;

use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::csv::num;
use super::render::{
    bounds, chart, colour, dashed_swatch, draw_err, draw_legend, draw_mesh, line_swatch,
    linear_chart, pad_linear, pad_log, render, titled, DrawResult, Figure, Ranges, TITLE_FONT,
};
use super::{Axes, FigureError, FigureFiles, Series};

/// Draws each series as a line (palette colour i) and each `hlines` entry (label, y) as a
/// dashed horizontal line across the plot (palette colours after the series'), e.g. σ_crit
/// against time with the σ_min line, or manipulability against time per failed roller.
/// With `log_y` the y axis is logarithmic and points with y ≤ 0 are left out of the
/// drawing (not of the CSV). Non-finite points are left out of the drawing too.
///
/// CSV `<stem>.csv`: `kind,label,x,y` with one row per point (`kind = series`) then one
/// per horizontal line (`kind = hline`, empty x).
///
/// Errors: any I/O or drawing failure.
pub fn time_series(
    dir: &Path,
    stem: &str,
    title: &str,
    series: &[Series],
    hlines: &[(&str, f64)],
    axes: &Axes,
    log_y: bool,
) -> Result<FigureFiles, FigureError> {
    let mut rows = Vec::new();
    for s in series {
        for &(x, y) in &s.points {
            rows.push(vec!["series".into(), s.label.clone(), num(x), num(y)]);
        }
    }
    for &(label, y) in hlines {
        rows.push(vec![
            "hline".into(),
            label.to_string(),
            String::new(),
            num(y),
        ]);
    }
    let figure = TimeSeriesFigure {
        title,
        series,
        hlines,
        axes,
        log_y,
    };
    render(
        dir,
        stem,
        axes.size,
        &["kind", "label", "x", "y"],
        &rows,
        &figure,
    )
}

struct TimeSeriesFigure<'a> {
    title: &'a str,
    series: &'a [Series],
    hlines: &'a [(&'a str, f64)],
    axes: &'a Axes,
    log_y: bool,
}

impl TimeSeriesFigure<'_> {
    /// Whether a point can be drawn on the y axis in use.
    fn visible(&self, (x, y): (f64, f64)) -> bool {
        x.is_finite() && y.is_finite() && (!self.log_y || y > 0.0)
    }

    fn draw_content<'a, DB, Y>(
        &self,
        chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
    ) -> DrawResult
    where
        DB: DrawingBackend + 'a,
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        draw_mesh(chart, self.axes)?;
        let x_range = chart.x_range();
        for (i, s) in self.series.iter().enumerate() {
            let style = colour(i).stroke_width(2);
            let pts = s.points.iter().copied().filter(|&p| self.visible(p));
            chart
                .draw_series(LineSeries::new(pts, style))
                .map_err(draw_err)?
                .label(s.label.as_str())
                .legend(line_swatch(style));
        }
        for (k, &(label, y)) in self.hlines.iter().enumerate() {
            let style = colour(self.series.len() + k).stroke_width(2);
            let line: Vec<(f64, f64)> = if self.visible((0.0, y)) {
                vec![(x_range.start, y), (x_range.end, y)]
            } else {
                Vec::new()
            };
            chart
                .draw_series(DashedLineSeries::new(line, 10, 6, style))
                .map_err(draw_err)?
                .label(label)
                .legend(dashed_swatch(style));
        }
        draw_legend(chart, self.axes.legend)
    }
}

impl Figure for TimeSeriesFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let area = titled(root, self.title, TITLE_FONT)?;
        let points = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().copied())
            .filter(|&p| self.visible(p));
        let b = bounds(points);
        let x_range = pad_linear(b.map(|r| r.x));
        let hline_ys = self
            .hlines
            .iter()
            .map(|&(_, y)| y)
            .filter(|&y| self.visible((0.0, y)));
        let y_span = hline_ys.fold(b.map(|r| r.y), |acc, y| match acc {
            None => Some((y, y)),
            Some((lo, hi)) => Some((lo.min(y), hi.max(y))),
        });
        if self.log_y {
            let y_range = pad_log(y_span);
            let mut c = chart(
                &area,
                x_range.0..x_range.1,
                (y_range.0..y_range.1).log_scale(),
            )?;
            self.draw_content(&mut c)
        } else {
            let ranges = Ranges {
                x: x_range,
                y: pad_linear(y_span),
            };
            let mut c = linear_chart(&area, ranges, self.axes.equal_aspect)?;
            self.draw_content(&mut c)
        }
    }
}
