//! Beyond the paper: the farthest target displacement along a direction over every
//! configuration the (failed) robot can hold, as a nonlinear program.
//!
//! **Program.** For a unit direction u of the horizontal plane and failure set F, over poses
//! x (D·N, m) and the distance t (m):
//!
//! max t   s.t.   p_target(x) = p₀ + t u          (planar; in 3D with z held also z = z₀)
//!                A_fixed (x − x₀) = 0
//!                N (L(x) − L₀) = 0              (lengths are tube lengths L₀ + Bᵀd: N spans
//!                                                 the complement of range Bᵀ, the perimeters)
//!                [(Bᵀ)⁺]_i (L(x) − L₀) = 0, i ∈ F   (failed rollers at d_i = 0)
//!                σ_j(R(x)) ≥ σ_min, j < K        (the K smallest non-structural values)
//!                L_e(x) ≥ L_min                  (when length bounds are on)
//!                L_a + L_b − L_c ≥ margin        (triangle inequality, every corner)
//!                det K(x) / det K(x₀) ≥ 0         (K = [R; A_fixed] square: the nominal branch)
//!
//! Every feasible x is a configuration of the tubes with d = (Bᵀ)⁺(L(x) − L₀), d_F = 0, that
//! holds rigid with margin σ_min: a failure adds equality rows, so the feasible set can only
//! shrink. Rows j ≥ 1 of the σ block are implied by row 0 but carry the gradients of the other
//! singular pairs, which matters where σ_crit is repeated (docs/conventions.md §1).
//!
//! **Solution.** A local solver (any backend of the registry, on a [`GenericNlp`] in
//! variables z = [x − x_s; t − t_s], so z = 0 is the start) is run from each start given
//! ([`crate::analysis::workspace`] chooses them), in three stages: the feasible point nearest
//! the start (min ½‖z‖² with every bound raised by a small margin), max t from the start, and
//! the feasible point nearest that result. The solver's word is not taken: each returned point
//! is *certified* by `certify`: d is recomputed from the lengths, d_F set to exactly 0, the
//! pose realised from those tube lengths, and σ_crit (a fresh SVD), lengths, triangle margins
//! and the distance to the ray are measured; the pose must be on the nominal branch — the sign
//! of det [R; A_fixed] and, in 2D, every triangle's orientation as at the nominal pose, and the
//! realisation reached by continuation along a path from the start (the straight line in x,
//! or the straight roller segment) must be this pose. The direction's reach is the largest
//! certified t. It is a lower bound on the true maximum (the solver is local), never an
//! overestimate: every reported point is a verified configuration.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use solvers::truss_opt::{SolverSettings, Status};
use truss_model::Truss;

use super::reach_certify::certify;
use super::reach_program::Setup;
use super::sweep::VerticalMotion;
use super::AnalysisError;

/// Settings of the reachability program. Defaults: σ_min 0.05, length bounds on, margin
/// 1 mm, 6 singular values, 300 iterations, the default backend.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReachConfig {
    /// Rigidity margin σ_min. Default 0.05.
    pub sigma_min: f64,
    /// Impose L ≥ L_min (the truss's limit). Default true.
    pub length_bounds: bool,
    /// Triangle-inequality margin (m). Default 1e-3.
    pub triangle_margin: f64,
    /// Number K of smallest singular values constrained (capped at their count). Default 6.
    pub singular_values: usize,
    /// Vertical motion of the target in 3D. Default free, as the sweep.
    pub vertical: VerticalMotion,
    /// Upper bound on t (m); `None`: [`super::sweep::displacement_bound`].
    pub max_distance: Option<f64>,
    /// Backend. Default [`default_reach_solver`]: nlopt-slsqp when compiled in.
    pub solver: String,
    /// Backend iteration cap. Default 300.
    pub max_iter: usize,
    /// Certification tolerance on σ, lengths and margins (1) and on the distance to the ray
    /// (m). Default 1e-6.
    pub tolerance: f64,
    /// Largest roller change (m) between realisations along the certification segment.
    /// Default 0.01.
    pub segment_step: f64,
    /// Largest number of continuation laps around the directions (see
    /// [`crate::analysis::workspace`]). Default 4.
    pub laps: usize,
    /// Largest number of exchange rounds between failure sets (see
    /// [`crate::analysis::workspace`]). Default 3.
    pub rounds: usize,
    /// Random starts per direction in the first pass. Default 8.
    pub random_starts: usize,
    /// Half-width of the random roller displacements (m). Default 0.5.
    pub random_scale: f64,
}

