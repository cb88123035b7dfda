//! The simulated robot (docs/conventions.md §3 "Plant"): the ground truth a controller and its estimator
//! are tested against.
//!
//! The state lives in roller space. With roller displacements d (active rollers, m) the tube
//! segment lengths are exactly
//!
//! ℓ = L_0 + Bᵀ d            (N_L, m; each tube's three rows of Bᵀ sum to zero),
//!
//! so tube perimeters never drift, whatever the commands. Joint positions are the realisation
//! x = realise(β ∘ ℓ, x_prev) (Newton with continuation from the previous pose, fixed
//! coordinates held; [`Truss::realise_with`]), where β_e = 1 − fraction_e shortens the
//! straight-line joint distance of bowed edges and β_e = 1 elsewhere.
//!
//! Each roller i follows its command u_i (m/s, held constant over a control period) through
//! a first-order motor lag of time constant τ and a speed factor f_i:
//!
//! v̇_i = (f_i u_i − v_i)/τ,  ḋ_i = v_i,
//!
//! integrated exactly over each substep h (zero-order hold):
//! v(h) = f u + (v_0 − f u) e^{−h/τ}, d(h) = d_0 + f u h + (v_0 − f u) τ (1 − e^{−h/τ});
//! with τ = 0 the roller moves at f u at once. A failed roller never moves (ḋ_i = 0, d_i exactly
//! constant). A roller can also fail mid-run ([`TimedFailure`]): it follows the equations above
//! up to its failure time t_f (the substep containing t_f is split there, exactly) and is
//! failed from then on (motor velocity 0, d_i constant). After each period the encoders are sampled once:
//! reading_i = q · round((d_i + σ n_i)/q), n_i ~ N(0, 1) from a seeded ChaCha RNG
//! (no rounding when q = 0).
//!
//! The plant deliberately differs from the controller's kinematic model: lag, speed factors,
//! quantisation, noise and bowing are invisible to it.

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use thiserror::Error;
use truss_model::{ModelError, RealiseOptions, Truss};

mod config;

use config::RollerTables;
pub use config::{EdgeBowing, SimulatedPlantConfig, SpeedFactor, TimedFailure};

