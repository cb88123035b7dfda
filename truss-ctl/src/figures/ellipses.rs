//! Manipulability ellipses: one panel per instant, panels side by side on shared axes.

use std::f64::consts::TAU;
use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::csv::num;
use super::render::{
    band_swatch, bounds, colour, draw_err, draw_legend, draw_mesh, linear_chart, pad_linear,
    render, titled, DrawResult, Figure, Ranges, PANEL_TITLE_FONT, TITLE_FONT,
};
use super::{Axes, FigureError, FigureFiles};

/// Points sampled along each ellipse outline.
const OUTLINE_POINTS: usize = 96;

/// An ellipse given as the image of the unit circle: {centre + M u : ‖u‖ = 1}. For a
/// manipulability ellipse M is the task Jacobian J_t (2 × 2, m per unit roller travel) or
/// any scaled version of it.
#[derive(Debug, Clone, PartialEq)]
pub struct Ellipse {
    /// Legend label; the same label gets the same colour in every panel.
    pub label: String,
    /// Centre (x, y) in axis units (m), e.g. the target vertex position.
    pub centre: (f64, f64),
    /// M = [[m11, m12], [m21, m22]] (row-major), axis units per unit of u.
    pub matrix: [[f64; 2]; 2],
}

impl Ellipse {
    /// The ellipse `centre + matrix · u`, ‖u‖ = 1, labelled `label`.
    pub fn new(label: impl Into<String>, centre: (f64, f64), matrix: [[f64; 2]; 2]) -> Self {
        Self {
            label: label.into(),
            centre,
            matrix,
        }
    }

    /// Semi-axes and orientation: (σ_max, σ_min, angle of the major axis from +x in rad,
    /// in (−π, π]), the singular values of M and the direction of its first left singular
    /// vector, in closed form for 2 × 2 matrices.
    pub fn axes(&self) -> (f64, f64, f64) {
        let [[a, b], [c, d]] = self.matrix;
        let (e, f, g, h) = ((a + d) / 2.0, (a - d) / 2.0, (c + b) / 2.0, (c - b) / 2.0);
        let (q, r) = (e.hypot(h), f.hypot(g));
        let angle = (g.atan2(f) + h.atan2(e)) / 2.0;
        (q + r, (q - r).abs(), angle)
    }

    /// `n` points of the outline, closed (the first point is repeated at the end).
    fn outline(&self, n: usize) -> Vec<(f64, f64)> {
        let [[a, b], [c, d]] = self.matrix;
        let (cx, cy) = self.centre;
        (0..=n)
            .map(|k| {
                let t = TAU * k as f64 / n as f64;
                let (ux, uy) = (t.cos(), t.sin());
                (cx + a * ux + b * uy, cy + c * ux + d * uy)
            })
            .collect()
    }
}

/// One panel: the ellipses at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct EllipsePanel {
    /// Panel title, e.g. `"t = 2.0 s"`.
    pub title: String,
    /// Ellipses drawn in this panel.
    pub ellipses: Vec<Ellipse>,
}

impl EllipsePanel {
    /// A panel titled `title`.
    pub fn new(title: impl Into<String>, ellipses: Vec<Ellipse>) -> Self {
        Self {
            title: title.into(),
            ellipses,
        }
    }
}

/// Draws `panels` side by side (n ≤ 3: one row; more: a ⌈√n⌉-column grid), each with its
/// title, the labels of `axes`, equal aspect ratio and the same ranges in every panel so
/// sizes compare across instants. Each ellipse is outlined and lightly filled, with a dot
/// at its centre; colours follow labels (first appearance order over all panels).
///
/// CSV `<stem>.csv`: `panel,label,centre_x,centre_y,m11,m12,m21,m22,sigma_max,sigma_min,
/// major_angle_rad`, one row per ellipse; see [`Ellipse::axes`].
///
/// Errors: any I/O or drawing failure.
pub fn ellipses(
    dir: &Path,
    stem: &str,
    title: &str,
    panels: &[EllipsePanel],
    axes: &Axes,
) -> Result<FigureFiles, FigureError> {
    let mut rows = Vec::new();
    for p in panels {
        for e in &p.ellipses {
            let [[m11, m12], [m21, m22]] = e.matrix;
            let (s_max, s_min, angle) = e.axes();
            rows.push(vec![
                p.title.clone(),
                e.label.clone(),
                num(e.centre.0),
                num(e.centre.1),
                num(m11),
                num(m12),
                num(m21),
                num(m22),
                num(s_max),
                num(s_min),
                num(angle),
            ]);
        }
    }
    let mut labels: Vec<&str> = Vec::new();
    for e in panels.iter().flat_map(|p| &p.ellipses) {
        if !labels.contains(&e.label.as_str()) {
            labels.push(&e.label);
        }
    }
    let figure = EllipsesFigure {
        title,
        panels,
        labels: &labels,
        axes,
    };
    render(
        dir,
        stem,
        axes.size,
        &[
            "panel",
            "label",
            "centre_x",
            "centre_y",
            "m11",
            "m12",
            "m21",
            "m22",
            "sigma_max",
            "sigma_min",
            "major_angle_rad",
        ],
        &rows,
        &figure,
    )
}

