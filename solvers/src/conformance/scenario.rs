//! The scenarios the suite draws: random trusses, poses reached by driving the truss along a
//! random admissible motion (so that every family, over-braced lattices included, realises),
//! random target velocities, failure sets of uniformly drawn size, and poses at the rigidity
//! boundary with a velocity chosen so that the barrier binds (at least a third of the cases).

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use truss_model::Truss;
use truss_opt::{
    defaults, Barrier, BrokenRollers, KktOracle, LoopClosure, Motion, NlpSolver, Prediction,
    Problem, RigidBody, Status, StepInput,
};

/// The trusses the suite draws from: both presets and small members of each generator
/// family (kept small so the suite runs in CI).
pub const TRUSSES: [&str; 5] = [
    "testbed-2d",
    "octahedron-3d",
    "strip-5",
    "lattice-3",
    "octahedron-chain-2",
];

/// Probability that a drawn case asks for a barrier-active step (pose at the rigidity
/// boundary, velocity chosen so that the barrier-free optimum would break the bound). About
/// nine in ten of these draws find no binding step and are redrawn, so the share of
/// barrier-active cases among those accepted is far below this weight (0.26 at 0.7 with the
/// default seed, 0.4 expected at 0.85; at least 1/3 is asserted). Until the lattices'
/// kinematic prediction became a least-squares realisation (docs/conventions.md §6), every
/// lattice draw counted as barrier-active (its prediction had no pose), which hid this.
pub const ACTIVE_WEIGHT: f64 = 0.85;

/// One generated control step.
#[derive(Clone)]
pub struct Scenario {
    /// Truss name (see [`TRUSSES`]).
    pub truss_name: String,
    /// The truss.
    pub truss: Truss,
    /// Pose x_k (reached from the nominal pose by exact realisation of admissible motion).
    pub x: DVector<f64>,
    /// Target velocity b_move (m/s).
    pub velocity: DVector<f64>,
    /// Failure set (0-based, sorted).
    pub failed: Vec<usize>,
    /// Whether the pose was pushed to the rigidity boundary (σ_crit ∈ [1, 1.6]·σ_min).
    pub near_boundary: bool,
    /// Whether the barrier binds: the barrier-free optimum (exact KKT oracle) breaks the
    /// bound under the kinematic prediction, so every solution has the barrier active.
    pub barrier_active: bool,
}

impl std::fmt::Debug for Scenario {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scenario")
            .field("truss", &self.truss_name)
            .field("x", &self.x.as_slice())
            .field("velocity", &self.velocity.as_slice())
            .field("failed", &self.failed)
            .field("near_boundary", &self.near_boundary)
            .field("barrier_active", &self.barrier_active)
            .finish()
    }
}

/// The paper's pieces at a failure set with the barrier under `prediction`.
pub fn paper_problem(truss: &Truss, failed: Vec<usize>, prediction: Prediction) -> Problem<'_> {
    Problem::new(truss)
        .with(Motion::all_axes())
        .with(RigidBody)
        .with(LoopClosure)
        .with(BrokenRollers::new(failed))
        .with(Barrier::default().with_prediction(prediction))
}

impl Scenario {
    /// The step problem with the kinematic prediction (the default of every caller).
    pub fn problem(&self) -> Result<Problem<'_>, truss_opt::OptError> {
        self.problem_with(Prediction::Kinematic)
    }

    /// The step problem with the barrier under `prediction`.
    pub fn problem_with(&self, prediction: Prediction) -> Result<Problem<'_>, truss_opt::OptError> {
        let mut p = paper_problem(&self.truss, self.failed.clone(), prediction);
        p.set_state(&self.input())?;
        Ok(p)
    }

    /// The step input (pose, target velocity, default Δt).
    pub fn input(&self) -> StepInput {
        StepInput::new(self.x.clone(), self.velocity.clone())
    }

    /// The scenario's class for the non-vacuity checks: truss and failure-set size.
    pub fn class(&self) -> String {
        format!("{} |F|={}", self.truss_name, self.failed.len())
    }
}

