//! The fit of a [`PlantProfile`] to chosen cells of a [`TargetTable`] and the report over
//! every cell (fitted and held out).
//!
//! Objective: J(z) = (1/|C|) Σ_{c ∈ C} ((r̄_c(z) − r_c)/r_c)² + λ‖z‖², where C are the fitted
//! cells, r_c the target RMSE mean, r̄_c the simulated RMSE mean over the seeds and z the
//! parameters scaled to [0, 1] by their bounds. λ (default 10⁻⁴) only picks the smallest
//! disturbance among equally good fits when there are more parameters than cells; a run
//! without a realisation, or a cell whose runs never reach the first corner, scores
//! [`PENALTY`]. Every run of every cell is simulated in parallel and collected in order, so
//! J, and with NLopt's deterministic BOBYQA the whole fit, does not depend on the thread count.

use std::cell::RefCell;

use nalgebra::DVector;
use nlopt::{Algorithm, Nlopt, Target};
use rayon::prelude::*;
use serde::Serialize;
use truss_model::Truss;

use super::{sensitivity, CalibrationError, Param, PlantProfile, Sensitivity, TargetTable};
use crate::analysis::table_one::{scenario_config, Condition, TableConfig, Variant, SCENARIOS};
use crate::control::tracking::{run_track, TrackConfig};

/// Objective value of a parameter point at which a cell cannot be simulated.
pub const PENALTY: f64 = 10.0;

/// Which cells of Table I to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum FitCells {
    /// The two all-rollers-on cells (OL, CL); the other eight are held out.
    AllOn,
    /// Every cell (nothing held out).
    All,
}

impl FitCells {
    /// Parse `all-on` or `all`.
    pub fn parse(name: &str) -> Result<Self, CalibrationError> {
        match name {
            "all-on" => Ok(Self::AllOn),
            "all" => Ok(Self::All),
            other => Err(CalibrationError::config(
                "fit",
                format!("unknown cell set {other:?} (known: all-on, all)"),
            )),
        }
    }

    /// Name as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::AllOn => "all-on",
            Self::All => "all",
        }
    }

    /// Indices into [`SCENARIOS`] of the fitted cells.
    pub fn cells(self) -> Vec<usize> {
        (0..SCENARIOS.len())
            .filter(|&k| self == Self::All || SCENARIOS[k].0 == Condition::AllOn)
            .collect()
    }
}

/// Settings of a calibration.
#[derive(Debug, Clone)]
pub struct CalibrationConfig {
    /// The cells to fit.
    pub fit: FitCells,
    /// The parameters to fit (the others keep their value in [`CalibrationConfig::start`]).
    /// Default: the bowing of the target's tube and the dead band, the pair the two all-on
    /// cells identify (docs/closed-loop.md, "Calibrated plant").
    pub params: Vec<Param>,
    /// The starting point and the values of every parameter not fitted.
    pub start: PlantProfile,
    /// Seeds per cell. Default 5 (the paper's repetitions).
    pub seeds: u64,
    /// First seed. Default 1.
    pub first_seed: u64,
    /// Controller, estimator and path of every run (mode, awareness and plant are set per
    /// cell, as in the table).
    pub base: TrackConfig,
    /// Backend name.
    pub solver: String,
    /// Objective evaluations allowed. Default 120.
    pub max_evals: u32,
    /// Weight λ of the regulariser on the scaled parameters. Default 1e-4.
    pub regularisation: f64,
    /// If set, the step h (scaled units) of a [`Sensitivity`] of every cell to every
    /// parameter ([`Param::ALL`]) at the fitted plant, added to the report. Default `None`.
    pub sensitivity_step: Option<f64>,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self {
            fit: FitCells::AllOn,
            params: vec![Param::TargetTubeBowing, Param::DeadBand],
            start: PlantProfile::default(),
            seeds: 5,
            first_seed: 1,
            base: TrackConfig::default(),
            solver: solvers::DEFAULT_BACKEND.to_string(),
            max_evals: 120,
            regularisation: 1e-4,
            sensitivity_step: None,
        }
    }
}

