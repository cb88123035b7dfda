//! Online roller failure detection and speed-factor estimation (beyond the paper: its §III-C
//! leaves detection "via encoder feedback when [a roller] fails to respond to commanded
//! motions within a specified time interval" to future work).
//!
//! Fed once per control period with the roller command u_k that was applied (m/s, held over
//! the period of Δt_k s) and the encoder readings e_k at its end (m), the [`FailureDetector`]
//! compares, roller by roller, the measured displacement Δe_k = e_k − e_{k−1} with the
//! displacement φ_k a unit-factor motor would have produced under that command. With the
//! first-order lag of the plant (time constant τ, speed factor f applied before the lag),
//! the motor velocity is f·w where w follows the commands through the same lag, so
//!
//! φ_k = u_k Δt + (w_{k−1} − u_k) τ (1 − e^{−Δt/τ}),   w_k = u_k + (w_{k−1} − u_k) e^{−Δt/τ}
//!
//! (φ_k = u_k Δt when τ = 0) and, for a working roller of constant factor f,
//!
//! Δe_k = f φ_k + η_k − η_{k−1},
//!
//! where η_k is the reading error (Gaussian noise of σ plus quantisation to steps of q,
//! modelled as independent with variance σ_r² = σ² + q²/12). Only informative periods count:
//! those with |φ_k| ≥ `min_displacement`; the others get weight φ_k = 0, so a roller commanded
//! zero carries no evidence and is never flagged.
//!
//! **Failure test.** Over the last periods spanning at most the configured interval T, the
//! least-squares gain ĝ = Σ φ_j Δe_j / Σ φ_j² has, because consecutive differences share a
//! reading, the exact standard error
//!
//! s(ĝ) = σ_r √(Σ_{j=0}^{W} (φ_j − φ_{j+1})²) / Σ φ_j²   (φ_0 = φ_{W+1} = 0).
//!
//! A working roller has gain f ≥ g_w (`working_gain`, default 0.5), a failed one gain 0. The
//! roller is flagged failed when the window separates the two hypotheses by 2z standard errors
//! (s(ĝ) ≤ g_w / (2z), `confidence` z default 5), holds at least `min_informative_periods`
//! informative periods, and ĝ < g_w / 2. Each decision then errs with probability at most
//! Φ(−z) ≈ 2.9·10⁻⁷ either way. Once a failed roller has been commanded enough for the whole
//! window, the window holds post-failure periods only, so a failure at t_f is flagged by
//! t_f + T + Δt at the latest (earlier when the commands before the failure were weak).
//! A flagged roller stays flagged.
//!
//! **Speed factors.** Each roller's factor is estimated by recursive least squares with
//! forgetting λ on the same regression, f̂ = S_φe / S_φφ with S ← λ S + (φ², φ Δe), and the
//! standard error under the same reading-error model, computed recursively:
//!
//! s(f̂) = σ_r √(I_k + a_k²) / S_φφ,   I_k = λ² I_{k−1} + (λ a_{k−1} − φ_k)²,  a_k = φ_k.
//!
//! The estimate is *confident* when s(f̂) ≤ `factor_standard_error` and the effective number
//! of informative samples n_k = λ n_{k−1} + 1{informative} reaches `min_factor_samples`. The
//! standard error covers the sensor model only, not model mismatch (a mis-set τ, a factor
//! drifting in time); forgetting bounds the memory of the latter to about 1/(1 − λ) periods.

use std::collections::VecDeque;

use nalgebra::DVector;
use serde::Serialize;
use thiserror::Error;

mod config;

pub use config::DetectorConfig;