/// Raw parameters from which a [`Scenario`] is built deterministically.
#[derive(Debug, Clone)]
pub struct ScenarioParams {
    /// Index into [`TRUSSES`].
    pub truss: usize,
    /// Motion direction weights, entries in [−1, 1] (cycled over the coordinates, then
    /// projected on the admissible motions).
    pub walk: Vec<f64>,
    /// Largest vertex displacement of the walk (m) for interior poses.
    pub magnitude: f64,
    /// Push the pose to the rigidity boundary.
    pub near_boundary: bool,
    /// Choose the velocity so that the barrier binds (implies `near_boundary`).
    pub want_active: bool,
    /// Velocity direction (entries in [−1, 1]).
    pub direction: Vec<f64>,
    /// Speed, at most the default target speed (m/s).
    pub speed: f64,
    /// Failure-set size (clamped to `max_failures` and to the roller count − 1).
    pub failures: usize,
    /// Seed of the choice of the failed rollers.
    pub failure_seed: u64,
    /// Largest failure set drawn.
    pub max_failures: usize,
}

/// Step length of the pose walk (largest vertex displacement per step, m).
const WALK_STEP: f64 = 0.01;

/// [A_fixed; (I − Π) R(x)] with Π = Bᵀ(Bᵀ)⁺ the projector on the length changes the rollers
/// can make: its null space is the set of motions the rollers can produce.
fn motion_constraints(truss: &Truss, x: &DVector<f64>) -> Option<DMatrix<f64>> {
    let r = truss.rigidity_matrix(x).ok()?;
    let b = truss.roller_matrix();
    let off = &r - b * (truss.roller_matrix_pinv() * &r);
    let a_fixed = truss.fixed_matrix();
    let n = truss.num_coords();
    let mut c = DMatrix::zeros(a_fixed.nrows() + off.nrows(), n);
    c.rows_mut(0, a_fixed.nrows()).copy_from(a_fixed);
    c.rows_mut(a_fixed.nrows(), off.nrows()).copy_from(&off);
    Some(c)
}

/// The producible motion nearest `w` (its projection on the null space of
/// [`motion_constraints`]), scaled to unit largest entry. `None` when it vanishes.
fn admissible(truss: &Truss, x: &DVector<f64>, w: &DVector<f64>) -> Option<DVector<f64>> {
    let c = motion_constraints(truss, x)?;
    let svd = c.svd(false, true);
    let vt = svd.v_t?;
    let smax = svd.singular_values.max();
    let mut v = w.clone();
    for i in 0..svd.singular_values.len() {
        if svd.singular_values[i] > 1e-10 * smax.max(1.0) {
            let row = vt.row(i).transpose();
            let k = row.dot(&v);
            v -= &row * k;
        }
    }
    let m = v.amax();
    (m > 1e-9).then(|| v / m)
}

/// One walk step: x + h v along the producible motion v nearest `w`, then Gauss–Newton back
/// onto the poses the rollers reach (fixed coordinates unchanged, L(x) − L₀ in the range of
/// Bᵀ to 1e-12). `None` when that correction does not converge.
fn walk_step(truss: &Truss, x: &DVector<f64>, w: &DVector<f64>, h: f64) -> Option<DVector<f64>> {
    let v = admissible(truss, x, w)?;
    let mut y = x + v * h;
    let b = truss.roller_matrix();
    let bp = truss.roller_matrix_pinv();
    let nf = truss.fixed_matrix().nrows();
    for _ in 0..30 {
        let dl = truss.edge_lengths(&y).ok()? - truss.nominal_lengths();
        let off = &dl - b * (bp * &dl);
        if off.amax() <= 1e-12 {
            return (truss.sigma_crit(&y).ok()? > 0.0).then_some(y);
        }
        let c = motion_constraints(truss, &y)?;
        let mut rhs = DVector::zeros(c.nrows());
        rhs.rows_mut(nf, off.len()).copy_from(&off);
        let dx = c.svd(true, true).solve(&rhs, 1e-12).ok()?;
        if !dx.iter().all(|d| d.is_finite()) {
            return None;
        }
        y -= dx;
    }
    None
}

