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
//! straight-line joint distance of bowed edges and β_e = 1 elsewhere. On an over-braced
//! truss (the lattices), whose rollers can set lengths no pose has, the realisation is the
//! least-squares one ([`Truss::realise_least_squares`], docs/conventions.md §6): the pose of an
//! elastic truss with equally stiff edges.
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
//!
//! # Hardware effects ([`HardwareEffects`], all off by default)
//!
//! With every effect off the plant performs exactly the operations above. Each effect, when on:
//!
//! - **Velocity loop.** The lag's target is f_i·s(u_i) instead of f_i·u_i, with
//!   s(u) = sign(u)·max(|u| − δ, 0)·max(1 − η|u|, 0): a dead band δ (static friction of the
//!   drive) and a speed-dependent error η (the loop losing authority at speed).
//! - **Backlash.** The lag integrates the *motor* position θ_i, which the encoders read; the
//!   tube position d_i follows it through a play of width b:
//!   d_i ← clamp(d_i, θ_i − b/2, θ_i + b/2) after each substep (d = θ when b = 0). Both start at 0,
//!   centred in the play.
//! - **Back-driven failed roller.** A failed roller is dragged by its tube: over each substep
//!   its d_i (and θ_i: the motor shaft turns with it) moves by s times the mean displacement
//!   change of the other active rollers of the same tube. s = 0 is the stuck roller.
//! - **Tube compliance.** External loads f (N, on vertices) are balanced by tube tensions t and
//!   the supports: [R(x); A_fixed]ᵀ [t; −ρ] = f (exact for statically determinate trusses, the
//!   least-squares force distribution otherwise). A segment under tension t is longer than its
//!   rigid length ℓ_e by c·ℓ_e·t_e (c = 1/EA). The forces are evaluated at the pose of the
//!   previous substep (at construction: the nominal pose), so each realisation stays one Newton
//!   solve. The encoders see nothing of it.
//! - **Bowing from earlier use.** [`HardwareEffects::bowing`] shortens edges like
//!   [`SimulatedPlantConfig::bowing`] (the factors multiply).
//! - **Bowing that grows with use.** Edge e's bowing fraction is
//!   min(fraction_e + γ_e·w_e, 0.5), where w_e = Σ|Δℓ_e| is the tube length change the edge
//!   has gone through since the start (its use) and γ_e its growth rate (1/m).
//!
//! Per substep the realised lengths are thus β(w) ∘ (L_0 + Bᵀd) + c·ℓ∘t(x_prev).

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use thiserror::Error;
use truss_model::{ModelError, RealiseOptions, Truss};

mod config;

use config::RollerTables;
pub use config::{
    BowingGrowth, EdgeBowing, HardwareEffects, SimulatedPlantConfig, SpeedFactor, TimedFailure,
    VertexLoad, MAX_REALISE_TOLERANCE, MAX_SUBSTEPS,
};

