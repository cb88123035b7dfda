//! The hardware effects of the simulated plant (`HardwareEffects`), each against its own
//! equations (module documentation of `truss_ctl::control::plant`): off means exactly the
//! plant without them; compliance balances the loads and stretches the tubes by c·ℓ·t;
//! bowing grows with the tube length change each edge goes through; a failed roller is
//! back-driven at s times its tube mate; the velocity loop's dead band and droop; backlash
//! between motor (encoders) and tube.

#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use truss_ctl::control::plant::{BowingGrowth, EdgeBowing, HardwareEffects, VertexLoad};
use truss_ctl::{Plant, PlantError, SimulatedPlant, SimulatedPlantConfig, SpeedFactor};
use truss_model::{testbed_2d, Truss};

const DT: f64 = 0.5;

fn command(rng: &mut ChaCha8Rng, d: &DVector<f64>) -> DVector<f64> {
    DVector::from_fn(d.len(), |i, _| 0.05 * rng.gen_range(-1.0..1.0) - 0.1 * d[i])
}

/// A plant with lag, speed factors, quantisation and noise: the table's kind of robot.
fn hardware_like(effects: HardwareEffects) -> SimulatedPlantConfig {
    SimulatedPlantConfig {
        speed_factors: vec![
            SpeedFactor {
                roller: 1,
                factor: 0.93,
            },
            SpeedFactor {
                roller: 4,
                factor: 1.06,
            },
        ],
        motor_time_constant: 0.1,
        encoder_step: 1e-4,
        encoder_noise: 1e-4,
        seed: 7,
        effects,
        ..SimulatedPlantConfig::default()
    }
}

fn target_load(truss: &Truss, fy: f64) -> Vec<VertexLoad> {
    vec![VertexLoad {
        vertex: truss.target(),
        force: vec![0.0, fy],
    }]
}

/// Effects whose parameters are zero change nothing, to the bit: zero compliance (with a
/// load) is the rigid plant, slip 0 the stuck roller, zero dead band, droop and backlash the
/// plain velocity loop.
#[test]
fn zero_effects_are_the_plain_plant_exactly() {
    let truss = testbed_2d();
    let zero = HardwareEffects {
        compliance: 0.0,
        loads: target_load(&truss, -10.0),
        failed_slip: 0.0,
        dead_band: 0.0,
        speed_droop: 0.0,
        backlash: 0.0,
        bowing: Vec::new(),
        bowing_growth: Vec::new(),
    };
    let mut plain_cfg = hardware_like(HardwareEffects::default());
    plain_cfg.failed = vec![0];
    let mut zero_cfg = hardware_like(zero);
    zero_cfg.failed = vec![0];
    let mut plain = SimulatedPlant::new(&truss, plain_cfg).unwrap();
    let mut zeroed = SimulatedPlant::new(&truss, zero_cfg).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..60 {
        let u = command(&mut rng, plain.roller_displacements());
        plain.apply(&u, DT).unwrap();
        zeroed.apply(&u, DT).unwrap();
        assert_eq!(plain.pose(), zeroed.pose());
        assert_eq!(plain.encoders(), zeroed.encoders());
        assert_eq!(plain.roller_displacements(), zeroed.roller_displacements());
        assert_eq!(plain.roller_displacements()[0], 0.0, "slip 0: R1 stuck");
    }
}

