//! Figures and CSV files of the workspace analysis (`truss workspace --out DIR`): regions
//! over the truss drawn at its nominal pose, the σ_crit trace of the example direction, and
//! one CSV row per region and direction.

use std::path::{Path, PathBuf};

use truss_model::Truss;

pub use super::regions::set_label;
use super::regions::{MethodResult, RegionLike};
use super::sweep::{DirectionSweep, SweepRegion};
use super::workspace::WorkspaceAnalysis;
use crate::figures::{
    regions, time_series, write_csv, Axes, FigureError, FigureFiles, LegendPosition, Region,
    Segment, Series,
};

/// The truss's edges at its nominal pose, in the horizontal plane (m).
pub fn truss_segments(truss: &Truss) -> Vec<Segment> {
    let x = truss.nominal_pose();
    truss
        .edges()
        .iter()
        .map(|e| {
            let a = truss.position(x, e.a);
            let b = truss.position(x, e.b);
            ((a[0], a[1]), (b[0], b[1]))
        })
        .collect()
}

fn files(f: FigureFiles) -> [PathBuf; 3] {
    [f.svg, f.png, f.csv]
}

fn axes() -> Axes {
    Axes::new("x (m)", "y (m)")
        .with_equal_aspect()
        .with_legend(LegendPosition::UpperRight)
}

fn region_of<R: RegionLike>(method: &MethodResult<R>, r: &R) -> Region {
    let label = if r.rollers().is_empty() {
        format!("nominal ({:.2} m²)", r.area_m2())
    } else {
        format!(
            "{} failed ({:.2} m², {:.0} %)",
            set_label(r.rollers()),
            r.area_m2(),
            method.preserved_pct(r)
        )
    };
    Region::new(label, r.boundary())
}

/// The single-failure, cumulative and named-set figures of one method; `name` is "sweep" or
/// "reach".
fn method_figures<R: RegionLike>(
    dir: &Path,
    truss: &Truss,
    method: &MethodResult<R>,
    name: &str,
    title: &str,
    marker: (&str, (f64, f64)),
) -> Result<Vec<PathBuf>, FigureError> {
    let segments = truss_segments(truss);
    let mut out = Vec::new();
    if !method.single.is_empty() {
        let mut list = vec![region_of(method, &method.nominal)];
        list.extend(method.single.iter().map(|r| region_of(method, r)));
        let f = regions(
            dir,
            &format!("workspace-{name}-single"),
            &format!("{title}: single roller failures ({})", truss.name()),
            &list,
            &segments,
            &[marker],
            &axes(),
        )?;
        out.extend(files(f));
    }
    if !method.cumulative.is_empty() {
        let mut list = vec![region_of(method, &method.nominal)];
        if let Some(first) = method
            .cumulative_order
            .first()
            .and_then(|&l| method.single.get(l - 1))
        {
            list.push(region_of(method, first));
        }
        list.extend(method.cumulative.iter().map(|r| region_of(method, r)));
        let order: Vec<String> = method
            .cumulative_order
            .iter()
            .map(|l| l.to_string())
            .collect();
        let f = regions(
            dir,
            &format!("workspace-{name}-cumulative"),
            &format!(
                "{title}: cumulative failures in impact order {} ({})",
                order.join(", "),
                truss.name()
            ),
            &list,
            &segments,
            &[marker],
            &axes(),
        )?;
        out.extend(files(f));
    }
    if let Some(broken) = &method.broken {
        let list = [
            region_of(method, &method.nominal),
            region_of(method, broken),
        ];
        let f = regions(
            dir,
            &format!("workspace-{name}-broken"),
            &format!(
                "{title}: {} failed ({})",
                set_label(broken.rollers()),
                truss.name()
            ),
            &list,
            &segments,
            &[marker],
            &axes(),
        )?;
        out.extend(files(f));
    }
    Ok(out)
}

fn sigma_series(label: &str, d: &DirectionSweep, dt: f64) -> Series {
    Series::new(
        label,
        d.sigma_trace
            .iter()
            .enumerate()
            .map(|(k, &s)| (k as f64 * dt, s))
            .collect(),
    )
}