impl CalibrationConfig {
    fn validate(&self) -> Result<(), CalibrationError> {
        if self.params.is_empty() {
            return Err(CalibrationError::config("params", "no parameter to fit"));
        }
        for (k, p) in self.params.iter().enumerate() {
            if self.params[..k].contains(p) {
                return Err(CalibrationError::config(
                    "params",
                    format!("{} is listed twice", p.name()),
                ));
            }
        }
        if self.seeds == 0 {
            return Err(CalibrationError::config("seeds", "must be at least 1"));
        }
        if self.max_evals == 0 {
            return Err(CalibrationError::config("max_evals", "must be at least 1"));
        }
        if let Some(h) = self.sensitivity_step {
            if !(h.is_finite() && h > 0.0 && h <= 0.5) {
                return Err(CalibrationError::config(
                    "sensitivity_step",
                    format!("{h} must be in (0, 0.5]"),
                ));
            }
        }
        if !(self.regularisation.is_finite() && self.regularisation >= 0.0) {
            return Err(CalibrationError::config(
                "regularisation",
                format!("{} must be finite and ≥ 0", self.regularisation),
            ));
        }
        Ok(())
    }
}

/// Simulated statistics of one cell.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellStats {
    /// RMSE mean over the seeds (mm); `None` if a run failed or never reached the first corner.
    pub rmse_mean_mm: Option<f64>,
    /// RMSE sample standard deviation (mm).
    pub rmse_std_mm: Option<f64>,
    /// Endpoint spread (mm), as in the table.
    pub endpoint_std_mm: Option<f64>,
    /// Runs that completed the square.
    pub completed: usize,
    /// Runs that failed (no realisation of the plant).
    pub failed: usize,
}

/// Simulate `cells` (indices into [`SCENARIOS`]) with `profile` over `seeds` seeds from
/// `first_seed`, every run in parallel (results in order, independent of the thread count).
/// The profile is checked against `truss` first ([`PlantProfile::validate`]); a run that
/// fails is counted in [`CellStats::failed`], not an error.
pub fn evaluate_cells(
    truss: &Truss,
    profile: &PlantProfile,
    cells: &[usize],
    seeds: u64,
    first_seed: u64,
    base: &TrackConfig,
    solver: &str,
) -> Result<Vec<CellStats>, CalibrationError> {
    profile.validate(truss)?;
    let table = TableConfig {
        seeds,
        first_seed,
        disturbance: profile.disturbance,
        base: base.clone(),
        solver: solver.to_string(),
        effects: profile.effects.clone(),
        ..TableConfig::default()
    };
    let jobs: Vec<(usize, u64)> = cells
        .iter()
        .flat_map(|&c| (0..seeds).map(move |k| (c, first_seed + k)))
        .collect();
    let runs: Vec<Option<(f64, Vec<f64>, bool)>> = jobs
        .par_iter()
        .map(|&(c, seed)| {
            let (condition, variant) = SCENARIOS[c];
            let config = scenario_config(truss, &table, condition, variant, seed);
            run_track(truss, &config, solver)
                .ok()
                .map(|r| (r.rmse_mm, r.endpoint, r.completed))
        })
        .collect();
    let per = usize::try_from(seeds).unwrap_or(usize::MAX);
    Ok(runs
        .chunks(per.max(1))
        .map(|chunk| {
            let failed = chunk.iter().filter(|r| r.is_none()).count();
            let ok: Vec<&(f64, Vec<f64>, bool)> = chunk.iter().flatten().collect();
            let completed = ok.iter().filter(|r| r.2).count();
            let rmse: Vec<f64> = ok.iter().map(|r| r.0).collect();
            let usable = failed == 0 && rmse.iter().all(|v| v.is_finite());
            if !usable {
                return CellStats {
                    rmse_mean_mm: None,
                    rmse_std_mm: None,
                    endpoint_std_mm: None,
                    completed,
                    failed,
                };
            }
            let n = rmse.len() as f64;
            let mean = rmse.iter().sum::<f64>() / n;
            let var = if rmse.len() > 1 {
                rmse.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
            } else {
                0.0
            };
            let d = truss.dim();
            let ends: Vec<DVector<f64>> = ok
                .iter()
                .map(|r| DVector::from_column_slice(&r.1))
                .collect();
            let centre = ends.iter().fold(DVector::zeros(d), |a, e| a + e) / n;
            let spread = ends
                .iter()
                .map(|e| (e - &centre).norm_squared())
                .sum::<f64>()
                / (ends.len().max(2) - 1) as f64;
            CellStats {
                rmse_mean_mm: Some(mean),
                rmse_std_mm: Some(var.sqrt()),
                endpoint_std_mm: Some(spread.sqrt() * 1e3),
                completed,
                failed,
            }
        })
        .collect())
}