/// Why a detector could not be built or updated. On error its state is unchanged.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum DetectorError {
    /// A vector has the wrong length.
    #[error("{what} has {got} entries, expected {expected}")]
    SizeMismatch {
        /// What was passed.
        what: &'static str,
        /// Expected length (the number of active rollers).
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A vector entry is NaN or infinite.
    #[error("{what} entry {index} (roller R{label}) is not finite", label = index + 1)]
    NonFinite {
        /// What was passed.
        what: &'static str,
        /// 0-based roller index.
        index: usize,
    },
    /// The period is not a finite positive number of seconds.
    #[error("period dt = {dt} s must be finite and positive")]
    InvalidPeriod {
        /// The period given (s).
        dt: f64,
    },
    /// A configuration field is out of range.
    #[error("detector configuration {field}: {reason}")]
    InvalidConfig {
        /// Field name as in [`DetectorConfig`].
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// A roller the detector flagged failed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FailureDetection {
    /// 0-based roller index.
    pub roller: usize,
    /// Time (s, since the reset) at the end of the period whose readings decided it.
    pub time: f64,
    /// 0-based index of that period; the controller knows the failure from the next one.
    pub period: usize,
    /// Window gain ĝ at the decision (1).
    pub gain: f64,
    /// Its standard error s(ĝ) (1).
    pub standard_error: f64,
}

/// The failure test over the current window of one roller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WindowTest {
    /// Least-squares gain ĝ of measured on expected displacement (1): about 1 for a healthy
    /// roller, 0 for a failed one.
    pub gain: f64,
    /// Its standard error s(ĝ) under the reading-error model (1).
    pub standard_error: f64,
    /// Informative periods in the window.
    pub informative_periods: usize,
}

/// The online estimate of one roller's speed factor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpeedFactorEstimate {
    /// 0-based roller index.
    pub roller: usize,
    /// Estimated factor f̂ (1); 1 until the first informative period.
    pub factor: f64,
    /// Standard error s(f̂) (1); +∞ until the first informative period.
    pub standard_error: f64,
    /// Effective number of informative samples (forgetting applied).
    pub samples: f64,
    /// Whether the estimate meets the confidence settings.
    pub confident: bool,
}

/// One period's data of one roller in the failure window.
#[derive(Debug, Clone, Copy)]
struct Sample {
    dt: f64,
    /// Expected displacement of a unit-factor motor (m), 0 when not informative.
    phi: f64,
    /// Measured displacement (m).
    de: f64,
}

#[derive(Debug, Clone)]
struct RollerState {
    /// Lag-filtered command w (m/s): the velocity of a unit-factor motor.
    w: f64,
    window: VecDeque<Sample>,
    s_pp: f64,
    s_pe: f64,
    /// I_k of the recursive standard error (m²).
    interior: f64,
    /// a_k = φ_k of the latest period (m).
    last_phi: f64,
    samples: f64,
    failed: bool,
}

impl RollerState {
    fn new() -> Self {
        Self {
            w: 0.0,
            window: VecDeque::new(),
            s_pp: 0.0,
            s_pe: 0.0,
            interior: 0.0,
            last_phi: 0.0,
            samples: 0.0,
            failed: false,
        }
    }
}

/// Online failure detector and speed-factor estimator (see the module documentation for
/// the statistics).
#[derive(Debug, Clone)]
pub struct FailureDetector {
    config: DetectorConfig,
    sigma_r: f64,
    rollers: Vec<RollerState>,
    last_encoders: DVector<f64>,
    time: f64,
    periods: usize,
    detections: Vec<FailureDetection>,
}

impl FailureDetector {
    /// A detector for `rollers` active rollers, encoders reading zero, nothing flagged.
    pub fn new(rollers: usize, config: DetectorConfig) -> Result<Self, DetectorError> {
        config.validate()?;
        Ok(Self {
            sigma_r: config.reading_sigma(),
            config,
            rollers: vec![RollerState::new(); rollers],
            last_encoders: DVector::zeros(rollers),
            time: 0.0,
            periods: 0,
            detections: Vec::new(),
        })
    }

