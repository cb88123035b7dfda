#![doc = include_str!("../README.md")]

#[cfg(feature = "argmin")]
pub mod argmin_al;
pub mod catalogue;
#[cfg(any(
    feature = "sqp-clarabel",
    feature = "osqp-linearised",
    feature = "argmin",
    feature = "nlopt-slsqp"
))]
mod common;
#[cfg(feature = "conformance")]
pub mod conformance;
#[cfg(feature = "nlopt-slsqp")]
pub mod nlopt_slsqp;
#[cfg(feature = "osqp-linearised")]
pub mod osqp_linearised;
pub mod registry;
#[cfg(feature = "sqp-clarabel")]
pub mod sqp_clarabel;

pub use registry::{
    available, backend, backend_info, backend_with, default_reach_backend, fallback_order,
    BackendInfo, UnknownSolver, ALL_BACKENDS, ARGMIN, BACKENDS, DEFAULT_BACKEND, NLOPT_SLSQP,
    OSQP_LINEARISED, PREFERRED_REACH_BACKEND, SQP_CLARABEL,
};
pub use truss_opt;