/// Compliance: after the plant settles under zero command, the pose's edge lengths are the
/// rigid lengths plus c·ℓ·t, with t the tensions balancing the load at that pose (checked
/// for equilibrium independently on the free coordinates), and the load does positive work
/// Σ c ℓ t² ≈ f·Δx on the deflection (first order in c).
#[test]
fn compliance_stretches_tubes_by_c_l_t_of_the_balancing_tensions() {
    let truss = testbed_2d();
    let c = 2e-4;
    let fy = -10.0;
    let effects = HardwareEffects {
        compliance: c,
        loads: target_load(&truss, fy),
        ..HardwareEffects::default()
    };
    let mut plant = SimulatedPlant::new(
        &truss,
        SimulatedPlantConfig {
            effects,
            ..SimulatedPlantConfig::default()
        },
    )
    .unwrap();
    let m = truss.num_rollers();
    // Settle: each period re-evaluates the tensions at the latest pose (a fixed point).
    for _ in 0..6 {
        plant.apply(&DVector::zeros(m), DT).unwrap();
    }
    let x = plant.pose().clone();
    let tube = plant.tube_lengths();
    let t = plant.tensions(&x).unwrap();
    // Equilibrium on the free coordinates: Rᵀ t = f there (the supports take the rest).
    let r = truss.rigidity_matrix(&x).unwrap();
    let mut f = DVector::zeros(truss.num_coords());
    f[truss.coord(truss.target(), 1)] = fy;
    let residual = r.transpose() * &t - &f;
    let fixed: Vec<usize> = truss
        .fixed()
        .iter()
        .map(|fc| truss.coord(fc.vertex, fc.axis))
        .collect();
    for i in (0..truss.num_coords()).filter(|i| !fixed.contains(i)) {
        assert!(
            residual[i].abs() < 1e-9,
            "coordinate {i}: residual {}",
            residual[i]
        );
    }
    // A downward load on the top vertex compresses the two tubes under it.
    assert!(
        t[7] < 0.0 && t[8] < 0.0,
        "E8, E9 tensions {} {}",
        t[7],
        t[8]
    );
    let l = truss.edge_lengths(&x).unwrap();
    let expected = &tube + (c * &tube).component_mul(&t);
    // Fixed point: the tensions of the previous substep differ from these by O(c²).
    let err = (&l - &expected).amax();
    let stretch = (c * &tube).component_mul(&t).amax();
    assert!(stretch > 1e-4, "deflection too small to test: {stretch}");
    assert!(
        err < 1e-3 * stretch,
        "lengths off by {err} (stretch {stretch})"
    );
    // Work: f·Δx = Σ c ℓ t² to first order (relative error O(c·t/ℓ)).
    let rigid = truss.nominal_pose();
    let work = f.dot(&(&x - rigid));
    let energy: f64 = (0..t.len()).map(|e| c * tube[e] * t[e] * t[e]).sum();
    assert!(work > 0.0);
    assert!(
        (work - energy).abs() < 0.05 * energy,
        "work {work} vs Σcℓt² {energy}"
    );
    // The encoders see none of it.
    assert!(plant.encoders().amax() == 0.0);
}