/// Where a walk to the boundary stops: σ_crit just above this many σ_min.
const WALK_TARGET: f64 = 1.3;
/// The closer stop used when nothing binds at [`WALK_TARGET`].
const WALK_TARGET_CLOSE: f64 = 1.05;

/// A pose reached from the nominal one by walking along `w`: `magnitude` in total, or (when
/// `near_boundary`) until σ_crit first drops below `target`·σ_min, the last step bisected so
/// that σ_crit ends in [1, 1.6]·σ_min (just above `target`·σ_min).
fn walk(
    truss: &Truss,
    w: &DVector<f64>,
    magnitude: f64,
    near_boundary: bool,
    target: f64,
) -> Option<DVector<f64>> {
    let smin = defaults::SIGMA_MIN;
    let mut x = truss.nominal_pose().clone();
    if !near_boundary {
        let steps = (magnitude / WALK_STEP).ceil() as usize;
        for _ in 0..steps {
            x = walk_step(truss, &x, w, magnitude / steps as f64)?;
        }
        return (truss.sigma_crit(&x).ok()? >= smin).then_some(x);
    }
    let target = target * smin;
    for _ in 0..80 {
        let next = walk_step(truss, &x, w, WALK_STEP);
        let sigma = next.as_ref().and_then(|p| truss.sigma_crit(p).ok());
        match (next, sigma) {
            (Some(p), Some(s)) if s > target => x = p,
            _ => {
                // Bisect the step length in (0, WALK_STEP) for σ_crit just above the target.
                let (mut lo, mut hi) = (0.0, WALK_STEP);
                let mut best = None;
                for _ in 0..30 {
                    let mid = 0.5 * (lo + hi);
                    match walk_step(truss, &x, w, mid)
                        .and_then(|p| Some((truss.sigma_crit(&p).ok()?, p)))
                    {
                        Some((s, p)) if s > target => {
                            lo = mid;
                            best = Some((s, p));
                        }
                        _ => hi = mid,
                    }
                }
                let (s, p) = best?;
                return (s >= smin && s <= 1.6 * smin).then_some(p);
            }
        }
    }
    None
}

/// Whether the barrier binds at (x, v, F): the barrier-free step's exact optimum breaks the
/// bound under the kinematic prediction. `None` when that step is infeasible or fails.
pub fn barrier_binds(
    truss: &Truss,
    x: &DVector<f64>,
    v: &DVector<f64>,
    failed: &[usize],
) -> Option<bool> {
    let mut p = paper_problem(truss, failed.to_vec(), Prediction::Kinematic);
    p.remove("barrier");
    p.set_state(&StepInput::new(x.clone(), v.clone())).ok()?;
    let free = KktOracle::new().solve(&p, None).ok()?;
    if free.status != Status::Solved {
        return None;
    }
    let barrier = Barrier::default();
    let ctx = p.context().ok()?;
    // The context of the barrier-free problem has no spectrum: the bound from a fresh SVD.
    let smin = barrier.sigma_min();
    let bound = smin + (1.0 - barrier.alpha()) * (truss.sigma_crit(x).ok()? - smin);
    Some(match barrier.h_next(ctx, &free.xdot) {
        Ok(h) => h + barrier.sigma_min() < bound,
        Err(_) => true,
    })
}

/// The failed rollers: `size` of the `m` rollers, chosen by a seeded shuffle, sorted.
fn failure_set(m: usize, size: usize, seed: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..m).collect();
    let mut s = seed | 1;
    for i in (1..m).rev() {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        order.swap(i, (s % (i as u64 + 1)) as usize);
    }
    let mut f: Vec<usize> = order.into_iter().take(size).collect();
    f.sort_unstable();
    f
}

