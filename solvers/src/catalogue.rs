//! The registry's catalogue: the one place that spells the backend names, with a short typed
//! description of each backend, which ones this build compiles in, and the fallback order of
//! the workspace sweep. It sits below the backends (each takes its name from here) and below
//! [`crate::registry`], which builds a backend by name.

/// Name of the SQP backend with Clarabel QP subproblems.
pub const SQP_CLARABEL: &str = "sqp-clarabel";
/// Name of the linearised-OSQP backend.
pub const OSQP_LINEARISED: &str = "osqp-linearised";
/// Name of the argmin augmented-Lagrangian backend.
pub const ARGMIN: &str = "argmin";
/// Name of the NLopt SLSQP backend.
pub const NLOPT_SLSQP: &str = "nlopt-slsqp";

/// Every backend name, whether compiled in or not, in registry order.
pub const ALL_BACKENDS: [&str; 4] = [SQP_CLARABEL, OSQP_LINEARISED, ARGMIN, NLOPT_SLSQP];

/// The default backend (the fastest on testbed-2d in `truss bench`).
pub const DEFAULT_BACKEND: &str = SQP_CLARABEL;

/// The backend preferred for general NLPs such as the reach search's (several times faster
/// there than the others at the same certified results), when compiled in; see
/// [`default_reach_backend`].
pub const PREFERRED_REACH_BACKEND: &str = NLOPT_SLSQP;

/// What the registry knows about one backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BackendInfo {
    /// Registry name, as given to [`backend`](crate::registry::backend).
    pub name: &'static str,
    /// One line: the method.
    pub description: &'static str,
    /// Whether it accepts a nonlinear objective term f(z) (osqp-linearised refuses one with
    /// [`truss_opt::OptError::Unsupported`]).
    pub handles_nonlinear_objective: bool,
    /// Whether it factorises its QP/KKT systems sparse (Clarabel's and OSQP's QDLDL) rather
    /// than dense (nalgebra, NLopt's SLSQP).
    pub sparse_factorisation: bool,
    /// Whether it reports Lagrange multipliers of a successful solve.
    pub reports_multipliers: bool,
    /// Whether it is compiled into this build (its cargo feature).
    pub compiled: bool,
}

/// Every backend, in registry order ([`ALL_BACKENDS`]).
pub const BACKENDS: [BackendInfo; 4] = [
    BackendInfo {
        name: SQP_CLARABEL,
        description: "SQP; QP subproblems by Clarabel's interior-point method",
        handles_nonlinear_objective: true,
        sparse_factorisation: true,
        reports_multipliers: true,
        compiled: cfg!(feature = "sqp-clarabel"),
    },
    BackendInfo {
        name: OSQP_LINEARISED,
        description: "nonlinear rows linearised, each QP by OSQP (ADMM), re-linearised until they hold",
        handles_nonlinear_objective: false,
        sparse_factorisation: true,
        reports_multipliers: true,
        compiled: cfg!(feature = "osqp-linearised"),
    },
    BackendInfo {
        name: ARGMIN,
        description: "null-space elimination, augmented Lagrangian around argmin's L-BFGS, active-set Newton polish",
        handles_nonlinear_objective: true,
        sparse_factorisation: false,
        reports_multipliers: true,
        compiled: cfg!(feature = "argmin"),
    },
    BackendInfo {
        name: NLOPT_SLSQP,
        description: "NLopt's SLSQP with Hessian scaling",
        handles_nonlinear_objective: true,
        sparse_factorisation: false,
        reports_multipliers: false,
        compiled: cfg!(feature = "nlopt-slsqp"),
    },
];

/// The description of the backend called `name` (compiled in or not), None for an unknown
/// name.
pub fn backend_info(name: &str) -> Option<&'static BackendInfo> {
    BACKENDS.iter().find(|b| b.name == name)
}

/// Names of the backends compiled into this build (cargo features), in registry order.
pub fn available() -> Vec<&'static str> {
    BACKENDS
        .iter()
        .filter(|b| b.compiled)
        .map(|b| b.name)
        .collect()
}

/// The backends a sweep falls back to when `main` fails a step: the compiled-in ones among
/// nlopt-slsqp, sqp-clarabel and osqp-linearised other than `main`, in that order (fastest
/// on failing steps first). argmin is left out because on a step it cannot solve it runs to
/// its iteration cap, and it rescued no step the others had not (docs/solvers.md); a caller
/// may still name it explicitly.
pub fn fallback_order(main: &str) -> Vec<&'static str> {
    let compiled = available();
    [NLOPT_SLSQP, SQP_CLARABEL, OSQP_LINEARISED]
        .into_iter()
        .filter(|b| *b != main && compiled.contains(b))
        .collect()
}

/// [`PREFERRED_REACH_BACKEND`] when compiled in, else [`DEFAULT_BACKEND`].
pub fn default_reach_backend() -> &'static str {
    if available().contains(&PREFERRED_REACH_BACKEND) {
        PREFERRED_REACH_BACKEND
    } else {
        DEFAULT_BACKEND
    }
}