/// The largest bowing fraction growth can reach (a tube bowed further is not a straight-ish
/// tube any more, and the realisation would be meaningless).
pub const MAX_GROWN_BOWING: f64 = 0.5;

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
    /// Bowing growth rate per edge (1/m).
    growth: DVector<f64>,
    /// External load per coordinate (N, D·N).
    load: DVector<f64>,
    /// The other active rollers of each roller's tube.
    mates: Vec<Vec<usize>>,
    /// Tube displacement.
    d: DVector<f64>,
    /// Motor (encoder-side) displacement: d unless there is backlash or back-drive.
    motor: DVector<f64>,
    /// Use of each edge: Σ|Δℓ_e| since the start (m).
    wear: DVector<f64>,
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
        config
            .effects
            .validate(truss.dim(), truss.num_vertices(), truss.num_edges())?;
        let m = truss.num_rollers();
        let mut load = DVector::zeros(truss.num_coords());
        for l in &config.effects.loads {
            for (k, &f) in l.force.iter().enumerate() {
                load[truss.coord(l.vertex, k)] = f;
            }
        }
        let rollers = truss.rollers();
        let mates = (0..m)
            .map(|i| {
                (0..m)
                    .filter(|&j| j != i && rollers[j].triangle == rollers[i].triangle)
                    .collect()
            })
            .collect();
        let growth = config.effects.growth_rates(truss.num_edges());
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
        let start = truss.nominal_pose().clone();
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        let mut plant = Self {
            truss: truss.clone(),
            config,
            gain,
            failed,
            fail_time,
            bow,
            realise,
            growth,
            load,
            mates,
            d: DVector::zeros(m),
            motor: DVector::zeros(m),
            wear: DVector::zeros(truss.num_edges()),
            v: DVector::zeros(m),
            x: start.clone(),
            encoders: DVector::zeros(m),
            time: 0.0,
            rng,
        };
        let compliant = plant.config.effects.compliant();
        if plant.config.bowed() || compliant {
            let tube = truss.nominal_lengths().clone();
            let mut lengths = tube.component_mul(&plant.bow);
            if compliant {
                lengths += plant.deflection(&start, &tube)?;
            }
            plant.x = realise_pose(truss, &lengths, &start, &plant.realise)?;
        }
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

    /// Motor-side roller displacements θ (m, what the encoders measure before noise and
    /// quantisation): the tube displacements d except for backlash.
    pub fn motor_displacements(&self) -> &DVector<f64> {
        &self.motor
    }

    /// Use of each edge so far: Σ|Δℓ_e| (m), what bowing growth is driven by.
    pub fn edge_use(&self) -> &DVector<f64> {
        &self.wear
    }

    /// Bowing factors β_e = 1 − fraction_e now (with growth applied).
    pub fn bow_factors(&self) -> DVector<f64> {
        self.bow_at(&self.wear)
    }

    /// Elastic elongation of each tube segment c·ℓ_e·t_e (m) at pose `x` with tube lengths
    /// `tube` under the configured loads (zeros when the plant is not compliant).
    pub fn deflection(
        &self,
        x: &DVector<f64>,
        tube: &DVector<f64>,
    ) -> Result<DVector<f64>, PlantError> {
        let ne = self.truss.num_edges();
        if !self.config.effects.compliant() {
            return Ok(DVector::zeros(ne));
        }
        let t = self.tensions(x)?;
        Ok((self.config.effects.compliance * tube).component_mul(&t))
    }

    /// Tube tensions t (N, positive = tension) balancing the configured loads at pose `x`:
    /// the first N_L entries of the solution of [R(x); A_fixed]ᵀ y = f (least squares when
    /// the system is not square or singular).
    pub fn tensions(&self, x: &DVector<f64>) -> Result<DVector<f64>, PlantError> {
        let ne = self.truss.num_edges();
        let r = self.truss.rigidity_matrix(x)?;
        let kt = self.truss.constraint_matrix(&r).transpose();
        let y = if kt.is_square() {
            kt.clone().lu().solve(&self.load)
        } else {
            None
        };
        let y = match y {
            Some(y) if y.iter().all(|v| v.is_finite()) => y,
            _ => kt
                .svd(true, true)
                .solve(&self.load, 1e-12)
                .map_err(|reason| PlantError::NoRealisation {
                    time: self.time,
                    substep: 0,
                    reason: format!("tube forces: {reason}"),
                })?,
        };
        Ok(y.rows(0, ne).into_owned())
    }

    fn bow_at(&self, wear: &DVector<f64>) -> DVector<f64> {
        if self.config.effects.bowing_growth.is_empty() {
            return self.bow.clone();
        }
        DVector::from_fn(self.bow.len(), |e, _| {
            let grown = (1.0 - self.bow[e]) + self.growth[e] * wear[e];
            1.0 - grown.min(MAX_GROWN_BOWING.max(1.0 - self.bow[e]))
        })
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

    /// Advance the motors θ, tubes d and motor velocities v by one substep [t, t + h] under
    /// command u (exact for the lag ODE); a roller whose failure time falls inside the
    /// substep moves until then only. Failed rollers are back-driven and backlash applied
    /// when those effects are on.
    fn advance_rollers(
        &self,
        u: &DVector<f64>,
        t: f64,
        h: f64,
        motor: &mut DVector<f64>,
        d: &mut DVector<f64>,
        v: &mut DVector<f64>,
    ) {
        let tau = self.config.motor_time_constant;
        let effects = &self.config.effects;
        let slip = effects.failed_slip;
        let before = (slip > 0.0).then(|| d.clone());
        let failed_now = |i: usize| self.failed[i] || self.fail_time[i] <= t;
        for i in 0..d.len() {
            if failed_now(i) {
                v[i] = 0.0;
                continue;
            }
            let fails_now = self.fail_time[i] <= t + h;
            let h = if fails_now { self.fail_time[i] - t } else { h };
            let target = self.gain[i] * effects.shaped_command(u[i]);
            if tau == 0.0 {
                motor[i] += target * h;
                v[i] = target;
            } else {
                // 1 − e^{−h/τ} without cancellation.
                let decay = -(-h / tau).exp_m1();
                motor[i] += target * h + (v[i] - target) * tau * decay;
                v[i] = target + (v[i] - target) * (1.0 - decay);
            }
            if fails_now {
                v[i] = 0.0;
            }
            d[i] = if effects.backlash == 0.0 {
                motor[i]
            } else {
                let half = 0.5 * effects.backlash;
                d[i].clamp(motor[i] - half, motor[i] + half)
            };
        }
        if let Some(before) = before {
            for i in (0..d.len()).filter(|&i| failed_now(i)) {
                let mates = &self.mates[i];
                if mates.is_empty() {
                    continue;
                }
                let mean =
                    mates.iter().map(|&j| d[j] - before[j]).sum::<f64>() / mates.len() as f64;
                d[i] += slip * mean;
                motor[i] += slip * mean;
            }
        }
    }

    fn sample_encoders(&mut self) {
        let sigma = self.config.encoder_noise;
        let q = self.config.encoder_step;
        for i in 0..self.d.len() {
            let mut reading = self.motor[i];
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
        let compliant = self.config.effects.compliant();
        let growing = !self.config.effects.bowing_growth.is_empty();
        let mut d = self.d.clone();
        let mut motor = self.motor.clone();
        let mut v = self.v.clone();
        let mut x = self.x.clone();
        let mut wear = self.wear.clone();
        let mut tube_prev = self.tube_lengths_of(&d);
        let failed_at = |s: usize, e: PlantError| match e {
            PlantError::Model(ModelError::NoRealisation { reason })
            | PlantError::NoRealisation { reason, .. } => PlantError::NoRealisation {
                time: self.time + (s + 1) as f64 * h,
                substep: s + 1,
                reason,
            },
            other => other,
        };
        for s in 0..n {
            let t = self.time + s as f64 * h;
            self.advance_rollers(roller_velocity, t, h, &mut motor, &mut d, &mut v);
            let tube = self.tube_lengths_of(&d);
            let mut lengths = if growing {
                wear += (&tube - &tube_prev).abs();
                tube.component_mul(&self.bow_at(&wear))
            } else {
                tube.component_mul(&self.bow)
            };
            if compliant {
                lengths += self.deflection(&x, &tube).map_err(|e| failed_at(s, e))?;
            }
            tube_prev = tube;
            x = realise_pose(&self.truss, &lengths, &x, &self.realise)
                .map_err(|e| failed_at(s, PlantError::Model(e)))?;
        }
        self.d = d;
        self.motor = motor;
        self.v = v;
        self.x = x;
        self.wear = wear;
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

/// The pose at `lengths` from `start`: the exact realisation ([`Truss::realise_with`]), or on
/// an over-braced truss, where the lengths its rollers set are in general not all realisable,
/// the least-squares one ([`Truss::realise_least_squares`]: an elastic truss with equally
/// stiff edges; docs/conventions.md §6).
fn realise_pose(
    truss: &Truss,
    lengths: &DVector<f64>,
    start: &DVector<f64>,
    options: &RealiseOptions,
) -> Result<DVector<f64>, truss_model::ModelError> {
    if truss.is_over_braced() {
        truss.realise_least_squares(lengths, start)
    } else {
        truss.realise_with(lengths, start, options)
    }
}
