//! What the manipulability study returns.

use serde::Serialize;

use super::measures::MeasureSeries;
use crate::control::controller::HaltRecord;

/// One ellipse of an [`EllipseInstant`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EllipseRecord {
    /// "all rollers" or the failed roller's label.
    pub label: String,
    /// E (2 × 2, row-major), see [`ellipse_matrix`](super::ellipse_matrix).
    pub matrix: [[f64; 2]; 2],
}

/// The ellipses at one chosen instant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EllipseInstant {
    /// What the instant is, e.g. "corner 2 (lower right)".
    pub label: String,
    /// Sample index into the series.
    pub sample: usize,
    /// Time (s).
    pub time: f64,
    /// Target position (D, m).
    pub target: Vec<f64>,
    /// J_t of the full robot (D rows of m entries).
    pub task_jacobian: Vec<Vec<f64>>,
    /// The full robot's ellipse first, then one per failed roller.
    pub ellipses: Vec<EllipseRecord>,
}

/// The outcome of [`run_manipulability`](super::run_manipulability). Samples are the start pose (t = 0) and the pose
/// after every period (t = k Δt).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ManipulabilityResult {
    /// Truss name.
    pub truss: String,
    /// Dimension D.
    pub dim: usize,
    /// Control period Δt (s).
    pub dt: f64,
    /// Sample times (s).
    pub time: Vec<f64>,
    /// Target position at every sample (D, m).
    pub target: Vec<Vec<f64>>,
    /// Pose at every sample (D·N, m).
    #[serde(skip)]
    pub poses: Vec<Vec<f64>>,
    /// How far the robot extends at every sample: the target's distance from the centroid
    /// of the vertices with a fixed coordinate (m).
    pub extension: Vec<f64>,
    /// The target's distance from its start (nominal) position at every sample (m).
    pub displacement: Vec<f64>,
    /// Distance from the neutral configuration at every sample: ‖L(x) − L_0‖ (m).
    pub length_deviation: Vec<f64>,
    /// Correlations of the full robot's measures with those distances.
    pub trends: Trends,
    /// M_max: the full robot's largest manipulability along the trajectory.
    pub m_max: f64,
    /// Sample where M_max is attained (the first, if several).
    pub m_max_sample: usize,
    /// The full robot.
    pub full: MeasureSeries,
    /// One series per failed roller, R1 first.
    pub failures: Vec<MeasureSeries>,
    /// Ellipses at four instants: the first arrival at each of the square's four corners, or
    /// four evenly spaced samples if the path was not completed.
    pub instants: Vec<EllipseInstant>,
    /// Whether the ellipses of a 3D truss are its horizontal (x–y) shadow.
    pub ellipses_projected: bool,
    /// Periods run.
    pub steps: usize,
    /// Periods in which the controller halted.
    pub halted_steps: usize,
    /// Corners reached, of 5 (the square is closed).
    pub corners_reached: usize,
    /// Whether the square was completed.
    pub completed: bool,
    /// Halted periods with their reason.
    pub halts: Vec<HaltRecord>,
}

impl ManipulabilityResult {
    /// Failed rollers (0-based) from most to least severe: by mean M/M_max, ascending
    /// (ties by label).
    pub fn ranking(&self) -> Vec<usize> {
        let mut order: Vec<&MeasureSeries> = self.failures.iter().collect();
        order.sort_by(|a, b| a.retention.mean.total_cmp(&b.retention.mean));
        order.iter().filter_map(|s| s.roller).collect()
    }
}

/// Pearson correlation coefficients r ∈ [−1, 1] over the samples, full robot (NaN when a
/// series is constant): the paper's trends, "the index grows as the robot extends outward"
/// (r > 0 for M against extension) and "anisotropy worsens away from the neutral
/// configuration" (r > 0 for κ against displacement and length deviation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Trends {
    /// r(M, extension).
    pub manipulability_vs_extension: f64,
    /// r(κ, extension).
    pub condition_vs_extension: f64,
    /// r(κ, displacement).
    pub condition_vs_displacement: f64,
    /// r(κ, length deviation).
    pub condition_vs_length_deviation: f64,
}
