//! Plumbing shared by the backends: validation of the problem and the start, and the Armijo
//! sufficient-decrease test of the merit line searches. (The constraint violation measure
//! itself is truss-opt's [`truss_opt::Violation`].)

pub(crate) mod input;
pub(crate) mod line_search;
