//! Backend registry: every compiled-in backend by name.

use thiserror::Error;
use truss_opt::{NlpSolver, SolverSettings};

/// Every backend name, whether compiled in or not.
pub const ALL_BACKENDS: [&str; 4] = ["sqp-clarabel", "osqp-linearised", "argmin", "nlopt-slsqp"];

/// The default backend (the fastest on testbed-2d in `truss bench`).
pub const DEFAULT_BACKEND: &str = "sqp-clarabel";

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
    ALL_BACKENDS
        .iter()
        .copied()
        .filter(|n| match *n {
            "sqp-clarabel" => cfg!(feature = "sqp-clarabel"),
            "osqp-linearised" => cfg!(feature = "osqp-linearised"),
            "argmin" => cfg!(feature = "argmin"),
            "nlopt-slsqp" => cfg!(feature = "nlopt-slsqp"),
            _ => false,
        })
        .collect()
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
        "sqp-clarabel" => Ok(Box::new(crate::sqp_clarabel::SqpClarabel::new(settings))),
        #[cfg(feature = "osqp-linearised")]
        "osqp-linearised" => Ok(Box::new(crate::osqp_linearised::OsqpLinearised::new(
            settings,
        ))),
        #[cfg(feature = "argmin")]
        "argmin" => Ok(Box::new(crate::argmin_al::ArgminAugmentedLagrangian::new(
            settings,
        ))),
        #[cfg(feature = "nlopt-slsqp")]
        "nlopt-slsqp" => Ok(Box::new(crate::nlopt_slsqp::NloptSlsqp::new(settings))),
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
}
