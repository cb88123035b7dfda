//! Calibration of the simulated plant (docs/closed-loop.md, "Calibrated plant"): the paper's
//! Table I data agree with the improvements the paper prints, and a fit to a table generated
//! by the plant itself recovers the parameters that generated it.

#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use truss_ctl::analysis::calibrate::{
    calibrate, evaluate_cells, sensitivity, CalibrationConfig, FitCells, Param, PlantProfile,
    TargetTable,
};
use truss_ctl::analysis::table_one::{run_table, Disturbance, TableConfig};
use truss_ctl::control::plant::PlantError;
use truss_ctl::control::tracking::TrackConfig;
use truss_model::testbed_2d;

/// The data file against the paper's own derived rows: global improvement over the all-on OL
/// mean and local improvement over the condition's OL-U, both as printed in Table I. The
/// paper derived them from unrounded means, so the bound is the effect of rounding both means
/// to 0.05 mm, 100·0.05·(1/r + v/r²), plus 0.05 for the printed decimal.
#[test]
fn paper_table_reproduces_the_printed_improvements() {
    let t = TargetTable::paper().unwrap();
    let m: Vec<f64> = t.cells.iter().map(|c| c.rmse_mean_mm).collect();
    let pct = |r: f64, v: f64| 100.0 * (r - v) / r;
    let bound = |r: f64, v: f64| 100.0 * 0.05 * (1.0 / r + v / (r * r)) + 0.05;
    let global = [30.7, -19.2, -11.8, 22.3, -41.7, -5.3, 24.0, -52.9, 7.1];
    for (k, g) in global.iter().enumerate() {
        let got = pct(m[0], m[k + 1]);
        assert!(
            (got - g).abs() <= bound(m[0], m[k + 1]),
            "cell {}: global {got} vs {g}",
            k + 1
        );
    }
    for (better, reference, printed) in [
        (3, 2, 6.3),
        (4, 2, 34.9),
        (6, 5, 25.7),
        (7, 5, 46.4),
        (9, 8, 39.2),
    ] {
        let got = pct(m[reference], m[better]);
        assert!(
            (got - printed).abs() <= bound(m[reference], m[better]),
            "cell {better}: local {got} vs {printed}"
        );
    }
    assert_eq!(t.repetitions, 5);
}

#[test]
fn a_target_table_in_the_wrong_order_is_refused() {
    let text = truss_ctl::analysis::calibrate::PAPER_TABLE1_TOML.replacen("\"OL\"", "\"CL\"", 1);
    let e = TargetTable::from_toml_str(&text).unwrap_err().to_string();
    assert!(e.contains("expected"), "{e}");
}

