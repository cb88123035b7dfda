//! Cross-crate and cross-backend tests of isotruss live in `tests/`; this library only
//! holds shared helpers.

/// Construct a registered backend, panicking with the registry's message in tests.
pub fn make(name: &str) -> Box<dyn solvers::truss_opt::NlpSolver> {
    match solvers::backend(name) {
        Ok(b) => b,
        Err(e) => panic!("{e}"),
    }
}
