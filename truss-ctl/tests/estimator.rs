//! The estimators against the simulated plant (docs/conventions.md §3, paper §III-F): the forward-kinematics
//! estimator tracks a perfect plant with the integration error of its scheme, sees what the
//! open loop cannot (a slow roller), and its moving average tames encoder noise.

#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use nalgebra::DVector;
use truss_ctl::{
    Estimator, EstimatorError, ForwardKinematicsConfig, ForwardKinematicsEstimator, Integrator,
    OpenLoopEstimator, Plant, SimulatedPlant, SimulatedPlantConfig, SpeedFactor,
};
use truss_model::{octahedron_3d, testbed_2d, Truss};

/// Control period of docs/conventions.md §2 (s).
const DT: f64 = 0.5;

/// Smooth roller velocities (m/s) at time t: ḋ_i = 0.02 sin(ω_i t + φ_i), with distinct
/// ω_i ∈ [0.2, 0.45] rad/s so that over 40 periods (20 s) each roller sweeps a few
/// centimetres back and forth, away from any flat triangle.
fn smooth_command(m: usize, t: f64) -> DVector<f64> {
    DVector::from_fn(m, |i, _| {
        let i = i as f64;
        0.02 * ((0.2 + 0.05 * i) * t + 0.7 * i).sin()
    })
}

fn fk(truss: &Truss, config: ForwardKinematicsConfig) -> ForwardKinematicsEstimator {
    ForwardKinematicsEstimator::new(truss, config).unwrap()
}

fn fk_with(truss: &Truss, substeps: usize, integrator: Integrator) -> ForwardKinematicsEstimator {
    fk(
        truss,
        ForwardKinematicsConfig {
            substeps,
            integrator,
            ..Default::default()
        },
    )
}

/// Drive `plant` with the smooth schedule for `periods` periods; each estimator is updated
/// with ẋ* = J(x̂) ḋ_cmd (the joint velocity a controller at x̂ would have commanded: its
/// inverse kinematics is ḋ_cmd, since (Bᵀ)⁺ R J = (Bᵀ)⁺ Bᵀ = I) and the encoder readings.
/// Returns the final estimation errors max_k |x̂_k − x_k| (m), one per estimator.
fn track(
    truss: &Truss,
    plant: &mut dyn Plant,
    estimators: &mut [&mut dyn Estimator],
    periods: usize,
) -> Vec<f64> {
    for est in estimators.iter_mut() {
        est.reset(plant.pose().unwrap(), plant.encoders()).unwrap();
    }
    let m = truss.num_rollers();
    for k in 0..periods {
        let u = smooth_command(m, k as f64 * DT);
        plant.apply(&u, DT).unwrap();
        for est in estimators.iter_mut() {
            let xdot = truss.jacobian(est.estimate()).unwrap().matrix * &u;
            est.update(&xdot, plant.encoders(), DT).unwrap();
        }
    }
    estimators
        .iter()
        .map(|e| (e.estimate() - plant.pose().unwrap()).amax())
        .collect()
}

fn perfect_plant(truss: &Truss) -> SimulatedPlant {
    SimulatedPlant::new(truss, SimulatedPlantConfig::default()).unwrap()
}

#[test]
fn fk_estimator_tracks_a_perfect_plant() {
    for truss in [testbed_2d(), octahedron_3d()] {
        let mut plant = perfect_plant(&truss);
        let mut euler = fk(&truss, ForwardKinematicsConfig::default());
        let mut rk4 = fk_with(&truss, 4, Integrator::Rk4);
        let err = track(&truss, &mut plant, &mut [&mut euler, &mut rk4], 40);
        let travel = (plant.pose() - truss.nominal_pose()).amax();
        // The rollers swing ±10–17 cm and the joints travel 20–30 cm. The plant's pose is
        // exact to its 1e-12 m realisation tolerance, so what is left is integration error:
        // Euler with the default 10 substeps leaves O(h) ≈ 1.3–1.6 mm (measured), bounded
        // here by 2.5 mm (under 1 % of the travel); RK4 with 4 substeps ≈ 3e-11 m, bounded
        // by 1e-9 m. A wrong J, sign or substep length misses by millimetres to centimetres.
        assert!(travel > 0.1, "{}: travel only {travel} m", truss.name());
        assert!(
            err[0] < 2.5e-3,
            "{}: Euler FK error {} m",
            truss.name(),
            err[0]
        );
        assert!(err[0] < 0.01 * travel);
        assert!(err[1] < 1e-9, "{}: RK4 FK error {} m", truss.name(), err[1]);
    }
}

