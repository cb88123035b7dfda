//! [`SimulatedPlantConfig`]: the disturbances and numerics of a simulated plant, checked by
//! [`SimulatedPlantConfig::validate`] before a plant is built.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use super::PlantError;

/// A roller running slower (or faster) than commanded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedFactor {
    /// 0-based roller index (R6 is 5).
    pub roller: usize,
    /// Ratio of actual to commanded steady-state speed (e.g. 0.66); finite and ≥ 0.
    pub factor: f64,
}

/// A roller that works until `time` and is failed from then on (mid-run failure injection).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimedFailure {
    /// 0-based roller index (R1 is 0).
    pub roller: usize,
    /// Simulated time t_f (s) at which the roller stops; finite and ≥ 0 (0 is the same as
    /// listing it in [`SimulatedPlantConfig::failed`]).
    pub time: f64,
}

/// An edge whose tube bows, so its joints are closer than the tube is long.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeBowing {
    /// 0-based edge index (docs/conventions.md §1 edge order).
    pub edge: usize,
    /// Fraction of the tube length lost: joint distance = (1 − fraction)·tube length;
    /// in [0, 1).
    pub fraction: f64,
}

/// Configuration of a [`SimulatedPlant`](super::SimulatedPlant). Every field has a default (`#[serde(default)]`),
/// so `{}` is an ideal robot: no failure, no lag, exact noiseless encoders, straight tubes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimulatedPlantConfig {
    /// 0-based indices of failed rollers: they never move. Default none.
    pub failed: Vec<usize>,
    /// Rollers that fail mid-run, at a given time (at most one entry per roller). Default
    /// none.
    pub failures_at: Vec<TimedFailure>,
    /// Per-roller speed factors (at most one per roller). Default none (factor 1).
    pub speed_factors: Vec<SpeedFactor>,
    /// First-order motor lag time constant τ (s), ≥ 0. Default 0 (no lag).
    pub motor_time_constant: f64,
    /// Encoder quantisation step q (m), ≥ 0. Default 0 (no quantisation).
    pub encoder_step: f64,
    /// Standard deviation σ of Gaussian encoder noise (m), ≥ 0. Default 0 (no noise).
    pub encoder_noise: f64,
    /// Seed of the ChaCha8 RNG drawing the encoder noise. Default 0.
    pub seed: u64,
    /// Bowed edges (at most one entry per edge). Default none.
    pub bowing: Vec<EdgeBowing>,
    /// Integration and realisation substeps per control period, ≥ 1. Default 10.
    pub substeps: usize,
    /// Realisation tolerance: max |L(x) − L*| (m) of each realised pose, > 0. Default 1e-12.
    pub realise_tolerance: f64,
}

impl Default for SimulatedPlantConfig {
    fn default() -> Self {
        Self {
            failed: Vec::new(),
            failures_at: Vec::new(),
            speed_factors: Vec::new(),
            motor_time_constant: 0.0,
            encoder_step: 0.0,
            encoder_noise: 0.0,
            seed: 0,
            bowing: Vec::new(),
            substeps: 10,
            realise_tolerance: 1e-12,
        }
    }
}

fn invalid(field: &'static str, reason: String) -> PlantError {
    PlantError::InvalidConfig { field, reason }
}

fn check_non_negative(field: &'static str, value: f64) -> Result<(), PlantError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("{value} must be finite and ≥ 0")))
    }
}

/// Per-roller tables a plant is built from (0-based roller index).
pub(super) struct RollerTables {
    /// Failed from the start.
    pub failed: Vec<bool>,
    /// Time (s) from which each roller is failed by a [`TimedFailure`]; +∞ if none.
    pub fail_time: Vec<f64>,
    /// Steady-state gain: the speed factor, 0 for a roller failed from the start.
    pub gain: Vec<f64>,
}

/// Indices of one configuration field seen so far, to reject an index out of range or listed
/// twice with a message naming the field.
struct IndexField {
    field: &'static str,
    what: &'static str,
    seen: Vec<bool>,
}

