//! [`ControllerConfig`]: the settings of the step problem the controller composes each period.

use serde::{Deserialize, Serialize};
use solvers::truss_opt::{defaults, Prediction};

/// Controller settings; defaults are docs/conventions.md §2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Control period Δt, s. Default 0.5.
    pub dt: f64,
    /// Largest commanded target speed, m/s. Default 0.05.
    pub target_speed: f64,
    /// Formation gain k_f. Default 1.
    pub k_f: f64,
    /// Include the DTCBF piece. Default true.
    pub barrier: bool,
    /// σ_min of the barrier. Default 0.05.
    pub sigma_min: f64,
    /// α of the barrier. Default 0.2.
    pub alpha: f64,
    /// How the barrier predicts the next pose. Default [`Prediction::Kinematic`] (realised
    /// lengths: the barrier then holds on the exact plant); [`Prediction::Euler`] is the
    /// paper's x_k + Δt ẋ.
    pub prediction: Prediction,
    /// Add the roller speed limit piece. Default false.
    pub speed_limit: bool,
    /// Use soft motion (penalised slack) instead of the hard motion constraint. Default false.
    pub soft_motion: bool,
    /// Keep non-adjacent tubes at least this far apart (m) with the clearance piece, at the
    /// barrier's rate α. Default `None` (no clearance piece).
    pub clearance: Option<f64>,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            dt: defaults::DT,
            target_speed: defaults::TARGET_SPEED_MAX,
            k_f: defaults::K_F,
            barrier: true,
            sigma_min: defaults::SIGMA_MIN,
            alpha: defaults::ALPHA,
            prediction: Prediction::default(),
            speed_limit: false,
            soft_motion: false,
            clearance: None,
        }
    }
}
