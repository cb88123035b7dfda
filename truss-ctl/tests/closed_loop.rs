//! Closed loop against open loop, failure-aware against failure-unaware, and the barrier on
//! the simulated plant (issue "Closed loop", docs/conventions.md §3).

use nalgebra::DVector;
use truss_ctl::analysis::table_one::{run_table, Condition, ScenarioSummary, TableConfig};
use truss_ctl::control::tracking::{run_radial, run_track, TrackConfig};
use truss_ctl::Integrator;
use truss_model::testbed_2d;

const SOLVER: &str = solvers::DEFAULT_BACKEND;

fn table() -> Vec<ScenarioSummary> {
    let truss = testbed_2d();
    let config = TableConfig {
        seeds: 3,
        ..TableConfig::default()
    };
    match run_table(&truss, &config, &|| {}) {
        Ok(rows) => rows,
        Err(e) => panic!("table failed: {e}"),
    }
}

fn row<'a>(rows: &'a [ScenarioSummary], c: Condition, variant: &str) -> &'a ScenarioSummary {
    match rows
        .iter()
        .find(|r| r.condition == c.label() && r.variant == variant)
    {
        Some(r) => r,
        None => panic!("no row {} {variant}", c.label()),
    }
}

#[test]
fn closed_loop_beats_open_loop_and_awareness_beats_unawareness() {
    let rows = table();
    for r in &rows {
        assert_eq!(
            r.completed, 3,
            "{} {} did not complete the square",
            r.condition, r.variant
        );
        assert_eq!(r.halted_steps, 0, "{} {} halted", r.condition, r.variant);
    }
    // Every condition carries a modelled disturbance (speed errors, lag, encoder noise), so
    // closed loop must beat every open-loop variant of the same condition.
    for c in [
        Condition::AllOn,
        Condition::Broken1,
        Condition::Broken1And4,
        Condition::Degraded6,
    ] {
        let cl = row(&rows, c, "CL").rmse_mean_mm;
        for r in rows
            .iter()
            .filter(|r| r.condition == c.label() && r.variant != "CL")
        {
            assert!(
                cl < r.rmse_mean_mm,
                "{}: CL {cl:.2} mm not better than {} {:.2} mm",
                c.label(),
                r.variant,
                r.rmse_mean_mm
            );
        }
    }
    for c in [Condition::Broken1, Condition::Broken1And4] {
        let aware = row(&rows, c, "OL-A").rmse_mean_mm;
        let unaware = row(&rows, c, "OL-U").rmse_mean_mm;
        assert!(
            aware < unaware,
            "{}: OL-A {aware:.2} mm not better than OL-U {unaware:.2} mm",
            c.label()
        );
    }
}

#[test]
fn kinematic_prediction_keeps_the_true_barrier_in_every_table_scenario() {
    let truss = testbed_2d();
    let mut config = TableConfig {
        seeds: 2,
        ..TableConfig::default()
    };
    config.base.controller.prediction = solvers::truss_opt::Prediction::Kinematic;
    let rows = match run_table(&truss, &config, &|| {}) {
        Ok(r) => r,
        Err(e) => panic!("{e}"),
    };
    for r in &rows {
        assert!(
            r.barrier_min >= config.base.controller.sigma_min,
            "{} {}: σ_crit {}",
            r.condition,
            r.variant,
            r.barrier_min
        );
    }
}

/// Radial pushes to the rigidity boundary on an ideal plant. With the kinematic prediction
/// and an exact forward-kinematics estimate, the model the barrier uses is the plant, so the
/// DTCBF's guarantee transfers: the true σ_crit stays ≥ σ_min up to the realisation tolerance
/// (1e-11 m on lengths, i.e. ~1e-10 on σ).
#[test]
fn kinematic_prediction_keeps_the_true_barrier_at_the_rigidity_boundary() {
    let truss = testbed_2d();
    let mut config = TrackConfig::default();
    config.controller.prediction = solvers::truss_opt::Prediction::Kinematic;
    config.estimator.integrator = Integrator::Realise;
    let mut reached_boundary = 0;
    for k in 0..12 {
        let a = k as f64 * std::f64::consts::PI / 6.0;
        let r = match run_radial(
            &truss,
            &config,
            SOLVER,
            &DVector::from_vec(vec![a.cos(), a.sin()]),
            3.0,
            100,
        ) {
            Ok(r) => r,
            Err(e) => panic!("direction {k}: {e}"),
        };
        assert!(
            r.barrier_min >= config.controller.sigma_min - 1e-9,
            "direction {k}: true σ_crit {}",
            r.barrier_min
        );
        if r.barrier_min < 1.1 * config.controller.sigma_min {
            reached_boundary += 1;
        }
    }
    assert!(
        reached_boundary >= 3,
        "the pushes must actually reach the boundary ({reached_boundary} did)"
    );
}

/// The paper's Euler prediction x_k + Δt ẋ does not transfer to the exact kinematics (docs/conventions.md
/// §6): along the same pushes, some run either lets the true σ_crit fall below σ_min or
/// drives a tube past flat (the plant reports no realisation).
#[test]
fn euler_prediction_does_not_hold_on_the_exact_plant() {
    let truss = testbed_2d();
    let mut config = TrackConfig::default();
    config.controller.prediction = solvers::truss_opt::Prediction::Euler;
    let mut broken = 0;
    for k in 0..12 {
        let a = k as f64 * std::f64::consts::PI / 6.0;
        match run_radial(
            &truss,
            &config,
            SOLVER,
            &DVector::from_vec(vec![a.cos(), a.sin()]),
            3.0,
            100,
        ) {
            Ok(r) if r.barrier_min < config.controller.sigma_min - 1e-6 => broken += 1,
            Ok(_) => {}
            Err(_) => broken += 1,
        }
    }
    assert!(broken > 0);
}

#[test]
fn tracking_reports_are_consistent() {
    let truss = testbed_2d();
    let r = match run_track(&truss, &TrackConfig::default(), SOLVER) {
        Ok(r) => r,
        Err(e) => panic!("{e}"),
    };
    assert!(r.completed && r.corners_reached == 5);
    assert_eq!(r.traced.len(), r.steps);
    assert!(r.rmse_mm.is_finite() && r.rmse_mm >= 0.0);
    // The square is 1.8 m long at ≤ 0.05 m/s per 0.5 s period: at least 72 periods.
    assert!(r.steps >= 72, "{} periods", r.steps);
}