impl Default for ReachConfig {
    fn default() -> Self {
        Self {
            sigma_min: solvers::truss_opt::defaults::SIGMA_MIN,
            length_bounds: true,
            triangle_margin: 1e-3,
            singular_values: 6,
            vertical: VerticalMotion::Free,
            max_distance: None,
            solver: default_reach_solver().to_string(),
            max_iter: 300,
            tolerance: 1e-6,
            segment_step: 0.01,
            laps: 4,
            rounds: 3,
            random_starts: 8,
            random_scale: 0.5,
        }
    }
}

/// The default backend of the program: `nlopt-slsqp` when compiled in (on this general NLP,
/// several times faster than the others at the same certified results), else
/// [`solvers::DEFAULT_BACKEND`] (the fastest on control steps).
pub fn default_reach_solver() -> &'static str {
    if solvers::available().contains(&"nlopt-slsqp") {
        "nlopt-slsqp"
    } else {
        solvers::DEFAULT_BACKEND
    }
}

impl ReachConfig {
    /// Check the settings; the message names the offending field.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        for (name, v) in [
            ("sigma_min", self.sigma_min),
            ("tolerance", self.tolerance),
            ("segment_step", self.segment_step),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(AnalysisError::config(name, format!("{v} must be positive")));
            }
        }
        if !(self.triangle_margin.is_finite() && self.triangle_margin >= 0.0) {
            return Err(AnalysisError::config(
                "triangle_margin",
                format!("{} m must be non-negative", self.triangle_margin),
            ));
        }
        if self.singular_values == 0 || self.max_iter == 0 {
            return Err(AnalysisError::config(
                "singular_values / max_iter",
                "must be at least 1",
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
        solvers::backend(&self.solver)?;
        Ok(())
    }

    pub(super) fn max_distance_for(&self, truss: &Truss) -> f64 {
        self.max_distance
            .unwrap_or_else(|| super::sweep::displacement_bound(truss))
    }
}

/// Where a candidate configuration came from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ReachSource {
    /// The program started from the nominal pose.
    Nominal,
    /// The program started from the sweep's end pose.
    Sweep,
    /// The program started from the best configuration of a neighbouring direction.
    Neighbour,
    /// The program started from a random configuration.
    Random,
    /// The program started from the best configuration of a smaller failure set with this
    /// set's rollers moved back to zero.
    Projected {
        /// The smaller failure set, 1-based labels.
        rollers: Vec<usize>,
    },
    /// A certified configuration of a larger failure set (valid here too: its failed
    /// rollers include ours).
    Superset {
        /// The larger failure set, 1-based labels.
        rollers: Vec<usize>,
    },
    /// No certified configuration (the reach is 0, the nominal pose).
    None,
}

impl ReachSource {
    /// Short name: "nominal", "sweep", "neighbour", "random", "R1+R4" (a larger failure set),
    /// "projected R1" (a smaller one), "none".
    pub fn name(&self) -> String {
        match self {
            ReachSource::Nominal => "nominal".into(),
            ReachSource::Sweep => "sweep".into(),
            ReachSource::Neighbour => "neighbour".into(),
            ReachSource::Random => "random".into(),
            ReachSource::Superset { rollers } => rollers
                .iter()
                .map(|r| format!("R{r}"))
                .collect::<Vec<_>>()
                .join("+"),
            ReachSource::Projected { rollers } => {
                let from: Vec<String> = rollers.iter().map(|r| format!("R{r}")).collect();
                if from.is_empty() {
                    "projected nominal".into()
                } else {
                    format!("projected {}", from.join("+"))
                }
            }
            ReachSource::None => "none".into(),
        }
    }
}

/// A start of the program: a configuration on the nominal branch.
#[derive(Debug, Clone, PartialEq)]
pub struct ReachStart {
    /// Where it comes from.
    pub source: ReachSource,
    /// Roller displacements d (m).
    pub rollers: DVector<f64>,
    /// Its pose x (D·N, m).
    pub pose: DVector<f64>,
}

