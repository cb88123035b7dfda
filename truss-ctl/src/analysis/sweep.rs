//! The radial sweep (docs/conventions.md §4, paper §IV-B/C): from the nominal pose, command the target
//! vertex outwards along one direction of the horizontal plane, step after step, until the
//! step problem fails, the rigidity threshold would be crossed, or progress stops.
//!
//! **One step** (period Δt, target speed s). With the target at p, the ray p₀ + r u and the
//! perpendicular error e = (p − p₀) − ((p − p₀)·u) u in the plane, the commanded target
//! velocity is
//!
//! b = −e/Δt (clipped to norm s) + √(s² − |e/Δt|²) u,   and in 3D with the z velocity held:
//! b_z = −(z − z₀)/Δt,
//!
//! i.e. the target moves at speed s along the ray and the drift off it (second-order in Δt)
//! is corrected in the next period. The step problem is the controller's
//! ([`crate::control::controller::build_problem`]: motion, rigid body, loop closure, broken rollers,
//! the DTCBF unless [`BarrierMode::Threshold`]) plus the length bounds
//! L_min ≤ L + Δt R ẋ when [`SweepConfig::length_bounds`] is on.
//!
//! **Exact kinematics.** The robot is integrated in roller space, as the plant of docs/conventions.md §3:
//! d ← d + Δt ḋ*, ḋ* = (Bᵀ)⁺ R ẋ* with the failed rollers' entries set to exactly zero,
//! x ← realise(L₀ + Bᵀ d) by Newton with continuation from the previous pose. Perimeters
//! are exact; Euler integration of ẋ would let them drift (docs/conventions.md §6). Whenever the step
//! satisfies its loop-closure and broken-roller rows (to the solver tolerance) this is
//! x ← realise(L + Δt R ẋ*), the pose the kinematic barrier prediction computes.
//!
//! **Stops** ([`StopReason`]): the step is not solved — by the backend, nor by any of
//! [`SweepConfig::fallbacks`] cold-started, and none of them returned a verified-feasible
//! step ([`SweepConfig::accept_feasible`]) — the paper's criterion with the DTCBF (a local
//! backend's iteration limit or numerical failure alone does not end a direction); with [`BarrierMode::Threshold`] the next pose has σ_crit < σ_min (the paper's
//! hard stop, the step is not taken); the next lengths have no realisation; the exact
//! kinematics did not follow the command — the realised target displacement differs from the
//! commanded Δt·b by more than [`SweepConfig::deviation`] of its length (progress stalls, or
//! the target jumps: near the rigidity boundary J(x) is large and the first-order motion
//! constraint A_move ẋ = b no longer describes a finite step; the step is not taken); the
//! maximum distance or step count is reached. The end point of a direction is therefore
//! always a pose the robot reached by steps that did what they were commanded to.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use solvers::truss_opt::defaults::VERIFY_TOL;
use solvers::truss_opt::{EdgeLengthBounds, Motion, Prediction, Problem, StepInput};
use truss_model::Truss;

use super::AnalysisError;
use crate::control::controller::{build_problem, ControllerConfig};

/// How the sweep keeps the truss rigid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum BarrierMode {
    /// The DTCBF piece h(x⁺) ≥ (1 − α) h(x_k) in every step; stop when a step fails.
    Dtcbf,
    /// No barrier piece; stop before the first pose with σ_crit < σ_min (the paper's fixed
    /// threshold).
    Threshold,
}

impl BarrierMode {
    /// Lower-case name, as on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            BarrierMode::Dtcbf => "dtcbf",
            BarrierMode::Threshold => "threshold",
        }
    }
}

/// In 3D, what happens to the target's vertical coordinate (2D trusses ignore it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum VerticalMotion {
    /// z held at its nominal value: the workspace is the slice of the reachable set by the
    /// horizontal plane through the nominal target position.
    Held,
    /// z free (default): only the horizontal velocity is commanded, and the workspace is the
    /// projection of the reachable set onto the horizontal plane.
    #[default]
    Free,
}

