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
//!
//! **Large trusses.** On a long strip the σ_crit mode is spread over the whole truss, and one
//! step of the target moves σ_crit by far less than α·0.2·σ_min, so no pose at the fixed
//! margin 1.2 makes the barrier bind (strip-101: none among 64 directions). Then the margin is
//! chosen *relative to the pose* instead ([`relative_margin_case`]): at a pose x (the nominal
//! one, then poses along seeded roller directions) and a commanded heading, the barrier-free
//! step lowers σ_crit by δ = σ_crit(x) − σ_crit(x⁺) > 0; with
//! h = σ_crit(x) − σ_min ≤ δ/(2α) the DTCBF asks σ_crit(x⁺) ≥ σ_crit(x) − α·h ≥ σ_crit(x) − δ/2,
//! which the barrier-free step misses by at least δ/2. The case carries its own σ_min
//! ([`StepCase::sigma_min`]); it is accepted by the same two checks as above. When neither
//! recipe gives a case, the near-boundary problem is reported as not applicable with the
//! reason ([`NearBoundary::NotApplicable`]) instead of failing the whole benchmark.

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
/// Poses tried by the relative-margin recipe: the nominal one, then this many more along
/// seeded roller directions.
const RELATIVE_POSES: usize = 4;
/// Commanded headings tried at each pose by the relative-margin recipe.
const RELATIVE_HEADINGS: usize = 8;
/// Smallest σ_crit drop δ of the barrier-free step the relative-margin recipe uses, in units
/// of [`ACTIVE_SLACK`]: the barrier-free step then misses the DTCBF by δ/2 ≥ 4·ACTIVE_SLACK,
/// well clear of the activity tolerance.
const MIN_DROP: f64 = 8.0 * ACTIVE_SLACK;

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

/// The label of a case at `pose` with `failures` (0-based): "nominal", "near-boundary R1
/// broken", …
pub fn case_label(pose: PoseKind, failures: &[usize]) -> String {
    if failures.is_empty() {
        pose.as_str().to_string()
    } else {
        format!(
            "{} {} broken",
            pose.as_str(),
            Truss::failure_set_label(failures)
        )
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
    /// σ_min of this case when it is not the controller's (a relative-margin near-boundary
    /// case, module documentation); None: the controller's.
    pub sigma_min: Option<f64>,
}

impl StepCase {
    /// "nominal", "near-boundary", "nominal R1 broken", …
    pub fn label(&self) -> String {
        case_label(self.pose, &self.failures)
    }

    /// The step input at period `dt` (s).
    pub fn input(&self, dt: f64) -> StepInput {
        StepInput {
            x: self.x.clone(),
            dt,
            target_velocity: self.velocity.clone(),
        }
    }

    /// The controller configuration of this case: `config` with the case's σ_min, if it
    /// has one.
    pub fn controller(&self, config: &ControllerConfig) -> ControllerConfig {
        let mut c = config.clone();
        if let Some(s) = self.sigma_min {
            c.sigma_min = s;
        }
        c
    }

    /// The controller's problem for this case, assembled (with the case's σ_min, if any).
    pub fn problem<'a>(
        &self,
        truss: &'a Truss,
        config: &ControllerConfig,
    ) -> Result<Problem<'a>, OptError> {
        let mut p = build_problem(truss, &self.controller(config), &self.failures)?;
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
        sigma_min: None,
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

/// The outcome of the near-boundary search.
#[derive(Debug, Clone, PartialEq)]
pub enum NearBoundary {
    /// A case with the barrier active at the reference solution.
    Found(StepCase),
    /// No such case was found; why, in one sentence.
    NotApplicable(String),
}

/// A near-boundary case for `failures` on which the barrier is active at the solution of
/// `reference` (module documentation): at the fixed margin σ_crit = 1.2·σ_min first, then with
/// a relative margin; [`NearBoundary::NotApplicable`] when neither gives one.
pub fn find_near_boundary_case(
    truss: &Truss,
    failures: &[usize],
    config: &ControllerConfig,
    reference: &mut dyn NlpSolver,
) -> Result<NearBoundary, BenchError> {
    if let Some(case) = fixed_margin_case(truss, failures, config, reference)? {
        return Ok(NearBoundary::Found(case));
    }
    if let Some(case) = relative_margin_case(truss, failures, config, reference)? {
        return Ok(NearBoundary::Found(case));
    }
    Ok(NearBoundary::NotApplicable(format!(
        "no pose with an active barrier: none of {MAX_DIRECTIONS} roller directions at \
         σ_crit = {NEAR_BOUNDARY_MARGIN}·σ_min, and no barrier-free step among \
         {RELATIVE_HEADINGS} headings at {} poses lowers σ_crit by more than {MIN_DROP:.0e}",
        RELATIVE_POSES + 1
    )))
}

/// A near-boundary case for `failures` (see [`find_near_boundary_case`]). Errors with
/// [`BenchError::NoNearBoundaryPose`] when there is none.
pub fn near_boundary_case(
    truss: &Truss,
    failures: &[usize],
    config: &ControllerConfig,
    reference: &mut dyn NlpSolver,
) -> Result<StepCase, BenchError> {
    match find_near_boundary_case(truss, failures, config, reference)? {
        NearBoundary::Found(case) => Ok(case),
        NearBoundary::NotApplicable(_) => Err(BenchError::NoNearBoundaryPose {
            truss: truss.name().to_string(),
            failures: Truss::failure_set_label(failures),
        }),
    }
}

/// A unit roller direction from `rng`, zero on the failed rollers (None when degenerate).
fn roller_direction(rng: &mut ChaCha8Rng, m: usize, failures: &[usize]) -> Option<DVector<f64>> {
    let dir: DVector<f64> = DVector::from_fn(m, |i, _| {
        if failures.contains(&i) {
            0.0
        } else {
            StandardNormal.sample(rng)
        }
    });
    let norm = dir.norm();
    // Also rejects a NaN norm.
    (norm > 1e-6).then(|| dir / norm)
}

/// Whether `case` is a near-boundary case: the barrier-free optimum (KKT oracle) breaks the
/// DTCBF by more than [`ACTIVE_SLACK`] and `reference` solves with the barrier active.
fn barrier_binds(
    truss: &Truss,
    case: &StepCase,
    config: &ControllerConfig,
    reference: &mut dyn NlpSolver,
) -> Result<bool, BenchError> {
    let own = case.controller(config);
    let barrier = barrier_of(&own)?;
    let mut free = own.clone();
    free.barrier = false;
    let (Ok(with), Ok(without)) = (case.problem(truss, &own), case.problem(truss, &free)) else {
        return Ok(false);
    };
    binds(&with, &without, &barrier, reference)
}

/// Given the same step assembled with (`with`) and without (`without`) `barrier`: whether
/// the barrier-free optimum (KKT oracle) breaks the DTCBF by more than [`ACTIVE_SLACK`] and
/// `reference` solves `with` with the barrier active (|slack| ≤ [`ACTIVE_SLACK`]).
pub(crate) fn binds(
    with: &Problem,
    without: &Problem,
    barrier: &Barrier,
    reference: &mut dyn NlpSolver,
) -> Result<bool, BenchError> {
    let relaxed = KktOracle::new().solve(without, None)?;
    if !relaxed.status.is_solved() || barrier_slack(with, barrier, &relaxed.xdot)? > -ACTIVE_SLACK {
        return Ok(false);
    }
    let sol = reference.solve(with, None)?;
    Ok(sol.status.is_solved() && barrier_slack(with, barrier, &sol.xdot)?.abs() <= ACTIVE_SLACK)
}

/// The fixed-margin recipe: σ_crit = 1.2·σ_min along seeded roller directions.
fn fixed_margin_case(
    truss: &Truss,
    failures: &[usize],
    config: &ControllerConfig,
    reference: &mut dyn NlpSolver,
) -> Result<Option<StepCase>, BenchError> {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let m = truss.num_rollers();
    let target = NEAR_BOUNDARY_MARGIN * config.sigma_min;
    for _ in 0..MAX_DIRECTIONS {
        let Some(dir) = roller_direction(&mut rng, m, failures) else {
            continue;
        };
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
            sigma_min: None,
        };
        if barrier_binds(truss, &case, config, reference)? {
            return Ok(Some(case));
        }
    }
    Ok(None)
}

