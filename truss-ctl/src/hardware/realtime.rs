//! The real-time loop behind `truss run`: the goal-visiting loop of
//! [`visit_goals`](crate::control::visit_goals) on a [`HardwarePlant`], paced by the wall
//! clock, with the halts a robot needs and a log line per period.
//!
//! Each period k, at the deadline of period k − 1 (docs/hardware.md "Faults"):
//! 1. rollers the plant reports lost (silent past the roller time-out, or flagged `LOST`) or
//!    that flag `STALLED`/`OVER_CURRENT` are declared failed: to the failure detector when
//!    there is one, and to the controller, which continues without them;
//! 2. if a working roller's telemetry is older than [`RealtimeSettings::late_after`], the
//!    period is a halt (`late-telemetry`) and no solve is attempted;
//! 3. otherwise the controller solves; a failed solve is a halt (`solve-failed`), and a solve
//!    that took longer than [`RealtimeSettings::solve_budget`] of the period is a halt
//!    (`missed-period`): its command would arrive too late to be the one planned;
//! 4. a halted period commands stop-all (repeated through the period), any other the
//!    setpoints; then the estimator and detector read the encoders. Between the two samples
//!    that bound the period ([`HardwarePlant::last_interval`], Δt up to the jitter of the wall
//!    clock) two commands were in force: the previous one (or stop-all) while the PC solved,
//!    until the new setpoints went out, then the new one until the poll
//!    ([`HardwarePlant::last_applied`]). The estimator and detector are given the interval and
//!    the time-weighted mean of the two commands, which is what the robot did; integrating the
//!    new command alone over its own time would lose the solve gap every period (about 1 % of
//!    the motion of an open-loop run at time scale 2).
//!
//! In lockstep ([`HardwareConfig::lockstep`](super::HardwareConfig::lockstep)) the device
//! waits for the PC: there is no solve gap (the interval and the applied time are both Δt)
//! and no budget to miss, so step 3 never halts for `missed-period`.
//!
//! Every period appends one JSON line to the log and flushes it, so a crash loses nothing.
//! On any error, and when `interrupt` is set, stop-all is sent before returning.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use nalgebra::DVector;
use serde::Serialize;
use serde_json::json;
use truss_model::Truss;

use super::plant::HardwarePlant;
use super::protocol::Flags;
use super::HardwareError;
use crate::control::controller::Controller;
use crate::control::detector::{FailureDetection, FailureDetector};
use crate::control::estimator::Estimator;
use crate::control::goal_loop::LoopLimits;
use crate::control::plant::Plant;

/// Settings of the real-time loop beyond the goal loop's limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealtimeSettings {
    /// A solve may take at most this fraction of the period (wall clock). Default 0.5.
    pub solve_budget: f64,
    /// A working roller's telemetry older than this (device s) halts the period. Default 0.3.
    pub late_after: f64,
}

impl Default for RealtimeSettings {
    fn default() -> Self {
        Self {
            solve_budget: 0.5,
            late_after: 0.3,
        }
    }
}

/// Why a period was halted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum HaltCause {
    /// The solve took longer than the budget.
    MissedPeriod,
    /// The solve failed (status or assembly error).
    SolveFailed,
    /// Telemetry of a working roller was late.
    LateTelemetry,
}

impl HaltCause {
    /// The name used in the log.
    pub fn name(self) -> &'static str {
        match self {
            HaltCause::MissedPeriod => "missed-period",
            HaltCause::SolveFailed => "solve-failed",
            HaltCause::LateTelemetry => "late-telemetry",
        }
    }
}

/// A halted period.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RealtimeHalt {
    /// Period index (0-based).
    pub step: usize,
    /// Cause.
    pub cause: HaltCause,
    /// Details, one line.
    pub detail: String,
}

/// What the real-time loop recorded.
#[derive(Debug, Clone, Default)]
pub struct RealtimeRecord {
    /// Periods run.
    pub steps: usize,
    /// Goals reached.
    pub goals_reached: usize,
    /// Period count when the first goal was reached.
    pub first_reached_at: Option<usize>,
    /// True target positions after each period (only from a device that reports truth).
    pub traced: Vec<DVector<f64>>,
    /// Estimated target positions after each period.
    pub estimated: Vec<DVector<f64>>,
    /// Smallest σ_crit of the true pose (of the estimate when the device reports no truth).
    pub barrier_min: f64,
    /// Solve times of the periods that solved (µs).
    pub solve_us: Vec<f64>,
    /// Halted periods with their causes.
    pub halts: Vec<RealtimeHalt>,
    /// Rollers declared failed, in order (detector statistics or hardware reports).
    pub detections: Vec<FailureDetection>,
    /// The last estimate of the full pose.
    pub final_estimate: Option<DVector<f64>>,
    /// The last true pose, if the device reports one.
    pub final_truth: Option<DVector<f64>>,
}