/// Settings of a radial sweep. Defaults: docs/conventions.md §2 (Δt 0.5 s, 0.05 m/s, k_f 1, σ_min 0.05,
/// α 0.2), 72 directions, DTCBF with the kinematic prediction, length bounds on, in 3D the
/// target's z free.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SweepConfig {
    /// Number of directions, uniformly spread: θ_k = 2πk/N. Default 72.
    pub directions: usize,
    /// DTCBF or fixed threshold. Default DTCBF.
    pub barrier: BarrierMode,
    /// DTCBF prediction. Default kinematic.
    pub prediction: Prediction,
    /// Vertical motion of the target in 3D. Default free.
    pub vertical: VerticalMotion,
    /// Control period Δt (s). Default 0.5.
    pub dt: f64,
    /// Target speed (m/s). Default 0.05.
    pub target_speed: f64,
    /// Formation gain k_f. Default 1.
    pub k_f: f64,
    /// σ_min of the barrier or threshold. Default 0.05.
    pub sigma_min: f64,
    /// DTCBF decay rate α. Default 0.2.
    pub alpha: f64,
    /// Add L_min ≤ L + Δt R ẋ (the truss's L_min, 0.15 m for the presets). Default true.
    pub length_bounds: bool,
    /// Add the roller speed limit |ḋ_i| ≤ ḋ_max (0.1 m/s for the presets). Default false.
    pub speed_limit: bool,
    /// Stop when the target is this far from its nominal position (m); `None`:
    /// [`displacement_bound`], which no configuration exceeds.
    pub max_distance: Option<f64>,
    /// Stop after this many periods; `None`: twice the periods needed for `max_distance`.
    pub max_steps: Option<usize>,
    /// A step whose realised target displacement differs from the commanded Δt·b by more
    /// than this fraction of s·Δt is not taken and ends the sweep. Default 0.5.
    pub deviation: f64,
    /// Backend name. Default [`solvers::DEFAULT_BACKEND`].
    pub solver: String,
    /// Backends tried in turn, cold-started, on a step `solver` does not solve; the sweep
    /// stops only when none of them solves it (the paper stops when "the optimizer" finds no
    /// solution: a local backend's iteration limit or numerical failure is not that).
    /// Default [`default_fallbacks`].
    pub fallbacks: Vec<String>,
    /// When no backend converges, take a step a backend returned anyway if truss-opt's
    /// verification finds every piece satisfied to [`VERIFY_TOL`] (iteration limit or
    /// numerical failure at a feasible point: the step does what the motion row commands,
    /// only its roller effort is not proven minimal). The paper's sweep stops on
    /// infeasibility, not on optimality. Default true.
    pub accept_feasible: bool,
}

/// A backend result truss-opt verified as satisfying every piece, whatever its status.
fn verified_feasible(s: &solvers::truss_opt::Solution) -> bool {
    s.max_violation <= VERIFY_TOL && s.z.iter().all(|v| v.is_finite())
}

/// [`fallbacks_for`] the default backend.
pub fn default_fallbacks() -> Vec<String> {
    fallbacks_for(solvers::DEFAULT_BACKEND)
}

/// The available backends other than `solver` among nlopt-slsqp, sqp-clarabel and
/// osqp-linearised, in that order (fastest on failing steps first). argmin is left out: on a
/// step it cannot solve it runs to its iteration cap (seconds per step in 3D, a 72-direction
/// octahedron sweep took 18 min instead of 9 s) and on both presets it rescued no step the
/// others had not; name it in [`SweepConfig::fallbacks`] to use it.
pub fn fallbacks_for(solver: &str) -> Vec<String> {
    let available = solvers::available();
    ["nlopt-slsqp", "sqp-clarabel", "osqp-linearised"]
        .into_iter()
        .filter(|b| *b != solver && available.contains(b))
        .map(str::to_string)
        .collect()
}