/// A fitted parameter in the report.
#[derive(Debug, Clone, Serialize)]
pub struct FittedParam {
    /// Name ([`Param::name`]).
    pub name: String,
    /// Fitted value.
    pub value: f64,
    /// Unit.
    pub unit: String,
    /// Starting value.
    pub start: f64,
    /// Lower bound.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
    /// Whether the value ended within 1 % of the range of a bound.
    pub at_bound: bool,
    /// Physical meaning.
    pub meaning: String,
}

/// One cell of the report: target, prediction of the calibrated plant and of today's
/// default plant.
#[derive(Debug, Clone, Serialize)]
pub struct CellReport {
    /// Condition label.
    pub condition: String,
    /// Variant label.
    pub variant: String,
    /// Whether the cell was fitted (else held out).
    pub fitted: bool,
    /// Target RMSE mean (mm).
    pub target_mm: f64,
    /// Target RMSE std (mm).
    pub target_std_mm: f64,
    /// Target endpoint std (mm).
    pub target_endpoint_std_mm: f64,
    /// Calibrated plant.
    pub predicted: CellStats,
    /// Relative error of the calibrated RMSE mean (%), signed.
    pub relative_error_pct: Option<f64>,
    /// Today's default (uncalibrated) plant.
    pub default_plant: CellStats,
    /// Relative error of the default plant's RMSE mean (%), signed.
    pub default_relative_error_pct: Option<f64>,
}

/// A relation the paper states, under the target numbers and under the calibrated plant.
#[derive(Debug, Clone, Serialize)]
pub struct Relation {
    /// What is compared.
    pub name: String,
    /// Improvement (%) computed from the target table.
    pub target_pct: f64,
    /// Improvement (%) under the calibrated plant.
    pub predicted_pct: Option<f64>,
    /// The paper's claim: improvement above this (%).
    pub threshold_pct: f64,
    /// Whether the calibrated plant satisfies the claim.
    pub holds: bool,
}

/// Everything `truss calibrate` reports.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationReport {
    /// Where the target numbers come from.
    pub target_source: String,
    /// Which cells were fitted.
    pub fit: String,
    /// Seeds per cell.
    pub seeds: u64,
    /// Objective evaluations used.
    pub evaluations: usize,
    /// Final objective value J.
    pub objective: f64,
    /// How the optimiser stopped.
    pub optimiser_status: String,
    /// The fitted parameters.
    pub params: Vec<FittedParam>,
    /// Every cell, in the paper's order.
    pub cells: Vec<CellReport>,
    /// Mean absolute percentage error of the calibrated RMSE means over the held-out cells.
    pub mape_held_out_pct: Option<f64>,
    /// The same for the default plant.
    pub default_mape_held_out_pct: Option<f64>,
    /// Mean absolute percentage error over the fitted cells.
    pub mape_fitted_pct: Option<f64>,
    /// The paper's relations re-checked under the calibrated plant.
    pub relations: Vec<Relation>,
    /// The fitted plant (what is written to the plant file).
    pub profile: PlantProfile,
    /// The sensitivity of every cell to every parameter at the fitted plant, if asked for
    /// ([`CalibrationConfig::sensitivity_step`]).
    pub sensitivity: Option<Sensitivity>,
}

fn with_params(truss: &Truss, start: &PlantProfile, params: &[Param], z: &[f64]) -> PlantProfile {
    let mut profile = start.clone();
    for (p, &zk) in params.iter().zip(z) {
        let (lo, hi) = p.bounds();
        p.set(&mut profile, truss, lo + zk.clamp(0.0, 1.0) * (hi - lo));
    }
    profile
}

struct Progress {
    evals: usize,
    best: f64,
    best_z: Vec<f64>,
}

