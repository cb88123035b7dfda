//! The radial sweep (docs/conventions.md §4, paper §IV-B/C): from the nominal pose, command the target
//! vertex outwards along one direction of the horizontal plane, step after step, until the
//! step problem fails, the rigidity threshold would be crossed, or progress stops.
//!
//! **One step** (period Δt, target speed s). With the target at p, the ray p₀ + r u and the
//! perpendicular error e = (p − p₀) − ((p − p₀)·u) u in the plane, the commanded target
//! velocity is
//!
//! b = −e/Δt (clipped to norm s) + √(s² − |e/Δt|²) u,   and in 3D with the z velocity held:
//! b_z = −(z − z₀)/Δt,
//!
//! i.e. the target moves at speed s along the ray and the drift off it (second-order in Δt)
//! is corrected in the next period. The step problem is the controller's
//! ([`crate::control::controller::build_problem`]: motion, rigid body, loop closure, broken rollers,
//! the DTCBF unless [`BarrierMode::Threshold`]) plus the length bounds
//! L_min ≤ L + Δt R ẋ when [`SweepConfig::length_bounds`] is on.
//!
//! **Exact kinematics.** The robot is integrated in roller space, as the plant of docs/conventions.md §3:
//! d ← d + Δt ḋ*, ḋ* = (Bᵀ)⁺ R ẋ* with the failed rollers' entries set to exactly zero,
//! x ← realise(L₀ + Bᵀ d) by Newton with continuation from the previous pose. Perimeters
//! are exact; Euler integration of ẋ would let them drift (docs/conventions.md §6). Whenever the step
//! satisfies its loop-closure and broken-roller rows (to the solver tolerance) this is
//! x ← realise(L + Δt R ẋ*), the pose the kinematic barrier prediction computes.
//!
//! **Stops** ([`StopReason`]): the step is not solved — by the backend, nor by any of
//! [`SweepConfig::fallbacks`] cold-started, and none of them returned a verified-feasible
//! step ([`SweepConfig::accept_feasible`]) — the paper's criterion with the DTCBF (a local
//! backend's iteration limit or numerical failure alone does not end a direction); with [`BarrierMode::Threshold`] the next pose has σ_crit < σ_min (the paper's
//! hard stop, the step is not taken); the next lengths have no realisation; the exact
//! kinematics did not follow the command — the realised target displacement differs from the
//! commanded Δt·b by more than [`SweepConfig::deviation`] of its length (progress stalls, or
//! the target jumps: near the rigidity boundary J(x) is large and the first-order motion
//! constraint A_move ẋ = b no longer describes a finite step; the step is not taken); the
//! maximum distance or step count is reached. The end point of a direction is therefore
//! always a pose the robot reached by steps that did what they were commanded to.
//!
//! **Layout.** `config` holds the settings and the bounds they default to, `step` one
//! period's command and checks, `direction` the loop along one direction, and `sets` the
//! regions of many failure sets, computed in parallel.

mod config;
mod direction;
mod sets;
mod step;

pub use config::{
    default_fallbacks, displacement_bound, fallbacks_for, BarrierMode, SweepConfig, VerticalMotion,
};
pub use direction::{sweep_direction, DirectionSweep, StopReason};
pub(crate) use sets::sweep_sets;
pub use sets::SweepRegion;