/// The relative-margin recipe (module documentation): σ_min = σ_crit(x) − h with
/// h = min(δ/(2α), σ_crit(x)/6), δ the σ_crit drop of the barrier-free step. h ≤ σ_crit/6 keeps
/// σ_crit(x) ≥ 1.2·σ_min, the fixed recipe's margin, when δ allows it.
pub fn relative_margin_case(
    truss: &Truss,
    failures: &[usize],
    config: &ControllerConfig,
    reference: &mut dyn NlpSolver,
) -> Result<Option<StepCase>, BenchError> {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED.wrapping_add(1));
    let m = truss.num_rollers();
    let dim = truss.dim();
    let alpha = config.alpha;
    let mut free = config.clone();
    free.barrier = false;
    let mut poses = vec![truss.nominal_pose().clone()];
    for _ in 0..RELATIVE_POSES {
        let Some(dir) = roller_direction(&mut rng, m, failures) else {
            continue;
        };
        // A few centimetres of roller travel: away from the nominal pose's symmetry, inside
        // the roller limits.
        if let Ok(x) = truss.pose_at_rollers(&(&dir * 0.05)) {
            poses.push(x);
        }
    }
    for x in poses {
        let Ok(sigma) = truss.sigma_crit(&x) else {
            continue;
        };
        for k in 0..RELATIVE_HEADINGS {
            let heading: DVector<f64> = if k == 0 {
                nominal_case(truss, failures)?.velocity
            } else {
                DVector::from_fn(dim, |_, _| StandardNormal.sample(&mut rng))
            };
            let mut case = StepCase {
                pose: PoseKind::NearBoundary,
                failures: failures.to_vec(),
                x: x.clone(),
                velocity: at_speed(heading, dim),
                sigma_crit: sigma,
                sigma_min: None,
            };
            // σ_crit drop of the barrier-free step, through the controller's own barrier
            // prediction: slack = σ⁺ − (1 − α)σ − α·σ_min, so δ = σ − σ⁺ = α(σ − σ_min) − slack.
            let (Ok(with), Ok(without)) = (case.problem(truss, config), case.problem(truss, &free))
            else {
                continue;
            };
            let relaxed = KktOracle::new().solve(&without, None)?;
            if !relaxed.status.is_solved() {
                continue;
            }
            let barrier = barrier_of(config)?;
            let slack = barrier_slack(&with, &barrier, &relaxed.xdot)?;
            if !slack.is_finite() {
                continue;
            }
            let drop = alpha * (sigma - config.sigma_min) - slack;
            if drop.is_nan() || drop < MIN_DROP {
                continue;
            }
            let h = (drop / (2.0 * alpha)).min(sigma / 6.0);
            case.sigma_min = Some(sigma - h);
            if barrier_binds(truss, &case, config, reference)? {
                return Ok(Some(case));
            }
        }
    }
    Ok(None)
}