/// Fit `config.params` to the cells `config.fit` of `target`, calling `progress(evals, best
/// J)` after each objective evaluation, then simulate every cell with the fitted and the
/// default plant and report.
pub fn calibrate(
    truss: &Truss,
    target: &TargetTable,
    config: &CalibrationConfig,
    progress: &dyn Fn(usize, f64),
) -> Result<CalibrationReport, CalibrationError> {
    config.validate()?;
    config.start.validate(truss)?;
    solvers::backend(&config.solver).map_err(crate::Error::from)?;
    let cells = config.fit.cells();
    // One run at the start point: a setting the controller or plant refuses (a period ≤ 0,
    // say) is an error here, not a penalty the optimiser would wander around.
    {
        let table = TableConfig {
            disturbance: config.start.disturbance,
            base: config.base.clone(),
            solver: config.solver.clone(),
            effects: config.start.effects.clone(),
            ..TableConfig::default()
        };
        let (condition, variant) = SCENARIOS[cells[0]];
        let run = scenario_config(truss, &table, condition, variant, config.first_seed);
        run_track(truss, &run, &config.solver)?;
    }
    let goal: Vec<f64> = cells
        .iter()
        .map(|&c| target.cells[c].rmse_mean_mm)
        .collect();
    let n = config.params.len();
    let z0: Vec<f64> = config
        .params
        .iter()
        .map(|p| {
            let (lo, hi) = p.bounds();
            ((p.get(&config.start) - lo) / (hi - lo)).clamp(0.0, 1.0)
        })
        .collect();
    let state = RefCell::new(Progress {
        evals: 0,
        best: f64::INFINITY,
        best_z: z0.clone(),
    });
    let objective = |z: &[f64], _grad: Option<&mut [f64]>, _: &mut ()| -> f64 {
        let profile = with_params(truss, &config.start, &config.params, z);
        let stats = evaluate_cells(
            truss,
            &profile,
            &cells,
            config.seeds,
            config.first_seed,
            &config.base,
            &config.solver,
        );
        let mut j = 0.0;
        for (k, &g) in goal.iter().enumerate() {
            // A profile the plant refuses (not reachable inside the bounds) scores as a
            // cell that cannot be simulated.
            let mean = stats.as_ref().ok().and_then(|s| s[k].rmse_mean_mm);
            j += match mean {
                Some(m) => ((m - g) / g).powi(2),
                None => PENALTY,
            };
        }
        j /= goal.len() as f64;
        j += config.regularisation * z.iter().map(|v| v * v).sum::<f64>();
        let mut st = state.borrow_mut();
        st.evals += 1;
        if j < st.best {
            st.best = j;
            st.best_z = z.to_vec();
        }
        progress(st.evals, st.best);
        j
    };
    let algorithm = if n >= 2 {
        Algorithm::Bobyqa
    } else {
        Algorithm::Neldermead
    };
    let mut opt = Nlopt::new(algorithm, n, objective, Target::Minimize, ());
    let setup = (|| {
        opt.set_lower_bounds(&vec![0.0; n])?;
        opt.set_upper_bounds(&vec![1.0; n])?;
        opt.set_initial_step1(0.2)?;
        opt.set_xtol_abs1(1e-4)?;
        opt.set_ftol_abs(1e-10)?;
        opt.set_maxeval(config.max_evals)
    })();
    setup.map_err(|e| CalibrationError::Optimiser(format!("{e:?}")))?;
    let mut z = z0.clone();
    let status = match opt.optimize(&mut z) {
        Ok((s, _)) => format!("{s:?}"),
        Err((s, _)) => format!("{s:?}"),
    };
    drop(opt);
    let st = state.into_inner();
    let z = st.best_z;
    let profile = with_params(truss, &config.start, &config.params, &z);
    let params = config
        .params
        .iter()
        .zip(&z)
        .zip(&z0)
        .map(|((p, &zk), &z0k)| {
            let (lo, hi) = p.bounds();
            FittedParam {
                name: p.name().into(),
                value: lo + zk * (hi - lo),
                unit: p.unit().into(),
                start: lo + z0k * (hi - lo),
                lower: lo,
                upper: hi,
                at_bound: !(0.01..=0.99).contains(&zk),
                meaning: p.meaning().into(),
            }
        })
        .collect();
    let mut report = predict_table(truss, target, &profile, config)?;
    report.evaluations = st.evals;
    report.objective = st.best;
    report.optimiser_status = status;
    report.params = params;
    if let Some(step) = config.sensitivity_step {
        let all: Vec<usize> = (0..SCENARIOS.len()).collect();
        report.sensitivity = Some(sensitivity(
            truss,
            &profile,
            &Param::ALL,
            &all,
            config.seeds,
            config.first_seed,
            &config.base,
            &config.solver,
            step,
        )?);
    }
    Ok(report)
}

fn pct(reference: f64, value: f64) -> f64 {
    100.0 * (reference - value) / reference
}

