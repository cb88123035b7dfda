//! The control library a researcher embeds: the controller, its settings, plants, estimators,
//! the failure detector, the square path and the tracking runs built from them
//! (docs/conventions.md §3). Builds with `default-features = false`: it needs nalgebra, rand,
//! serde, thiserror and the three lower crates only.
//!
//! - [`config`]: [`ControllerConfig`], the settings of the step problem;
//! - [`controller`]: [`Controller`], one period: goal → target velocity → step problem →
//!   roller command, halting on a failed solve;
//! - [`plant`]: the [`Plant`] trait and [`SimulatedPlant`] (roller space, lag, speed factors,
//!   encoders, bowing);
//! - [`estimator`]: open-loop and forward-kinematics estimators;
//! - [`detector`]: online detection of failed rollers and speed factors from the encoders;
//! - [`goal_loop`]: the closed loop itself, for any [`Plant`]: goals visited in turn;
//! - [`path`]: the square path and its tracking error;
//! - [`tracking`]: closed- and open-loop runs along the square and radial pushes.

pub mod config;
pub mod controller;
pub mod detector;
mod error;
pub mod estimator;
pub mod goal_loop;
pub mod path;
pub mod plant;
pub mod tracking;

pub use config::ControllerConfig;
pub use controller::{build_problem, ControlStep, Controller, HaltRecord};
pub use detector::{
    DetectorConfig, DetectorError, FailureDetection, FailureDetector, SpeedFactorEstimate,
    WindowTest,
};
pub use error::Error;
pub use estimator::{
    Estimator, EstimatorError, ForwardKinematicsConfig, ForwardKinematicsEstimator, Integrator,
    OpenLoopEstimator,
};
pub use goal_loop::{visit_goals, LoopLimits, LoopRecord};
pub use path::SquarePath;
pub use plant::{
    EdgeBowing, Plant, PlantError, SimulatedPlant, SimulatedPlantConfig, SpeedFactor, TimedFailure,
};
pub use tracking::{run_radial, run_track, LoopMode, RadialResult, TrackConfig, TrackResult};