impl Default for SweepConfig {
    fn default() -> Self {
        let c = ControllerConfig::default();
        Self {
            directions: 72,
            barrier: BarrierMode::Dtcbf,
            prediction: Prediction::default(),
            vertical: VerticalMotion::Free,
            dt: c.dt,
            target_speed: c.target_speed,
            k_f: c.k_f,
            sigma_min: c.sigma_min,
            alpha: c.alpha,
            length_bounds: true,
            speed_limit: false,
            max_distance: None,
            max_steps: None,
            deviation: 0.5,
            solver: solvers::DEFAULT_BACKEND.to_string(),
            fallbacks: default_fallbacks(),
            accept_feasible: true,
        }
    }
}

impl SweepConfig {
    /// Check the settings; the message names the offending field.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        let positive = [
            ("dt", self.dt),
            ("target_speed", self.target_speed),
            ("sigma_min", self.sigma_min),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(AnalysisError::config(name, format!("{v} must be positive")));
            }
        }
        if self.directions < 3 {
            return Err(AnalysisError::config(
                "directions",
                format!(
                    "{} directions cannot bound a region (need ≥ 3)",
                    self.directions
                ),
            ));
        }
        if !(self.alpha > 0.0 && self.alpha <= 1.0) {
            return Err(AnalysisError::config(
                "alpha",
                format!("{} must lie in (0, 1]", self.alpha),
            ));
        }
        if !(self.deviation.is_finite() && self.deviation > 0.0) {
            return Err(AnalysisError::config(
                "deviation",
                format!("{} must be positive", self.deviation),
            ));
        }
        if let Some(d) = self.max_distance {
            if !(d.is_finite() && d > 0.0) {
                return Err(AnalysisError::config(
                    "max_distance",
                    format!("{d} m must be positive"),
                ));
            }
        }
        if self.max_steps == Some(0) {
            return Err(AnalysisError::config("max_steps", "must be at least 1"));
        }
        solvers::backend(&self.solver)?;
        for name in &self.fallbacks {
            solvers::backend(name)?;
        }
        Ok(())
    }

    /// The controller settings of every step.
    pub fn controller(&self) -> ControllerConfig {
        ControllerConfig {
            dt: self.dt,
            target_speed: self.target_speed,
            k_f: self.k_f,
            barrier: self.barrier == BarrierMode::Dtcbf,
            sigma_min: self.sigma_min,
            alpha: self.alpha,
            prediction: self.prediction,
            speed_limit: self.speed_limit,
            ..ControllerConfig::default()
        }
    }

    /// The maximum distance in force for `truss` (m).
    pub fn max_distance_for(&self, truss: &Truss) -> f64 {
        self.max_distance
            .unwrap_or_else(|| displacement_bound(truss))
    }

    /// The step cap in force for `truss`.
    pub fn max_steps_for(&self, truss: &Truss) -> usize {
        self.max_steps.unwrap_or_else(|| {
            let per_step = self.target_speed * self.dt;
            (2.0 * self.max_distance_for(truss) / per_step).ceil() as usize
        })
    }

    /// Unit direction k of N in the plane: (cos 2πk/N, sin 2πk/N).
    pub fn direction(&self, k: usize) -> (f64, f64) {
        let theta = std::f64::consts::TAU * k as f64 / self.directions as f64;
        (theta.cos(), theta.sin())
    }

    /// The step problem for failure set `failed` (0-based).
    pub fn problem<'a>(
        &self,
        truss: &'a Truss,
        failed: &[usize],
    ) -> Result<Problem<'a>, AnalysisError> {
        let mut p = build_problem(truss, &self.controller(), failed)?;
        if truss.dim() == 3 && self.vertical == VerticalMotion::Free {
            p.remove("motion");
            p.push(Box::new(Motion::axes(vec![0, 1])));
        }
        if self.length_bounds {
            p.push(Box::new(EdgeLengthBounds::default()));
        }
        Ok(p)
    }

    /// The step input of direction `k` at pose `x`: the commanded target velocity of the
    /// module docs (the last period shortened to the maximum distance).
    pub fn step_input(&self, truss: &Truss, x: &DVector<f64>, k: usize) -> StepInput {
        let p0 = truss.target_position(truss.nominal_pose());
        self.step_input_from(truss, x, k, &p0, self.max_distance_for(truss))
    }

    /// [`SweepConfig::step_input`] with the nominal target position `p0` and the maximum
    /// distance in force already known (the sweep loop computes them once per direction).
    fn step_input_from(
        &self,
        truss: &Truss,
        x: &DVector<f64>,
        k: usize,
        p0: &DVector<f64>,
        max_distance: f64,
    ) -> StepInput {
        let (ux, uy) = self.direction(k);
        let p = truss.target_position(x);
        let r = (p[0] - p0[0]) * ux + (p[1] - p0[1]) * uy;
        StepInput {
            x: x.clone(),
            dt: self.dt,
            target_velocity: command(self, truss, x, p0, (ux, uy), r, max_distance - r),
        }
    }
}