fn mape(cells: &[CellReport], fitted: bool, default: bool) -> Option<f64> {
    let errs: Vec<Option<f64>> = cells
        .iter()
        .filter(|c| c.fitted == fitted)
        .map(|c| {
            if default {
                c.default_relative_error_pct
            } else {
                c.relative_error_pct
            }
        })
        .collect();
    if errs.is_empty() {
        return None;
    }
    let all: Option<Vec<f64>> = errs.into_iter().collect();
    all.map(|v| v.iter().map(|e| e.abs()).sum::<f64>() / v.len() as f64)
}

/// The paper's relations [paper §III-F]: (name, better cell, reference cell, threshold %).
const RELATIONS: [(&str, usize, usize, f64); 8] = [
    ("CL vs OL baseline, all on", 1, 0, 22.0),
    ("CL vs OL baseline, R1 broken", 4, 0, 22.0),
    ("CL vs OL baseline, R1+R4 broken", 7, 0, 22.0),
    ("CL vs OL-U, R1 broken", 4, 2, 34.0),
    ("CL vs OL-U, R1+R4 broken", 7, 5, 34.0),
    ("CL vs OL-U, R6 at 66 %", 9, 8, 34.0),
    ("OL-A vs OL-U, R1 broken", 3, 2, 0.0),
    ("OL-A vs OL-U, R1+R4 broken", 6, 5, 0.0),
];

/// Simulate every cell of `target` with `profile` and with today's default plant (the
/// table's default disturbance, no effects) and report errors, held-out MAPE and relations.
/// The fit fields of the report ([`CalibrationReport::params`], evaluations, objective)
/// are left empty.
pub fn predict_table(
    truss: &Truss,
    target: &TargetTable,
    profile: &PlantProfile,
    config: &CalibrationConfig,
) -> Result<CalibrationReport, CalibrationError> {
    let all: Vec<usize> = (0..SCENARIOS.len()).collect();
    let fitted = config.fit.cells();
    let eval = |p: &PlantProfile| {
        evaluate_cells(
            truss,
            p,
            &all,
            config.seeds,
            config.first_seed,
            &config.base,
            &config.solver,
        )
    };
    let predicted = eval(profile)?;
    let default = eval(&PlantProfile::default())?;
    let rel = |s: &CellStats, t: f64| s.rmse_mean_mm.map(|m| 100.0 * (m - t) / t);
    let cells: Vec<CellReport> = SCENARIOS
        .iter()
        .enumerate()
        .map(|(k, &(c, v)): (usize, &(Condition, Variant))| {
            let t = &target.cells[k];
            CellReport {
                condition: c.label().into(),
                variant: v.label().into(),
                fitted: fitted.contains(&k),
                target_mm: t.rmse_mean_mm,
                target_std_mm: t.rmse_std_mm,
                target_endpoint_std_mm: t.endpoint_std_mm,
                relative_error_pct: rel(&predicted[k], t.rmse_mean_mm),
                predicted: predicted[k].clone(),
                default_relative_error_pct: rel(&default[k], t.rmse_mean_mm),
                default_plant: default[k].clone(),
            }
        })
        .collect();
    let relations = RELATIONS
        .iter()
        .map(|&(name, better, reference, threshold)| {
            let target_pct = pct(
                target.cells[reference].rmse_mean_mm,
                target.cells[better].rmse_mean_mm,
            );
            let predicted_pct = match (
                predicted[reference].rmse_mean_mm,
                predicted[better].rmse_mean_mm,
            ) {
                (Some(r), Some(b)) => Some(pct(r, b)),
                _ => None,
            };
            Relation {
                name: name.into(),
                target_pct,
                predicted_pct,
                threshold_pct: threshold,
                holds: predicted_pct.is_some_and(|p| p > threshold),
            }
        })
        .collect();
    Ok(CalibrationReport {
        target_source: target.source.clone(),
        fit: config.fit.name().into(),
        seeds: config.seeds,
        evaluations: 0,
        objective: f64::NAN,
        optimiser_status: String::new(),
        params: Vec::new(),
        mape_held_out_pct: mape(&cells, false, false),
        default_mape_held_out_pct: mape(&cells, false, true),
        mape_fitted_pct: mape(&cells, true, false),
        cells,
        relations,
        profile: profile.clone(),
        sensitivity: None,
    })
}
