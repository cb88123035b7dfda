//! The closed loop itself, for any plant: each period the controller steps from the
//! estimate towards the current goal, the plant applies the command, the estimator reads the
//! encoders and (optionally) the failure detector flags rollers and speed factors for the
//! controller. Goals are visited in turn; a goal counts as reached when the *estimate* of the
//! target is within the tolerance of it, as on the robot. [`run_track`](super::run_track)
//! runs it around a [`SimulatedPlant`](super::SimulatedPlant) along the square; a hardware or
//! foreign-language plant runs it through the [`Plant`] trait.

use nalgebra::DVector;
use truss_model::Truss;

use crate::control::controller::Controller;
use crate::control::detector::{FailureDetection, FailureDetector};
use crate::control::estimator::Estimator;
use crate::control::plant::Plant;

/// When a goal-visiting loop stops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopLimits {
    /// Give up after this many periods.
    pub max_steps: usize,
    /// A goal is reached when the estimated target is within this distance of it (m).
    pub tolerance: f64,
    /// Stop after this many halted periods in a row.
    pub max_consecutive_halts: usize,
}

/// What a goal-visiting loop recorded, one entry per period unless stated.
#[derive(Debug, Clone, Default)]
pub struct LoopRecord {
    /// Periods run.
    pub steps: usize,
    /// Goals reached (all of them when the loop completed).
    pub goals_reached: usize,
    /// The period count when the first goal was reached (None if it never was).
    pub first_reached_at: Option<usize>,
    /// True target positions after each period (m); empty when the plant's pose is not
    /// ground truth (`measure_truth` false, or a plant without a pose).
    pub traced: Vec<DVector<f64>>,
    /// Estimated target positions after each period (m).
    pub estimated: Vec<DVector<f64>>,
    /// Roller commands (m/s).
    pub commands: Vec<DVector<f64>>,
    /// Encoder readings (m), one more than the commands: the first is before the first period.
    pub encoders: Vec<DVector<f64>>,
    /// Solve times of the periods with a solution (µs).
    pub solve_us: Vec<f64>,
    /// Smallest σ_crit of the true pose, the start included (NaN when not measured).
    pub barrier_min: f64,
    /// Rollers the detector flagged, in order.
    pub detections: Vec<FailureDetection>,
}

/// Run the loop from the nominal pose (the estimator and detector are reset to it and to the
/// plant's first encoder readings) until every goal is reached, `limits.max_steps` periods
/// have run, or the controller halted `limits.max_consecutive_halts` periods in a row. With
/// `measure_truth`, the traced path and σ_crit are recorded from the plant's true pose
/// whenever it reports one ([`Plant::pose`] is `Some`); a period without one is not traced.
#[allow(clippy::too_many_arguments)]
pub fn visit_goals(
    truss: &Truss,
    controller: &mut Controller<'_>,
    plant: &mut dyn Plant,
    estimator: &mut dyn Estimator,
    mut detector: Option<&mut FailureDetector>,
    goals: &[DVector<f64>],
    limits: &LoopLimits,
    measure_truth: bool,
) -> Result<LoopRecord, crate::Error> {
    let dt = controller.config().dt;
    estimator.reset(truss.nominal_pose(), plant.encoders())?;
    if let Some(d) = detector.as_deref_mut() {
        d.reset(plant.encoders())?;
    }
    let mut r = LoopRecord {
        encoders: vec![plant.encoders().clone()],
        barrier_min: match truth(plant, measure_truth) {
            Some(x) => truss.sigma_crit(x)?,
            None => f64::NAN,
        },
        ..LoopRecord::default()
    };
    let mut consecutive_halts = 0;
    while r.steps < limits.max_steps {
        let estimate = estimator.estimate().clone();
        while r.goals_reached < goals.len()
            && (truss.target_position(&estimate) - &goals[r.goals_reached]).norm()
                <= limits.tolerance
        {
            r.goals_reached += 1;
            r.first_reached_at.get_or_insert(r.steps);
        }
        if r.goals_reached == goals.len() {
            break;
        }
        let out = controller.step(&estimate, &goals[r.goals_reached]);
        if let Some(s) = &out.solution {
            r.solve_us.push(s.solve_time.as_secs_f64() * 1e6);
        }
        consecutive_halts = if out.halted { consecutive_halts + 1 } else { 0 };
        plant.apply(&out.command, dt)?;
        estimator.update(&out.xdot, plant.encoders(), dt)?;
        if let Some(d) = detector.as_deref_mut() {
            for detection in d.update(&out.command, plant.encoders(), dt)? {
                controller.add_failure(detection.roller)?;
                r.detections.push(detection);
            }
            let factors = d.compensation();
            controller.set_speed_factors(factors.iter().any(|&f| f != 1.0).then_some(factors))?;
        }
        r.commands.push(out.command.clone());
        r.encoders.push(plant.encoders().clone());
        r.steps += 1;
        if let Some(x) = truth(plant, measure_truth) {
            r.barrier_min = r.barrier_min.min(truss.sigma_crit(x)?);
            r.traced.push(truss.target_position(x));
        }
        r.estimated
            .push(truss.target_position(estimator.estimate()));
        if consecutive_halts >= limits.max_consecutive_halts {
            break;
        }
    }
    Ok(r)
}

/// The plant's true pose when it is to be measured and the plant knows it.
fn truth(plant: &dyn Plant, measure: bool) -> Option<&DVector<f64>> {
    if measure {
        plant.pose()
    } else {
        None
    }
}
