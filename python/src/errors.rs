//! Rust errors as Python exceptions: one class per Rust error family, all deriving from
//! `isotruss.IsotrussError`, each carrying the Rust error's one-line message unchanged.

use pyo3::create_exception;
use std::sync::{Mutex, MutexGuard};

use pyo3::exceptions::{PyException, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use solvers::truss_opt::{OptError, UnknownPrediction};
use solvers::UnknownSolver;
use truss_ctl::analysis::AnalysisError as RsAnalysisError;
use truss_ctl::cli::CliError;
use truss_ctl::{
    DetectorError as RsDetectorError, EstimatorError as RsEstimatorError,
    PlantError as RsPlantError,
};
use truss_model::ModelError;

create_exception!(
    isotruss,
    IsotrussError,
    PyException,
    "Base class of every isotruss error."
);
create_exception!(isotruss, TrussError, IsotrussError, "A truss description was rejected, or a kinematic quantity does not exist at the pose (Rust `ModelError`).");
create_exception!(
    isotruss,
    ProblemError,
    IsotrussError,
    "The step problem could not be composed or assembled (Rust `OptError`)."
);
create_exception!(
    isotruss,
    SolverError,
    IsotrussError,
    "Unknown backend name, or a backend failed outright (not a solve status)."
);
create_exception!(
    isotruss,
    PlantError,
    IsotrussError,
    "The simulated plant rejected its configuration or a command (Rust `PlantError`)."
);
create_exception!(
    isotruss,
    EstimatorError,
    IsotrussError,
    "A state estimator rejected its configuration or a reading (Rust `EstimatorError`)."
);
create_exception!(
    isotruss,
    DetectorError,
    IsotrussError,
    "The failure detector rejected its configuration or a reading (Rust `DetectorError`)."
);
create_exception!(
    isotruss,
    AnalysisError,
    IsotrussError,
    "An analysis (workspace, manipulability, Table I) could not be set up."
);

/// Conversion of a Rust error into the matching Python exception.
pub trait ToPyErr {
    /// The Python exception carrying this error's message.
    fn to_py(&self) -> PyErr;
}

/// `impl ToPyErr` mapping every value of a Rust error type to one exception class.
macro_rules! one_class {
    ($($rust:ty => $class:ident),* $(,)?) => {$(
        impl ToPyErr for $rust {
            fn to_py(&self) -> PyErr {
                $class::new_err(self.to_string())
            }
        }
    )*};
}

one_class!(
    ModelError => TrussError,
    UnknownSolver => SolverError,
    UnknownPrediction => PyValueError,
    RsEstimatorError => EstimatorError,
    RsDetectorError => DetectorError,
);

impl ToPyErr for OptError {
    fn to_py(&self) -> PyErr {
        match self {
            OptError::Model(m) => m.to_py(),
            OptError::Backend { .. } | OptError::Unsupported { .. } => {
                SolverError::new_err(self.to_string())
            }
            other => ProblemError::new_err(other.to_string()),
        }
    }
}

impl ToPyErr for RsPlantError {
    fn to_py(&self) -> PyErr {
        match self {
            RsPlantError::Model(m) => m.to_py(),
            other => PlantError::new_err(other.to_string()),
        }
    }
}

impl ToPyErr for truss_ctl::Error {
    fn to_py(&self) -> PyErr {
        use truss_ctl::Error as E;
        match self {
            E::Plant(e) => e.to_py(),
            E::Estimator(e) => e.to_py(),
            E::Opt(e) => e.to_py(),
            E::Model(e) => e.to_py(),
            E::Solver(e) => e.to_py(),
            E::Detector(e) => e.to_py(),
            other => IsotrussError::new_err(other.to_string()),
        }
    }
}

impl ToPyErr for RsAnalysisError {
    fn to_py(&self) -> PyErr {
        match self {
            RsAnalysisError::Model(e) => e.to_py(),
            RsAnalysisError::Opt(e) => e.to_py(),
            RsAnalysisError::Solver(e) => e.to_py(),
            other => AnalysisError::new_err(other.to_string()),
        }
    }
}

impl ToPyErr for CliError {
    fn to_py(&self) -> PyErr {
        match self {
            CliError::Model(e) => e.to_py(),
            CliError::Opt(e) => e.to_py(),
            CliError::UnknownSolver(e) => e.to_py(),
            CliError::Track(e) => e.to_py(),
            CliError::Input { message } | CliError::Usage { message } => {
                PyValueError::new_err(message.clone())
            }
            other => IsotrussError::new_err(other.to_string()),
        }
    }
}

/// `result.py()?`: a Rust result as a Python result.
pub trait PyResultExt<T> {
    /// Map the error to its Python exception.
    fn py(self) -> PyResult<T>;
}

impl<T, E: ToPyErr> PyResultExt<T> for Result<T, E> {
    fn py(self) -> PyResult<T> {
        self.map_err(|e| e.to_py())
    }
}

/// Add the exception classes to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("IsotrussError", py.get_type::<IsotrussError>())?;
    m.add("TrussError", py.get_type::<TrussError>())?;
    m.add("ProblemError", py.get_type::<ProblemError>())?;
    m.add("SolverError", py.get_type::<SolverError>())?;
    m.add("PlantError", py.get_type::<PlantError>())?;
    m.add("EstimatorError", py.get_type::<EstimatorError>())?;
    m.add("DetectorError", py.get_type::<DetectorError>())?;
    m.add("AnalysisError", py.get_type::<AnalysisError>())?;
    Ok(())
}

/// Lock a mutex; a poisoned one (a panic elsewhere) is a `RuntimeError`, never a panic.
pub fn lock<'a, T>(m: &'a Mutex<T>, what: &str) -> PyResult<MutexGuard<'a, T>> {
    m.lock().map_err(|_| {
        PyRuntimeError::new_err(format!(
            "{what} is unusable after an earlier internal error"
        ))
    })
}