    /// Settings in force.
    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// Restart at rest with the encoders reading `encoders0` (m): every estimate, window and
    /// detection is cleared and the clock restarts at 0.
    pub fn reset(&mut self, encoders0: &DVector<f64>) -> Result<(), DetectorError> {
        self.check("encoder readings", encoders0)?;
        self.rollers.fill(RollerState::new());
        self.last_encoders.copy_from(encoders0);
        self.time = 0.0;
        self.periods = 0;
        self.detections.clear();
        Ok(())
    }

    fn check(&self, what: &'static str, v: &DVector<f64>) -> Result<(), DetectorError> {
        if v.len() != self.rollers.len() {
            return Err(DetectorError::SizeMismatch {
                what,
                expected: self.rollers.len(),
                got: v.len(),
            });
        }
        match v.iter().position(|a| !a.is_finite()) {
            Some(index) => Err(DetectorError::NonFinite { what, index }),
            None => Ok(()),
        }
    }

    /// Take one period of `dt` (s) during which `command` (m/s, one per active roller) was
    /// applied, ending with the readings `encoders` (m). Returns the rollers newly flagged
    /// failed by this period (usually none).
    pub fn update(
        &mut self,
        command: &DVector<f64>,
        encoders: &DVector<f64>,
        dt: f64,
    ) -> Result<Vec<FailureDetection>, DetectorError> {
        self.check("roller command", command)?;
        self.check("encoder readings", encoders)?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(DetectorError::InvalidPeriod { dt });
        }
        self.time += dt;
        let period = self.periods;
        self.periods += 1;
        let tau = self.config.motor_time_constant;
        let lambda = self.config.forgetting;
        let mut new = Vec::new();
        for i in 0..self.rollers.len() {
            let de = encoders[i] - self.last_encoders[i];
            let u = command[i];
            let r = &mut self.rollers[i];
            // φ_k and w_k of the module documentation (exact for the zero-order hold).
            let phi = if tau > 0.0 {
                let decay = -(-dt / tau).exp_m1();
                let phi = u * dt + (r.w - u) * tau * decay;
                r.w = u + (r.w - u) * (1.0 - decay);
                phi
            } else {
                r.w = u;
                u * dt
            };
            if r.failed {
                continue;
            }
            let informative = phi.abs() >= self.config.min_displacement && phi != 0.0;
            let phi = if informative { phi } else { 0.0 };
            r.s_pp = lambda * r.s_pp + phi * phi;
            r.s_pe = lambda * r.s_pe + phi * de;
            r.interior = lambda * lambda * r.interior + (lambda * r.last_phi - phi).powi(2);
            r.last_phi = phi;
            r.samples = lambda * r.samples + if informative { 1.0 } else { 0.0 };
            r.window.push_back(Sample { dt, phi, de });
            let limit = self.config.interval * (1.0 + 1e-9);
            while r.window.len() > 1 && r.window.iter().map(|s| s.dt).sum::<f64>() > limit {
                r.window.pop_front();
            }
            if let Some(test) = window_test(&r.window, self.sigma_r) {
                let g_w = self.config.working_gain;
                if test.informative_periods >= self.config.min_informative_periods
                    && test.standard_error <= g_w / (2.0 * self.config.confidence)
                    && test.gain < g_w / 2.0
                {
                    r.failed = true;
                    new.push(FailureDetection {
                        roller: i,
                        time: self.time,
                        period,
                        gain: test.gain,
                        standard_error: test.standard_error,
                    });
                }
            }
        }
        self.last_encoders.copy_from(encoders);
        self.detections.extend_from_slice(&new);
        Ok(new)
    }

    /// Flag roller `i` (0-based) failed from outside the statistics, e.g. because the
    /// hardware reports it stalled or it stopped answering. Returns the detection (time and
    /// period of the last update, gain and standard error NaN: nothing was estimated), or
    /// `None` if it was already flagged or `i` is not a roller.
    pub fn report_failed(&mut self, i: usize) -> Option<FailureDetection> {
        let r = self.rollers.get_mut(i)?;
        if r.failed {
            return None;
        }
        r.failed = true;
        let d = FailureDetection {
            roller: i,
            time: self.time,
            period: self.periods.saturating_sub(1),
            gain: f64::NAN,
            standard_error: f64::NAN,
        };
        self.detections.push(d);
        Some(d)
    }

    /// Every detection since the reset, in order.
    pub fn detections(&self) -> &[FailureDetection] {
        &self.detections
    }

    /// Rollers flagged failed (0-based, ascending).
    pub fn failed(&self) -> Vec<usize> {
        (0..self.rollers.len())
            .filter(|&i| self.rollers[i].failed)
            .collect()
    }

    /// The failure test on roller `i`'s current window; `None` for an unknown roller or
    /// when the window holds no informative period.
    pub fn window_test(&self, i: usize) -> Option<WindowTest> {
        self.rollers
            .get(i)
            .and_then(|r| window_test(&r.window, self.sigma_r))
    }

    /// The speed-factor estimate of roller `i` (frozen once the roller is flagged failed);
    /// `None` for an unknown roller.
    pub fn speed_factor(&self, i: usize) -> Option<SpeedFactorEstimate> {
        let r = self.rollers.get(i)?;
        let (factor, standard_error) = if r.s_pp > 0.0 {
            (
                r.s_pe / r.s_pp,
                self.sigma_r * (r.interior + r.last_phi.powi(2)).sqrt() / r.s_pp,
            )
        } else {
            (1.0, f64::INFINITY)
        };
        Some(SpeedFactorEstimate {
            roller: i,
            factor,
            standard_error,
            samples: r.samples,
            confident: standard_error <= self.config.factor_standard_error
                && r.samples >= self.config.min_factor_samples as f64,
        })
    }

    /// Every roller's speed-factor estimate, in roller order.
    pub fn speed_factors(&self) -> Vec<SpeedFactorEstimate> {
        (0..self.rollers.len())
            .filter_map(|i| self.speed_factor(i))
            .collect()
    }

    /// The factors a controller should compensate (one per roller, 1 for "leave alone"): a
    /// working roller's confident estimate when |f̂ − 1| exceeds both `min_factor_deviation`
    /// and z standard errors, clamped to [g_w, 1/g_w]; 1 otherwise, and for flagged rollers.
    pub fn compensation(&self) -> DVector<f64> {
        let c = &self.config;
        DVector::from_iterator(
            self.rollers.len(),
            self.speed_factors().into_iter().map(|e| {
                let deviation = (e.factor - 1.0).abs();
                let failed = self.rollers[e.roller].failed;
                if e.confident
                    && !failed
                    && deviation >= c.min_factor_deviation
                    && deviation > c.confidence * e.standard_error
                {
                    e.factor.clamp(c.working_gain, 1.0 / c.working_gain)
                } else {
                    1.0
                }
            }),
        )
    }
}

