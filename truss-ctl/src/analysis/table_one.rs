//! The paper's Table I in simulation (docs/conventions.md §3): ten scenarios over four actuator conditions,
//! each repeated over seeds, with RMSE, endpoint spread and improvements.
//!
//! The simulated robot differs from the controller's model by a seeded "hardware-like"
//! disturbance profile ([`Disturbance`]): per-roller speed errors (velocity-tracking error of
//! the motor controllers), first-order motor lag and encoder quantisation and noise, plus the
//! scenario's failures or degradation. Open loop cannot see any of it; closed loop sees it
//! through the encoders.
//!
//! Beyond the paper, [`TableConfig::detection`] adds the rows of [`DETECTION_SCENARIOS`]:
//! R1 failing mid-run ([`TableConfig::failure_time`]) under failure-unaware, failure-aware
//! (from the start) and detecting control, and online detection with speed-factor
//! compensation on the healthy and the degraded robot.

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use truss_model::Truss;

use crate::control::detector::DetectorConfig;
use crate::control::plant::{
    HardwareEffects, PlantError, SimulatedPlantConfig, SpeedFactor, TimedFailure,
};
use crate::control::tracking::{plant_failures, run_track, LoopMode, TrackConfig, TrackResult};

/// The disturbance profile of the simulated robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Disturbance {
    /// Standard deviation of each roller's speed factor around 1 (drawn per seed), in
    /// [0, [`Disturbance::MAX_SPEED_ERROR`]]. Default 0.05.
    pub speed_error: f64,
    /// Motor time constant τ (s). Default 0.1.
    pub motor_time_constant: f64,
    /// Encoder quantisation step (m). Default 1e-4.
    pub encoder_step: f64,
    /// Encoder noise standard deviation (m). Default 1e-4.
    pub encoder_noise: f64,
}

impl Default for Disturbance {
    fn default() -> Self {
        Self {
            speed_error: 0.05,
            motor_time_constant: 0.1,
            encoder_step: 1e-4,
            encoder_noise: 1e-4,
        }
    }
}

impl Disturbance {
    /// The largest speed error accepted: each factor 1 + e is clamped to [0.5, 1.5], so with a
    /// standard deviation beyond the clamp's half-width the clamp, not the normal
    /// distribution, would set the spread.
    pub const MAX_SPEED_ERROR: f64 = 0.5;

    /// Check every field: the speed error finite and in [0, [`Self::MAX_SPEED_ERROR`]], the
    /// motor time constant and the encoder step and noise finite and ≥ 0. The first problem
    /// found is the error, naming its field (`disturbance.<field>`).
    pub fn validate(&self) -> Result<(), PlantError> {
        let invalid =
            |field: &'static str, reason: String| PlantError::InvalidConfig { field, reason };
        if !(self.speed_error.is_finite()
            && (0.0..=Self::MAX_SPEED_ERROR).contains(&self.speed_error))
        {
            return Err(invalid(
                "disturbance.speed_error",
                format!(
                    "{} must be in [0, {}] (a standard deviation of the speed factor)",
                    self.speed_error,
                    Self::MAX_SPEED_ERROR
                ),
            ));
        }
        for (field, v) in [
            ("disturbance.motor_time_constant", self.motor_time_constant),
            ("disturbance.encoder_step", self.encoder_step),
            ("disturbance.encoder_noise", self.encoder_noise),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(field, format!("{v} must be finite and ≥ 0")));
            }
        }
        Ok(())
    }
}

/// An actuator condition of Table I.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Condition {
    /// All rollers on.
    AllOn,
    /// R1 broken.
    Broken1,
    /// R1 and R4 broken.
    Broken1And4,
    /// R6 at 66 % speed (unmodelled).
    Degraded6,
    /// R1 works until [`TableConfig::failure_time`], then fails (not in the paper).
    FailsMidRun1,
}

impl Condition {
    /// Label as in the paper's table.
    pub fn label(self) -> &'static str {
        match self {
            Condition::AllOn => "All rollers on",
            Condition::Broken1 => "Broken 1",
            Condition::Broken1And4 => "Broken 1 & 4",
            Condition::Degraded6 => "Roller 6 at 66% speed",
            Condition::FailsMidRun1 => "R1 fails mid-run",
        }
    }
    /// Rollers failed from the start (0-based).
    pub fn failed(self) -> Vec<usize> {
        match self {
            Condition::Broken1 => vec![0],
            Condition::Broken1And4 => vec![0, 3],
            _ => vec![],
        }
    }
}

