//! The OSQP side of the backend: the QP staged densely (`data`), its CSC pattern
//! (`pattern`), the workspace kept between calls and updated in place, the two-stage solve
//! and the independent check of its result (`workspace`).

mod data;
mod pattern;
mod workspace;

#[cfg(test)]
pub(crate) use data::SparseStage;
pub(crate) use data::{sym_upper_mul, HessianPattern, QpData, Shape};
pub(crate) use workspace::{QpOutcome, QpWorkspace};

#[cfg(test)]
mod tests;