/// An upper bound on how far the target can move from its nominal position (m), which no
/// configuration exceeds: a tube segment is shorter than half its tube's perimeter, so the
/// target lies within the graph distance ρ (edge weights: half perimeters) of any vertex v
/// with every coordinate fixed, and |p − p₀| ≤ ρ + |p₀ − v|; the smallest over such v.
/// Without such a vertex, twice the sum of the perimeters.
pub fn displacement_bound(truss: &Truss) -> f64 {
    let n = truss.num_vertices();
    let x0 = truss.nominal_pose();
    let p0 = truss.target_position(x0);
    let mut fixed_axes = vec![0usize; n];
    for f in truss.fixed() {
        fixed_axes[f.vertex] += 1;
    }
    // Dijkstra from the target (dense, N is small).
    let mut dist = vec![f64::INFINITY; n];
    let mut done = vec![false; n];
    dist[truss.target()] = 0.0;
    for _ in 0..n {
        let Some(v) = (0..n)
            .filter(|&v| !done[v] && dist[v].is_finite())
            .min_by(|&a, &b| dist[a].total_cmp(&dist[b]))
        else {
            break;
        };
        done[v] = true;
        for e in truss.edges() {
            let w = 0.5 * truss.perimeter(e.triangle);
            for (a, b) in [(e.a, e.b), (e.b, e.a)] {
                if a == v && dist[v] + w < dist[b] {
                    dist[b] = dist[v] + w;
                }
            }
        }
    }
    let fallback = 2.0
        * (0..truss.num_triangles())
            .map(|t| truss.perimeter(t))
            .sum::<f64>();
    (0..n)
        .filter(|&v| fixed_axes[v] == truss.dim() && dist[v].is_finite())
        .map(|v| {
            let pv = truss.position(x0, v);
            let gap: f64 = (0..truss.dim())
                .map(|k| (p0[k] - pv[k]).powi(2))
                .sum::<f64>()
                .sqrt();
            dist[v] + gap
        })
        .fold(fallback, f64::min)
}

/// Why the sweep along one direction ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum StopReason {
    /// The step problem was not solved by the backend nor by any fallback (status as in
    /// [`solvers::truss_opt::Status`]).
    StepFailed {
        /// The main backend's verified status, e.g. "infeasible".
        status: String,
    },
    /// The step problem could not be assembled or handed to the backend.
    StepError {
        /// The one-line error.
        message: String,
    },
    /// Threshold mode: the next pose would have σ_crit < σ_min.
    Threshold,
    /// The next tube lengths have no realisation.
    Realisation {
        /// The model's reason.
        message: String,
    },
    /// The realised target displacement deviated from the commanded one (progress stalled
    /// or the target jumped); the step was not taken.
    Deviated,
    /// The maximum distance was reached.
    MaxDistance,
    /// The step cap was reached.
    MaxSteps,
}

impl StopReason {
    /// The name with the step status when there is one: "step_failed (infeasible)", ….
    pub fn describe(&self) -> String {
        match self {
            StopReason::StepFailed { status } => format!("step_failed ({status})"),
            other => other.name().to_string(),
        }
    }

    /// Short stable name ("step_failed", "threshold", …).
    pub fn name(&self) -> &'static str {
        match self {
            StopReason::StepFailed { .. } => "step_failed",
            StopReason::StepError { .. } => "step_error",
            StopReason::Threshold => "threshold",
            StopReason::Realisation { .. } => "realisation",
            StopReason::Deviated => "deviated",
            StopReason::MaxDistance => "max_distance",
            StopReason::MaxSteps => "max_steps",
        }
    }
}

