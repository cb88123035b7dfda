//! Settings of the radial sweep and the bounds they default to.

use serde::{Deserialize, Serialize};
use solvers::truss_opt::{EdgeLengthBounds, Motion, Prediction, Problem};
use truss_model::Truss;

use crate::analysis::error::AnalysisError;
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
    /// Keep non-adjacent tubes this far apart (m) with the clearance piece. Default `None`.
    pub clearance: Option<f64>,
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
    /// verification finds every piece satisfied to
    /// [`VERIFY_TOL`](solvers::truss_opt::defaults::VERIFY_TOL) (iteration limit or
    /// numerical failure at a feasible point: the step does what the motion row commands,
    /// only its roller effort is not proven minimal). The paper's sweep stops on
    /// infeasibility, not on optimality. Default true.
    pub accept_feasible: bool,
}

/// [`fallbacks_for`] the default backend.
pub fn default_fallbacks() -> Vec<String> {
    fallbacks_for(solvers::DEFAULT_BACKEND)
}

/// The available backends other than `solver` among nlopt-slsqp, sqp-clarabel and
/// osqp-linearised, in that order (fastest on failing steps first). argmin is left out: on a
/// step it cannot solve it runs to its iteration cap, seconds per step in 3D, and it rescued
/// no step the others had not (docs/analysis-notes.md); name it in [`SweepConfig::fallbacks`]
/// to use it.
pub fn fallbacks_for(solver: &str) -> Vec<String> {
    solvers::fallback_order(solver)
        .into_iter()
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
            clearance: None,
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
            clearance: self.clearance,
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
