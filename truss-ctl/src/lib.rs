//! Closed-loop control of isoperimetric truss robots (docs/conventions.md §3–5).
//!
//! The crate is split by concern, each part behind a cargo feature so that a controller
//! embedded in another program compiles none of the command-line, plotting or parallel
//! crates:
//!
//! | module | feature | holds |
//! |---|---|---|
//! | [`control`] | always | controller, settings, plants, estimators, detector, path, tracking |
//! | `analysis` | `analysis` (rayon) | workspace sweeps and reachability, manipulability, Table I |
//! | `figures` | `figures` (plotters) | SVG/PNG figures and CSV data |
//! | `bench` | `bench` | per-step timing and the scaling study |
//! | `cli` | `cli` (clap, indicatif, serde_json) | the `truss` command |
//!
//! Default features enable everything. With `default-features = false` only [`control`]
//! is built.
//!
//! # A closed loop in ten lines
//!
//! The testbed's target follows a goal 5 cm to the right, the controller seeing the robot
//! through forward kinematics of its (noisy, quantised) encoders:
//!
//! ```
//! use truss_ctl::{Controller, ControllerConfig, Estimator, ForwardKinematicsEstimator, Plant,
//!                 SimulatedPlant, SimulatedPlantConfig};
//! # fn main() -> Result<(), truss_ctl::Error> {
//! let truss = truss_model::preset("testbed-2d")?;
//! let mut plant = SimulatedPlant::new(&truss, SimulatedPlantConfig::default())?;
//! let mut estimator = ForwardKinematicsEstimator::new(&truss, Default::default())?;
//! estimator.reset(plant.pose(), plant.encoders())?;
//! let solver = solvers::backend(solvers::DEFAULT_BACKEND)?;
//! let mut controller = Controller::new(&truss, ControllerConfig::default(), solver, vec![])?;
//! let goal = truss.target_position(plant.pose()) + nalgebra::DVector::from_vec(vec![0.05, 0.0]);
//! // One record kept across periods: `step_into` reuses its buffers (`step` returns a new one).
//! let mut step = truss_ctl::ControlStep::empty();
//! for _ in 0..4 {
//!     controller.step_into(estimator.estimate(), &goal, &mut step);
//!     plant.apply(&step.command, controller.config().dt)?;
//!     estimator.update(&step.xdot, plant.encoders(), controller.config().dt)?;
//! }
//! let reached = truss.target_position(plant.pose())[0] - truss.target_position(truss.nominal_pose())[0];
//! assert!(reached > 0.04, "the target moved {reached} m towards the goal");
//! # Ok(()) }
//! ```

pub mod control;

#[cfg(feature = "analysis")]
pub mod analysis;
#[cfg(feature = "bench")]
pub mod bench;
#[cfg(feature = "cli")]
pub mod cli;
#[cfg(feature = "figures")]
pub mod figures;
#[cfg(feature = "hardware")]
pub mod hardware;

pub use control::{
    ControlStep, Controller, ControllerConfig, DetectorConfig, DetectorError, EdgeBowing, Error,
    Estimator, EstimatorError, FailureDetection, FailureDetector, ForwardKinematicsConfig,
    ForwardKinematicsEstimator, Integrator, OpenLoopEstimator, Plant, PlantError, SimulatedPlant,
    SimulatedPlantConfig, SpeedFactor, SpeedFactorEstimate, TimedFailure, WindowTest,
};
