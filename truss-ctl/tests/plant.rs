//! The simulated plant against its definition (docs/conventions.md §3): roller-space state with exactly
//! conserved perimeters, realised poses, per-roller failures, speed factors, motor lag,
//! encoder quantisation and seeded noise, unmodelled bowing, and transactional failure.

#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use truss_ctl::{EdgeBowing, Plant, PlantError, SimulatedPlant, SimulatedPlantConfig, SpeedFactor};
use truss_model::{octahedron_3d, testbed_2d, Truss};

/// Control period of docs/conventions.md §2 (s).
const DT: f64 = 0.5;

/// Bounded random roller commands (m/s): u = 0.05 ξ − 0.1 d with ξ uniform in [−1, 1]
/// per roller. The restoring term keeps d a stationary AR(1) walk (per period
/// d ← 0.95 d + 0.025 ξ, standard deviation ≈ 5 cm), far from any flat triangle of unit tubes.
fn bounded_command(rng: &mut ChaCha8Rng, d: &DVector<f64>) -> DVector<f64> {
    DVector::from_fn(d.len(), |i, _| 0.05 * rng.gen_range(-1.0..1.0) - 0.1 * d[i])
}

fn perimeters(truss: &Truss, lengths: &DVector<f64>) -> Vec<f64> {
    (0..truss.num_triangles())
        .map(|t| lengths.rows(3 * t, 3).sum())
        .collect()
}

/// Run `periods` random bounded commands and check, after every period, that the tube
/// perimeters are those of the nominal truss and that the pose realises the tube lengths.
fn check_perimeters_over_run(truss: &Truss, periods: usize, seed: u64) {
    let config = SimulatedPlantConfig::default();
    let tol = config.realise_tolerance;
    let mut plant = SimulatedPlant::new(truss, config).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let p0 = perimeters(truss, truss.nominal_lengths());
    let mut moved: f64 = 0.0;
    for _ in 0..periods {
        let u = bounded_command(&mut rng, plant.roller_displacements());
        plant.apply(&u, DT).unwrap();
        // ℓ = L_0 + Bᵀd adds and subtracts each d_i once per tube: the perimeter is exact up
        // to a few ulps of 3 m (≈ 1e-15), far inside 1e-12.
        for (p, q) in perimeters(truss, &plant.tube_lengths()).iter().zip(&p0) {
            assert!((p - q).abs() < 1e-12, "tube perimeter {p} drifted from {q}");
        }
        // The pose's edge lengths match ℓ to the realisation tolerance (each of 3 edges
        // within `tol`, so a perimeter within 3·tol), with a 2× margin for rounding.
        let l = truss.edge_lengths(plant.pose()).unwrap();
        assert!((&l - plant.tube_lengths()).amax() < 2.0 * tol);
        for (p, q) in perimeters(truss, &l).iter().zip(&p0) {
            assert!((p - q).abs() < 6.0 * tol, "realised perimeter {p} vs {q}");
        }
        for f in truss.fixed() {
            let i = truss.coord(f.vertex, f.axis);
            assert_eq!(
                plant.pose()[i],
                truss.nominal_pose()[i],
                "fixed coordinate moved"
            );
        }
        moved = moved.max(plant.roller_displacements().amax());
    }
    // The run must actually explore: rollers move several centimetres.
    assert!(moved > 0.05, "largest displacement only {moved} m");
    assert!((plant.time() - periods as f64 * DT).abs() < 1e-9);
}

#[test]
fn tube_perimeters_are_constant_over_a_long_random_run_testbed() {
    check_perimeters_over_run(&testbed_2d(), 200, 1);
}

#[test]
fn tube_perimeters_are_constant_over_a_random_run_octahedron() {
    check_perimeters_over_run(&octahedron_3d(), 100, 2);
}