/// The plant generates Table I with known compliance c = 3·10⁻³ N⁻¹ and dead band
/// δ = 3 mm/s (the rest is the table's default disturbance); the calibration fits both jointly
/// on the two all-on cells only, from the rigid, frictionless plant (c = δ = 0; the truth is at
/// z = 0.15, 0.15 in scaled units, 0.21 away), and predicts the eight other cells.
///
/// Identifiability. The sensitivity S (relative change of each cell's RMSE mean per unit of
/// scaled parameter, forward differences h = 0.02 over the fixed seeds) of the two all-on
/// cells to (c, δ) has singular values ≈ 6.7 and 4.3, condition number ≈ 1.6 (measured;
/// asserted ≤ 3): OL responds mostly to δ, CL mostly to c. A third parameter is not
/// identifiable here: on all ten cells, adding the motor lag, the speed error or the droop
/// gives condition numbers 21, 25 and 27, and the lag's and speed error's columns come
/// mostly from the R1+R4 CL cell, whose finite differences at h = 0.01 and 0.02 disagree
/// by up to 100 % (the cell is not smooth in the parameters).
///
/// Noise and tolerance. The table is generated with seeds 3–4 and the fit uses seeds 1–2,
/// so the fit cannot reproduce the table's noise: at the truth the fitted cells differ by
/// the seed noise ν = ‖(r̄_c(seeds 1–2) − r_c)/r_c‖ (measured 0.047). The linearised fit
/// then ends within ‖δz‖ ≤ ν/σ_min of the truth; the stated tolerance is twice that (for
/// the nonlinearity), ≈ 0.02 in scaled units, i.e. ≈ 14 % of each true value — and it must be
/// below a fifth of the start's distance from the truth, so the test is not vacuous. The
/// held-out cells must be predicted within the seed noise of the held-out cells plus the
/// parameter error propagated through their sensitivities (twice the linear estimate).
///
/// Measured: 26 evaluations, c = 2.991·10⁻³ (−0.3 %), δ = 2.80 mm/s (−6.6 %), ‖δz‖ = 0.0099
/// against the tolerance 0.0217; held-out MAPE 2.2 % against its bound 12.9 % (the default
/// plant, c = δ = 0, must miss the same table by more than four times that bound).
#[test]
fn calibration_recovers_compliance_and_dead_band_jointly_from_a_table_the_plant_generated() {
    let truss = testbed_2d();
    let base = TrackConfig::default();
    let solver = solvers::DEFAULT_BACKEND;
    let params = [Param::Compliance, Param::DeadBand];
    let values = [0.003, 0.003];
    let scaled = |p: Param, v: f64| {
        let (lo, hi) = p.bounds();
        (v - lo) / (hi - lo)
    };
    let mut truth = PlantProfile::default();
    for (p, v) in params.iter().zip(values) {
        p.set(&mut truth, &truss, v);
    }
    let seeds = 2;
    let all: Vec<usize> = (0..10).collect();
    let fitted = FitCells::AllOn.cells();
    let held: Vec<usize> = all
        .iter()
        .copied()
        .filter(|c| !fitted.contains(c))
        .collect();

    // Sensitivity at the truth over the fit's seeds (1–2), every cell.
    let s = sensitivity(&truss, &truth, &params, &all, seeds, 1, &base, solver, 0.02).unwrap();
    let sv = s.singular_values(&fitted).unwrap();
    let cond = s.condition(&fitted).unwrap();
    if let Some(m) = s.matrix(&fitted) {
        eprintln!("all-on sensitivity (rows OL, CL; columns c, δ):{m:.3}");
    }
    eprintln!("singular values {sv:?}, condition {cond:.2}");
    assert!(cond <= 3.0, "condition number {cond}");
    let sigma_min = sv[1];

    // The table: the plant with the truth, other seeds (3–4).
    let stats = evaluate_cells(&truss, &truth, &all, seeds, 3, &base, solver).unwrap();
    let mut target = TargetTable::paper().unwrap();
    target.source = "generated by the plant".into();
    for (cell, st) in target.cells.iter_mut().zip(&stats) {
        cell.rmse_mean_mm = st.rmse_mean_mm.unwrap();
    }
    let rel = |c: usize, m: f64| (m - target.cells[c].rmse_mean_mm) / target.cells[c].rmse_mean_mm;
    let nu = fitted
        .iter()
        .map(|&c| rel(c, s.base_mm[c]).powi(2))
        .sum::<f64>()
        .sqrt();
    let tol = 2.0 * nu / sigma_min;
    let z_true: Vec<f64> = params
        .iter()
        .zip(values)
        .map(|(&p, v)| scaled(p, v))
        .collect();
    let z_start = [0.0, 0.0];
    let start_distance = z_true
        .iter()
        .zip(z_start)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    eprintln!("seed noise ν = {nu:.4}, σ_min = {sigma_min:.3}: tolerance {tol:.4} (start {start_distance:.3} away)");
    assert!(
        tol <= 0.2 * start_distance,
        "tolerance {tol} is not informative"
    );

    let mut start = PlantProfile::default();
    for (p, z) in params.iter().zip(z_start) {
        let (lo, hi) = p.bounds();
        p.set(&mut start, &truss, lo + z * (hi - lo));
    }
    let config = CalibrationConfig {
        fit: FitCells::AllOn,
        params: params.to_vec(),
        start,
        seeds,
        base,
        solver: solver.into(),
        max_evals: 40,
        regularisation: 0.0,
        ..CalibrationConfig::default()
    };
    let report = calibrate(&truss, &target, &config, &|_, _| {}).unwrap();
    let z_fit: Vec<f64> = params
        .iter()
        .zip(&report.params)
        .map(|(&p, f)| scaled(p, f.value))
        .collect();
    let dz = z_fit
        .iter()
        .zip(&z_true)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    eprintln!(
        "J = {:.3e} after {} evaluations ({}); c = {:.4e}, δ = {:.4e}; ‖δz‖ = {dz:.4}",
        report.objective,
        report.evaluations,
        report.optimiser_status,
        report.params[0].value,
        report.params[1].value
    );
    assert!(dz <= tol, "‖δz‖ = {dz} > tolerance {tol}");
    // Held out: the seed noise of the cell plus twice its linearised response to δz.
    let mut bound = 0.0;
    for &c in &held {
        bound += 100.0 * (rel(c, s.base_mm[c]).abs() + 2.0 * s.row_norm(c).unwrap() * dz);
    }
    bound /= held.len() as f64;
    let mape = report.mape_held_out_pct.unwrap();
    eprintln!("held-out MAPE {mape:.2} % (bound {bound:.2} %)");
    assert!(mape <= bound, "held-out MAPE {mape} % > {bound} %");
    // The default plant (c = δ = 0) is far from this table: the comparison is not vacuous.
    assert!(report.default_mape_held_out_pct.unwrap() > 4.0 * bound);
}