/// A controller variant of Table I.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Variant {
    /// Open loop (all rollers on).
    Ol,
    /// Open loop, failure-unaware.
    OlU,
    /// Open loop, failure-aware.
    OlA,
    /// Closed loop (failure-aware where there is a failure to be aware of).
    Cl,
    /// Closed loop, failure-unaware.
    ClU,
    /// Closed loop, failure-aware from the start (also of failures still to come).
    ClA,
    /// Closed loop, learning failures and speed factors online ([`crate::FailureDetector`]).
    ClD,
    /// Open loop with online detection and compensation (the detector reads the encoders;
    /// the estimate still integrates ẋ*).
    OlD,
}

impl Variant {
    /// Label as in the paper.
    pub fn label(self) -> &'static str {
        match self {
            Variant::Ol => "OL",
            Variant::OlU => "OL-U",
            Variant::OlA => "OL-A",
            Variant::Cl => "CL",
            Variant::ClU => "CL-U",
            Variant::ClA => "CL-A",
            Variant::ClD => "CL-D",
            Variant::OlD => "OL-D",
        }
    }
}

/// The ten scenarios of Table I, in the paper's column order.
pub const SCENARIOS: [(Condition, Variant); 10] = [
    (Condition::AllOn, Variant::Ol),
    (Condition::AllOn, Variant::Cl),
    (Condition::Broken1, Variant::OlU),
    (Condition::Broken1, Variant::OlA),
    (Condition::Broken1, Variant::Cl),
    (Condition::Broken1And4, Variant::OlU),
    (Condition::Broken1And4, Variant::OlA),
    (Condition::Broken1And4, Variant::Cl),
    (Condition::Degraded6, Variant::OlU),
    (Condition::Degraded6, Variant::Cl),
];

/// The extra scenarios of online detection, after [`SCENARIOS`] when
/// [`TableConfig::detection`] is set.
pub const DETECTION_SCENARIOS: [(Condition, Variant); 7] = [
    (Condition::AllOn, Variant::ClD),
    (Condition::FailsMidRun1, Variant::ClU),
    (Condition::FailsMidRun1, Variant::ClA),
    (Condition::FailsMidRun1, Variant::ClD),
    (Condition::FailsMidRun1, Variant::OlD),
    (Condition::Degraded6, Variant::OlD),
    (Condition::Degraded6, Variant::ClD),
];

/// Settings of a table run.
#[derive(Debug, Clone, PartialEq)]
pub struct TableConfig {
    /// Seeds per scenario. Default 5.
    pub seeds: u64,
    /// First seed. Default 1.
    pub first_seed: u64,
    /// Disturbance profile.
    pub disturbance: Disturbance,
    /// Base tracking configuration (controller, estimator, path); mode, awareness and plant
    /// are set per scenario.
    pub base: TrackConfig,
    /// Backend name.
    pub solver: String,
    /// Add the [`DETECTION_SCENARIOS`] rows, whose detector uses these settings with the
    /// disturbance's sensor and motor model ([`DetectorConfig::for_plant`]). Default `None`.
    pub detection: Option<DetectorConfig>,
    /// Time (s) at which R1 fails in [`Condition::FailsMidRun1`]. Default 10.
    pub failure_time: f64,
    /// Hardware effects of every scenario's plant (e.g. a calibrated plant file,
    /// [`crate::analysis::calibrate::PlantProfile`]). Default: all off.
    pub effects: HardwareEffects,
}

impl TableConfig {
    /// The scenarios this table runs, in row order.
    pub fn scenarios(&self) -> Vec<(Condition, Variant)> {
        let mut all = SCENARIOS.to_vec();
        if self.detection.is_some() {
            all.extend(DETECTION_SCENARIOS);
        }
        all
    }
}

impl Default for TableConfig {
    fn default() -> Self {
        Self {
            seeds: 5,
            first_seed: 1,
            disturbance: Disturbance::default(),
            base: TrackConfig::default(),
            solver: solvers::DEFAULT_BACKEND.to_string(),
            detection: None,
            failure_time: 10.0,
            effects: HardwareEffects::default(),
        }
    }
}

