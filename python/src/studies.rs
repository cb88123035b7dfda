//! Workspace sweeps as independent jobs: one (failure set, direction) sweep
//! (`sweep_direction`, the job `truss workspace` runs per direction), many of them in
//! parallel on rayon, and the region area. `isotruss.studies` maps the same jobs over a Dask
//! cluster; both give identical results because each job is deterministic.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use truss_ctl::analysis::{area, sweep_direction, AnalysisError, DirectionSweep, SweepConfig};

use crate::arrays;
use crate::control::settings;
use crate::errors::PyResultExt;
use crate::truss::PyTruss;

fn sweep_dict<'py>(py: Python<'py>, s: &DirectionSweep) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("angle_deg", s.angle_deg)?;
    d.set_item("end", (s.end.0, s.end.1))?;
    d.set_item("reach", s.reach)?;
    d.set_item("steps", s.steps)?;
    d.set_item("rescued", s.rescued)?;
    d.set_item("unconverged", s.unconverged)?;
    d.set_item("stop", s.stop.name())?;
    d.set_item("stop_description", s.stop.describe())?;
    d.set_item("sigma_min_seen", s.sigma_min_seen)?;
    d.set_item("sigma_trace", arrays::out_slice(py, &s.sigma_trace))?;
    let path: Vec<Vec<f64>> = s.path.iter().map(|&(x, y)| vec![x, y]).collect();
    d.set_item("path", arrays::out_rows(py, &path, 2))?;
    d.set_item("end_rollers", arrays::out1(py, &s.end_rollers))?;
    d.set_item("end_pose", arrays::out1(py, &s.end_pose))?;
    Ok(d)
}

/// The sweep settings of keyword arguments (``SweepConfig`` field names: ``directions``,
/// ``barrier`` ("dtcbf"/"threshold"), ``prediction``, ``sigma_min``, ``alpha``,
/// ``length_bounds``, ``speed_limit``, ``solver``, ``fallbacks``, …), checked.
fn config(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<SweepConfig> {
    let c: SweepConfig = settings("sweep settings", kwargs)?;
    c.validate().py()?;
    Ok(c)
}

/// Sweep direction ``k`` (0 … directions−1) for the failed rollers ``failed`` (1-based
/// labels): the dict of one ``DirectionSweep``. The GIL is released while it runs.
#[pyfunction]
#[pyo3(signature = (truss, failed, k, **sweep))]
pub fn sweep_job<'py>(
    py: Python<'py>,
    truss: &PyTruss,
    failed: Vec<usize>,
    k: usize,
    sweep: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let c = config(sweep)?;
    let failed = truss.indices(&failed)?;
    let t = &truss.inner;
    let s = py
        .allow_threads(|| sweep_direction(t, &c, &failed, k))
        .py()?;
    sweep_dict(py, &s)
}

/// Many ``sweep_job``s in parallel on rayon (as ``truss workspace`` runs them), results in
/// job order. ``jobs`` is a list of ``(failed, k)``.
#[pyfunction]
#[pyo3(signature = (truss, jobs, **sweep))]
pub fn sweep_jobs<'py>(
    py: Python<'py>,
    truss: &PyTruss,
    jobs: Vec<(Vec<usize>, usize)>,
    sweep: Option<&Bound<'py, PyDict>>,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let c = config(sweep)?;
    let jobs: Vec<(Vec<usize>, usize)> = jobs
        .into_iter()
        .map(|(f, k)| Ok((truss.indices(&f)?, k)))
        .collect::<PyResult<_>>()?;
    let t = &truss.inner;
    let results: Result<Vec<DirectionSweep>, AnalysisError> = py.allow_threads(|| {
        jobs.par_iter()
            .map(|(f, k)| sweep_direction(t, &c, f, *k))
            .collect()
    });
    results.py()?.iter().map(|s| sweep_dict(py, s)).collect()
}

/// Area (m²) of the polygon through ``points`` ``(n, 2)`` in order (the shoelace formula
/// ``truss workspace`` uses).
#[pyfunction]
pub fn polygon_area(points: &Bound<'_, PyAny>) -> PyResult<f64> {
    let rows = arrays::rows(points, "points", Some(2))?;
    let pts: Vec<(f64, f64)> = rows.iter().map(|r| (r[0], r[1])).collect();
    Ok(area(&pts))
}

/// Add the study functions to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(sweep_job, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_jobs, m)?)?;
    m.add_function(wrap_pyfunction!(polygon_area, m)?)?;
    Ok(())
}