#[test]
fn fk_error_shrinks_as_1_over_n_for_euler_and_far_faster_for_rk4() {
    let truss = testbed_2d();
    let run = |substeps, integrator| {
        let mut plant = perfect_plant(&truss);
        let mut est = fk_with(&truss, substeps, integrator);
        track(&truss, &mut plant, &mut [&mut est], 40)[0]
    };
    let euler: Vec<f64> = [1, 4, 16]
        .iter()
        .map(|&n| run(n, Integrator::Euler))
        .collect();
    // The plant realises its pose to 1e-12 m, so these errors (mm) are integration error.
    // Euler is first order: quadrupling n divides the error by about 4 (measured 4.02 and
    // 4.01). The band [3.5, 4.5] rejects a zeroth- or second-order scheme.
    for w in euler.windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            (3.5..4.5).contains(&ratio),
            "Euler errors {euler:?}: ratio {ratio}"
        );
    }
    // RK4 is fourth order: from 1 to 4 substeps the error falls by about 4⁴ = 256 (measured
    // 253; the band [128, 512] rejects third and fifth order), and at 4 substeps it is
    // orders of magnitude below Euler's (measured ≈ 1e-8 of it).
    let rk4: Vec<f64> = [1, 4].iter().map(|&n| run(n, Integrator::Rk4)).collect();
    let ratio = rk4[0] / rk4[1];
    assert!(
        (128.0..512.0).contains(&ratio),
        "RK4 errors {rk4:?}: ratio {ratio}"
    );
    assert!(
        rk4[1] < 1e-6 * euler[1],
        "RK4 {} vs Euler {}",
        rk4[1],
        euler[1]
    );
}

#[test]
fn open_loop_drifts_with_a_slow_roller_the_fk_estimator_does_not() {
    let truss = testbed_2d();
    let run = |factor| {
        let config = SimulatedPlantConfig {
            speed_factors: vec![SpeedFactor { roller: 5, factor }],
            ..Default::default()
        };
        let mut plant = SimulatedPlant::new(&truss, config).unwrap();
        let mut open_loop = OpenLoopEstimator::new(&truss);
        let mut closed = fk(&truss, ForwardKinematicsConfig::default());
        track(&truss, &mut plant, &mut [&mut open_loop, &mut closed], 40)
    };
    let healthy = run(1.0);
    let slow = run(0.66);
    // R6 delivers 34 % less than commanded, which the open loop never learns: its error
    // grows from 1.3 cm (one Euler step per period, healthy plant) to 3.4 cm (measured).
    // The FK estimator reads the slow roller off the encoders and keeps the integration
    // error it has on a healthy plant (≈ 1.2 mm, bounded by 2.5 mm as in
    // fk_estimator_tracks_a_perfect_plant).
    assert!(
        slow[0] > 2.0 * healthy[0],
        "open loop: {healthy:?} → {slow:?}"
    );
    assert!(
        slow[1] < 2.5e-3,
        "FK error {} m with a slow roller",
        slow[1]
    );
    assert!(slow[1] < 1.5 * healthy[1], "FK: {healthy:?} → {slow:?}");
    assert!(slow[0] > 10.0 * slow[1], "errors {slow:?}");
}

#[test]
fn open_loop_equals_one_euler_substep_on_exact_encoders() {
    // With ẋ* = J(x̂) ḋ and exact encoders, x̂ + Δt ẋ* is exactly the FK estimator's single
    // Euler substep x̂ + Δt J(x̂) (Δe/Δt); only rounding of Δe/Δt·Δt separates them.
    let truss = testbed_2d();
    let mut plant = perfect_plant(&truss);
    let mut open_loop = OpenLoopEstimator::new(&truss);
    let mut one_step = fk_with(&truss, 1, Integrator::Euler);
    track(&truss, &mut plant, &mut [&mut open_loop, &mut one_step], 40);
    let gap = (open_loop.estimate() - one_step.estimate()).amax();
    assert!(gap < 1e-12, "open loop vs 1-substep FK: {gap} m");
}

#[test]
fn offset_model_with_zero_inset_equals_the_plain_fk_estimator() {
    let truss = testbed_2d();
    let mut plant = perfect_plant(&truss);
    let mut plain = fk_with(&truss, 4, Integrator::Rk4);
    let mut offset = fk(
        &truss,
        ForwardKinematicsConfig {
            substeps: 4,
            integrator: Integrator::Rk4,
            roller_offset: Some(0.0),
            ..Default::default()
        },
    );
    let mut inset = fk(
        &truss,
        ForwardKinematicsConfig {
            substeps: 4,
            integrator: Integrator::Rk4,
            roller_offset: Some(0.03),
            ..Default::default()
        },
    );
    track(
        &truss,
        &mut plant,
        &mut [&mut plain, &mut offset, &mut inset],
        40,
    );
    // r = 0 makes ∂f/∂L the identity, so J_r = J up to the rounding of one extra LU solve.
    let gap = (plain.estimate() - offset.estimate()).amax();
    assert!(gap < 1e-12, "offset r = 0 vs plain: {gap} m");
    // Guard that the offset path is live: with r = 3 cm the estimate differs visibly.
    let gap = (plain.estimate() - inset.estimate()).amax();
    assert!(
        gap > 1e-5,
        "offset r = 3 cm changed the estimate by only {gap} m"
    );
}

