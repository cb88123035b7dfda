//! The reachability program's settings, starts and results.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use truss_model::Truss;

use crate::analysis::error::AnalysisError;
use crate::analysis::regions::{region_like, set_label};
use crate::analysis::sweep::{displacement_bound, VerticalMotion};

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
    /// Upper bound on t (m); `None`: [`displacement_bound`].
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
    /// Non-adjacent tubes keep at least this distance (m) in every certified configuration,
    /// as the clearance piece keeps them in a sweep; `None`: tubes may pass through each
    /// other, as in the model. Default `None`.
    pub clearance: Option<f64>,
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
            clearance: None,
        }
    }
}

/// The default backend of the program: `nlopt-slsqp` when compiled in (on this general NLP
/// the fastest of the backends at the same certified results, docs/analysis-notes.md), else
/// [`solvers::DEFAULT_BACKEND`] (the fastest on control steps).
pub fn default_reach_solver() -> &'static str {
    solvers::default_reach_backend()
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
        if let Some(c) = self.clearance {
            if !(c.is_finite() && c > 0.0) {
                return Err(AnalysisError::config(
                    "clearance",
                    format!("{c} m must be positive"),
                ));
            }
        }
        solvers::backend(&self.solver)?;
        Ok(())
    }

    pub(crate) fn max_distance_for(&self, truss: &Truss) -> f64 {
        self.max_distance
            .unwrap_or_else(|| displacement_bound(truss))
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
            ReachSource::Superset { rollers } => set_label(rollers),
            ReachSource::Projected { rollers } => format!("projected {}", set_label(rollers)),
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

/// A reach region: one failure set, every direction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReachRegion {
    /// Failed rollers, 1-based labels.
    pub rollers: Vec<usize>,
    /// Area (m²).
    pub area_m2: f64,
    /// Per direction, in direction order (after the monotone maximum).
    pub directions: Vec<DirectionReach>,
}

region_like!(ReachRegion);
