//! Analyses of docs/conventions.md §4: the workspace of the target vertex by radial sweeps and by a
//! reachability program, per roller failure, and the DTCBF against a fixed threshold; the
//! manipulability study along the square path; Table I.
//!
//! - [`sweep`]: the paper's radial sweep along one direction (greedy control steps on the
//!   exact kinematics);
//! - [`reach`]: beyond the paper, the farthest target displacement along a direction over
//!   every configuration the (failed) robot can hold, a nonlinear program;
//! - [`regions`]: failure sets (scope, labels, ranking) and the regions of both methods;
//! - [`workspace`]: regions over all directions, failure sets, impact ranking, comparisons;
//! - [`polygon`]: the shoelace area.
//!
//! Imports run one way: `error`, `polygon` and `regions` at the bottom, then `sweep`, then
//! `reach` (which seeds from the sweep), then `workspace` on top; the flat re-exports below
//! are the public API.
//!
//! Directions run in parallel (rayon) and are independent and deterministic, so every
//! result is identical whatever the number of threads.

pub mod calibrate;
mod error;
pub mod manipulability;
#[cfg(feature = "figures")]
pub mod plots;
pub mod polygon;
pub mod reach;
pub mod regions;
pub mod sweep;
pub mod table_one;
pub mod workspace;

pub use error::AnalysisError;
pub use polygon::{area, signed_area};
pub use reach::{
    default_reach_solver, reach_direction, Certified, DirectionReach, ReachConfig, ReachRegion,
    ReachRun, ReachSource, ReachStart,
};
pub use regions::{failure_set, impact_ranking, set_label, FailureScope, MethodResult, RegionLike};
pub use sweep::{
    default_fallbacks, displacement_bound, fallbacks_for, sweep_direction, BarrierMode,
    DirectionSweep, StopReason, SweepConfig, SweepRegion, VerticalMotion,
};
pub use workspace::{
    analyse, compare_barriers, job_count, BarrierChoice, BarrierComparison, Method,
    SoonerDirection, WorkspaceAnalysis, WorkspaceConfig,
};
