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
//!                d_ef(x) ≥ c                     (edges sharing no joint, with a clearance c)
//!
//! Every feasible x is a configuration of the tubes with d = (Bᵀ)⁺(L(x) − L₀), d_F = 0, that
//! holds rigid with margin σ_min: a failure adds equality rows, so the feasible set can only
//! shrink. Rows j ≥ 1 of the σ block are implied by row 0 but carry the gradients of the other
//! singular pairs, which matters where σ_crit is repeated (docs/conventions.md §1).
//!
//! **Solution.** A local solver (any backend of the registry, on a [`GenericNlp`](solvers::truss_opt::GenericNlp) in
//! variables z = [x − x_s; t − t_s], so z = 0 is the start) is run from each start given
//! ([`crate::analysis::workspace`] describes how `search` chooses them), in three stages: the feasible point nearest
//! the start (min ½‖z‖² with every bound raised by a small margin), max t from the start, and
//! the feasible point nearest that result. The solver's word is not taken: each returned point
//! is *certified*: d is recomputed from the lengths, d_F set to exactly 0, the
//! pose realised from those tube lengths, and σ_crit (a fresh SVD), lengths, triangle margins
//! and the distance to the ray are measured; the pose must be on the nominal branch — the sign
//! of det [R; A_fixed] and, in 2D, every triangle's orientation as at the nominal pose, and the
//! realisation reached by continuation along a path from the start (the straight line in x,
//! or the straight roller segment) must be this pose. The direction's reach is the largest
//! certified t. It is a lower bound on the true maximum (the solver is local), never an
//! overestimate: every reported point is a verified configuration.
//!
//! **Layout.** `types` holds the settings, starts and results, `program` the NLP's rows,
//! `certify` the check of a returned point, `direction` the program along one direction, and
//! `search` the starts, laps and exchange over directions and failure sets.

mod certify;
mod direction;
mod program;
mod search;
mod types;

pub use direction::reach_direction;
pub(crate) use search::reach_method;
pub use types::{
    default_reach_solver, Certified, DirectionReach, ReachConfig, ReachRegion, ReachRun,
    ReachSource, ReachStart,
};