/// Run constant commands on a noisy plant and return, for the FK estimator with window `w`,
/// the RMS over the run of (ḋ̂ − true per-period roller velocity) (m/s) and of the error of
/// the per-period increment of x̂ (m), plus the RMS position error (m).
fn noisy_run(w: usize, sigma: f64, seed: u64) -> (f64, f64, f64) {
    let truss = testbed_2d();
    let config = SimulatedPlantConfig {
        encoder_noise: sigma,
        seed,
        ..Default::default()
    };
    let mut plant = SimulatedPlant::new(&truss, config).unwrap();
    let mut est = fk(
        &truss,
        ForwardKinematicsConfig {
            window: w,
            ..Default::default()
        },
    );
    est.reset(plant.pose(), plant.encoders()).unwrap();
    let u = DVector::from_column_slice(&[0.004, -0.003, 0.002, 0.003, -0.004, 0.002]);
    let xdot = DVector::zeros(truss.num_coords());
    let (mut sv, mut si, mut sp) = (0.0, 0.0, 0.0);
    let periods = 80;
    for _ in 0..periods {
        let (d0, x0, xh0) = (
            plant.roller_displacements().clone(),
            plant.pose().clone(),
            est.estimate().clone(),
        );
        plant.apply(&u, DT).unwrap();
        est.update(&xdot, plant.encoders(), DT).unwrap();
        let v_true = (plant.roller_displacements() - d0) / DT;
        sv += (est.roller_velocity_estimate() - v_true).norm_squared();
        let inc_err = (est.estimate() - xh0) - (plant.pose() - x0);
        si += inc_err.norm_squared();
        sp += (est.estimate() - plant.pose()).norm_squared();
    }
    let n = periods as f64;
    ((sv / n).sqrt(), (si / n).sqrt(), (sp / n).sqrt())
}

#[test]
fn a_moving_average_window_reduces_the_effect_of_encoder_noise() {
    // σ = 1 mm of encoder noise against 1–2 mm of roller motion per period: raw differences
    // carry √2σ/Δt ≈ 2.8 mm/s of noise on 2–4 mm/s of velocity.
    let sigma = 1e-3;
    let w = 8;
    let mut ratios = Vec::new();
    for seed in 0..4 {
        let (v1, i1, p1) = noisy_run(1, sigma, seed);
        let (vw, iw, pw) = noisy_run(w, sigma, seed);
        // Velocity noise of raw differences: √2σ/Δt per roller. The w-average of
        // differences telescopes to (e_k − e_{k−w})/(wΔt): √2σ/(wΔt) in steady state, so
        // the ratio tends to w = 8 (less over the filling window). Require half of it.
        assert!(
            v1 > 3.0 * vw,
            "seed {seed}: ḋ̂ RMS {v1} (w = 1) vs {vw} (w = {w})"
        );
        // The increments of x̂ are J(x̂)ḋ̂Δt to first order: the same reduction.
        assert!(i1 > 3.0 * iw, "seed {seed}: increment RMS {i1} vs {iw}");
        // The position error is not reduced (documented on ForwardKinematicsEstimator):
        // w = 1 telescopes to J·(n_k − n_0) already, and the lag-free start of the average
        // weights the first readings' noise by up to H_8 ≈ 2.7 (measured 1.2–2× the w = 1
        // RMS). Guard the documented claim with margin.
        assert!(
            pw > 0.8 * p1,
            "seed {seed}: position RMS {p1} (w = 1) vs {pw}"
        );
        ratios.push(v1 / vw);
    }
    // Without noise the filter changes nothing under constant commands (no lag from the
    // first period), so the gain above is noise reduction, not a different bias.
    let (v1, _, p1) = noisy_run(1, 0.0, 0);
    let (vw, _, pw) = noisy_run(w, 0.0, 0);
    assert!(v1 < 1e-12 && vw < 1e-12, "noise-free ḋ̂ errors {v1}, {vw}");
    assert!(
        (p1 - pw).abs() < 1e-12,
        "noise-free position RMS {p1} vs {pw}"
    );
    assert!(ratios.iter().all(|r| *r < 2.0 * w as f64), "{ratios:?}");
}