#[test]
fn a_failed_rollers_encoder_never_moves() {
    let truss = testbed_2d();
    let config = SimulatedPlantConfig {
        failed: vec![0, 3],
        ..Default::default()
    };
    let mut plant = SimulatedPlant::new(&truss, config).unwrap();
    let e0 = plant.encoders().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..50 {
        // Every roller, failed ones included, is commanded to move.
        let u = DVector::from_fn(6, |_, _| 0.02 * rng.gen_range(-1.0..1.0));
        plant.apply(&u, DT).unwrap();
        for i in [0, 3] {
            assert_eq!(plant.encoders()[i], e0[i]);
            assert_eq!(plant.roller_displacements()[i], 0.0);
            assert_eq!(plant.roller_velocities()[i], 0.0);
        }
    }
    for i in [1, 2, 4, 5] {
        assert!(
            plant.encoders()[i] != e0[i],
            "healthy roller R{} never moved",
            i + 1
        );
    }
}

#[test]
fn a_speed_factor_scales_the_displacement() {
    let truss = testbed_2d();
    let config = SimulatedPlantConfig {
        speed_factors: vec![SpeedFactor {
            roller: 5,
            factor: 0.66,
        }],
        ..Default::default()
    };
    let mut plant = SimulatedPlant::new(&truss, config).unwrap();
    let u = DVector::from_column_slice(&[0.01, -0.01, 0.01, -0.01, 0.008, 0.008]);
    for k in 1..=10 {
        plant.apply(&u, DT).unwrap();
        let t = k as f64 * DT;
        let d = plant.roller_displacements();
        // d accumulates 10 substeps per period of exact products: relative error a few ulps
        // per addition, so 1e-13 relative is generous and still catches a wrong factor.
        for i in 0..5 {
            assert!((d[i] - u[i] * t).abs() < 1e-13 * (u[i] * t).abs());
        }
        assert!((d[5] - 0.66 * u[5] * t).abs() < 1e-13 * (u[5] * t).abs());
        assert_eq!(plant.encoders(), d, "noiseless encoders read d exactly");
    }
}

#[test]
fn motor_lag_follows_the_first_order_step_response() {
    let truss = testbed_2d();
    let tau = 0.3;
    let factor = 0.8;
    let u_cmd = 0.01;
    for substeps in [1, 10] {
        let config = SimulatedPlantConfig {
            motor_time_constant: tau,
            speed_factors: vec![SpeedFactor { roller: 2, factor }],
            substeps,
            ..Default::default()
        };
        let mut plant = SimulatedPlant::new(&truss, config).unwrap();
        let mut u = DVector::zeros(6);
        u[1] = u_cmd;
        u[2] = u_cmd;
        let dt = 0.1;
        for k in 1..=30 {
            plant.apply(&u, dt).unwrap();
            let t = k as f64 * dt;
            for (i, f) in [(1, 1.0), (2, factor)] {
                let target = f * u_cmd;
                let analytic = target * (t - tau * (1.0 - (-t / tau).exp()));
                // The substep update is the exact solution of the lag ODE, so only rounding
                // separates it from the closed form: ≈ 1e-16 m per substep, ≤ 300 substeps.
                let d = plant.roller_displacements()[i];
                assert!(
                    (d - analytic).abs() < 1e-15,
                    "R{} at t = {t}: {d} vs {analytic} ({substeps} substeps)",
                    i + 1
                );
                let v = plant.roller_velocities()[i];
                let v_analytic = target * (1.0 - (-t / tau).exp());
                assert!((v - v_analytic).abs() < 1e-15);
            }
        }
        // After 10 τ the motor runs at factor·u to within e^{−10} ≈ 5e-5 of it.
        let v = plant.roller_velocities()[2];
        assert!((v - factor * u_cmd).abs() < 1e-4 * u_cmd);
        // A lagging roller is visibly behind an ideal one: at t = 3 s by τ·f·u = 2.4 mm.
        let d = plant.roller_displacements()[2];
        assert!(factor * u_cmd * 3.0 - d > 0.9 * tau * factor * u_cmd);
    }
}