impl IndexField {
    fn new(field: &'static str, what: &'static str, len: usize) -> Self {
        Self {
            field,
            what,
            seen: vec![false; len],
        }
    }

    /// Record index `i`; repeats are an error unless `allow_repeat`.
    fn insert(&mut self, i: usize, allow_repeat: bool) -> Result<(), PlantError> {
        let (field, what, len) = (self.field, self.what, self.seen.len());
        match self.seen.get_mut(i) {
            None => Err(invalid(
                field,
                format!("{what} index {i} out of range (the truss has {len} {what}s)"),
            )),
            Some(true) if !allow_repeat => {
                Err(invalid(field, format!("{what} index {i} is listed twice")))
            }
            Some(seen) => {
                *seen = true;
                Ok(())
            }
        }
    }
}

impl SimulatedPlantConfig {
    /// Check the configuration against a truss with `rollers` active rollers and `edges`
    /// edges: indices in range and listed once per field, times, factors, lag and encoder
    /// parameters finite and ≥ 0, at least one substep, a positive realisation tolerance,
    /// bowing fractions in [0, 1). The first problem found is the error, naming its field.
    pub fn validate(&self, rollers: usize, edges: usize) -> Result<(), PlantError> {
        let mut failed = IndexField::new("failed", "roller", rollers);
        for &i in &self.failed {
            failed.insert(i, true)?;
        }
        let mut failures_at = IndexField::new("failures_at", "roller", rollers);
        for tf in &self.failures_at {
            failures_at.insert(tf.roller, false)?;
            check_non_negative("failures_at", tf.time)?;
        }
        let mut speed_factors = IndexField::new("speed_factors", "roller", rollers);
        for sf in &self.speed_factors {
            speed_factors.insert(sf.roller, false)?;
            check_non_negative("speed_factors", sf.factor)?;
        }
        check_non_negative("motor_time_constant", self.motor_time_constant)?;
        check_non_negative("encoder_step", self.encoder_step)?;
        check_non_negative("encoder_noise", self.encoder_noise)?;
        if self.substeps == 0 {
            return Err(invalid("substeps", "must be at least 1".into()));
        }
        if !(self.realise_tolerance.is_finite() && self.realise_tolerance > 0.0) {
            return Err(invalid(
                "realise_tolerance",
                format!("{} must be finite and > 0", self.realise_tolerance),
            ));
        }
        let mut bowing = IndexField::new("bowing", "edge", edges);
        for b in &self.bowing {
            bowing.insert(b.edge, false)?;
            if !(b.fraction.is_finite() && (0.0..1.0).contains(&b.fraction)) {
                return Err(invalid(
                    "bowing",
                    format!("edge {}: fraction {} must be in [0, 1)", b.edge, b.fraction),
                ));
            }
        }
        Ok(())
    }

    /// Failure flags, failure times and gains of `rollers` rollers (a validated configuration).
    pub(super) fn roller_tables(&self, rollers: usize) -> RollerTables {
        let mut failed = vec![false; rollers];
        for &i in &self.failed {
            failed[i] = true;
        }
        let mut fail_time = vec![f64::INFINITY; rollers];
        for tf in &self.failures_at {
            fail_time[tf.roller] = tf.time;
        }
        let mut gain = vec![1.0; rollers];
        for sf in &self.speed_factors {
            gain[sf.roller] = sf.factor;
        }
        for (g, &f) in gain.iter_mut().zip(&failed) {
            if f {
                *g = 0.0;
            }
        }
        RollerTables {
            failed,
            fail_time,
            gain,
        }
    }

    /// β_e = 1 − bowing fraction of each of `edges` edges (a validated configuration).
    pub(super) fn bow_factors(&self, edges: usize) -> DVector<f64> {
        let mut bow = DVector::from_element(edges, 1.0);
        for b in &self.bowing {
            bow[b.edge] = 1.0 - b.fraction;
        }
        bow
    }
}
