//! State estimators (docs/conventions.md §3, paper §III-F): the controller's belief x̂ about the joint
//! positions, updated once per control period.
//!
//! - [`OpenLoopEstimator`], the scheme of Usevitch et al.: x̂ ← x̂ + Δt ẋ*, integrating the
//!   commanded joint velocity and ignoring the encoders. It inherits every plant error
//!   (failure, slow rollers, lag) and, being an Euler step in x, does not keep tube perimeters:
//!   near the rigidity boundary they drift far from the true ones (docs/conventions.md §6: 3.0 m to over
//!   7 m in 180 steps).
//! - [`ForwardKinematicsEstimator`], the paper's closed loop: roller velocities from encoder
//!   differences ḋ̂_k = (e_k − e_{k−1})/Δt, optionally averaged over the last w periods, mapped
//!   through the forward kinematics ẋ = J(x) ḋ (paper Eq. 8) and integrated over the period in
//!   n fixed substeps of h = Δt/n (forward Euler x̂ ← x̂ + h J(x̂) ḋ̂, or classical RK4).
//!
//! Both take the same inputs each period — the commanded ẋ* that was applied and the encoder
//! readings at its end — so a control loop can swap them behind `Box<dyn Estimator>`.

use std::collections::VecDeque;

use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use thiserror::Error;
use truss_model::{Jacobian, ModelError, Truss};

