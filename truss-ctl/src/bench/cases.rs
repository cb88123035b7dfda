//! Fixed step problems to time: the nominal pose, and a pose near the rigidity boundary where
//! the DTCBF is active at the solution.
//!
//! **Near-boundary poses** follow the conformance suite's recipe (`solvers::conformance`,
//! `build_scenario` with `near_boundary`): move the rollers along a direction d of roller
//! space (failed rollers stay still), realise the lengths L₀ + Bᵀ(s·d) exactly, and bisect on
//! the scale s until σ_crit = [`NEAR_BOUNDARY_MARGIN`]·σ_min. The commanded target velocity
//! continues the motion that led there (the finite-difference direction of the target along
//! d, at the default target speed), so the step pushes on the boundary. A candidate is accepted
//! only when the barrier is *active*: the barrier-free step (the same problem without the
//! DTCBF, solved exactly by the KKT oracle) violates h(x⁺) ≥ (1 − α)h(x_k), and the
//! reference backend's solution has slack h(x⁺) − (1 − α)h(x_k) within
//! [`ACTIVE_SLACK`] of 0. Directions are drawn from a seeded generator, so the case is the
//! same on every run.

use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;
use solvers::truss_opt::{defaults, Barrier, KktOracle, NlpSolver, OptError, Problem, StepInput};
use truss_model::Truss;

use super::BenchError;
use crate::control::controller::{build_problem, ControllerConfig};
use crate::control::path::SquarePath;

/// σ_crit of a near-boundary pose, as a multiple of σ_min.
pub const NEAR_BOUNDARY_MARGIN: f64 = 1.2;
/// Largest barrier slack (h(x⁺) − (1 − α)h(x_k), 1) for which the barrier counts as active.
pub const ACTIVE_SLACK: f64 = 1e-6;
/// Roller-space directions tried before giving up on a near-boundary pose.
const MAX_DIRECTIONS: usize = 64;
/// Seed of the direction generator.
const SEED: u64 = 7;

/// Which kind of pose a case is at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseKind {
    /// The truss's nominal pose.
    Nominal,
    /// σ_crit = 1.2 σ_min with the barrier active at the solution.
    NearBoundary,
}

impl PoseKind {
    /// "nominal" or "near-boundary".
    pub fn as_str(self) -> &'static str {
        match self {
            PoseKind::Nominal => "nominal",
            PoseKind::NearBoundary => "near-boundary",
        }
    }
}

/// One fixed step problem: pose, commanded target velocity and failure set.
#[derive(Debug, Clone, PartialEq)]
pub struct StepCase {
    /// Kind of pose.
    pub pose: PoseKind,
    /// Failed rollers (0-based), entered into A_broken.
    pub failures: Vec<usize>,
    /// Pose x_k (D·N, m).
    pub x: DVector<f64>,
    /// Target-vertex velocity b_move (D, m/s).
    pub velocity: DVector<f64>,
    /// σ_crit(x_k).
    pub sigma_crit: f64,
}

impl StepCase {
    /// "nominal", "near-boundary", "nominal R1 broken", …
    pub fn label(&self) -> String {
        if self.failures.is_empty() {
            self.pose.as_str().to_string()
        } else {
            format!(
                "{} {} broken",
                self.pose.as_str(),
                Truss::failure_set_label(&self.failures)
            )
        }
    }

    /// The step input at period `dt` (s).
    pub fn input(&self, dt: f64) -> StepInput {
        StepInput {
            x: self.x.clone(),
            dt,
            target_velocity: self.velocity.clone(),
        }
    }

    /// The controller's problem for this case, assembled.
    pub fn problem<'a>(
        &self,
        truss: &'a Truss,
        config: &ControllerConfig,
    ) -> Result<Problem<'a>, OptError> {
        let mut p = build_problem(truss, config, &self.failures)?;
        p.set_state(&self.input(config.dt))?;
        Ok(p)
    }
}

/// The barrier the controller configuration describes (Euler or kinematic prediction).
pub fn barrier_of(config: &ControllerConfig) -> Result<Barrier, OptError> {
    Ok(Barrier::new(config.sigma_min, config.alpha)?.with_prediction(config.prediction))
}