/// The sweep along one direction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DirectionSweep {
    /// Direction angle θ (degrees, from +x towards +y).
    pub angle_deg: f64,
    /// Final target position in the plane (x, y) (m).
    pub end: (f64, f64),
    /// Distance travelled along the ray, (p_end − p₀)·u (m).
    pub reach: f64,
    /// Periods taken.
    pub steps: usize,
    /// Periods the main backend did not solve and a fallback did.
    pub rescued: usize,
    /// Periods no backend solved to optimality but one returned a verified-feasible step
    /// (taken with [`SweepConfig::accept_feasible`]).
    pub unconverged: usize,
    /// Why it ended.
    pub stop: StopReason,
    /// Smallest σ_crit along the way (nominal pose included).
    pub sigma_min_seen: f64,
    /// σ_crit after every period, the nominal pose first (time k·Δt).
    #[serde(skip)]
    pub sigma_trace: Vec<f64>,
    /// Target positions in the plane after every period, the nominal first (m).
    #[serde(skip)]
    pub path: Vec<(f64, f64)>,
    /// Final roller displacements d (m, one per active roller; failed ones exactly 0).
    #[serde(skip)]
    pub end_rollers: DVector<f64>,
    /// Final pose x (D·N, m).
    #[serde(skip)]
    pub end_pose: DVector<f64>,
}

/// Sweep direction `k` for failure set `failed` (0-based): deterministic, independent of
/// every other direction. `Err` only for a setup failure (unknown solver, bad problem).
pub fn sweep_direction(
    truss: &Truss,
    config: &SweepConfig,
    failed: &[usize],
    k: usize,
) -> Result<DirectionSweep, AnalysisError> {
    let mut problem = config.problem(truss, failed)?;
    let mut solver = solvers::backend(&config.solver)?;
    for name in &config.fallbacks {
        solvers::backend(name)?;
    }
    let mut rescued = 0;
    let mut unconverged = 0;
    let (ux, uy) = config.direction(k);
    let x0 = truss.nominal_pose().clone();
    let p0 = truss.target_position(&x0);
    let planar = |x: &DVector<f64>| {
        let p = truss.target_position(x);
        (p[0], p[1])
    };
    let max_distance = config.max_distance_for(truss);
    let max_steps = config.max_steps_for(truss);
    let travel = config.target_speed * config.dt;

    let mut x = x0.clone();
    let mut d = DVector::zeros(truss.num_rollers());
    let sigma0 = truss.sigma_crit(&x)?;
    let mut sigma_trace = vec![sigma0];
    let mut path = vec![planar(&x)];
    let mut warm: Option<DVector<f64>> = None;
    let radial = |p: (f64, f64)| (p.0 - p0[0]) * ux + (p.1 - p0[1]) * uy;

    let stop = loop {
        let p = planar(&x);
        let r = radial(p);
        // Within a micrometre of the maximum distance (the last period is shortened to it).
        if r >= max_distance - 1e-6 {
            break StopReason::MaxDistance;
        }
        if sigma_trace.len() > max_steps {
            break StopReason::MaxSteps;
        }
        let input = config.step_input_from(truss, &x, k, &p0, max_distance);
        let velocity = input.target_velocity.clone();
        if let Err(e) = problem.set_state(&input) {
            break StopReason::StepError {
                message: e.to_string(),
            };
        }
        let start = warm.as_ref().filter(|w| w.len() == problem.num_vars());
        let mut solution = match solver.solve(&problem, start) {
            Ok(s) => s,
            Err(e) => {
                break StopReason::StepError {
                    message: e.to_string(),
                }
            }
        };
        if !solution.status.is_solved() {
            let status = solution.status.to_string();
            // Fresh instances: a fallback's answer depends on this step's problem only.
            // The first converged answer wins; failing that, with `accept_feasible`, the
            // first verified-feasible one (the main backend's first).
            let mut feasible =
                (config.accept_feasible && verified_feasible(&solution)).then(|| solution.clone());
            let mut converged = None;
            for name in &config.fallbacks {
                let Ok(mut b) = solvers::backend(name) else {
                    continue;
                };
                let Ok(s) = b.solve(&problem, None) else {
                    continue;
                };
                if s.status.is_solved() {
                    converged = Some(s);
                    break;
                }
                if feasible.is_none() && config.accept_feasible && verified_feasible(&s) {
                    feasible = Some(s);
                }
            }
            match (converged, feasible) {
                (Some(s), _) => {
                    solution = s;
                    rescued += 1;
                }
                (None, Some(s)) => {
                    solution = s;
                    unconverged += 1;
                }
                (None, None) => break StopReason::StepFailed { status },
            }
        }
        let mut ddot = solution.roller_velocities.clone();
        for &i in failed {
            ddot[i] = 0.0;
        }
        let d_next = &d + &ddot * config.dt;
        let lengths = truss.nominal_lengths() + truss.roller_matrix() * &d_next;
        let x_next = match truss.realise(&lengths, &x) {
            Ok(x) => x,
            Err(e) => {
                break StopReason::Realisation {
                    message: e.to_string(),
                }
            }
        };
        let sigma_next = match truss.sigma_crit(&x_next) {
            Ok(s) => s,
            Err(e) => {
                break StopReason::Realisation {
                    message: e.to_string(),
                }
            }
        };
        if config.barrier == BarrierMode::Threshold && sigma_next < config.sigma_min {
            break StopReason::Threshold;
        }
        if deviation(truss, config, &x, &x_next, &velocity) > config.deviation * travel {
            break StopReason::Deviated;
        }
        warm = Some(solution.z);
        d = d_next;
        x = x_next;
        sigma_trace.push(sigma_next);
        path.push(planar(&x));
    };
    let end = planar(&x);
    Ok(DirectionSweep {
        angle_deg: 360.0 * k as f64 / config.directions as f64,
        end,
        reach: radial(end),
        steps: sigma_trace.len() - 1,
        rescued,
        unconverged,
        stop,
        sigma_min_seen: sigma_trace.iter().copied().fold(f64::INFINITY, f64::min),
        sigma_trace,
        path,
        end_rollers: d,
        end_pose: x,
    })
}