#[test]
fn quantised_readings_are_multiples_of_the_step() {
    let truss = testbed_2d();
    let q = 1e-3;
    for noise in [0.0, 2e-4] {
        let config = SimulatedPlantConfig {
            encoder_step: q,
            encoder_noise: noise,
            seed: 7,
            ..Default::default()
        };
        let mut plant = SimulatedPlant::new(&truss, config).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut off_grid_truth = 0;
        for _ in 0..40 {
            let u = bounded_command(&mut rng, plant.roller_displacements());
            plant.apply(&u, DT).unwrap();
            for (e, d) in plant
                .encoders()
                .iter()
                .zip(plant.roller_displacements().iter())
            {
                let k = (e / q).round();
                // A reading is computed as k·q, so it equals k·q exactly.
                assert_eq!(*e, k * q, "reading {e} is not a multiple of {q}");
                // Within half a step of the truth, plus 5σ of noise.
                assert!((e - d).abs() <= 0.5 * q + 5.0 * noise + 1e-15);
                if (d / q - (d / q).round()).abs() > 1e-6 {
                    off_grid_truth += 1;
                }
            }
        }
        assert!(
            off_grid_truth > 100,
            "the truth was on the grid: nothing tested"
        );
    }
}

fn noisy_run(seed: u64) -> (Vec<DVector<f64>>, Vec<DVector<f64>>) {
    let truss = testbed_2d();
    let config = SimulatedPlantConfig {
        encoder_noise: 1e-4,
        seed,
        ..Default::default()
    };
    let mut plant = SimulatedPlant::new(&truss, config).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut readings = vec![plant.encoders().clone()];
    let mut poses = vec![plant.pose().clone()];
    for _ in 0..20 {
        let u = bounded_command(&mut rng, plant.roller_displacements());
        plant.apply(&u, DT).unwrap();
        readings.push(plant.encoders().clone());
        poses.push(plant.pose().clone());
    }
    (readings, poses)
}

#[test]
fn encoder_noise_is_reproducible_by_seed() {
    let (a, pose_a) = noisy_run(11);
    let (b, pose_b) = noisy_run(11);
    let (c, pose_c) = noisy_run(12);
    assert_eq!(a, b, "same seed, different readings");
    assert_eq!(pose_a, pose_b);
    for (ra, rc) in a.iter().zip(&c) {
        assert!(ra != rc, "different seeds gave an identical sample");
    }
    // Noise is in the measurement only: the true motion does not depend on the seed.
    assert_eq!(pose_a, pose_c);
}

/// Everything a caller can observe, to check that a failed command changed nothing.
fn snapshot(
    plant: &SimulatedPlant,
) -> (DVector<f64>, DVector<f64>, DVector<f64>, DVector<f64>, f64) {
    (
        plant.roller_displacements().clone(),
        plant.roller_velocities().clone(),
        plant.pose().clone(),
        plant.encoders().clone(),
        plant.time(),
    )
}