/// Write one JSON line and flush it.
fn log_line(log: &mut dyn Write, v: &serde_json::Value) -> Result<(), HardwareError> {
    let mut s = v.to_string();
    s.push('\n');
    log.write_all(s.as_bytes())
        .and_then(|()| log.flush())
        .map_err(|e| HardwareError::Io {
            what: "write the run log".into(),
            message: e.to_string(),
        })
}

fn vec_of(v: &DVector<f64>) -> Vec<f64> {
    v.iter().copied().collect()
}

/// Run the loop (module documentation). Errors are returned after stop-all was sent and an
/// `error` line was logged; the record so far is lost only for errors, the log keeps it.
#[allow(clippy::too_many_arguments)]
pub fn run_realtime(
    truss: &Truss,
    controller: &mut Controller<'_>,
    plant: &mut HardwarePlant,
    estimator: &mut dyn Estimator,
    detector: Option<&mut FailureDetector>,
    goals: &[DVector<f64>],
    limits: &LoopLimits,
    settings: &RealtimeSettings,
    log: &mut dyn Write,
    interrupt: &AtomicBool,
) -> Result<RealtimeRecord, crate::Error> {
    let mut step = 0usize;
    let result = run_inner(
        truss, controller, plant, estimator, detector, goals, limits, settings, log, interrupt,
        &mut step,
    );
    match result {
        Ok(r) => {
            // Leave the robot at rest.
            let stopped = plant.stop_all();
            let _ = log_line(
                log,
                &json!({"event": "end", "steps": r.steps, "goals_reached": r.goals_reached,
                        "stop_all_sent": stopped.is_ok(), "link": plant.counters()}),
            );
            Ok(r)
        }
        Err(e) => {
            let stopped = plant.stop_all().is_ok();
            let _ = log_line(
                log,
                &json!({"event": "error", "step": step, "t_s": plant.time(),
                        "message": e.to_string(), "stop_all_sent": stopped,
                        "link": plant.counters()}),
            );
            Err(e)
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn run_inner(
    truss: &Truss,
    controller: &mut Controller<'_>,
    plant: &mut HardwarePlant,
    estimator: &mut dyn Estimator,
    mut detector: Option<&mut FailureDetector>,
    goals: &[DVector<f64>],
    limits: &LoopLimits,
    settings: &RealtimeSettings,
    log: &mut dyn Write,
    interrupt: &AtomicBool,
    step_out: &mut usize,
) -> Result<RealtimeRecord, crate::Error> {
    let dt = controller.config().dt;
    let period_wall = dt / plant.config().time_scale;
    let m = truss.num_rollers();
    estimator.reset(truss.nominal_pose(), plant.encoders())?;
    if let Some(d) = detector.as_deref_mut() {
        d.reset(plant.encoders())?;
    }
    let mut r = RealtimeRecord {
        barrier_min: match plant.pose() {
            Some(x) => truss.sigma_crit(x)?,
            None => truss.sigma_crit(truss.nominal_pose())?,
        },
        ..RealtimeRecord::default()
    };
    let mut failed: Vec<bool> = vec![false; m];
    for &i in controller.known_failures() {
        failed[i] = true;
    }
    let mut consecutive_halts = 0;
    // The command in force before this period's setpoints go out (stop-all at the start).
    let mut previous_xdot = DVector::zeros(truss.num_coords());
    let mut previous_command = DVector::zeros(m);
    // One record kept across periods: the controller's steady state allocates nothing of
    // its own (`Controller::step_into`).
    let mut out = crate::control::controller::ControlStep::empty();
    while r.steps < limits.max_steps {
        *step_out = r.steps;
        if interrupt.load(Ordering::Relaxed) {
            return Err(crate::Error::Plant(HardwareError::Interrupted.into()));
        }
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
        // 1. Rollers the hardware reports as gone.
        let ages = plant.telemetry_ages();
        let flags = plant.flags();
        let lost = plant.lost_rollers();
        let mut events = Vec::new();
        for i in 0..m {
            if failed[i] {
                continue;
            }
            let why = if lost.contains(&i) {
                Some(format!("no telemetry for {:.2} s", ages[i]))
            } else if flags[i].has(Flags::LOST) {
                Some("the bridge reports the node lost".to_string())
            } else if flags[i].has(Flags::STALLED) {
                Some("the node reports a stall".to_string())
            } else if flags[i].has(Flags::OVER_CURRENT) {
                Some("the node reports over-current".to_string())
            } else {
                None
            };
            if let Some(why) = why {
                failed[i] = true;
                let detection = match detector.as_deref_mut() {
                    Some(d) => d.report_failed(i),
                    None => None,
                };
                let detection = detection.unwrap_or(FailureDetection {
                    roller: i,
                    time: r.steps as f64 * dt,
                    period: r.steps.saturating_sub(1),
                    gain: f64::NAN,
                    standard_error: f64::NAN,
                });
                controller.add_failure(i)?;
                r.detections.push(detection);
                events.push(json!({"roller": Truss::roller_label(i), "failed": why}));
            }
        }
        // 2. Late telemetry.
        let late: Vec<String> = (0..m)
            .filter(|&i| !failed[i] && ages[i] > settings.late_after)
            .map(|i| format!("R{} {:.2} s old", i + 1, ages[i]))
            .collect();
        // 3. Solve.
        let goal = &goals[r.goals_reached];
        let mut halt: Option<(HaltCause, String)> = None;
        let mut status = serde_json::Value::Null;
        let mut solve_us = serde_json::Value::Null;
        let mut command = DVector::zeros(m);
        let mut xdot = DVector::zeros(truss.num_coords());
        if late.is_empty() {
            let t0 = Instant::now();
            controller.step_into(&estimate, goal, &mut out);
            let wall = t0.elapsed().as_secs_f64();
            if let Some(s) = &out.solution {
                status = json!(s.status.to_string());
                let us = s.solve_time.as_secs_f64() * 1e6;
                solve_us = json!(us);
                if !out.halted {
                    r.solve_us.push(us);
                }
            }
            if out.halted {
                halt = Some((
                    HaltCause::SolveFailed,
                    out.halt_reason
                        .clone()
                        .unwrap_or_else(|| "no solution".into()),
                ));
            } else if !plant.config().lockstep && wall > settings.solve_budget * period_wall {
                halt = Some((
                    HaltCause::MissedPeriod,
                    format!(
                        "the solve took {:.1} ms of a {:.1} ms budget",
                        wall * 1e3,
                        settings.solve_budget * period_wall * 1e3
                    ),
                ));
            } else {
                command.copy_from(&out.command);
                xdot.copy_from(&out.xdot);
            }
        } else {
            halt = Some((HaltCause::LateTelemetry, late.join(", ")));
        }
        // 4. Command the period.
        match &halt {
            Some(_) => plant.run_period(None, dt),
            None => plant.run_period(Some(&command), dt),
        }
        .map_err(|e| crate::Error::Plant(e.into()))?;
        // Between the two samples the previous command ran during the solve gap, this one
        // for the measured time it was in force: integrate their time-weighted mean over the
        // interval (both measured, not exactly Δt).
        let interval = plant.last_interval();
        let interval = if interval > 0.0 { interval } else { dt };
        let applied = plant.last_applied().clamp(0.0, interval);
        let (w_now, w_before) = (applied / interval, 1.0 - applied / interval);
        let mean_xdot = &xdot * w_now + &previous_xdot * w_before;
        let mean_command = &command * w_now + &previous_command * w_before;
        previous_xdot.copy_from(&xdot);
        previous_command.copy_from(&command);
        estimator.update(&mean_xdot, plant.encoders(), interval)?;
        if let Some(d) = detector.as_deref_mut() {
            for detection in d.update(&mean_command, plant.encoders(), interval)? {
                failed[detection.roller] = true;
                controller.add_failure(detection.roller)?;
                events.push(json!({"roller": Truss::roller_label(detection.roller),
                                   "failed": "detected from the encoders"}));
                r.detections.push(detection);
            }
            let factors = d.compensation();
            controller.set_speed_factors(factors.iter().any(|&f| f != 1.0).then_some(factors))?;
        }
        let truth = plant.pose().cloned();
        if let Some(x) = &truth {
            r.barrier_min = r.barrier_min.min(truss.sigma_crit(x)?);
            r.traced.push(truss.target_position(x));
        } else if let Ok(s) = truss.sigma_crit(estimator.estimate()) {
            r.barrier_min = r.barrier_min.min(s);
        }
        let est_target = truss.target_position(estimator.estimate());
        r.estimated.push(est_target.clone());
        consecutive_halts = if halt.is_some() {
            consecutive_halts + 1
        } else {
            0
        };
        log_line(
            log,
            &json!({
                "step": r.steps,
                "t_s": plant.time(),
                "applied_s": applied,
                "interval_s": interval,
                "goal": r.goals_reached,
                "estimate_target_m": vec_of(&est_target),
                "estimate_m": vec_of(estimator.estimate()),
                "true_target_m": truth.as_ref().map(|x| vec_of(&truss.target_position(x))),
                "command_mps": vec_of(&command),
                "setpoints": plant.setpoints(),
                "encoders_m": vec_of(plant.encoders()),
                "telemetry_age_s": plant.telemetry_ages(),
                "flags": plant.flags().iter().map(|f| f.0).collect::<Vec<u8>>(),
                "device_ms": plant.device_times_ms(),
                "solver_status": status,
                "solve_us": solve_us,
                "halt": halt.as_ref().map(|(c, d)| json!({"cause": c.name(), "detail": d})),
                "events": events,
                "failed": (0..m).filter(|&i| failed[i]).map(Truss::roller_label).collect::<Vec<_>>(),
            }),
        )
        .map_err(|e| crate::Error::Plant(e.into()))?;
        if let Some((cause, detail)) = halt {
            r.halts.push(RealtimeHalt {
                step: r.steps,
                cause,
                detail,
            });
        }
        r.steps += 1;
        if consecutive_halts >= limits.max_consecutive_halts {
            break;
        }
    }
    *step_out = r.steps;
    r.final_estimate = Some(estimator.estimate().clone());
    r.final_truth = plant.pose().cloned();
    Ok(r)
}
