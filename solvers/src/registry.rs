//! Backend registry: a backend built by name. The names, descriptions and fallback order
//! are in [`crate::catalogue`], re-exported here.

use thiserror::Error;
use truss_opt::{NlpSolver, SolverSettings};

pub use crate::catalogue::{
    available, backend_info, default_reach_backend, fallback_order, BackendInfo, ALL_BACKENDS,
    ARGMIN, BACKENDS, DEFAULT_BACKEND, NLOPT_SLSQP, OSQP_LINEARISED, PREFERRED_REACH_BACKEND,
    SQP_CLARABEL,
};

/// An unknown or not-compiled-in backend name.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown solver {name:?}; valid solvers: {valid}")]
pub struct UnknownSolver {
    /// Name given.
    pub name: String,
    /// Comma-separated names compiled into this build.
    pub valid: String,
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