/// A disturbance or plant file with NaN, negative or out-of-range values is refused with an
/// error naming the field, by the library (`Disturbance::validate`, the table, the plant
/// file) before any simulation.
#[test]
fn bad_disturbance_values_name_their_field() {
    let field = |d: Disturbance| match d.validate() {
        Err(PlantError::InvalidConfig { field, .. }) => field,
        other => panic!("expected InvalidConfig, got {other:?}"),
    };
    let d = Disturbance::default;
    assert!(d().validate().is_ok());
    for bad in [f64::NAN, -0.01, 0.51, f64::INFINITY] {
        assert_eq!(
            field(Disturbance {
                speed_error: bad,
                ..d()
            }),
            "disturbance.speed_error",
            "{bad}"
        );
    }
    assert!(Disturbance {
        speed_error: Disturbance::MAX_SPEED_ERROR,
        ..d()
    }
    .validate()
    .is_ok());
    for bad in [f64::NAN, -1e-3, f64::INFINITY] {
        assert_eq!(
            field(Disturbance {
                motor_time_constant: bad,
                ..d()
            }),
            "disturbance.motor_time_constant"
        );
        assert_eq!(
            field(Disturbance {
                encoder_step: bad,
                ..d()
            }),
            "disturbance.encoder_step"
        );
        assert_eq!(
            field(Disturbance {
                encoder_noise: bad,
                ..d()
            }),
            "disturbance.encoder_noise"
        );
    }
    // The table refuses it before running anything.
    let truss = testbed_2d();
    let table = TableConfig {
        disturbance: Disturbance {
            speed_error: f64::NAN,
            ..d()
        },
        ..TableConfig::default()
    };
    let e = run_table(&truss, &table, &|| {}).unwrap_err().to_string();
    assert!(
        e.contains("disturbance.speed_error") && !e.contains('\n'),
        "{e}"
    );
    // A plant file (TOML has nan and inf literals) is checked field by field.
    for (text, name) in [
        (
            "[disturbance]\nspeed_error = nan",
            "disturbance.speed_error",
        ),
        (
            "[disturbance]\nspeed_error = 0.8",
            "disturbance.speed_error",
        ),
        (
            "[disturbance]\nmotor_time_constant = -0.1",
            "disturbance.motor_time_constant",
        ),
        (
            "[disturbance]\nencoder_noise = inf",
            "disturbance.encoder_noise",
        ),
        ("[effects]\nfailed_slip = 1.5", "effects.failed_slip"),
        ("[effects]\ncompliance = nan", "effects.compliance"),
    ] {
        let profile = PlantProfile::from_toml_str(text).unwrap();
        let e = profile.validate(&truss).unwrap_err().to_string();
        assert!(e.contains(name) && !e.contains('\n'), "{text}: {e}");
        let e = evaluate_cells(
            &truss,
            &profile,
            &[0],
            1,
            1,
            &TrackConfig::default(),
            solvers::DEFAULT_BACKEND,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(name), "{text}: {e}");
    }
}

/// Calibration settings out of range are refused before any simulation, naming the setting.
#[test]
fn bad_calibration_settings_are_refused_before_simulating() {
    let truss = testbed_2d();
    let target = TargetTable::paper().unwrap();
    let run = |config: CalibrationConfig| {
        calibrate(&truss, &target, &config, &|_, _| panic!("simulated"))
            .unwrap_err()
            .to_string()
    };
    for h in [0.0, -0.1, 0.6, f64::NAN] {
        let e = run(CalibrationConfig {
            sensitivity_step: Some(h),
            ..CalibrationConfig::default()
        });
        assert!(e.contains("sensitivity_step"), "{h}: {e}");
    }
    let e = run(CalibrationConfig {
        params: vec![Param::DeadBand, Param::DeadBand],
        ..CalibrationConfig::default()
    });
    assert!(e.contains("dead-band is listed twice"), "{e}");
    let mut start = PlantProfile::default();
    start.disturbance.speed_error = f64::NAN;
    let e = run(CalibrationConfig {
        start,
        ..CalibrationConfig::default()
    });
    assert!(e.contains("disturbance.speed_error"), "{e}");
    assert_eq!(
        CalibrationConfig::default().params,
        vec![Param::TargetTubeBowing, Param::DeadBand]
    );
}