/// Why a plant could not be built or could not execute a command.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum PlantError {
    /// The truss model rejected a quantity (e.g. the bowed nominal lengths at construction).
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The tube lengths reached during a command have no realisation as joint positions
    /// (triangle inequality violated, Newton diverged, rigidity lost). The plant state is
    /// unchanged.
    #[error("no realisation at t = {time:.4} s (substep {substep} of the period): {reason}")]
    NoRealisation {
        /// Simulated time (s) of the substep that failed.
        time: f64,
        /// 1-based substep within the period.
        substep: usize,
        /// The model's reason.
        reason: String,
    },
    /// A command vector has the wrong length.
    #[error("{what} has {got} entries, expected {expected}")]
    SizeMismatch {
        /// What was passed.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A command entry is NaN or infinite.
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
    /// The link to a real (or emulated) robot failed: closed, silent, or unusable.
    #[error("hardware link: {reason}")]
    Link {
        /// What went wrong, one line.
        reason: String,
    },
    /// A configuration field is out of range.
    #[error("plant configuration {field}: {reason}")]
    InvalidConfig {
        /// Field name as in [`SimulatedPlantConfig`].
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// A robot that takes roller velocity commands and reports encoder readings.
///
/// Object safe: a controller holds a `Box<dyn Plant>` so the same loop drives the simulation
/// and (behind another implementation, e.g. the hardware bridge) a real robot. Only the
/// encoders are a measurement; the pose and the true displacements are ground truth for
/// evaluation, which a simulation has and a robot does not: they are `Option`s, `None` when
/// the plant cannot know them.
pub trait Plant {
    /// Apply roller velocities `roller_velocity` (m/s, one per active roller) for a period
    /// `dt` (s), held constant over it. On error the plant state is unchanged.
    fn apply(&mut self, roller_velocity: &DVector<f64>, dt: f64) -> Result<(), PlantError>;
    /// Latest encoder readings (roller displacements as measured, m, one per active roller).
    fn encoders(&self) -> &DVector<f64>;
    /// True joint positions x (ground truth, D·N, m), if the plant knows them.
    fn pose(&self) -> Option<&DVector<f64>>;
    /// True roller displacements d since the start (m, one per active roller), if the plant
    /// knows them.
    fn roller_displacements(&self) -> Option<&DVector<f64>>;
    /// Time since the start (s): simulated time, or the robot's clock.
    fn time(&self) -> f64;
}

/// The simulated robot of docs/conventions.md §3 (see the module documentation for its equations).
#[derive(Debug, Clone)]
pub struct SimulatedPlant {
    truss: Truss,
    config: SimulatedPlantConfig,
    /// Steady-state gain per roller: the speed factor, 0 for a failed roller.
    gain: Vec<f64>,
    failed: Vec<bool>,
    /// Time (s) from which each roller is failed by a [`TimedFailure`]; +∞ if none.
    fail_time: Vec<f64>,
    /// β_e = 1 − bowing fraction, per edge.
    bow: DVector<f64>,
    realise: RealiseOptions,
    d: DVector<f64>,
    v: DVector<f64>,
    x: DVector<f64>,
    encoders: DVector<f64>,
    time: f64,
    rng: ChaCha8Rng,
}

impl SimulatedPlant {
    /// A plant of `truss` at rest with d = 0. Without bowing it starts at the nominal pose;
    /// with bowing at the realisation of the bowed nominal lengths from the nominal pose.
    /// The first encoder sample (noise and quantisation applied) is taken here.
    pub fn new(truss: &Truss, config: SimulatedPlantConfig) -> Result<Self, PlantError> {
        config.validate(truss.num_rollers(), truss.num_edges())?;
        let m = truss.num_rollers();
        let RollerTables {
            failed,
            fail_time,
            gain,
        } = config.roller_tables(m);
        let bow = config.bow_factors(truss.num_edges());
        let realise = RealiseOptions {
            tol: config.realise_tolerance,
            ..RealiseOptions::default()
        };
        let start = truss.nominal_pose();
        let x = if config.bowing.is_empty() {
            start.clone()
        } else {
            let lengths = truss.nominal_lengths().component_mul(&bow);
            truss.realise_with(&lengths, start, &realise)?
        };
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        let mut plant = Self {
            truss: truss.clone(),
            config,
            gain,
            failed,
            fail_time,
            bow,
            realise,
            d: DVector::zeros(m),
            v: DVector::zeros(m),
            x,
            encoders: DVector::zeros(m),
            time: 0.0,
            rng,
        };
        plant.sample_encoders();
        Ok(plant)
    }

    /// The plant's (true) truss.
    pub fn truss(&self) -> &Truss {
        &self.truss
    }

    /// The configuration the plant was built with.
    pub fn config(&self) -> &SimulatedPlantConfig {
        &self.config
    }

    /// True joint positions x (D·N, m). A simulation always knows its pose: this inherent
    /// method returns it directly; [`Plant::pose`] returns the same inside `Some`.
    pub fn pose(&self) -> &DVector<f64> {
        &self.x
    }

    /// True roller displacements d since the start (m, one per active roller); also
    /// [`Plant::roller_displacements`] inside `Some`.
    pub fn roller_displacements(&self) -> &DVector<f64> {
        &self.d
    }

    /// Tube segment lengths ℓ = L_0 + Bᵀ d (N_L, m), before bowing.
    pub fn tube_lengths(&self) -> DVector<f64> {
        self.tube_lengths_of(&self.d)
    }

    /// Rollers failed at the current time (0-based, ascending): those of
    /// [`SimulatedPlantConfig::failed`] and the [`TimedFailure`]s whose time has come
    /// (ground truth, for evaluation).
    pub fn failed_rollers(&self) -> Vec<usize> {
        (0..self.failed.len())
            .filter(|&i| self.failed[i] || self.fail_time[i] <= self.time)
            .collect()
    }

    /// Actual roller velocities v at the end of the last period (m/s): the motor state of
    /// the lag model (equal to the speed-factored command when τ = 0, 0 for failed rollers).
    pub fn roller_velocities(&self) -> &DVector<f64> {
        &self.v
    }

    fn tube_lengths_of(&self, d: &DVector<f64>) -> DVector<f64> {
        self.truss.nominal_lengths() + self.truss.roller_matrix() * d
    }

    fn check_command(&self, u: &DVector<f64>, dt: f64) -> Result<(), PlantError> {
        let m = self.truss.num_rollers();
        if u.len() != m {
            return Err(PlantError::SizeMismatch {
                what: "roller velocity command",
                expected: m,
                got: u.len(),
            });
        }
        if let Some(index) = u.iter().position(|v| !v.is_finite()) {
            return Err(PlantError::NonFinite {
                what: "roller velocity command",
                index,
            });
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(PlantError::InvalidPeriod { dt });
        }
        Ok(())
    }

    /// Advance d and v by one substep [t, t + h] under command u (exact for the lag ODE); a
    /// roller whose failure time falls inside the substep moves until then only.
    fn advance_rollers(
        &self,
        u: &DVector<f64>,
        t: f64,
        h: f64,
        d: &mut DVector<f64>,
        v: &mut DVector<f64>,
    ) {
        let tau = self.config.motor_time_constant;
        for i in 0..d.len() {
            if self.failed[i] || self.fail_time[i] <= t {
                v[i] = 0.0;
                continue;
            }
            let fails_now = self.fail_time[i] <= t + h;
            let h = if fails_now { self.fail_time[i] - t } else { h };
            let target = self.gain[i] * u[i];
            if tau == 0.0 {
                d[i] += target * h;
                v[i] = target;
            } else {
                // 1 − e^{−h/τ} without cancellation.
                let decay = -(-h / tau).exp_m1();
                d[i] += target * h + (v[i] - target) * tau * decay;
                v[i] = target + (v[i] - target) * (1.0 - decay);
            }
            if fails_now {
                v[i] = 0.0;
            }
        }
    }

    fn sample_encoders(&mut self) {
        let sigma = self.config.encoder_noise;
        let q = self.config.encoder_step;
        for i in 0..self.d.len() {
            let mut reading = self.d[i];
            if sigma > 0.0 {
                let n: f64 = self.rng.sample(StandardNormal);
                reading += sigma * n;
            }
            if q > 0.0 {
                reading = (reading / q).round() * q;
            }
            self.encoders[i] = reading;
        }
    }
}

impl Plant for SimulatedPlant {
    /// Integrate `substeps` substeps of dt/substeps: advance the rollers, then realise the
    /// (bowed) lengths from the previous substep's pose. Transactional: the state (d, motor
    /// velocities, pose, encoders, time, RNG) changes only if every substep realises.
    fn apply(&mut self, roller_velocity: &DVector<f64>, dt: f64) -> Result<(), PlantError> {
        self.check_command(roller_velocity, dt)?;
        let n = self.config.substeps;
        let h = dt / n as f64;
        let mut d = self.d.clone();
        let mut v = self.v.clone();
        let mut x = self.x.clone();
        for s in 0..n {
            let t = self.time + s as f64 * h;
            self.advance_rollers(roller_velocity, t, h, &mut d, &mut v);
            let lengths = self.tube_lengths_of(&d).component_mul(&self.bow);
            x = self
                .truss
                .realise_with(&lengths, &x, &self.realise)
                .map_err(|e| match e {
                    ModelError::NoRealisation { reason } => PlantError::NoRealisation {
                        time: self.time + (s + 1) as f64 * h,
                        substep: s + 1,
                        reason,
                    },
                    other => PlantError::Model(other),
                })?;
        }
        self.d = d;
        self.v = v;
        self.x = x;
        self.time += dt;
        self.sample_encoders();
        Ok(())
    }

    fn encoders(&self) -> &DVector<f64> {
        &self.encoders
    }

    fn pose(&self) -> Option<&DVector<f64>> {
        Some(&self.x)
    }

    fn roller_displacements(&self) -> Option<&DVector<f64>> {
        Some(&self.d)
    }

    fn time(&self) -> f64 {
        self.time
    }
}