/// Build the scenario; `None` when the drawn pose has no realisation (the strategy filters it).
pub fn build_scenario(p: &ScenarioParams) -> Option<Scenario> {
    let name = TRUSSES[p.truss % TRUSSES.len()];
    let truss = truss_model::named(name).ok()?;
    let n = truss.num_coords();
    let w = DVector::from_fn(n, |i, _| p.walk[i % p.walk.len()]);
    let near = p.near_boundary || p.want_active;
    let mut x = walk(&truss, &w, p.magnitude, near, WALK_TARGET)?;
    let d = truss.dim();
    let mut v = DVector::from_fn(d, |i, _| p.direction[i % p.direction.len()]);
    let vn = v.norm();
    if vn < 1e-3 {
        return None;
    }
    v *= p.speed / vn;
    let m = truss.num_rollers();
    let size = p.failures.min(p.max_failures).min(m.saturating_sub(1));
    let failed = failure_set(m, size, p.failure_seed);
    let mut active = barrier_binds(&truss, &x, &v, &failed).unwrap_or(false);
    if p.want_active && !active {
        // Other directions at the largest speed: the first one that makes the barrier bind.
        let top = defaults::TARGET_SPEED_MAX;
        let mut candidates = Vec::new();
        // First the target velocity along which σ_crit falls fastest (its gradient there).
        if let Ok(spectrum) = truss_model::RigiditySpectrum::new(&truss, &x) {
            let grad = spectrum.value_gradient(&truss, 0);
            let g = DVector::from_fn(d, |k, _| -grad[truss.coord(truss.target(), k)]);
            if g.norm() > 0.0 {
                candidates.push(&g * (top / g.norm()));
            }
        }
        candidates.push(-&v * (top / p.speed));
        candidates.push(&v * (top / p.speed));
        for axis in 0..d {
            for sign in [1.0, -1.0] {
                let mut c = DVector::zeros(d);
                c[axis] = sign * top;
                candidates.push(c);
            }
        }
        let binding = |x: &DVector<f64>| {
            candidates
                .iter()
                .find(|c| barrier_binds(&truss, x, c, &failed) == Some(true))
                .cloned()
        };
        // At σ_crit ≈ 1.3 σ_min one step at the largest speed often lowers σ_crit by less than
        // α·h(x_k), so nothing binds; walking on to σ_crit ≈ 1.05 σ_min shrinks h(x_k) five
        // times over, and there most of these directions bind.
        let found = binding(&x).or_else(|| {
            let closer = walk(&truss, &w, p.magnitude, true, WALK_TARGET_CLOSE)?;
            let c = binding(&closer)?;
            x = closer;
            Some(c)
        });
        if let Some(c) = found {
            v = c;
            active = true;
        } else {
            // Asked for a binding barrier and none found: redraw (keeps the share ≥ 1/3).
            return None;
        }
    }
    Some(Scenario {
        truss_name: name.to_string(),
        truss,
        x,
        velocity: v,
        failed,
        near_boundary: near,
        barrier_active: active,
    })
}

/// Scenarios: random truss, random pose (interior or at the rigidity boundary), random
/// velocity with speed ≤ 0.05 m/s, failure set of size uniform in 0..=`max_failures`,
/// barrier-active steps asked for with probability [`ACTIVE_WEIGHT`].
pub fn scenarios(max_failures: usize) -> impl Strategy<Value = Scenario> {
    (
        (
            0..TRUSSES.len(),
            prop::collection::vec(-1.0f64..1.0, 24),
            0.0f64..0.15,
            prop::bool::weighted(0.3),
            prop::bool::weighted(ACTIVE_WEIGHT),
        ),
        (
            prop::collection::vec(-1.0f64..1.0, 3),
            0.005f64..defaults::TARGET_SPEED_MAX,
            0..=max_failures,
            any::<u64>(),
        ),
    )
        .prop_filter_map(
            "pose without realisation",
            move |(
                (truss, walk, magnitude, near, want_active),
                (direction, speed, failures, seed),
            )| {
                build_scenario(&ScenarioParams {
                    truss,
                    walk,
                    magnitude,
                    near_boundary: near,
                    want_active,
                    direction,
                    speed,
                    failures,
                    failure_seed: seed,
                    max_failures,
                })
            },
        )
}