/// Why an estimator could not be built, reset or updated. On error its state is unchanged.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum EstimatorError {
    /// A vector has the wrong length.
    #[error("{what} has {got} entries, expected {expected}")]
    SizeMismatch {
        /// What was passed.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A vector entry is NaN or infinite.
    #[error("{what} entry {index} is not finite")]
    NonFinite {
        /// What was passed.
        what: &'static str,
        /// 0-based index of the bad entry.
        index: usize,
    },
    /// The period is not a finite positive number of seconds.
    #[error("period dt = {dt} s must be finite and positive")]
    InvalidPeriod {
        /// The period given (s).
        dt: f64,
    },
    /// A configuration field is out of range.
    #[error("estimator configuration {field}: {reason}")]
    InvalidConfig {
        /// Field name as in [`ForwardKinematicsConfig`].
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// [R(x̂); A_fixed] is singular at the estimate, so J(x̂) does not exist.
    #[error("J(x̂) is singular at substep {substep} (smallest singular value of [R; A_fixed] {sigma:.3e}): the estimate has lost rigidity")]
    SingularJacobian {
        /// 1-based substep within the period at which J was needed.
        substep: usize,
        /// Smallest singular value of [R; A_fixed].
        sigma: f64,
    },
    /// Any other model failure at the estimate (zero-length edge, infeasible offset model).
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// A state estimator updated once per control period.
///
/// Object safe. Inputs are validated on every call (sizes, finiteness, dt > 0) even by an
/// estimator that ignores them, so swapping estimators never hides a wiring bug.
pub trait Estimator {
    /// Restart from the known pose `x0` (D·N, m) with the encoders reading `encoders0`
    /// (m, one per active roller) at that pose; any filter history is cleared.
    fn reset(&mut self, x0: &DVector<f64>, encoders0: &DVector<f64>) -> Result<(), EstimatorError>;

    /// Advance over one period of `dt` (s), during which the controller commanded the joint
    /// velocity `commanded_xdot` (ẋ*, D·N, m/s), ending with the readings `encoders` (m).
    /// Returns the new estimate x̂ (D·N, m).
    fn update(
        &mut self,
        commanded_xdot: &DVector<f64>,
        encoders: &DVector<f64>,
        dt: f64,
    ) -> Result<&DVector<f64>, EstimatorError>;

    /// Current estimate x̂ (D·N, m).
    fn estimate(&self) -> &DVector<f64>;
}

fn check_vector(
    what: &'static str,
    v: &DVector<f64>,
    expected: usize,
) -> Result<(), EstimatorError> {
    if v.len() != expected {
        return Err(EstimatorError::SizeMismatch {
            what,
            expected,
            got: v.len(),
        });
    }
    match v.iter().position(|a| !a.is_finite()) {
        Some(index) => Err(EstimatorError::NonFinite { what, index }),
        None => Ok(()),
    }
}

fn check_period(dt: f64) -> Result<(), EstimatorError> {
    if dt.is_finite() && dt > 0.0 {
        Ok(())
    } else {
        Err(EstimatorError::InvalidPeriod { dt })
    }
}

/// Sizes of a truss's pose and roller vectors, checked by both estimators.
#[derive(Debug, Clone, Copy)]
struct Shape {
    coords: usize,
    rollers: usize,
}

impl Shape {
    fn of(truss: &Truss) -> Self {
        Self {
            coords: truss.num_coords(),
            rollers: truss.num_rollers(),
        }
    }

    fn check(
        &self,
        xdot_or_pose: (&'static str, &DVector<f64>),
        encoders: &DVector<f64>,
    ) -> Result<(), EstimatorError> {
        check_vector(xdot_or_pose.0, xdot_or_pose.1, self.coords)?;
        check_vector("encoder readings", encoders, self.rollers)
    }
}

/// The open-loop estimator x̂_{k+1} = x̂_k + Δt ẋ*_k (Usevitch et al.): encoders are
/// checked for size but not used.
///
/// Known property of the scheme (docs/conventions.md §6): an Euler step in x does not keep tube perimeters,
/// and nothing corrects a roller that moved differently from its command, so x̂ drifts from the
/// truth without bound.
#[derive(Debug, Clone)]
pub struct OpenLoopEstimator {
    shape: Shape,
    x: DVector<f64>,
}

impl OpenLoopEstimator {
    /// Start at the nominal pose of `truss`.
    pub fn new(truss: &Truss) -> Self {
        Self {
            shape: Shape::of(truss),
            x: truss.nominal_pose().clone(),
        }
    }
}

impl Estimator for OpenLoopEstimator {
    fn reset(&mut self, x0: &DVector<f64>, encoders0: &DVector<f64>) -> Result<(), EstimatorError> {
        self.shape.check(("initial pose x0", x0), encoders0)?;
        self.x.copy_from(x0);
        Ok(())
    }

    fn update(
        &mut self,
        commanded_xdot: &DVector<f64>,
        encoders: &DVector<f64>,
        dt: f64,
    ) -> Result<&DVector<f64>, EstimatorError> {
        self.shape
            .check(("commanded velocity ẋ*", commanded_xdot), encoders)?;
        check_period(dt)?;
        self.x.axpy(dt, commanded_xdot, 1.0);
        Ok(&self.x)
    }

    fn estimate(&self) -> &DVector<f64> {
        &self.x
    }
}

/// Integration scheme of [`ForwardKinematicsEstimator`] over each substep.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Integrator {
    /// Forward Euler x̂ ← x̂ + h J(x̂) ḋ̂ (the paper's choice): one J per substep, error O(h).
    #[default]
    Euler,
    /// Exact forward kinematics in length space: the estimate's lengths advance by
    /// Bᵀ ḋ̂ Δt (tube lengths under the offset model) and the pose is realised from them by
    /// Newton ([`Truss::realise`]); no integration error and no perimeter drift, whatever the
    /// substeps (which it ignores).
    Realise,
    /// Classical fourth-order Runge–Kutta on ẋ = J(x) ḋ̂: four J per substep, error O(h⁴).
    Rk4,
}

/// Configuration of a [`ForwardKinematicsEstimator`]; every field has a default
/// (`#[serde(default)]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ForwardKinematicsConfig {
    /// Fixed integration substeps n per period, ≥ 1. Default 10.
    pub substeps: usize,
    /// Integration scheme. Default [`Integrator::Euler`].
    pub integrator: Integrator,
    /// Moving-average window w (periods) of the roller-velocity estimate, ≥ 1. Default 1
    /// (raw encoder differences). With w > 1 the average runs over the last min(k, w)
    /// differences since the reset, so a constant velocity is estimated without lag from the
    /// first period; when the velocity changes the estimate lags by about (w − 1)/2 periods.
    pub window: usize,
    /// Offset model: `Some(r)` replaces J by the offset Jacobian J_r(x̂)
    /// ([`Truss::offset_jacobian`]) with rollers inset r (m, ≥ 0) from the joint centres;
    /// `None` (default) uses the simplified model J(x̂) ([`Truss::jacobian`]).
    pub roller_offset: Option<f64>,
}

impl Default for ForwardKinematicsConfig {
    fn default() -> Self {
        Self {
            substeps: 10,
            integrator: Integrator::Euler,
            window: 1,
            roller_offset: None,
        }
    }
}

/// The paper's forward-kinematics estimator (§III-F, Fig. 3): encoder differences →
/// ḋ̂ (optionally moving-averaged) → ẋ̂ = J(x̂) ḋ̂ → fixed-substep integration.
///
/// Encoder noise n_k: with w = 1 the velocity estimates telescope (Σ Δt ḋ̂ = e_k − e_0), so
/// noise does not accumulate in x̂; the position error it causes stays about J·(n_k − n_0).
/// A window w > 1 divides the noise of ḋ̂ and of the period-to-period increments of x̂ by
/// about w, but not the position error: the lag-free start (averaging the min(k, w)
/// differences available) weights the noise of the first readings by up to
/// H_w = 1 + 1/2 + … + 1/w. With σ = 1 mm and w = 8 the RMS position error over a run was
/// 1.2–2× that of w = 1 (tests/estimator.rs). Filter for a smooth velocity, not for a
/// more accurate pose.
#[derive(Debug, Clone)]
pub struct ForwardKinematicsEstimator {
    truss: Truss,
    config: ForwardKinematicsConfig,
    x: DVector<f64>,
    last_encoders: DVector<f64>,
    /// The last min(k, w) raw velocity estimates, oldest first.
    history: VecDeque<DVector<f64>>,
    ddot: DVector<f64>,
}

impl ForwardKinematicsEstimator {
    /// An estimator of `truss` at its nominal pose with encoders reading zero there.
    pub fn new(truss: &Truss, config: ForwardKinematicsConfig) -> Result<Self, EstimatorError> {
        if config.substeps == 0 {
            return Err(EstimatorError::InvalidConfig {
                field: "substeps",
                reason: "must be at least 1".into(),
            });
        }
        if config.window == 0 {
            return Err(EstimatorError::InvalidConfig {
                field: "window",
                reason: "must be at least 1".into(),
            });
        }
        if let Some(r) = config.roller_offset {
            if !(r.is_finite() && r >= 0.0) {
                return Err(EstimatorError::InvalidConfig {
                    field: "roller_offset",
                    reason: format!("{r} m must be finite and ≥ 0"),
                });
            }
        }
        let m = truss.num_rollers();
        Ok(Self {
            truss: truss.clone(),
            config,
            x: truss.nominal_pose().clone(),
            last_encoders: DVector::zeros(m),
            history: VecDeque::with_capacity(config.window),
            ddot: DVector::zeros(m),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ForwardKinematicsConfig {
        &self.config
    }

    /// The roller-velocity estimate ḋ̂ used by the last update (m/s, one per active roller;
    /// zero after a reset).
    pub fn roller_velocity_estimate(&self) -> &DVector<f64> {
        &self.ddot
    }

    /// ẋ = J(x) ḋ̂ (D·N, m/s), with J from the configured model.
    fn xdot(
        &self,
        x: &DVector<f64>,
        ddot: &DVector<f64>,
        substep: usize,
    ) -> Result<DVector<f64>, EstimatorError> {
        let jacobian: Result<Jacobian, ModelError> = match self.config.roller_offset {
            None => self.truss.jacobian(x),
            Some(r) => self.truss.offset_jacobian(x, r),
        };
        match jacobian {
            Ok(j) => Ok(j.matrix * ddot),
            Err(ModelError::SingularPose { sigma }) => {
                Err(EstimatorError::SingularJacobian { substep, sigma })
            }
            Err(e) => Err(e.into()),
        }
    }

    /// [`Integrator::Realise`]: advance the lengths by Bᵀ ḋ̂ Δt and realise them (in the
    /// least-squares sense on an over-braced truss, docs/conventions.md §6; exactly otherwise).
    fn realise_step(
        &self,
        x: &DVector<f64>,
        ddot: &DVector<f64>,
        dt: f64,
    ) -> Result<DVector<f64>, EstimatorError> {
        let t = &self.truss;
        let step = t.roller_matrix() * ddot * dt;
        let joint = t.edge_lengths(x)?;
        let lengths = match self.config.roller_offset {
            None => joint + step,
            Some(r) => t.joint_lengths_from_tubes(&(t.tube_lengths(&joint, r)? + step), r)?,
        };
        Ok(t.realise_least_squares(&lengths, x)?)
    }

    /// Integrate ẋ = J(x) ḋ̂ from `x` over `dt` in the configured substeps.
    fn integrate(
        &self,
        mut x: DVector<f64>,
        ddot: &DVector<f64>,
        dt: f64,
    ) -> Result<DVector<f64>, EstimatorError> {
        if self.config.integrator == Integrator::Realise {
            return self.realise_step(&x, ddot, dt);
        }
        let n = self.config.substeps;
        let h = dt / n as f64;
        for s in 1..=n {
            match self.config.integrator {
                Integrator::Euler => {
                    let k1 = self.xdot(&x, ddot, s)?;
                    x.axpy(h, &k1, 1.0);
                }
                Integrator::Realise => return self.realise_step(&x, ddot, dt),
                Integrator::Rk4 => {
                    let k1 = self.xdot(&x, ddot, s)?;
                    let k2 = self.xdot(&(&x + &k1 * (0.5 * h)), ddot, s)?;
                    let k3 = self.xdot(&(&x + &k2 * (0.5 * h)), ddot, s)?;
                    let k4 = self.xdot(&(&x + &k3 * h), ddot, s)?;
                    x += (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
                }
            }
        }
        Ok(x)
    }
}

impl Estimator for ForwardKinematicsEstimator {
    fn reset(&mut self, x0: &DVector<f64>, encoders0: &DVector<f64>) -> Result<(), EstimatorError> {
        Shape::of(&self.truss).check(("initial pose x0", x0), encoders0)?;
        self.x.copy_from(x0);
        self.last_encoders.copy_from(encoders0);
        self.history.clear();
        self.ddot.fill(0.0);
        Ok(())
    }

    /// ḋ̂ from the encoder difference (averaged over the window), then `substeps` steps of
    /// the configured integrator; `commanded_xdot` is checked for size but not used.
    fn update(
        &mut self,
        commanded_xdot: &DVector<f64>,
        encoders: &DVector<f64>,
        dt: f64,
    ) -> Result<&DVector<f64>, EstimatorError> {
        Shape::of(&self.truss).check(("commanded velocity ẋ*", commanded_xdot), encoders)?;
        check_period(dt)?;
        let raw = (encoders - &self.last_encoders) / dt;
        let mut history = self.history.clone();
        history.push_back(raw);
        if history.len() > self.config.window {
            history.pop_front();
        }
        let mut ddot = DVector::zeros(encoders.len());
        for r in &history {
            ddot += r;
        }
        ddot /= history.len() as f64;
        let x = self.integrate(self.x.clone(), &ddot, dt)?;
        self.x = x;
        self.history = history;
        self.last_encoders.copy_from(encoders);
        self.ddot = ddot;
        Ok(&self.x)
    }

    fn estimate(&self) -> &DVector<f64> {
        &self.x
    }
}