/// Barrier slack h(x⁺) − (1 − α)h(x_k) of the step `xdot` of an assembled problem (1;
/// ≥ 0 when the DTCBF holds, ≈ 0 when it is active). No realisable x⁺ counts as −∞.
pub fn barrier_slack(
    problem: &Problem,
    barrier: &Barrier,
    xdot: &DVector<f64>,
) -> Result<f64, OptError> {
    let ctx = problem.context()?;
    let bound = (1.0 - barrier.alpha()) * barrier.h_now(ctx)?;
    match barrier.h_next(ctx, xdot) {
        Ok(h) => Ok(h - bound),
        Err(OptError::Model(_)) => Ok(f64::NEG_INFINITY),
        Err(e) => Err(e),
    }
}

/// The nominal-pose case: the target heads for the square path's first corner at the default
/// target speed (the first step of a square-path run).
pub fn nominal_case(truss: &Truss, failures: &[usize]) -> Result<StepCase, BenchError> {
    let x = truss.nominal_pose().clone();
    let centre = truss.target_position(&x);
    let square = SquarePath::centred(&centre, 0.45);
    let towards = square
        .corners
        .first()
        .map(|c| c - &centre)
        .unwrap_or_else(|| DVector::zeros(truss.dim()));
    Ok(StepCase {
        pose: PoseKind::Nominal,
        failures: failures.to_vec(),
        sigma_crit: truss.sigma_crit(&x)?,
        velocity: at_speed(towards, truss.dim()),
        x,
    })
}

fn at_speed(v: DVector<f64>, dim: usize) -> DVector<f64> {
    let norm = v.norm();
    if norm > 0.0 && norm.is_finite() {
        v * (defaults::TARGET_SPEED_MAX / norm)
    } else {
        let mut e = DVector::zeros(dim);
        e[0] = defaults::TARGET_SPEED_MAX;
        e
    }
}

/// A near-boundary case for `failures` on which the barrier is active at the solution of
/// `reference` (module documentation). Errors when no direction among the first 64 gives one.
pub fn near_boundary_case(
    truss: &Truss,
    failures: &[usize],
    config: &ControllerConfig,
    reference: &mut dyn NlpSolver,
) -> Result<StepCase, BenchError> {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let m = truss.num_rollers();
    let barrier = barrier_of(config)?;
    let target = NEAR_BOUNDARY_MARGIN * config.sigma_min;
    let mut free = config.clone();
    free.barrier = false;
    for _ in 0..MAX_DIRECTIONS {
        let mut dir: DVector<f64> = DVector::from_fn(m, |i, _| {
            if failures.contains(&i) {
                0.0
            } else {
                StandardNormal.sample(&mut rng)
            }
        });
        let norm = dir.norm();
        // Also skips a NaN norm.
        if norm.is_nan() || norm <= 1e-6 {
            continue;
        }
        dir /= norm;
        let Some((x, s)) = truss.pose_at_margin(&dir, target, 0.02) else {
            continue;
        };
        let Ok(ahead) = truss.pose_at_rollers(&(&dir * (s + 1e-3))) else {
            continue;
        };
        let velocity = at_speed(
            truss.target_position(&ahead) - truss.target_position(&x),
            truss.dim(),
        );
        let Ok(sigma_crit) = truss.sigma_crit(&x) else {
            continue;
        };
        let case = StepCase {
            pose: PoseKind::NearBoundary,
            failures: failures.to_vec(),
            x,
            velocity,
            sigma_crit,
        };
        let (Ok(with), Ok(without)) = (case.problem(truss, config), case.problem(truss, &free))
        else {
            continue;
        };
        let relaxed = KktOracle::new().solve(&without, None)?;
        if !relaxed.status.is_solved() {
            continue;
        }
        // The barrier binds: the barrier-free optimum would break it.
        if barrier_slack(&with, &barrier, &relaxed.xdot)? > -ACTIVE_SLACK {
            continue;
        }
        let sol = reference.solve(&with, None)?;
        if sol.status.is_solved()
            && barrier_slack(&with, &barrier, &sol.xdot)?.abs() <= ACTIVE_SLACK
        {
            return Ok(case);
        }
    }
    Err(BenchError::NoNearBoundaryPose {
        truss: truss.name().to_string(),
        failures: Truss::failure_set_label(failures),
    })
}