#[test]
fn a_singular_estimate_is_a_typed_error_and_changes_nothing() {
    // T1 = (V1, V2, V5) flattened onto the x axis: [R; A_fixed] loses rank.
    let truss = testbed_2d();
    let mut flat = truss.nominal_pose().clone();
    flat[truss.coord(4, 0)] = 0.5;
    flat[truss.coord(4, 1)] = 0.0;
    for integrator in [Integrator::Euler, Integrator::Rk4] {
        let mut est = fk_with(&truss, 10, integrator);
        est.reset(&flat, &DVector::zeros(6)).unwrap();
        let err = est
            .update(&DVector::zeros(12), &DVector::from_element(6, 1e-3), DT)
            .unwrap_err();
        assert!(
            matches!(err, EstimatorError::SingularJacobian { substep: 1, .. }),
            "{err}"
        );
        assert_eq!(est.estimate(), &flat);
        assert_eq!(est.roller_velocity_estimate(), &DVector::zeros(6));
    }
}

#[test]
fn bad_inputs_are_typed_errors_and_change_nothing() {
    let truss = testbed_2d();
    let mut closed = fk(&truss, ForwardKinematicsConfig::default());
    let mut open_loop = OpenLoopEstimator::new(&truss);
    let x0 = truss.nominal_pose().clone();
    let ests: [&mut dyn Estimator; 2] = [&mut closed, &mut open_loop];
    for est in ests {
        est.reset(&x0, &DVector::zeros(6)).unwrap();
        let ok_xdot = DVector::zeros(12);
        let ok_enc = DVector::from_element(6, 1e-3);
        let mut nan = ok_enc.clone();
        nan[2] = f64::NAN;
        assert_eq!(
            est.update(&ok_xdot, &nan, DT).unwrap_err(),
            EstimatorError::NonFinite {
                what: "encoder readings",
                index: 2
            }
        );
        assert!(matches!(
            est.update(&DVector::zeros(11), &ok_enc, DT).unwrap_err(),
            EstimatorError::SizeMismatch {
                expected: 12,
                got: 11,
                ..
            }
        ));
        assert!(matches!(
            est.update(&ok_xdot, &DVector::zeros(5), DT).unwrap_err(),
            EstimatorError::SizeMismatch { .. }
        ));
        for dt in [0.0, -1.0, f64::NAN] {
            assert!(matches!(
                est.update(&ok_xdot, &ok_enc, dt).unwrap_err(),
                EstimatorError::InvalidPeriod { .. }
            ));
        }
        assert!(est.reset(&DVector::zeros(3), &ok_enc).is_err());
        assert_eq!(est.estimate(), &x0);
    }
    // After the rejected calls the FK estimator still differences against the reset reading.
    let e = DVector::from_element(6, 1e-3);
    closed.update(&DVector::zeros(12), &e, DT).unwrap();
    assert!((closed.roller_velocity_estimate() - &e / DT).amax() < 1e-15);
}

#[test]
fn config_defaults_serde_and_validation() {
    let default: ForwardKinematicsConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(default, ForwardKinematicsConfig::default());
    assert_eq!(default.substeps, 10);
    assert_eq!(default.integrator, Integrator::Euler);
    assert_eq!(default.window, 1);
    assert_eq!(default.roller_offset, None);
    let c: ForwardKinematicsConfig =
        serde_json::from_str(r#"{"integrator": "rk4", "window": 3, "roller_offset": 0.02}"#)
            .unwrap();
    assert_eq!(c.integrator, Integrator::Rk4);
    assert_eq!(c.roller_offset, Some(0.02));
    let truss = testbed_2d();
    let field = |c: ForwardKinematicsConfig| match ForwardKinematicsEstimator::new(&truss, c) {
        Err(EstimatorError::InvalidConfig { field, .. }) => field,
        other => panic!("expected InvalidConfig, got {other:?}"),
    };
    let d = ForwardKinematicsConfig::default;
    assert_eq!(
        field(ForwardKinematicsConfig { substeps: 0, ..d() }),
        "substeps"
    );
    assert_eq!(
        field(ForwardKinematicsConfig { window: 0, ..d() }),
        "window"
    );
    assert_eq!(
        field(ForwardKinematicsConfig {
            roller_offset: Some(-0.01),
            ..d()
        }),
        "roller_offset"
    );
}

#[test]
fn reset_clears_the_filter_history() {
    let truss = testbed_2d();
    let mut est = fk(
        &truss,
        ForwardKinematicsConfig {
            window: 4,
            ..Default::default()
        },
    );
    let xdot = DVector::zeros(12);
    est.reset(truss.nominal_pose(), &DVector::zeros(6)).unwrap();
    est.update(&xdot, &DVector::from_element(6, 5e-3), DT)
        .unwrap();
    // A fresh start at rest: the first difference alone is the estimate, not averaged with
    // the 1 cm/s of before the reset.
    est.reset(truss.nominal_pose(), &DVector::zeros(6)).unwrap();
    est.update(&xdot, &DVector::zeros(6), DT).unwrap();
    assert_eq!(est.roller_velocity_estimate(), &DVector::zeros(6));
    assert_eq!(est.estimate(), truss.nominal_pose());
}