/// Slip s: over any run, a failed roller's displacement is s times its tube mate's (R1's mate
/// on T1 is R2), to rounding.
#[test]
fn a_failed_roller_is_back_driven_at_s_times_its_tube_mate() {
    let truss = testbed_2d();
    for s in [0.0, 0.3, 1.0] {
        let mut plant = SimulatedPlant::new(
            &truss,
            SimulatedPlantConfig {
                failed: vec![0],
                motor_time_constant: 0.1,
                effects: HardwareEffects {
                    failed_slip: s,
                    ..HardwareEffects::default()
                },
                ..SimulatedPlantConfig::default()
            },
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..40 {
            let u = command(&mut rng, plant.roller_displacements());
            plant.apply(&u, DT).unwrap();
            let d = plant.roller_displacements();
            assert!(
                (d[0] - s * d[1]).abs() < 1e-14,
                "s = {s}: d1 {} vs s·d2 {}",
                d[0],
                s * d[1]
            );
            // The shaft turns with the tube: the (noise-free) encoder reads it.
            assert_eq!(plant.encoders()[0], d[0]);
        }
        if s > 0.0 {
            assert!(plant.roller_displacements()[1].abs() > 1e-3);
        }
    }
}

/// The velocity loop without lag: one period of constant command u moves the roller by
/// f·sign(u)·max(|u| − δ, 0)·max(1 − η|u|, 0)·Δt.
#[test]
fn dead_band_and_droop_shape_the_steady_speed() {
    let truss = testbed_2d();
    let (delta, eta) = (0.004, 2.0);
    let u = DVector::from_vec(vec![0.03, -0.02, 0.003, -0.05, 0.0, 0.01]);
    let mut plant = SimulatedPlant::new(
        &truss,
        SimulatedPlantConfig {
            speed_factors: vec![SpeedFactor {
                roller: 5,
                factor: 0.66,
            }],
            effects: HardwareEffects {
                dead_band: delta,
                speed_droop: eta,
                ..HardwareEffects::default()
            },
            ..SimulatedPlantConfig::default()
        },
    )
    .unwrap();
    plant.apply(&u, DT).unwrap();
    for i in 0..6 {
        let f = if i == 5 { 0.66 } else { 1.0 };
        let a: f64 = u[i].abs();
        let expected = f * u[i].signum() * (a - delta).max(0.0) * (1.0 - eta * a) * DT;
        let got = plant.roller_displacements()[i];
        assert!(
            (got - expected).abs() < 1e-15,
            "R{}: {got} vs {expected}",
            i + 1
        );
    }
    assert_eq!(plant.roller_displacements()[2], 0.0, "inside the dead band");
}

/// Backlash b: the tube lags the motor by b/2 after the first move and takes b of motor
/// travel to follow a reversal; the encoders read the motor.
#[test]
fn backlash_is_taken_up_at_reversals_and_invisible_to_encoders() {
    let truss = testbed_2d();
    let b = 0.01;
    let mut plant = SimulatedPlant::new(
        &truss,
        SimulatedPlantConfig {
            effects: HardwareEffects {
                backlash: b,
                ..HardwareEffects::default()
            },
            ..SimulatedPlantConfig::default()
        },
    )
    .unwrap();
    let m = truss.num_rollers();
    let mut u = DVector::zeros(m);
    u[0] = 0.02; // 10 mm per period
    plant.apply(&u, DT).unwrap();
    let theta = plant.motor_displacements()[0];
    assert!((theta - 0.01).abs() < 1e-15);
    assert!((plant.roller_displacements()[0] - (theta - b / 2.0)).abs() < 1e-15);
    assert_eq!(plant.encoders()[0], theta);
    // Reverse by 8 mm < b: the tube does not move.
    u[0] = -0.016;
    let before = plant.roller_displacements()[0];
    plant.apply(&u, DT).unwrap();
    assert_eq!(plant.roller_displacements()[0], before);
    // Another 8 mm: the play is taken up after b, the tube follows by the rest.
    plant.apply(&u, DT).unwrap();
    let theta = plant.motor_displacements()[0];
    assert!((plant.roller_displacements()[0] - (theta + b / 2.0)).abs() < 1e-15);
}

/// Bowing growth: with a constant lag-free command, each substep changes ℓ by Bᵀu·h, so the
/// edge use is |Bᵀu|·Δt after one period and the realised lengths are ℓ∘(1 − γ·use).
#[test]
fn bowing_grows_with_the_tube_length_change_of_each_edge() {
    let truss = testbed_2d();
    let gamma = 0.1;
    let growth: Vec<BowingGrowth> = (0..truss.num_edges())
        .map(|edge| BowingGrowth { edge, rate: gamma })
        .collect();
    let mut plant = SimulatedPlant::new(
        &truss,
        SimulatedPlantConfig {
            effects: HardwareEffects {
                bowing_growth: growth,
                ..HardwareEffects::default()
            },
            ..SimulatedPlantConfig::default()
        },
    )
    .unwrap();
    let u = DVector::from_vec(vec![0.02, -0.01, 0.015, 0.0, -0.02, 0.01]);
    plant.apply(&u, DT).unwrap();
    let change = (truss.roller_matrix() * &u * DT).abs();
    assert!((plant.edge_use() - &change).amax() < 1e-15);
    let beta = change.map(|w| 1.0 - gamma * w);
    assert!((plant.bow_factors() - &beta).amax() < 1e-15);
    let l = truss.edge_lengths(plant.pose()).unwrap();
    assert!((&l - plant.tube_lengths().component_mul(&beta)).amax() < 1e-10);
    // The encoders read the rollers, not the bowing.
    assert!((plant.encoders() - &u * DT).amax() < 1e-15);
}

/// Bowing from earlier use (`effects.bowing`) is the configuration's bowing by another name:
/// on its own it gives the same plant bit for bit, and together with it the factors
/// multiply, β_e = (1 − f₁)(1 − f₂), so the realised joint distances are β ∘ (L₀ + Bᵀd).
#[test]
fn effects_bowing_is_the_configured_bowing_and_composes_multiplicatively() {
    let truss = testbed_2d();
    let bow = |edge, fraction| vec![EdgeBowing { edge, fraction }];
    let mut via_config = hardware_like(HardwareEffects::default());
    via_config.bowing = bow(7, 0.03);
    let via_effects = hardware_like(HardwareEffects {
        bowing: bow(7, 0.03),
        ..HardwareEffects::default()
    });
    let mut both = hardware_like(HardwareEffects {
        bowing: [bow(7, 0.02), bow(8, 0.04)].concat(),
        ..HardwareEffects::default()
    });
    both.bowing = bow(7, 0.01);
    let mut a = SimulatedPlant::new(&truss, via_config).unwrap();
    let mut b = SimulatedPlant::new(&truss, via_effects).unwrap();
    let mut c = SimulatedPlant::new(&truss, both).unwrap();
    let mut beta = DVector::from_element(truss.num_edges(), 1.0);
    beta[7] = (1.0 - 0.01) * (1.0 - 0.02);
    beta[8] = 1.0 - 0.04;
    assert_eq!(c.bow_factors(), beta);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..20 {
        let u = command(&mut rng, a.roller_displacements());
        a.apply(&u, DT).unwrap();
        b.apply(&u, DT).unwrap();
        c.apply(&u, DT).unwrap();
        assert_eq!(a.pose(), b.pose());
        assert_eq!(a.encoders(), b.encoders());
        let l = truss.edge_lengths(c.pose()).unwrap();
        assert!((&l - c.tube_lengths().component_mul(&beta)).amax() < 1e-10);
    }
}

#[test]
fn invalid_effects_name_their_field() {
    let truss = testbed_2d();
    let bad = |effects: HardwareEffects| -> String {
        match SimulatedPlant::new(
            &truss,
            SimulatedPlantConfig {
                effects,
                ..SimulatedPlantConfig::default()
            },
        ) {
            Err(PlantError::InvalidConfig { field, .. }) => field.to_string(),
            other => panic!("expected InvalidConfig, got {other:?}"),
        }
    };
    let d = HardwareEffects::default;
    assert_eq!(
        bad(HardwareEffects {
            compliance: -1.0,
            ..d()
        }),
        "effects.compliance"
    );
    assert_eq!(
        bad(HardwareEffects {
            failed_slip: 1.5,
            ..d()
        }),
        "effects.failed_slip"
    );
    assert_eq!(
        bad(HardwareEffects {
            dead_band: f64::NAN,
            ..d()
        }),
        "effects.dead_band"
    );
    assert_eq!(
        bad(HardwareEffects {
            speed_droop: -0.1,
            ..d()
        }),
        "effects.speed_droop"
    );
    assert_eq!(
        bad(HardwareEffects {
            backlash: -0.1,
            ..d()
        }),
        "effects.backlash"
    );
    assert_eq!(
        bad(HardwareEffects {
            loads: vec![VertexLoad {
                vertex: 9,
                force: vec![0.0, 1.0]
            }],
            ..d()
        }),
        "effects.loads"
    );
    assert_eq!(
        bad(HardwareEffects {
            loads: vec![VertexLoad {
                vertex: 5,
                force: vec![1.0]
            }],
            ..d()
        }),
        "effects.loads"
    );
    for (edge, fraction) in [(9, 0.1), (0, 1.0), (0, f64::NAN), (0, -0.1)] {
        assert_eq!(
            bad(HardwareEffects {
                bowing: vec![EdgeBowing { edge, fraction }],
                ..d()
            }),
            "effects.bowing"
        );
    }
    assert_eq!(
        bad(HardwareEffects {
            bowing_growth: vec![BowingGrowth {
                edge: 0,
                rate: -1.0
            }],
            ..d()
        }),
        "effects.bowing_growth"
    );
}
