//! The `isotruss._isotruss` extension module: a thin PyO3 layer over the isotruss crates.
//! It converts arrays, settings and errors and holds no control or optimisation logic; the
//! Python package `isotruss` (python/isotruss) re-exports it with documentation and stubs.
//!
//! One concern per file: `arrays` (NumPy ↔ nalgebra), `errors` (exception hierarchy),
//! `truss`, `pieces`, `problem` (Problem, solve, Solution), `control` (controller,
//! estimators, detector), `plant` (SimulatedPlant and the Python plant adaptor),
//! `closed_loop` (run_loop), `reports` (the `truss` subcommands' JSON reports), `studies`
//! (one workspace sweep job, and many in parallel), `bench` (the benchmark suite's problems).

use pyo3::prelude::*;

mod arrays;
mod bench;
mod closed_loop;
mod control;
mod errors;
mod pieces;
mod plant;
mod problem;
mod reports;
mod studies;
mod truss;

#[pymodule]
fn _isotruss(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add_class::<truss::PyTruss>()?;
    pieces::register(m)?;
    problem::register(m)?;
    control::register(m)?;
    m.add_class::<plant::PySimulatedPlant>()?;
    m.add_function(wrap_pyfunction!(closed_loop::run_loop, m)?)?;
    m.add_function(wrap_pyfunction!(reports::cli_json, m)?)?;
    studies::register(m)?;
    bench::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