/// The plant of one scenario and seed.
pub fn scenario_plant(
    truss: &Truss,
    condition: Condition,
    disturbance: &Disturbance,
    seed: u64,
) -> SimulatedPlantConfig {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, disturbance.speed_error.max(0.0)).ok();
    let mut speed_factors: Vec<SpeedFactor> = (0..truss.num_rollers())
        .map(|roller| {
            let e: f64 = normal.map_or(0.0, |n| n.sample(&mut rng));
            SpeedFactor {
                roller,
                factor: (1.0 + e).clamp(0.5, 1.5),
            }
        })
        .collect();
    if condition == Condition::Degraded6 && truss.num_rollers() > 5 {
        speed_factors[5].factor *= 0.66;
    }
    SimulatedPlantConfig {
        failed: condition.failed(),
        speed_factors,
        motor_time_constant: disturbance.motor_time_constant,
        encoder_step: disturbance.encoder_step,
        encoder_noise: disturbance.encoder_noise,
        seed: rng.gen(),
        ..SimulatedPlantConfig::default()
    }
}

/// The tracking configuration of one scenario and seed.
pub fn scenario_config(
    truss: &Truss,
    table: &TableConfig,
    condition: Condition,
    variant: Variant,
    seed: u64,
) -> TrackConfig {
    let mut c = table.base.clone();
    c.mode = match variant {
        Variant::Cl | Variant::ClU | Variant::ClA | Variant::ClD => LoopMode::Closed,
        Variant::Ol | Variant::OlU | Variant::OlA | Variant::OlD => LoopMode::Open,
    };
    c.failure_aware = matches!(variant, Variant::OlA | Variant::Cl | Variant::ClA);
    c.plant = scenario_plant(truss, condition, &table.disturbance, seed);
    c.plant.effects = table.effects.clone();
    if condition == Condition::FailsMidRun1 {
        c.plant.failures_at = vec![TimedFailure {
            roller: 0,
            time: table.failure_time,
        }];
    }
    c.detector = match variant {
        Variant::ClD | Variant::OlD => Some(
            table
                .detection
                .clone()
                .unwrap_or_default()
                .for_plant(&c.plant),
        ),
        _ => None,
    };
    c
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioSummary {
    /// Actuator condition label.
    pub condition: String,
    /// Controller variant label.
    pub variant: String,
    /// Mean RMSE over seeds (mm).
    pub rmse_mean_mm: f64,
    /// Sample standard deviation of the RMSE (mm).
    pub rmse_std_mm: f64,
    /// Endpoint spread: RMS distance of the final positions from their mean (mm).
    pub endpoint_std_mm: f64,
    /// Improvement over the all-on OL baseline (%).
    pub improvement_global_pct: Option<f64>,
    /// Improvement over OL-U of the same condition (all-on: over OL) (%).
    pub improvement_local_pct: Option<f64>,
    /// Runs that completed the square.
    pub completed: usize,
    /// Halted periods, summed over seeds.
    pub halted_steps: usize,
    /// Smallest true σ_crit over all runs.
    pub barrier_min: f64,
    /// With a detector and injected failures: runs in which every one was detected.
    pub detected: Option<usize>,
    /// With a detector: mean delay from failure to detection over the detected failures (s).
    pub detection_delay_mean_s: Option<f64>,
    /// With a detector: longest such delay (s).
    pub detection_delay_max_s: Option<f64>,
    /// With a detector: detections of rollers that never failed (or before they failed),
    /// summed over seeds.
    pub false_alarms: Option<usize>,
    /// Per-seed results.
    #[serde(skip)]
    pub runs: Vec<TrackResult>,
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, var.sqrt())
}

/// Detection statistics of one scenario's runs: (runs with every injected failure detected,
/// `None` if none is injected; delays of the detected failures (s); false alarms).
fn detection_stats(config: &TrackConfig, runs: &[TrackResult]) -> (Option<usize>, Vec<f64>, usize) {
    let failures = plant_failures(&config.plant);
    let time_of = |roller: usize| {
        config
            .plant
            .failures_at
            .iter()
            .find(|f| f.roller == roller)
            .map_or(0.0, |f| f.time)
    };
    let mut detected = 0;
    let mut delays = Vec::new();
    let mut false_alarms = 0;
    for r in runs {
        let found: Vec<f64> = failures
            .iter()
            .filter_map(|&i| r.detection_delay(i, time_of(i)))
            .collect();
        if found.len() == failures.len() {
            detected += 1;
        }
        delays.extend(found);
        false_alarms += r
            .detections
            .iter()
            .filter(|d| !failures.contains(&d.roller) || d.time < time_of(d.roller))
            .count();
    }
    (
        (!failures.is_empty()).then_some(detected),
        delays,
        false_alarms,
    )
}

