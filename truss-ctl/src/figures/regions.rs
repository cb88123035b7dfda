//! Workspace regions: closed polygons with light fill and coloured outlines, over the truss.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::csv::num;
use super::render::{
    band_swatch, bounds, colour, draw_err, draw_legend, draw_mesh, line_swatch, linear_chart,
    pad_linear, render, titled, DrawResult, Figure, Ranges, CONTEXT_GREY, TITLE_FONT,
};
use super::{Axes, FigureError, FigureFiles, LegendPosition, Segment};

/// Extra width beside the data, as a fraction of its padded span, kept free for the legend.
const LEGEND_ROOM: f64 = 0.45;

/// A labelled region of the plane, e.g. the workspace of the target vertex when one roller
/// has failed.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    /// Legend label.
    pub label: String,
    /// Boundary vertices (x, y) in axis units (m), in order; closed implicitly (the last
    /// vertex joins the first).
    pub boundary: Vec<(f64, f64)>,
}

impl Region {
    /// A region labelled `label` bounded by `boundary`.
    pub fn new(label: impl Into<String>, boundary: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            boundary,
        }
    }
}

/// Draws `regions` (light fill, outline in palette colour i), the truss as grey segments
/// with joint dots (legend entry "truss"), and `markers` as filled circles in the palette
/// colours after the regions', each with a legend entry. Use `axes.equal_aspect` for
/// geometry.
///
/// CSV `<stem>.csv`: `kind,label,point,x,y` with one row per boundary vertex
/// (`kind = region`), two per truss segment (`kind = truss`, label `segment k`, points 0
/// and 1) and one per marker (`kind = marker`, point 0).
///
/// Errors: any I/O or drawing failure.
pub fn regions(
    dir: &Path,
    stem: &str,
    title: &str,
    regions: &[Region],
    truss_segments: &[Segment],
    markers: &[(&str, (f64, f64))],
    axes: &Axes,
) -> Result<FigureFiles, FigureError> {
    let mut rows = Vec::new();
    let mut row = |kind: &str, label: &str, point: usize, (x, y): (f64, f64)| {
        rows.push(vec![
            kind.to_string(),
            label.to_string(),
            point.to_string(),
            num(x),
            num(y),
        ]);
    };
    for r in regions {
        for (i, &p) in r.boundary.iter().enumerate() {
            row("region", &r.label, i, p);
        }
    }
    for (k, &(a, b)) in truss_segments.iter().enumerate() {
        let label = format!("segment {k}");
        row("truss", &label, 0, a);
        row("truss", &label, 1, b);
    }
    for &(label, p) in markers {
        row("marker", label, 0, p);
    }
    let figure = RegionsFigure {
        title,
        regions,
        truss_segments,
        markers,
        axes,
    };
    render(
        dir,
        stem,
        axes.size,
        &["kind", "label", "point", "x", "y"],
        &rows,
        &figure,
    )
}

struct RegionsFigure<'a> {
    title: &'a str,
    regions: &'a [Region],
    truss_segments: &'a [Segment],
    markers: &'a [(&'a str, (f64, f64))],
    axes: &'a Axes,
}

impl Figure for RegionsFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let area = titled(root, self.title, TITLE_FONT)?;
        let all = self
            .regions
            .iter()
            .flat_map(|r| r.boundary.iter().copied())
            .chain(self.truss_segments.iter().flat_map(|&(a, b)| [a, b]))
            .chain(self.markers.iter().map(|&(_, p)| p));
        let b = bounds(all);
        // Room beside the data for the legend, on its side, so that it hides no boundary.
        let (mut x0, mut x1) = pad_linear(b.map(|r| r.x));
        let room = LEGEND_ROOM * (x1 - x0);
        match self.axes.legend {
            LegendPosition::UpperRight | LegendPosition::LowerRight => x1 += room,
            LegendPosition::UpperLeft | LegendPosition::LowerLeft => x0 -= room,
        }
        let ranges = Ranges {
            x: (x0, x1),
            y: pad_linear(b.map(|r| r.y)),
        };
        let mut chart = linear_chart(&area, ranges, self.axes.equal_aspect)?;
        draw_mesh(&mut chart, self.axes)?;

        if !self.truss_segments.is_empty() {
            let style = CONTEXT_GREY.stroke_width(3);
            let segments = self
                .truss_segments
                .iter()
                .map(|&(a, b)| PathElement::new(vec![a, b], style));
            chart
                .draw_series(segments)
                .map_err(draw_err)?
                .label("truss")
                .legend(line_swatch(style));
            let joints = self
                .truss_segments
                .iter()
                .flat_map(|&(a, b)| [a, b])
                .map(|p| Circle::new(p, 4, CONTEXT_GREY.filled()));
            chart.draw_series(joints).map_err(draw_err)?;
        }
        for (i, r) in self.regions.iter().enumerate() {
            let c = colour(i);
            let fill = c.mix(0.12).filled();
            let line = c.stroke_width(3);
            let finite: Vec<(f64, f64)> = r
                .boundary
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            if finite.len() >= 3 {
                chart
                    .draw_series(std::iter::once(Polygon::new(finite.clone(), fill)))
                    .map_err(draw_err)?;
            }
            let closed = finite.iter().chain(finite.first()).copied();
            chart
                .draw_series(LineSeries::new(closed, line))
                .map_err(draw_err)?
                .label(r.label.as_str())
                .legend(band_swatch(fill, line));
        }
        for (j, &(label, p)) in self.markers.iter().enumerate() {
            let c = colour(self.regions.len() + j);
            chart
                .draw_series([
                    Circle::new(p, 7, c.filled()),
                    Circle::new(p, 7, BLACK.stroke_width(1)),
                ])
                .map_err(draw_err)?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 12, y), 6, c.filled()));
        }
        draw_legend(&mut chart, self.axes.legend)
    }
}