/// A certified configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Certified {
    /// Distance along the ray, (p − p₀)·u (m).
    pub reach: f64,
    /// Target position in the plane (m).
    pub end: (f64, f64),
    /// σ_crit at the pose.
    pub sigma: f64,
    /// Roller displacements d (m), failed ones exactly 0.
    pub rollers: DVector<f64>,
    /// The pose.
    pub pose: DVector<f64>,
    /// Whether every realisation along the straight roller segment from the start also
    /// satisfied σ_crit ≥ σ_min and the length bounds (a certified path, not only a pose).
    pub segment_feasible: bool,
}

/// One run of the program.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReachRun {
    /// Its start.
    pub source: ReachSource,
    /// Whether this is the polish stage (nearest feasible point to the stage-1 result).
    pub polish: bool,
    /// The backend's verified status.
    pub status: String,
    /// Backend iterations.
    pub iterations: usize,
    /// Certified distance (m), or `None`.
    pub reach: Option<f64>,
    /// Why certification failed, if it did.
    pub rejected: Option<String>,
}

/// The program along one direction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DirectionReach {
    /// Direction angle θ (degrees).
    pub angle_deg: f64,
    /// Largest certified distance along the ray (m; 0 when nothing was certified).
    pub reach: f64,
    /// Target position in the plane there (m).
    pub end: (f64, f64),
    /// Which start (or failure set) gave it.
    pub source: ReachSource,
    /// σ_crit at the best configuration.
    pub sigma: f64,
    /// Whether its straight roller segment from its start was feasible throughout.
    pub segment_feasible: bool,
    /// Every run.
    pub runs: Vec<ReachRun>,
    /// The best configuration (`None` when nothing was certified).
    #[serde(skip)]
    pub best: Option<Certified>,
}

/// The program along direction `u` (unit, planar) with angle `angle_deg`, for failure set
/// `failed` (0-based), from each start. Deterministic. `Err` only for a setup failure.
pub fn reach_direction(
    truss: &Truss,
    config: &ReachConfig,
    failed: &[usize],
    angle_deg: f64,
    u: (f64, f64),
    starts: &[ReachStart],
) -> Result<DirectionReach, AnalysisError> {
    let setup = Setup::new(truss, config, failed, u);
    let settings = SolverSettings {
        max_iter: config.max_iter,
        ..SolverSettings::default()
    };
    let mut solver = solvers::backend_with(&config.solver, settings)?;
    let mut runs = Vec::with_capacity(starts.len());
    let mut best: Option<(Certified, ReachSource)> = None;
    let n = truss.num_coords();
    for start in starts {
        // Stage 0: the feasible point nearest the start; stage 1: maximise t from the start;
        // stage 2: the feasible point nearest the stage-1 result.
        let mut from = start.pose.clone();
        for (stage, polish) in [(0, true), (1, false), (2, true)] {
            if stage == 1 {
                from = start.pose.clone();
            }
            let program = setup.program(&from, polish)?;
            let z0 = DVector::zeros(n + 1);
            let (status, iterations, x) = match solver.solve_generic(&program, &z0) {
                Ok((raw, _)) => (raw.status, raw.iterations, &from + raw.z.rows(0, n)),
                Err(e) => {
                    runs.push(ReachRun {
                        source: start.source.clone(),
                        polish,
                        status: Status::NumericalFailure.to_string(),
                        iterations: 0,
                        reach: None,
                        rejected: Some(e.to_string()),
                    });
                    break;
                }
            };
            let certified = certify(&setup, start, &x);
            runs.push(ReachRun {
                source: start.source.clone(),
                polish,
                status: status.to_string(),
                iterations,
                reach: certified.as_ref().ok().map(|c| c.reach),
                rejected: certified.as_ref().err().cloned(),
            });
            if let Ok(c) = certified {
                if !best.as_ref().is_some_and(|(b, _)| c.reach <= b.reach) {
                    best = Some((c, start.source.clone()));
                }
            }
            from = x;
        }
    }
    let p0 = truss.target_position(truss.nominal_pose());
    Ok(match best {
        Some((c, source)) if c.reach > 0.0 => DirectionReach {
            angle_deg,
            reach: c.reach,
            end: c.end,
            source,
            sigma: c.sigma,
            segment_feasible: c.segment_feasible,
            runs,
            best: Some(c),
        },
        _ => DirectionReach {
            angle_deg,
            reach: 0.0,
            end: (p0[0], p0[1]),
            source: ReachSource::None,
            sigma: truss.sigma_crit(truss.nominal_pose())?,
            segment_feasible: true,
            runs,
            best: None,
        },
    })
}