/// ĝ, s(ĝ) and the informative count over `window` (see the module documentation).
fn window_test(window: &VecDeque<Sample>, sigma_r: f64) -> Option<WindowTest> {
    let mut s_pp = 0.0;
    let mut s_pe = 0.0;
    let mut variance = 0.0;
    let mut previous = 0.0;
    let mut informative_periods = 0;
    for s in window {
        s_pp += s.phi * s.phi;
        s_pe += s.phi * s.de;
        variance += (previous - s.phi).powi(2);
        previous = s.phi;
        if s.phi != 0.0 {
            informative_periods += 1;
        }
    }
    variance += previous * previous;
    (s_pp > 0.0).then(|| WindowTest {
        gain: s_pe / s_pp,
        standard_error: sigma_r * variance.sqrt() / s_pp,
        informative_periods,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn detector(config: DetectorConfig) -> FailureDetector {
        let mut d = FailureDetector::new(2, config).unwrap();
        d.reset(&DVector::zeros(2)).unwrap();
        d
    }

    #[test]
    fn a_perfect_roller_has_unit_gain_and_a_stuck_one_is_flagged() {
        let mut d = detector(DetectorConfig::default());
        let u = DVector::from_vec(vec![0.01, 0.01]);
        let mut e = DVector::zeros(2);
        for _ in 0..4 {
            e[0] += 0.01 * 0.5;
            d.update(&u, &e, 0.5).unwrap();
        }
        assert!((d.speed_factor(0).unwrap().factor - 1.0).abs() < 1e-12);
        assert_eq!(d.failed(), vec![1]);
        // Noise-free: decided at the first period that had enough informative ones.
        assert_eq!(d.detections()[0].period, 1);
    }

    #[test]
    fn zero_commands_carry_no_evidence() {
        let mut d = detector(DetectorConfig {
            encoder_noise: 1e-4,
            ..DetectorConfig::default()
        });
        let u = DVector::zeros(2);
        let e = DVector::from_vec(vec![3e-4, -3e-4]);
        for _ in 0..100 {
            assert!(d.update(&u, &e, 0.5).unwrap().is_empty());
        }
        assert!(d.window_test(0).is_none());
        assert!(!d.speed_factor(0).unwrap().confident);
        assert_eq!(d.compensation(), DVector::from_element(2, 1.0));
    }

    #[test]
    fn the_lag_model_makes_the_gain_exact_for_a_lagged_motor() {
        let tau = 0.2;
        let mut d = detector(DetectorConfig {
            motor_time_constant: tau,
            ..DetectorConfig::default()
        });
        let (f, dt) = (0.66, 0.5);
        let (mut v, mut pos) = (0.0, 0.0);
        for k in 0..20 {
            let u = if k % 5 == 4 { 0.0 } else { 0.02 };
            let decay = -(-dt / tau).exp_m1();
            pos += f * u * dt + (v - f * u) * tau * decay;
            v = f * u + (v - f * u) * (1.0 - decay);
            let cmd = DVector::from_vec(vec![u, 0.0]);
            d.update(&cmd, &DVector::from_vec(vec![pos, 0.0]), dt)
                .unwrap();
        }
        let est = d.speed_factor(0).unwrap();
        assert!((est.factor - f).abs() < 1e-12, "{}", est.factor);
        assert_eq!(est.standard_error, 0.0);
        assert!((d.compensation()[0] - f).abs() < 1e-12);
    }

    #[test]
    fn invalid_settings_and_inputs_are_typed_errors() {
        for (field, c) in [
            (
                "interval",
                DetectorConfig {
                    interval: 0.0,
                    ..Default::default()
                },
            ),
            (
                "working_gain",
                DetectorConfig {
                    working_gain: 1.5,
                    ..Default::default()
                },
            ),
            (
                "forgetting",
                DetectorConfig {
                    forgetting: 0.0,
                    ..Default::default()
                },
            ),
            (
                "encoder_noise",
                DetectorConfig {
                    encoder_noise: -1.0,
                    ..Default::default()
                },
            ),
            (
                "min_factor_samples",
                DetectorConfig {
                    min_factor_samples: 0,
                    ..Default::default()
                },
            ),
        ] {
            match FailureDetector::new(3, c) {
                Err(DetectorError::InvalidConfig { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
        let mut d = detector(DetectorConfig::default());
        let ok = DVector::zeros(2);
        assert!(matches!(
            d.update(&DVector::zeros(3), &ok, 0.5),
            Err(DetectorError::SizeMismatch {
                expected: 2,
                got: 3,
                ..
            })
        ));
        assert!(matches!(
            d.update(&DVector::from_vec(vec![f64::NAN, 0.0]), &ok, 0.5),
            Err(DetectorError::NonFinite { index: 0, .. })
        ));
        assert!(matches!(
            d.update(&ok, &ok, 0.0),
            Err(DetectorError::InvalidPeriod { .. })
        ));
    }
}