#[test]
fn an_impossible_command_is_a_typed_error_and_changes_nothing() {
    let truss = testbed_2d();
    let config = SimulatedPlantConfig {
        encoder_noise: 1e-4,
        motor_time_constant: 0.1,
        ..Default::default()
    };
    let mut plant = SimulatedPlant::new(&truss, config.clone()).unwrap();
    let mut twin = SimulatedPlant::new(&truss, config).unwrap();
    let mut u = DVector::from_element(6, 0.01);
    plant.apply(&u, DT).unwrap();
    twin.apply(&u, DT).unwrap();
    let before = snapshot(&plant);

    // R1 (T1 at V1) lengthens V1→V2 and shortens V5→V1 by d: T1 = (1 + d, 1, 1 − d) breaks
    // the triangle inequality once d ≥ 0.5 m. Huge: the first substep already fails.
    u[0] = 100.0;
    let err = plant.apply(&u, DT).unwrap_err();
    assert!(
        matches!(err, PlantError::NoRealisation { substep: 1, .. }),
        "{err}"
    );
    assert_eq!(snapshot(&plant), before);

    // 0.8 m in one period: d(t) = u(t − τ(1 − e^{−t/τ})) passes 0.5 m between substeps 8
    // and 9, so the first substeps are realisable and a later one is not (Newton may give
    // up a little earlier, near the flat triangle). The substeps taken must be rolled back.
    u[0] = 1.6;
    let err = plant.apply(&u, DT).unwrap_err();
    match &err {
        PlantError::NoRealisation { substep, time, .. } => {
            assert!(*substep > 1 && *substep <= 9, "failed at substep {substep}");
            assert!(*time > before.4 && *time < before.4 + DT);
        }
        other => panic!("expected NoRealisation, got {other}"),
    }
    assert_eq!(snapshot(&plant), before);

    // Bad input is a typed error too, and also changes nothing.
    let mut nan = DVector::from_element(6, 0.01);
    nan[4] = f64::NAN;
    assert_eq!(
        plant.apply(&nan, DT).unwrap_err(),
        PlantError::NonFinite {
            what: "roller velocity command",
            index: 4
        }
    );
    assert!(matches!(
        plant.apply(&DVector::zeros(5), DT).unwrap_err(),
        PlantError::SizeMismatch {
            expected: 6,
            got: 5,
            ..
        }
    ));
    for dt in [0.0, -0.5, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            plant.apply(&DVector::zeros(6), dt).unwrap_err(),
            PlantError::InvalidPeriod { .. }
        ));
    }
    assert_eq!(snapshot(&plant), before);

    // The plant carries on exactly as an untouched twin (RNG state included).
    let ok = DVector::from_element(6, -0.01);
    plant.apply(&ok, DT).unwrap();
    twin.apply(&ok, DT).unwrap();
    assert_eq!(snapshot(&plant), snapshot(&twin));
}

