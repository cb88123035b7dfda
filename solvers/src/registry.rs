//! Backend registry: the one place that spells the backend names, with a short typed
//! description of each backend, construction by name and the fallback order of the
//! workspace sweep.

use thiserror::Error;
use truss_opt::{NlpSolver, SolverSettings};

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
    /// Registry name, as given to [`backend`].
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

/// An unknown or not-compiled-in backend name.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown solver {name:?}; valid solvers: {valid}")]
pub struct UnknownSolver {
    /// Name given.
    pub name: String,
    /// Comma-separated names compiled into this build.
    pub valid: String,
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

/// The backend called `name` with default settings.
pub fn backend(name: &str) -> Result<Box<dyn NlpSolver>, UnknownSolver> {
    backend_with(name, SolverSettings::default())
}

/// The backend called `name` with the given common settings.
pub fn backend_with(
    name: &str,
    settings: SolverSettings,
) -> Result<Box<dyn NlpSolver>, UnknownSolver> {
    let _ = &settings;
    match name {
        #[cfg(feature = "sqp-clarabel")]
        SQP_CLARABEL => Ok(Box::new(crate::sqp_clarabel::SqpClarabel::new(settings))),
        #[cfg(feature = "osqp-linearised")]
        OSQP_LINEARISED => Ok(Box::new(crate::osqp_linearised::OsqpLinearised::new(
            settings,
        ))),
        #[cfg(feature = "argmin")]
        ARGMIN => Ok(Box::new(crate::argmin_al::ArgminAugmentedLagrangian::new(
            settings,
        ))),
        #[cfg(feature = "nlopt-slsqp")]
        NLOPT_SLSQP => Ok(Box::new(crate::nlopt_slsqp::NloptSlsqp::new(settings))),
        _ => Err(UnknownSolver {
            name: name.to_string(),
            valid: available().join(", "),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_name_lists_the_valid_ones() {
        let e = backend("ipopt")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        for name in available() {
            assert!(e.contains(name), "{e}");
        }
    }

    #[test]
    fn every_available_name_resolves_to_itself() {
        for name in available() {
            let b = backend(name)
                .map(|b| b.name().to_string())
                .unwrap_or_default();
            assert_eq!(b, name);
        }
    }

    #[test]
    fn the_descriptions_follow_the_registry_order() {
        let names: Vec<_> = BACKENDS.iter().map(|b| b.name).collect();
        assert_eq!(names, ALL_BACKENDS.to_vec());
        assert_eq!(backend_info(ARGMIN).map(|b| b.name), Some(ARGMIN));
        assert!(backend_info("ipopt").is_none());
    }

    #[test]
    fn the_fallbacks_leave_out_the_main_backend_and_argmin() {
        let all = cfg!(all(
            feature = "sqp-clarabel",
            feature = "osqp-linearised",
            feature = "nlopt-slsqp"
        ));
        if all {
            assert_eq!(
                fallback_order(SQP_CLARABEL),
                vec![NLOPT_SLSQP, OSQP_LINEARISED]
            );
            assert_eq!(
                fallback_order(ARGMIN),
                vec![NLOPT_SLSQP, SQP_CLARABEL, OSQP_LINEARISED]
            );
        }
        for main in ALL_BACKENDS {
            let f = fallback_order(main);
            assert!(!f.contains(&main) && !f.contains(&ARGMIN));
        }
    }
}
