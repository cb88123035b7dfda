//! [`DetectorConfig`]: the sensor, motor and decision settings of a [`FailureDetector`](super::FailureDetector).

use serde::{Deserialize, Serialize};

use super::DetectorError;
use crate::control::plant::SimulatedPlantConfig;

/// Settings of a [`FailureDetector`](super::FailureDetector); every field has a default (`#[serde(default)]`). The
/// sensor and motor fields describe the robot's hardware (data-sheet values), not its faults;
/// [`DetectorConfig::for_plant`] copies them from a simulated plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// Detection interval T (s), > 0: the failure test looks at the last periods spanning at
    /// most T (at least the latest one). Default 2.0 (4 periods of 0.5 s).
    pub interval: f64,
    /// Encoder noise standard deviation σ (m), ≥ 0. Default 0.
    pub encoder_noise: f64,
    /// Encoder quantisation step q (m), ≥ 0. Default 0.
    pub encoder_step: f64,
    /// Motor time constant τ (s) of the first-order lag, ≥ 0. Default 0.
    pub motor_time_constant: f64,
    /// Smallest expected per-period displacement |φ| (m) for a period to be informative, ≥ 0.
    /// Default 2·10⁻⁴ (0.4 mm/s at Δt = 0.5 s).
    pub min_displacement: f64,
    /// Smallest speed factor g_w of a roller that still works, in (0, 1]: the failure test
    /// separates gain ≥ g_w from gain 0 and decides at g_w / 2. Default 0.5.
    pub working_gain: f64,
    /// Separation z (standard errors, > 0) each failure decision needs between the two
    /// hypotheses' thresholds; the error rate per decision is at most Φ(−z). Default 5.
    pub confidence: f64,
    /// Fewest informative periods in the window before a failure can be declared, ≥ 1.
    /// Default 2.
    pub min_informative_periods: usize,
    /// Forgetting factor λ of the speed-factor estimate, in (0, 1] (1: no forgetting).
    /// Default 0.99 (memory about 100 periods).
    pub forgetting: f64,
    /// Largest standard error (1) of a confident speed-factor estimate, > 0. Default 0.02.
    pub factor_standard_error: f64,
    /// Fewest effective informative samples of a confident speed-factor estimate, ≥ 1.
    /// Default 6.
    pub min_factor_samples: usize,
    /// Smallest |f̂ − 1| (1, ≥ 0) for a confident estimate to be compensated (it must also
    /// exceed z standard errors). Default 0.02.
    pub min_factor_deviation: f64,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            interval: 2.0,
            encoder_noise: 0.0,
            encoder_step: 0.0,
            motor_time_constant: 0.0,
            min_displacement: 2e-4,
            working_gain: 0.5,
            confidence: 5.0,
            min_informative_periods: 2,
            forgetting: 0.99,
            factor_standard_error: 0.02,
            min_factor_samples: 6,
            min_factor_deviation: 0.02,
        }
    }
}

impl DetectorConfig {
    /// The same settings with the sensor and motor model (encoder noise and step, motor time
    /// constant) of `plant`; its failures and speed factors are not looked at.
    pub fn for_plant(self, plant: &SimulatedPlantConfig) -> Self {
        Self {
            encoder_noise: plant.encoder_noise,
            encoder_step: plant.encoder_step,
            motor_time_constant: plant.motor_time_constant,
            ..self
        }
    }

    /// Check every field; the first problem found is the error, naming its field.
    pub fn validate(&self) -> Result<(), DetectorError> {
        let bad = |field: &'static str, reason: String| {
            Err(DetectorError::InvalidConfig { field, reason })
        };
        let positive = [
            ("interval", self.interval),
            ("confidence", self.confidence),
            ("factor_standard_error", self.factor_standard_error),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("{v} must be finite and > 0"));
            }
        }
        let non_negative = [
            ("encoder_noise", self.encoder_noise),
            ("encoder_step", self.encoder_step),
            ("motor_time_constant", self.motor_time_constant),
            ("min_displacement", self.min_displacement),
            ("min_factor_deviation", self.min_factor_deviation),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("{v} must be finite and ≥ 0"));
            }
        }
        for (field, v) in [
            ("working_gain", self.working_gain),
            ("forgetting", self.forgetting),
        ] {
            if !(v > 0.0 && v <= 1.0) {
                return bad(field, format!("{v} must lie in (0, 1]"));
            }
        }
        for (field, v) in [
            ("min_informative_periods", self.min_informative_periods),
            ("min_factor_samples", self.min_factor_samples),
        ] {
            if v == 0 {
                return bad(field, "must be at least 1".into());
            }
        }
        Ok(())
    }

    /// Reading-error standard deviation σ_r = √(σ² + q²/12) (m).
    pub(super) fn reading_sigma(&self) -> f64 {
        (self.encoder_noise.powi(2) + self.encoder_step.powi(2) / 12.0).sqrt()
    }
}