#[test]
fn bowing_shortens_the_realised_edge_but_not_the_encoders() {
    let truss = testbed_2d();
    // Edge 8 is T3's (V6, V5); edge 1 is T1's (V2, V5).
    let bowing = vec![
        EdgeBowing {
            edge: 8,
            fraction: 0.02,
        },
        EdgeBowing {
            edge: 1,
            fraction: 0.01,
        },
    ];
    let config = SimulatedPlantConfig {
        bowing: bowing.clone(),
        ..Default::default()
    };
    let tol = config.realise_tolerance;
    let mut bowed = SimulatedPlant::new(&truss, config).unwrap();
    let mut straight = SimulatedPlant::new(&truss, SimulatedPlantConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for k in 0..=20 {
        if k > 0 {
            let u = bounded_command(&mut rng, bowed.roller_displacements());
            bowed.apply(&u, DT).unwrap();
            straight.apply(&u, DT).unwrap();
        }
        assert_eq!(
            bowed.encoders(),
            straight.encoders(),
            "bowing reached the encoders"
        );
        let ell = bowed.tube_lengths();
        let l = truss.edge_lengths(bowed.pose()).unwrap();
        for e in 0..truss.num_edges() {
            let fraction = bowing
                .iter()
                .find(|b| b.edge == e)
                .map_or(0.0, |b| b.fraction);
            // Realised to the realisation tolerance (2× margin for rounding).
            assert!(
                (l[e] - (1.0 - fraction) * ell[e]).abs() < 2.0 * tol,
                "edge {e}: {} vs {}",
                l[e],
                (1.0 - fraction) * ell[e]
            );
        }
        // The shortfall is a real, millimetre-scale pose error, not a rounding effect.
        let shift = (bowed.pose() - straight.pose()).amax();
        assert!(shift > 1e-3, "bowing moved the pose by only {shift} m");
    }
}

#[test]
fn octahedron_handles_failures_factors_and_lag() {
    let truss = octahedron_3d();
    let config = SimulatedPlantConfig {
        failed: vec![2],
        speed_factors: vec![SpeedFactor {
            roller: 7,
            factor: 0.5,
        }],
        motor_time_constant: 0.2,
        bowing: vec![EdgeBowing {
            edge: 4,
            fraction: 0.01,
        }],
        ..Default::default()
    };
    let tol = config.realise_tolerance;
    let mut plant = SimulatedPlant::new(&truss, config).unwrap();
    let u = DVector::from_fn(8, |i, _| if i % 2 == 0 { 0.01 } else { -0.01 });
    for _ in 0..20 {
        plant.apply(&u, DT).unwrap();
    }
    let d = plant.roller_displacements();
    assert_eq!(d[2], 0.0);
    // After 10 s the lag costs τ·f·u of displacement (e^{−50} of transient left).
    let t = plant.time();
    assert!((d[0] - 0.01 * (t - 0.2)).abs() < 1e-12);
    assert!((d[7] - 0.5 * -0.01 * (t - 0.2)).abs() < 1e-12);
    let l = truss.edge_lengths(plant.pose()).unwrap();
    let mut expected = plant.tube_lengths();
    expected[4] *= 0.99;
    assert!((l - expected).amax() < 2.0 * tol);
}

#[test]
fn config_defaults_serde_and_validation() {
    let default: SimulatedPlantConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(default, SimulatedPlantConfig::default());
    assert_eq!(default.substeps, 10);
    assert_eq!(default.motor_time_constant, 0.0);
    let config = SimulatedPlantConfig {
        failed: vec![0],
        speed_factors: vec![SpeedFactor {
            roller: 5,
            factor: 0.66,
        }],
        bowing: vec![EdgeBowing {
            edge: 3,
            fraction: 0.05,
        }],
        seed: 42,
        ..Default::default()
    };
    let json = serde_json::to_string(&config).unwrap();
    assert_eq!(
        serde_json::from_str::<SimulatedPlantConfig>(&json).unwrap(),
        config
    );
    assert!(serde_json::from_str::<SimulatedPlantConfig>(r#"{"substep": 3}"#).is_err());

    let truss = testbed_2d();
    let bad = |c: SimulatedPlantConfig| match SimulatedPlant::new(&truss, c) {
        Err(PlantError::InvalidConfig { field, .. }) => field,
        other => panic!("expected InvalidConfig, got {other:?}"),
    };
    let sf = |roller, factor| vec![SpeedFactor { roller, factor }];
    let bow = |edge, fraction| vec![EdgeBowing { edge, fraction }];
    let d = SimulatedPlantConfig::default;
    assert_eq!(
        bad(SimulatedPlantConfig {
            failed: vec![6],
            ..d()
        }),
        "failed"
    );
    assert_eq!(
        bad(SimulatedPlantConfig {
            speed_factors: sf(6, 0.5),
            ..d()
        }),
        "speed_factors"
    );
    assert_eq!(
        bad(SimulatedPlantConfig {
            speed_factors: sf(0, -0.5),
            ..d()
        }),
        "speed_factors"
    );
    let twice = [sf(1, 0.5), sf(1, 0.7)].concat();
    assert_eq!(
        bad(SimulatedPlantConfig {
            speed_factors: twice,
            ..d()
        }),
        "speed_factors"
    );
    assert_eq!(
        bad(SimulatedPlantConfig {
            motor_time_constant: f64::NAN,
            ..d()
        }),
        "motor_time_constant"
    );
    assert_eq!(
        bad(SimulatedPlantConfig {
            encoder_step: -1e-3,
            ..d()
        }),
        "encoder_step"
    );
    assert_eq!(
        bad(SimulatedPlantConfig {
            encoder_noise: -1.0,
            ..d()
        }),
        "encoder_noise"
    );
    assert_eq!(bad(SimulatedPlantConfig { substeps: 0, ..d() }), "substeps");
    assert_eq!(
        bad(SimulatedPlantConfig {
            substeps: truss_ctl::control::plant::MAX_SUBSTEPS + 1,
            ..d()
        }),
        "substeps"
    );
    for tol in [f64::NAN, -1e-9, 2e-3, f64::INFINITY] {
        assert_eq!(
            bad(SimulatedPlantConfig {
                realise_tolerance: tol,
                ..d()
            }),
            "realise_tolerance",
            "{tol}"
        );
    }
    for factor in [f64::NAN, f64::INFINITY] {
        assert_eq!(
            bad(SimulatedPlantConfig {
                speed_factors: sf(0, factor),
                ..d()
            }),
            "speed_factors"
        );
    }
    let at = |roller, time| vec![truss_ctl::control::plant::TimedFailure { roller, time }];
    assert_eq!(
        bad(SimulatedPlantConfig {
            failures_at: at(0, f64::NAN),
            ..d()
        }),
        "failures_at"
    );
    assert_eq!(
        bad(SimulatedPlantConfig {
            failures_at: at(6, 1.0),
            ..d()
        }),
        "failures_at"
    );
    assert_eq!(
        bad(SimulatedPlantConfig {
            bowing: bow(0, f64::NAN),
            ..d()
        }),
        "bowing"
    );
    assert_eq!(
        bad(SimulatedPlantConfig {
            realise_tolerance: 0.0,
            ..d()
        }),
        "realise_tolerance"
    );
    assert_eq!(
        bad(SimulatedPlantConfig {
            bowing: bow(9, 0.1),
            ..d()
        }),
        "bowing"
    );
    assert_eq!(
        bad(SimulatedPlantConfig {
            bowing: bow(0, 1.0),
            ..d()
        }),
        "bowing"
    );
}

#[test]
fn the_plant_is_usable_as_a_trait_object() {
    let truss = testbed_2d();
    let mut plant: Box<dyn Plant> =
        Box::new(SimulatedPlant::new(&truss, SimulatedPlantConfig::default()).unwrap());
    assert_eq!(plant.pose(), Some(truss.nominal_pose()));
    assert_eq!(plant.encoders().len(), 6);
    plant.apply(&DVector::from_element(6, 0.01), DT).unwrap();
    assert!((plant.time() - DT).abs() < 1e-15);
    assert!(plant.pose().is_some_and(|x| x != truss.nominal_pose()));
    assert!(plant.roller_displacements().is_some());
}

/// On an over-braced lattice the tube lengths the rollers set are in general not realisable
/// (before the least-squares realisation the plant failed at its first substep); the plant's
/// pose is then the least-squares one (docs/conventions.md §6): perimeters still exact in
/// roller space, the fixed coordinates held, and the pose stationary for ½‖L(x) − ℓ‖², i.e.
/// Rᵀ(L(x) − ℓ) = 0 on the free coordinates, checked here with a dense R.
#[test]
fn on_an_over_braced_lattice_the_pose_is_the_least_squares_realisation() {
    let truss = truss_model::generators::lattice(3).unwrap();
    assert!(truss.is_over_braced());
    let mut plant = SimulatedPlant::new(&truss, SimulatedPlantConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let p0 = perimeters(&truss, truss.nominal_lengths());
    let mut worst_residual: f64 = 0.0;
    for _ in 0..20 {
        let u = bounded_command(&mut rng, plant.roller_displacements());
        plant.apply(&u, DT).unwrap();
        for (p, q) in perimeters(&truss, &plant.tube_lengths()).iter().zip(&p0) {
            assert!((p - q).abs() < 1e-12, "tube perimeter {p} drifted from {q}");
        }
        let x = plant.pose();
        let r = truss.edge_lengths(x).unwrap() - plant.tube_lengths();
        worst_residual = worst_residual.max(r.amax());
        let mut grad = truss.rigidity_matrix(x).unwrap().tr_mul(&r);
        for f in truss.fixed() {
            let i = truss.coord(f.vertex, f.axis);
            assert_eq!(x[i], truss.nominal_pose()[i], "fixed coordinate moved");
            grad[i] = 0.0;
        }
        assert!(
            grad.amax() <= 1e-10 * r.norm().max(1e-12),
            "not stationary: ‖Rᵀr‖∞ = {:e}, ‖r‖ = {:e}",
            grad.amax(),
            r.norm()
        );
    }
    // The commands made the lengths unrealisable (else the test would not test this path).
    assert!(
        worst_residual > 1e-6,
        "every length was realisable ({worst_residual:e})"
    );
}