/// (rows, columns) of the panel grid for `n` panels.
fn grid(n: usize) -> (usize, usize) {
    let cols = if n <= 3 {
        n
    } else {
        (n as f64).sqrt().ceil() as usize
    };
    (n.div_ceil(cols.max(1)), cols)
}

struct EllipsesFigure<'a> {
    title: &'a str,
    panels: &'a [EllipsePanel],
    labels: &'a [&'a str],
    axes: &'a Axes,
}

impl Figure for EllipsesFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let area = titled(root, self.title, TITLE_FONT)?;
        if self.panels.is_empty() {
            return Ok(());
        }
        let outlines: Vec<Vec<Vec<(f64, f64)>>> = self
            .panels
            .iter()
            .map(|p| {
                p.ellipses
                    .iter()
                    .map(|e| e.outline(OUTLINE_POINTS))
                    .collect()
            })
            .collect();
        let b = bounds(outlines.iter().flatten().flatten().copied());
        let ranges = Ranges {
            x: pad_linear(b.map(|r| r.x)),
            y: pad_linear(b.map(|r| r.y)),
        };
        let cells = area.split_evenly(grid(self.panels.len()));
        for ((panel, shapes), cell) in self.panels.iter().zip(&outlines).zip(&cells) {
            let cell = titled(cell, &panel.title, PANEL_TITLE_FONT)?;
            let mut chart = linear_chart(&cell, ranges, true)?;
            draw_mesh(&mut chart, self.axes)?;
            for (e, outline) in panel.ellipses.iter().zip(shapes) {
                let i = self
                    .labels
                    .iter()
                    .position(|l| *l == e.label)
                    .unwrap_or_default();
                let c = colour(i);
                let fill = c.mix(0.15).filled();
                let line = c.stroke_width(2);
                let finite: Vec<(f64, f64)> = outline
                    .iter()
                    .copied()
                    .filter(|(x, y)| x.is_finite() && y.is_finite())
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(finite.clone(), fill)))
                    .map_err(draw_err)?;
                chart
                    .draw_series(LineSeries::new(finite, line))
                    .map_err(draw_err)?
                    .label(e.label.as_str())
                    .legend(band_swatch(fill, line));
                chart
                    .draw_series(std::iter::once(Circle::new(e.centre, 4, c.filled())))
                    .map_err(draw_err)?;
            }
            if !panel.ellipses.is_empty() {
                draw_legend(&mut chart, self.axes.legend)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_axes_match_the_sampled_outline() {
        for m in [
            [[2.0, 0.0], [0.0, 1.0]],
            [[1.0, 0.0], [0.0, 2.0]],
            [[0.3, -1.2], [0.7, 0.4]],
            [[-0.5, 0.2], [1.1, -0.9]],
        ] {
            let e = Ellipse::new("e", (0.0, 0.0), m);
            let (s_max, s_min, angle) = e.axes();
            let pts = e.outline(20_000);
            let radius = |&(x, y): &(f64, f64)| x.hypot(y);
            let far = pts
                .iter()
                .copied()
                .max_by(|a, b| radius(a).total_cmp(&radius(b)))
                .unwrap_or_default();
            let near = pts.iter().map(radius).fold(f64::INFINITY, f64::min);
            assert!((radius(&far) - s_max).abs() < 1e-6, "{m:?}");
            assert!((near - s_min).abs() < 1e-6, "{m:?}");
            // The farthest point lies along the major axis (either direction).
            let cross = angle.cos() * far.1 - angle.sin() * far.0;
            assert!(cross.abs() < 1e-3 * s_max, "{m:?}");
        }
    }

    #[test]
    fn grid_is_one_row_up_to_three_panels() {
        assert_eq!(grid(1), (1, 1));
        assert_eq!(grid(3), (1, 3));
        assert_eq!(grid(4), (2, 2));
        assert_eq!(grid(5), (2, 3));
    }
}
