//! `isotruss.run_loop`: the closed loop of a controller, a plant (the Rust `SimulatedPlant` or
//! any Python object with the plant protocol) and an estimator, visiting goals in turn as
//! `truss track` visits the square's corners. The loop runs with the GIL released; a Python
//! plant takes it only inside its callbacks.

use nalgebra::DVector;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use truss_ctl::control::{visit_goals, LoopLimits};
use truss_ctl::FailureDetector;

use crate::arrays;
use crate::control::{
    detection_dict, ControllerCell, EstimatorKind, PyController, PyEstimator, PyFailureDetector,
};
use crate::errors::{lock, PyResultExt};
use crate::plant::{PyPlant, PySimulatedPlant};

fn v(x: &DVector<f64>) -> Vec<f64> {
    x.iter().copied().collect()
}

fn rows(xs: &[DVector<f64>]) -> Vec<Vec<f64>> {
    xs.iter().map(v).collect()
}

/// Run the closed loop: ``controller`` drives ``plant`` (a ``SimulatedPlant`` or any object
/// with the ``isotruss.PlantProtocol``) seen through ``estimator``, visiting the rows of
/// ``goals`` (``(K, D)``, m) in turn (a goal counts as reached within ``tolerance`` m of the
/// estimate), for at most ``max_steps`` periods. With a ``detector``, flagged rollers enter
/// A_broken and speed factors are compensated, as in ``truss track --detect``.
///
/// Returns a dict: ``steps``, ``halted_steps``, ``halts``, ``goals_reached``, ``completed``,
/// ``traced`` (true target positions, ``None`` if the plant has no ``positions()``),
/// ``estimated``, ``commands``, ``encoders`` (one more row than ``commands``),
/// ``solve_times_us``, ``barrier_min`` and ``detections``. An exception raised by a Python
/// plant stops the loop and is re-raised unchanged.
#[pyfunction]
#[pyo3(signature = (controller, plant, estimator, goals, max_steps = 600, tolerance = 0.005, detector = None, max_consecutive_halts = 20))]
#[allow(clippy::too_many_arguments)]
pub fn run_loop<'py>(
    py: Python<'py>,
    controller: PyRef<'py, PyController>,
    plant: &Bound<'py, PyAny>,
    estimator: PyRef<'py, PyEstimator>,
    goals: &Bound<'py, PyAny>,
    max_steps: usize,
    tolerance: f64,
    detector: Option<PyRef<'py, PyFailureDetector>>,
    max_consecutive_halts: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let truss = controller.truss.inner.clone();
    let goals: Vec<DVector<f64>> = arrays::rows(goals, "goals", Some(truss.dim()))?
        .into_iter()
        .map(DVector::from_vec)
        .collect();
    let lim = LoopLimits {
        max_steps,
        tolerance,
        max_consecutive_halts,
    };
    let mut cguard = lock(&controller.cell, "controller")?;
    let cell: &mut ControllerCell = &mut cguard;
    let mut eguard = lock(&estimator.inner, "estimator")?;
    let est: &mut EstimatorKind = &mut eguard;
    let mut dguard = match &detector {
        Some(d) => Some(lock(&d.inner, "detector")?),
        None => None,
    };
    let det: Option<&mut FailureDetector> = dguard.as_deref_mut();
    let (record, has_pose) = if let Ok(sim) = plant.downcast::<PySimulatedPlant>() {
        let sim = sim.get();
        let mut pguard = lock(&sim.inner, "plant")?;
        let p: &mut truss_ctl::SimulatedPlant = &mut pguard;
        let r = py.allow_threads(|| {
            cell.with_dependent_mut(|_, c| {
                visit_goals(&truss, c, p, est.as_dyn(), det, &goals, &lim, true)
            })
        });
        (r.py()?, true)
    } else {
        let mut p = PyPlant::new(plant, &truss, truss.nominal_pose().clone())?;
        let has_pose = p.has_positions();
        let r = py.allow_threads(|| {
            cell.with_dependent_mut(|_, c| {
                visit_goals(&truss, c, &mut p, est.as_dyn(), det, &goals, &lim, has_pose)
            })
        });
        if let Some(e) = p.error.take() {
            return Err(e);
        }
        (r.py()?, has_pose)
    };
    let ctl = cell.borrow_dependent();
    let m = truss.num_rollers();
    let d = PyDict::new(py);
    d.set_item("steps", record.steps)?;
    d.set_item("halted_steps", ctl.halts().len())?;
    d.set_item(
        "halts",
        ctl.halts()
            .iter()
            .map(|h| (h.step, h.reason.clone()))
            .collect::<Vec<_>>(),
    )?;
    d.set_item("goals_reached", record.goals_reached)?;
    d.set_item("completed", record.goals_reached == goals.len())?;
    let traced = has_pose.then(|| arrays::out_rows(py, &rows(&record.traced), truss.dim()));
    d.set_item("traced", traced)?;
    d.set_item(
        "estimated",
        arrays::out_rows(py, &rows(&record.estimated), truss.dim()),
    )?;
    d.set_item("commands", arrays::out_rows(py, &rows(&record.commands), m))?;
    d.set_item("encoders", arrays::out_rows(py, &rows(&record.encoders), m))?;
    d.set_item("solve_times_us", arrays::out_slice(py, &record.solve_us))?;
    d.set_item("barrier_min", record.barrier_min)?;
    let det: Vec<_> = record
        .detections
        .iter()
        .map(|x| detection_dict(py, x))
        .collect::<PyResult<_>>()?;
    d.set_item("detections", det)?;
    Ok(d)
}
