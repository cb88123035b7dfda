#![doc = include_str!("../README.md")]

#[cfg(feature = "argmin")]
pub mod argmin_al;
#[cfg(feature = "conformance")]
pub mod conformance;
#[cfg(feature = "nlopt-slsqp")]
pub mod nlopt_slsqp;
#[cfg(feature = "osqp-linearised")]
pub mod osqp_linearised;
mod registry;
#[cfg(feature = "sqp-clarabel")]
pub mod sqp_clarabel;

pub use registry::{
    available, backend, backend_with, UnknownSolver, ALL_BACKENDS, DEFAULT_BACKEND,
};
pub use truss_opt;