/// Run every scenario over every seed (in parallel; results do not depend on the thread
/// count), calling `progress` after each finished run. The disturbance is checked first
/// ([`Disturbance::validate`]).
pub fn run_table(
    truss: &Truss,
    table: &TableConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<ScenarioSummary>, crate::Error> {
    table.disturbance.validate()?;
    let scenarios = table.scenarios();
    let jobs: Vec<(usize, u64)> = (0..scenarios.len())
        .flat_map(|s| (0..table.seeds).map(move |k| (s, table.first_seed + k)))
        .collect();
    let results: Vec<Result<TrackResult, crate::Error>> = jobs
        .par_iter()
        .map(|&(s, seed)| {
            let (condition, variant) = scenarios[s];
            let r = run_track(
                truss,
                &scenario_config(truss, table, condition, variant, seed),
                &table.solver,
            );
            progress();
            r
        })
        .collect();
    let mut per: Vec<Vec<TrackResult>> = vec![Vec::new(); scenarios.len()];
    for ((s, _), r) in jobs.iter().zip(results) {
        per[*s].push(r?);
    }
    let mut rows: Vec<ScenarioSummary> = Vec::new();
    for (s, runs) in per.into_iter().enumerate() {
        let (condition, variant) = scenarios[s];
        // The failures, their times and the detector do not depend on the seed.
        let config = scenario_config(truss, table, condition, variant, table.first_seed);
        let detection = config
            .detector
            .is_some()
            .then(|| detection_stats(&config, &runs));
        let rmse: Vec<f64> = runs.iter().map(|r| r.rmse_mm).collect();
        let (rmse_mean_mm, rmse_std_mm) = mean_std(&rmse);
        let d = truss.dim();
        let mean_end = runs.iter().fold(DVector::zeros(d), |acc, r| {
            acc + DVector::from_column_slice(&r.endpoint)
        }) / runs.len().max(1) as f64;
        let spread = runs
            .iter()
            .map(|r| (DVector::from_column_slice(&r.endpoint) - &mean_end).norm_squared())
            .sum::<f64>()
            / (runs.len().max(2) - 1) as f64;
        rows.push(ScenarioSummary {
            condition: condition.label().into(),
            variant: variant.label().into(),
            rmse_mean_mm,
            rmse_std_mm,
            endpoint_std_mm: spread.sqrt() * 1e3,
            improvement_global_pct: None,
            improvement_local_pct: None,
            completed: runs.iter().filter(|r| r.completed).count(),
            halted_steps: runs.iter().map(|r| r.halted_steps).sum(),
            barrier_min: runs
                .iter()
                .map(|r| r.barrier_min)
                .fold(f64::INFINITY, f64::min),
            detected: detection.as_ref().and_then(|d| d.0),
            detection_delay_mean_s: detection
                .as_ref()
                .filter(|d| !d.1.is_empty())
                .map(|d| d.1.iter().sum::<f64>() / d.1.len() as f64),
            detection_delay_max_s: detection
                .as_ref()
                .and_then(|d| d.1.iter().copied().reduce(f64::max)),
            false_alarms: detection.as_ref().map(|d| d.2),
            runs,
        });
    }
    let baseline = rows[0].rmse_mean_mm;
    for s in 0..rows.len() {
        let (condition, _) = scenarios[s];
        if s > 0 {
            rows[s].improvement_global_pct =
                Some(100.0 * (baseline - rows[s].rmse_mean_mm) / baseline);
        }
        // The local reference: failure-unaware closed loop where the table has it (the
        // mid-run failure), else the condition's OL-U (all on: OL).
        let local_ref = [Variant::ClU, Variant::OlU, Variant::Ol]
            .iter()
            .find_map(|&v| scenarios.iter().position(|&sc| sc == (condition, v)));
        if let Some(r) = local_ref.filter(|&r| r != s) {
            let reference = rows[r].rmse_mean_mm;
            rows[s].improvement_local_pct =
                Some(100.0 * (reference - rows[s].rmse_mean_mm) / reference);
        }
    }
    Ok(rows)
}
