//! Figures and CSV files written by `truss track` and `truss table` with `--out DIR`.

use std::path::{Path, PathBuf};

use truss_model::Truss;

use crate::analysis::table_one::{Condition, ScenarioSummary, TableConfig, Variant};
use crate::cli::CliError;
use crate::control::path::SquarePath;
use crate::control::tracking::{plant_failures, TrackConfig, TrackResult};
use crate::figures::{
    paths_with_band, time_series, write_csv, Axes, FigureError, FigureFiles, LegendPosition,
    PathSeries, Series,
};

/// Points per resampled path (by arc length).
const RESAMPLE: usize = 200;

impl From<FigureError> for CliError {
    fn from(e: FigureError) -> Self {
        CliError::Write {
            path: e.path.display().to_string(),
            message: e.message,
        }
    }
}

fn files(f: FigureFiles) -> Vec<PathBuf> {
    vec![f.svg, f.png, f.csv]
}

/// Resample a polyline (x–y) to `k` points uniformly spaced in arc length.
fn resample(points: &[(f64, f64)], k: usize) -> Vec<(f64, f64)> {
    if points.len() < 2 {
        return points.to_vec();
    }
    let mut cum = vec![0.0];
    for w in points.windows(2) {
        let d = ((w[1].0 - w[0].0).powi(2) + (w[1].1 - w[0].1).powi(2)).sqrt();
        cum.push(cum[cum.len() - 1] + d);
    }
    let total = cum[cum.len() - 1];
    if total <= 0.0 {
        return vec![points[0]; k];
    }
    let mut out = Vec::with_capacity(k);
    let mut j = 0;
    for i in 0..k {
        let s = total * i as f64 / (k - 1) as f64;
        while j + 2 < cum.len() && cum[j + 1] < s {
            j += 1;
        }
        let span = cum[j + 1] - cum[j];
        let t = if span > 0.0 {
            ((s - cum[j]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push((
            points[j].0 + t * (points[j + 1].0 - points[j].0),
            points[j].1 + t * (points[j + 1].1 - points[j].1),
        ));
    }
    out
}

/// Mean path and per-point spread (RMS distance from the mean, m) over runs.
fn mean_band(runs: &[&TrackResult]) -> (Vec<(f64, f64)>, Vec<f64>) {
    let paths: Vec<Vec<(f64, f64)>> = runs
        .iter()
        .map(|r| {
            resample(
                &r.traced.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>(),
                RESAMPLE,
            )
        })
        .filter(|p| p.len() == RESAMPLE)
        .collect();
    if paths.is_empty() {
        return (Vec::new(), Vec::new());
    }
    let n = paths.len() as f64;
    let mut mean = Vec::with_capacity(RESAMPLE);
    let mut std = Vec::with_capacity(RESAMPLE);
    for i in 0..RESAMPLE {
        let mx = paths.iter().map(|p| p[i].0).sum::<f64>() / n;
        let my = paths.iter().map(|p| p[i].1).sum::<f64>() / n;
        let var = paths
            .iter()
            .map(|p| (p[i].0 - mx).powi(2) + (p[i].1 - my).powi(2))
            .sum::<f64>()
            / n;
        mean.push((mx, my));
        std.push(var.sqrt());
    }
    (mean, std)
}

fn square_xy(truss: &Truss, config: &TrackConfig) -> Vec<(f64, f64)> {
    let sq = SquarePath::centred(&truss.target_position(truss.nominal_pose()), config.side);
    sq.corners.iter().map(|c| (c[0], c[1])).collect()
}

fn axes() -> Axes {
    Axes::new("x (m)", "y (m)").with_equal_aspect()
}

/// Roller `roller`'s commanded displacement ∫u dt against its measured one (encoders minus
/// their first reading) over a run, with the injected failure (if any) and its detection
/// (if any) marked as vertical lines: `<stem>-R<k>.svg/png/csv`.
pub fn roller_figure(
    dir: &Path,
    stem: &str,
    result: &TrackResult,
    config: &TrackConfig,
    roller: usize,
) -> Result<FigureFiles, CliError> {
    let dt = config.controller.dt;
    let mm = 1e3;
    let mut commanded = vec![(0.0, 0.0)];
    let mut sum = 0.0;
    for (k, u) in result.commands.iter().enumerate() {
        sum += u.get(roller).copied().unwrap_or(0.0) * dt;
        commanded.push(((k + 1) as f64 * dt, sum * mm));
    }
    let e0 = result
        .encoders
        .first()
        .and_then(|e| e.get(roller))
        .copied()
        .unwrap_or(0.0);
    let measured: Vec<(f64, f64)> = result
        .encoders
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let reading = e.get(roller).copied().unwrap_or(e0);
            (k as f64 * dt, (reading - e0) * mm)
        })
        .collect();
    let (lo, hi) = commanded
        .iter()
        .chain(&measured)
        .fold((0.0f64, 0.0f64), |(lo, hi), &(_, y)| (lo.min(y), hi.max(y)));
    let marker = |label: String, t: f64| Series::new(label, vec![(t, lo), (t, hi)]);
    let label = Truss::roller_label(roller);
    let mut series = vec![
        Series::new(format!("{label} commanded ∫u dt"), commanded),
        Series::new(format!("{label} measured (encoder)"), measured),
    ];
    let failure = config
        .plant
        .failures_at
        .iter()
        .find(|f| f.roller == roller)
        .map(|f| f.time)
        .or_else(|| config.plant.failed.contains(&roller).then_some(0.0));
    if let Some(t) = failure {
        series.push(marker(format!("failure injected, t = {t:.1} s"), t));
    }
    let mut title = format!("{label}: commanded and measured displacement");
    if let Some(d) = result.detections.iter().find(|d| d.roller == roller) {
        series.push(marker(
            format!("failure detected, t = {:.1} s", d.time),
            d.time,
        ));
        if let Some(t) = failure {
            title += &format!(", detected {:.1} s after failing", d.time - t);
        }
    }
    Ok(time_series(
        dir,
        &format!("{stem}-{label}"),
        &title,
        &series,
        &[],
        &Axes::new("t (s)", "roller displacement (mm)").with_legend(LegendPosition::UpperLeft),
        false,
    )?)
}

/// The rollers worth a [`roller_figure`]: every roller the plant fails and every roller the
/// detector flagged (0-based, ascending).
fn rollers_of_interest(result: &TrackResult, config: &TrackConfig) -> Vec<usize> {
    let mut rollers = plant_failures(&config.plant);
    rollers.extend(result.detections.iter().map(|d| d.roller));
    rollers.sort_unstable();
    rollers.dedup();
    rollers
}

/// The traced target path(s) of `truss track` against the square, plus a per-period CSV
/// and, for every failed or detected roller, its commanded against measured displacement.
pub fn track_figure(
    dir: &Path,
    truss: &Truss,
    config: &TrackConfig,
    runs: &[TrackResult],
    stem: &str,
) -> Result<Vec<PathBuf>, CliError> {
    let refs: Vec<&TrackResult> = runs.iter().collect();
    let (mean, std) = mean_band(&refs);
    let series = vec![PathSeries::new("true target path", mean, std)];
    let title = format!(
        "Square path on {} (target {})",
        truss.name(),
        truss.labels()[truss.target()]
    );
    let mut out = files(paths_with_band(
        dir,
        stem,
        &title,
        &square_xy(truss, config),
        &series,
        &axes(),
    )?);
    let d = truss.dim();
    let mut header: Vec<String> = vec!["period".into()];
    header.extend((0..d).map(|k| format!("true_{}_m", ["x", "y", "z"][k])));
    header.extend((0..d).map(|k| format!("estimated_{}_m", ["x", "y", "z"][k])));
    let header_ref: Vec<&str> = header.iter().map(String::as_str).collect();
    if let Some(r) = runs.first() {
        let rows: Vec<Vec<String>> = r
            .traced
            .iter()
            .zip(&r.estimated)
            .enumerate()
            .map(|(k, (t, e))| {
                let mut row = vec![k.to_string()];
                row.extend(t.iter().map(|v| format!("{v:.9}")));
                row.extend(e.iter().map(|v| format!("{v:.9}")));
                row
            })
            .collect();
        let path = dir.join(format!("{stem}-periods.csv"));
        write_csv(&path, &header_ref, &rows)?;
        out.push(path);
        for roller in rollers_of_interest(r, config) {
            out.extend(files(roller_figure(dir, stem, r, config, roller)?));
        }
    }
    Ok(out)
}

/// One figure per actuator condition (mean ± 1 std path of each variant over seeds), the
/// table as CSV and, with the detection rows, R1's commanded against measured displacement
/// in the first seed of the mid-run failure under detection (`table1-detection-R1`).
pub fn table_figures(
    dir: &Path,
    truss: &Truss,
    config: &TableConfig,
    rows: &[ScenarioSummary],
) -> Result<Vec<PathBuf>, CliError> {
    let mut out = Vec::new();
    let reference = square_xy(truss, &config.base);
    let scenarios = config.scenarios();
    let mut conditions: Vec<&str> = Vec::new();
    for (c, _) in &scenarios {
        if !conditions.contains(&c.label()) {
            conditions.push(c.label());
        }
    }
    for (k, condition) in conditions.iter().enumerate() {
        let series: Vec<PathSeries> = rows
            .iter()
            .filter(|r| r.condition == *condition)
            .map(|r| {
                let refs: Vec<&TrackResult> = r.runs.iter().collect();
                let (mean, std) = mean_band(&refs);
                PathSeries::new(
                    format!("{} (RMSE {:.1} mm)", r.variant, r.rmse_mean_mm),
                    mean,
                    std,
                )
            })
            .collect();
        let stem = format!("table1-{}", k + 1);
        let title = format!(
            "{condition}: traced paths, mean ± 1 std over {} seeds",
            config.seeds
        );
        out.extend(files(paths_with_band(
            dir,
            &stem,
            &title,
            &reference,
            &series,
            &axes(),
        )?));
    }
    let header = [
        "condition",
        "variant",
        "rmse_mean_mm",
        "rmse_std_mm",
        "endpoint_std_mm",
        "improvement_global_pct",
        "improvement_local_pct",
        "completed",
        "halted_steps",
        "barrier_min",
        "detected",
        "detection_delay_mean_s",
        "detection_delay_max_s",
        "false_alarms",
    ];
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.3}"));
    let csv_rows: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.condition.clone(),
                r.variant.clone(),
                format!("{:.3}", r.rmse_mean_mm),
                format!("{:.3}", r.rmse_std_mm),
                format!("{:.3}", r.endpoint_std_mm),
                opt(r.improvement_global_pct),
                opt(r.improvement_local_pct),
                r.completed.to_string(),
                r.halted_steps.to_string(),
                format!("{:.6}", r.barrier_min),
                r.detected.map_or(String::new(), |d| d.to_string()),
                opt(r.detection_delay_mean_s),
                opt(r.detection_delay_max_s),
                r.false_alarms.map_or(String::new(), |d| d.to_string()),
            ]
        })
        .collect();
    let path = dir.join("table1.csv");
    write_csv(&path, &header, &csv_rows)?;
    out.push(path);
    let detecting = (Condition::FailsMidRun1, Variant::ClD);
    let first_run = scenarios
        .iter()
        .position(|&s| s == detecting)
        .and_then(|k| rows.get(k))
        .and_then(|row| row.runs.first());
    if let Some(first) = first_run {
        let track = crate::analysis::table_one::scenario_config(
            truss,
            config,
            detecting.0,
            detecting.1,
            config.first_seed,
        );
        out.extend(files(roller_figure(
            dir,
            "table1-detection",
            first,
            &track,
            0,
        )?));
    }
    Ok(out)
}