/// The target velocity of one period (see the module docs), D entries (m/s); the speed
/// along the ray is at most `remaining`/Δt, so the last period ends at the maximum distance.
fn command(
    config: &SweepConfig,
    truss: &Truss,
    x: &DVector<f64>,
    p0: &DVector<f64>,
    (ux, uy): (f64, f64),
    r: f64,
    remaining: f64,
) -> DVector<f64> {
    let p = truss.target_position(x);
    let s = config.target_speed;
    let (ex, ey) = (p[0] - p0[0] - r * ux, p[1] - p0[1] - r * uy);
    let (mut cx, mut cy) = (-ex / config.dt, -ey / config.dt);
    let c = (cx * cx + cy * cy).sqrt();
    if c > s {
        cx *= s / c;
        cy *= s / c;
    }
    let along = (s * s - (cx * cx + cy * cy))
        .max(0.0)
        .sqrt()
        .min(remaining / config.dt);
    let mut v = DVector::zeros(truss.dim());
    v[0] = cx + along * ux;
    v[1] = cy + along * uy;
    if truss.dim() == 3 {
        v[2] = (-(p[2] - p0[2]) / config.dt).clamp(-s, s);
    }
    v
}

/// |Δp − Δt b| (m): how far the realised target displacement from `x` to `x_next` is from
/// the commanded one, over the constrained axes.
fn deviation(
    truss: &Truss,
    config: &SweepConfig,
    x: &DVector<f64>,
    x_next: &DVector<f64>,
    velocity: &DVector<f64>,
) -> f64 {
    let dp = truss.target_position(x_next) - truss.target_position(x);
    let axes = match (truss.dim(), config.vertical) {
        (3, VerticalMotion::Free) => 2,
        (d, _) => d,
    };
    (0..axes)
        .map(|a| (dp[a] - config.dt * velocity[a]).powi(2))
        .sum::<f64>()
        .sqrt()
}