/// Write every figure of `analysis` into `dir`; returns the files written.
pub fn write_figures(
    dir: &Path,
    truss: &Truss,
    analysis: &WorkspaceAnalysis,
    dt: f64,
    sigma_min: f64,
) -> Result<Vec<PathBuf>, FigureError> {
    let segments = truss_segments(truss);
    let p0 = truss.target_position(truss.nominal_pose());
    let target = (p0[0], p0[1]);
    let target_label = format!("{} at the nominal pose", truss.labels()[truss.target()]);
    let marker = (target_label.as_str(), target);
    let mut out = Vec::new();
    if let Some(c) = &analysis.comparison {
        let k = c.example_direction;
        let (dtcbf, threshold) = (&c.dtcbf.directions[k], &c.threshold.directions[k]);
        let list = vec![
            Region::new(
                format!("DTCBF ({:.2} m²)", c.dtcbf.area_m2),
                c.dtcbf.boundary(),
            ),
            Region::new(
                format!(
                    "fixed threshold σ_min = {sigma_min} ({:.2} m²)",
                    c.threshold.area_m2
                ),
                c.threshold.boundary(),
            ),
        ];
        let dtcbf_end = format!("DTCBF end, {:.0}°", dtcbf.angle_deg);
        let threshold_end = format!("threshold end, {:.0}°", threshold.angle_deg);
        let f = regions(
            dir,
            "workspace-barrier",
            &format!(
                "DTCBF against fixed threshold on {}: {:+.0} % area",
                truss.name(),
                c.increase_pct
            ),
            &list,
            &segments,
            &[
                marker,
                (dtcbf_end.as_str(), dtcbf.end),
                (threshold_end.as_str(), threshold.end),
            ],
            &axes(),
        )?;
        out.extend(files(f));
        let f = time_series(
            dir,
            "sigma-example",
            &format!(
                "σ_crit along the {:.0}° sweep on {}",
                dtcbf.angle_deg,
                truss.name()
            ),
            &[
                sigma_series("DTCBF", dtcbf, dt),
                sigma_series("fixed threshold", threshold, dt),
            ],
            &[("σ_min", sigma_min)],
            &Axes::new("t (s)", "σ_crit (1)"),
            false,
        )?;
        out.extend(files(f));
    }
    if let Some(s) = &analysis.sweep {
        out.extend(method_figures(
            dir,
            truss,
            s,
            "sweep",
            &format!("Radial sweep ({})", analysis.barrier.as_str()),
            marker,
        )?);
    }
    if let Some(r) = &analysis.reach {
        out.extend(method_figures(
            dir,
            truss,
            r,
            "reach",
            "Reachability program",
            marker,
        )?);
    }
    if let (Some(s), Some(r)) = (&analysis.sweep, &analysis.reach) {
        let list = vec![
            Region::new(
                format!("reachability program ({:.2} m²)", r.nominal.area_m2),
                r.nominal.boundary(),
            ),
            Region::new(
                format!(
                    "radial sweep, {} ({:.2} m²)",
                    analysis.barrier.as_str(),
                    s.nominal.area_m2
                ),
                s.nominal.boundary(),
            ),
        ];
        let f = regions(
            dir,
            "workspace-methods",
            &format!(
                "Radial sweep against reachability program ({})",
                truss.name()
            ),
            &list,
            &segments,
            &[marker],
            &axes(),
        )?;
        out.extend(files(f));
    }
    out.push(directions_csv(dir, analysis)?);
    Ok(out)
}

/// `workspace-directions.csv`: method, barrier, failure set, direction, angle, reach, end
/// point, stop reason (sweep) or source (reach), σ_crit at the end.
fn directions_csv(dir: &Path, analysis: &WorkspaceAnalysis) -> Result<PathBuf, FigureError> {
    let header = [
        "method",
        "barrier",
        "failed",
        "direction",
        "angle_deg",
        "reach_m",
        "end_x_m",
        "end_y_m",
        "outcome",
        "sigma_crit",
    ];
    let mut rows = Vec::new();
    let mut sweep_rows = |barrier: &str, r: &SweepRegion| {
        for (k, d) in r.directions.iter().enumerate() {
            rows.push(vec![
                "sweep".into(),
                barrier.to_string(),
                set_label(&r.rollers),
                k.to_string(),
                format!("{}", d.angle_deg),
                format!("{:.9}", d.reach),
                format!("{:.9}", d.end.0),
                format!("{:.9}", d.end.1),
                d.stop.describe(),
                format!("{:.9}", d.sigma_trace.last().copied().unwrap_or(f64::NAN)),
            ]);
        }
    };
    if let Some(s) = &analysis.sweep {
        let b = analysis.barrier.as_str();
        for r in s.regions() {
            sweep_rows(b, r);
        }
    }
    if let Some(c) = &analysis.comparison {
        sweep_rows("threshold", &c.threshold);
    }
    if let Some(m) = &analysis.reach {
        for r in m.regions() {
            for (k, d) in r.directions.iter().enumerate() {
                rows.push(vec![
                    "reach".into(),
                    String::new(),
                    set_label(&r.rollers),
                    k.to_string(),
                    format!("{}", d.angle_deg),
                    format!("{:.9}", d.reach),
                    format!("{:.9}", d.end.0),
                    format!("{:.9}", d.end.1),
                    d.source.name(),
                    format!("{:.9}", d.sigma),
                ]);
            }
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| FigureError::new(dir, e.to_string()))?;
    let path = dir.join("workspace-directions.csv");
    write_csv(&path, &header, &rows)?;
    Ok(path)
}
