//! Online failure detection and speed-factor estimation (docs/closed-loop.md): detection delay after a
//! mid-run failure, no false alarm on long noisy fault-free runs (rollers commanded zero
//! included), convergence of the speed-factor estimate, and the tracking error with
//! detection between failure-aware and failure-unaware control.

#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use truss_ctl::analysis::table_one::{
    run_table, scenario_config, scenario_plant, Condition, Disturbance, TableConfig, Variant,
};
use truss_ctl::control::controller::{Controller, ControllerConfig};
use truss_ctl::control::tracking::{run_track, TrackConfig, TrackResult};
use truss_ctl::{
    DetectorConfig, FailureDetector, Plant, SimulatedPlant, SimulatedPlantConfig, SpeedFactor,
    TimedFailure,
};
use truss_model::testbed_2d;

/// Control period of docs/conventions.md §2 (s).
const DT: f64 = 0.5;
const SOLVER: &str = solvers::DEFAULT_BACKEND;

/// The sensor and motor model of the Table I disturbance: encoder noise and step 0.1 mm,
/// motor lag 0.1 s.
fn hardware_like() -> SimulatedPlantConfig {
    let d = Disturbance::default();
    SimulatedPlantConfig {
        motor_time_constant: d.motor_time_constant,
        encoder_step: d.encoder_step,
        encoder_noise: d.encoder_noise,
        ..SimulatedPlantConfig::default()
    }
}

/// Random speed factors N(1, 0.05²) on every roller (the Table I velocity-tracking error).
fn speed_errors(rng: &mut ChaCha8Rng) -> Vec<SpeedFactor> {
    (0..6)
        .map(|roller| SpeedFactor {
            roller,
            factor: 1.0 + 0.05 * (rng.gen_range(-1.0..1.0) + rng.gen_range(-1.0..1.0)),
        })
        .collect()
}

/// Which rollers are commanded in period `k`: `always` every period, `never` none, the others
/// in on/off blocks of 15 periods (a third of the time off, staggered by roller).
fn commanded(i: usize, k: usize, always: Option<usize>, never: Option<usize>) -> bool {
    Some(i) == always || (Some(i) != never && !(k / 15 + i).is_multiple_of(3))
}

/// Drive `plant` for `periods` periods with bounded random commands (u = 0.03 ξ − 0.1 e, ξ
/// uniform in [−1, 1] per roller and period, e the encoder reading, so d stays a stationary
/// AR(1) walk of a few cm), feeding every detector. Roller `always` is commanded at least
/// 10 mm/s in every period (meaningfully non-zero), `never` never.
fn drive(
    plant: &mut SimulatedPlant,
    detectors: &mut [&mut FailureDetector],
    periods: usize,
    rng: &mut ChaCha8Rng,
    always: Option<usize>,
    never: Option<usize>,
) {
    for k in 0..periods {
        let e = plant.encoders().clone();
        let u = DVector::from_fn(6, |i, _| {
            let xi: f64 = rng.gen_range(-1.0..1.0);
            let u = 0.03 * xi - 0.1 * e[i];
            if Some(i) == always {
                u.signum() * u.abs().max(0.01)
            } else if commanded(i, k, always, never) {
                u
            } else {
                0.0
            }
        });
        plant.apply(&u, DT).unwrap();
        for d in detectors.iter_mut() {
            d.update(&u, plant.encoders(), DT).unwrap();
        }
    }
}

fn detector_for(plant: &SimulatedPlantConfig, interval: f64) -> DetectorConfig {
    DetectorConfig {
        interval,
        ..DetectorConfig::default()
    }
    .for_plant(plant)
}

/// A roller failing at a random time (random roller, 12 seeds, two intervals) and
/// commanded on is flagged no later than the interval plus one period after the failure,
/// and nothing else is flagged.
#[test]
fn a_roller_failed_at_a_random_time_is_detected_within_the_interval_plus_one_period() {
    let truss = testbed_2d();
    for interval in [2.0, 4.0] {
        for seed in 0..12 {
            let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
            let roller = rng.gen_range(0..6);
            let time = rng.gen_range(5.0..40.0);
            let config = SimulatedPlantConfig {
                failures_at: vec![TimedFailure { roller, time }],
                speed_factors: speed_errors(&mut rng),
                seed,
                ..hardware_like()
            };
            let mut detector = FailureDetector::new(6, detector_for(&config, interval)).unwrap();
            let mut plant = SimulatedPlant::new(&truss, config).unwrap();
            detector.reset(plant.encoders()).unwrap();
            let periods = ((time + interval) / DT) as usize + 4;
            drive(
                &mut plant,
                &mut [&mut detector],
                periods,
                &mut rng,
                Some(roller),
                None,
            );
            assert_eq!(plant.failed_rollers(), vec![roller]);
            let found = detector.detections();
            assert_eq!(
                found.len(),
                1,
                "seed {seed}, R{} at {time:.2} s, T = {interval}: {found:?}",
                roller + 1
            );
            let delay = found[0].time - time;
            assert_eq!(found[0].roller, roller);
            assert!(
                delay > 0.0 && delay <= interval + DT + 1e-9,
                "seed {seed}, T = {interval}: detected {delay:.2} s after the failure"
            );
        }
    }
}

/// 3 sensor profiles × 4 seeds × 3000 periods (25 min of robot time each) with every roller
/// working, one slow (R6 at 66 %) and one never commanded (R3), the others idle a third of
/// the time: no roller is ever flagged, and the one commanded zero carries no evidence.
#[test]
fn no_false_alarm_over_long_noisy_fault_free_runs() {
    let truss = testbed_2d();
    let profiles = [
        hardware_like(),
        // Quantisation alone (deterministic reading errors), no lag.
        SimulatedPlantConfig {
            encoder_step: 1e-4,
            ..SimulatedPlantConfig::default()
        },
        // Ten times the noise and a slower motor.
        SimulatedPlantConfig {
            encoder_noise: 1e-3,
            motor_time_constant: 0.2,
            ..SimulatedPlantConfig::default()
        },
    ];
    for (p, profile) in profiles.iter().enumerate() {
        for seed in 0..4 {
            let mut rng = ChaCha8Rng::seed_from_u64(200 + seed);
            let mut speed_factors = speed_errors(&mut rng);
            speed_factors[5].factor = 0.66;
            let config = SimulatedPlantConfig {
                speed_factors,
                seed,
                ..profile.clone()
            };
            let mut detector =
                FailureDetector::new(6, detector_for(&config, DetectorConfig::default().interval))
                    .unwrap();
            let mut plant = SimulatedPlant::new(&truss, config).unwrap();
            detector.reset(plant.encoders()).unwrap();
            drive(
                &mut plant,
                &mut [&mut detector],
                3000,
                &mut rng,
                None,
                Some(2),
            );
            assert!(
                detector.detections().is_empty(),
                "profile {p}, seed {seed}: false alarm {:?}",
                detector.detections()
            );
            assert!(detector.window_test(2).is_none());
            assert_eq!(detector.speed_factor(2).unwrap().samples, 0.0);
        }
    }
}

/// R6 at 66 % (with the Table I sensor model and lag, 8 seeds): after 200 periods its
/// estimate is confident and within 0.01 (1.5 %) of 0.66, every roller's estimate lies
/// within 4 of its own standard errors of the truth, and a roller is compensated (with its
/// estimate) exactly when its estimate is confident and (significantly) at least 2 % off.
#[test]
fn the_speed_factor_estimate_converges_to_the_injected_factor() {
    let truss = testbed_2d();
    let min_deviation = DetectorConfig::default().min_factor_deviation;
    for seed in 0..8 {
        let mut rng = ChaCha8Rng::seed_from_u64(300 + seed);
        let mut speed_factors = speed_errors(&mut rng);
        speed_factors[5].factor = 0.66;
        let config = SimulatedPlantConfig {
            speed_factors: speed_factors.clone(),
            seed,
            ..hardware_like()
        };
        let mut detector =
            FailureDetector::new(6, detector_for(&config, DetectorConfig::default().interval))
                .unwrap();
        let mut plant = SimulatedPlant::new(&truss, config).unwrap();
        detector.reset(plant.encoders()).unwrap();
        drive(&mut plant, &mut [&mut detector], 200, &mut rng, None, None);
        let r6 = detector.speed_factor(5).unwrap();
        assert!(r6.confident, "seed {seed}: {r6:?}");
        assert!((r6.factor - 0.66).abs() <= 0.01, "seed {seed}: {r6:?}");
        let compensation = detector.compensation();
        for (est, truth) in detector.speed_factors().iter().zip(&speed_factors) {
            let z = (est.factor - truth.factor) / est.standard_error;
            assert!(z.abs() <= 4.0, "seed {seed}: {est:?} against {truth:?}");
            let expected = if est.confident && (est.factor - 1.0).abs() >= min_deviation {
                est.factor
            } else {
                1.0
            };
            assert_eq!(compensation[est.roller], expected, "seed {seed}: {est:?}");
        }
    }
}

fn track(config: &TrackConfig) -> TrackResult {
    match run_track(&testbed_2d(), config, SOLVER) {
        Ok(r) => r,
        Err(e) => panic!("{e}"),
    }
}

/// Inside the closed loop on the Table I robot (R6 at 66 % of its seeded speed error), the
/// detector's R6 estimate ends within 0.02 of the plant's factor and compensating it lowers
/// the RMSE below that of plain closed loop.
#[test]
fn closed_loop_speed_factor_estimates_match_the_plant_and_compensation_helps() {
    let truss = testbed_2d();
    let table = TableConfig {
        detection: Some(DetectorConfig::default()),
        ..TableConfig::default()
    };
    let (mut plain, mut compensated) = (0.0, 0.0);
    for seed in 1..=3 {
        let c = scenario_config(&truss, &table, Condition::Degraded6, Variant::ClD, seed);
        let r = track(&c);
        assert!(r.completed && r.detections.is_empty(), "seed {seed}");
        let truth = c.plant.speed_factors[5].factor;
        let est = r.speed_factors[5];
        assert!(
            est.confident && (est.factor - truth).abs() <= 0.02,
            "{est:?} vs {truth}"
        );
        compensated += r.rmse_mm;
        plain += track(&scenario_config(
            &truss,
            &table,
            Condition::Degraded6,
            Variant::Cl,
            seed,
        ))
        .rmse_mm;
    }
    assert!(compensated < plain, "{compensated} vs {plain}");
}

/// R1 failing at a random time of the square path (8 seeds, T = 4 s) under the detecting
/// closed loop: detected within T + Δt of the failure, and nothing else is flagged.
#[test]
fn a_mid_run_failure_in_the_closed_loop_is_detected_within_the_interval_plus_one_period() {
    let truss = testbed_2d();
    let mut rng = ChaCha8Rng::seed_from_u64(400);
    let interval = DetectorConfig::default().interval;
    for seed in 1..=8 {
        let time = rng.gen_range(5.0..30.0);
        let mut config = TrackConfig {
            failure_aware: false,
            plant: scenario_plant(&truss, Condition::AllOn, &Disturbance::default(), seed),
            ..TrackConfig::default()
        };
        config.plant.failures_at = vec![TimedFailure { roller: 0, time }];
        config.detector = Some(detector_for(&config.plant, interval));
        let r = track(&config);
        assert_eq!(r.detections.len(), 1, "seed {seed}: {:?}", r.detections);
        let delay = r.detection_delay(0, time);
        assert!(
            delay.is_some_and(|d| d <= interval + DT + 1e-9),
            "seed {seed}, failure at {time:.2} s: delay {delay:?}"
        );
        assert!(r.completed, "seed {seed}");
    }
}

/// R1 failing at 10 s (3 seeds): the detecting closed loop's mean RMSE is closer to the
/// failure-aware one than to the failure-unaware one; the table reports the detection.
#[test]
fn tracking_with_detection_ends_closer_to_failure_aware_than_to_failure_unaware_rmse() {
    let truss = testbed_2d();
    let config = TableConfig {
        seeds: 3,
        detection: Some(DetectorConfig::default()),
        ..TableConfig::default()
    };
    let rows = run_table(&truss, &config, &|| {}).unwrap();
    let rmse = |c: Condition, v: Variant| match rows
        .iter()
        .find(|r| r.condition == c.label() && r.variant == v.label())
    {
        Some(r) => r,
        None => panic!("no row {} {}", c.label(), v.label()),
    };
    let unaware = rmse(Condition::FailsMidRun1, Variant::ClU);
    let aware = rmse(Condition::FailsMidRun1, Variant::ClA);
    let detecting = rmse(Condition::FailsMidRun1, Variant::ClD);
    let (u, a, d) = (
        unaware.rmse_mean_mm,
        aware.rmse_mean_mm,
        detecting.rmse_mean_mm,
    );
    assert!(
        (d - a).abs() < (d - u).abs(),
        "U {u:.1}, A {a:.1}, D {d:.1} mm"
    );
    assert_eq!(detecting.detected, Some(3));
    assert_eq!(detecting.false_alarms, Some(0));
    assert_eq!(detecting.completed, 3);
    let healthy = rmse(Condition::AllOn, Variant::ClD);
    assert_eq!(healthy.false_alarms, Some(0));
    assert_eq!(healthy.detected, None);
}

/// A mid-run failure in the plant stops the roller exactly at its failure time, also inside
/// a substep, with the motor lag on.
#[test]
fn a_timed_failure_stops_the_roller_at_its_time() {
    let truss = testbed_2d();
    let time = 1.234;
    let lagged = SimulatedPlantConfig {
        motor_time_constant: 0.1,
        ..SimulatedPlantConfig::default()
    };
    let config = SimulatedPlantConfig {
        failures_at: vec![TimedFailure { roller: 2, time }],
        ..lagged.clone()
    };
    let mut plant = SimulatedPlant::new(&truss, config).unwrap();
    let u = DVector::from_element(6, 0.01);
    let mut healthy = SimulatedPlant::new(&truss, lagged).unwrap();
    for _ in 0..6 {
        plant.apply(&u, DT).unwrap();
        healthy.apply(&u, DT).unwrap();
    }
    assert_eq!(plant.failed_rollers(), vec![2]);
    assert_eq!(plant.roller_velocities()[2], 0.0);
    // Unit lag response up to t_f: d(t) = u (t − τ (1 − e^{−t/τ})).
    let expected = 0.01 * (time - 0.1 * (1.0 - (-time / 0.1_f64).exp()));
    assert!((plant.roller_displacements()[2] - expected).abs() < 1e-15);
    assert_eq!(
        plant.roller_displacements()[0],
        healthy.roller_displacements()[0]
    );
}

/// Compensating speed factors divides the commands by them; with the speed limit on, the
/// limit bounds the commands (|u_i| ≤ ḋ_max), not the planned roller speeds (soft motion, so
/// that the planner can trade target speed for the limit).
#[test]
fn compensated_commands_respect_the_roller_speed_limit() {
    let truss = testbed_2d();
    let limit = truss.limits().roller_speed_max;
    let x = truss.nominal_pose().clone();
    let goal = truss.target_position(&x) + DVector::from_vec(vec![0.3, -0.2]);
    let factors = DVector::from_element(6, 0.1);
    let command = |speed_limit: bool| {
        let config = ControllerConfig {
            speed_limit,
            soft_motion: true,
            ..ControllerConfig::default()
        };
        let backend = solvers::backend(SOLVER).unwrap();
        let mut c = Controller::new(&truss, config, backend, Vec::new()).unwrap();
        c.set_speed_factors(Some(factors.clone())).unwrap();
        let out = c.step(&x, &goal);
        assert!(!out.halted, "{:?}", out.halt_reason);
        let planned = out.solution.unwrap().roller_velocities;
        assert!((&out.command - planned.component_div(&factors)).amax() < 1e-12);
        out.command.amax()
    };
    let free = command(false);
    assert!(
        free > limit,
        "the limit must bind for this test: {free} vs {limit}"
    );
    assert!(command(true) <= limit * (1.0 + 1e-6), "{}", command(true));
    let backend = solvers::backend(SOLVER).unwrap();
    let mut c = Controller::new(&truss, ControllerConfig::default(), backend, vec![]).unwrap();
    assert!(c
        .set_speed_factors(Some(DVector::from_element(5, 1.0)))
        .is_err());
    assert!(c
        .set_speed_factors(Some(DVector::from_element(6, 0.0)))
        .is_err());
    assert!(c.speed_factors().is_none());
}

/// `truss track --fail-at 1:10 --detect --json` reports the detection and its delay.
#[test]
fn truss_track_reports_the_detection() {
    let cli =
        truss_ctl::cli::parse_from(["truss", "track", "--fail-at", "1:10", "--detect", "--json"])
            .unwrap();
    let mut out = Vec::new();
    truss_ctl::cli::execute(&cli, &mut out).unwrap();
    let report: serde_json::Value = serde_json::from_slice(&out).unwrap();
    let detections = report["detections"].as_array().unwrap();
    assert_eq!(detections.len(), 1, "{report}");
    assert_eq!(detections[0]["roller"], "R1");
    let delay = detections[0]["delay_s"].as_f64().unwrap();
    assert!(delay > 0.0 && delay <= 2.5, "{delay}");
    assert_eq!(report["completed"], true);
    let bad = truss_ctl::cli::parse_from(["truss", "track", "--fail-at", "1-10"]).unwrap();
    assert!(truss_ctl::cli::execute(&bad, &mut Vec::new())
        .unwrap_err()
        .to_string()
        .contains("ROLLER:TIME"));
}

/// The measurements quoted in docs/closed-loop.md ("Online failure detection"); run with
/// `cargo test --release -p truss-ctl --test detection -- --ignored --nocapture`.
#[test]
#[ignore = "measurement for the docs (about a minute)"]
fn measure_detection_for_the_docs() {
    let truss = testbed_2d();
    let intervals = [1.0, 2.0, 4.0];
    let noisy = SimulatedPlantConfig {
        encoder_noise: 1e-3,
        motor_time_constant: 0.2,
        ..SimulatedPlantConfig::default()
    };
    for (name, profile) in [
        ("hardware-like", hardware_like()),
        ("σ = 1 mm, τ = 0.2 s", noisy.clone()),
    ] {
        println!("delay after a failure at a random time (200 failures, {name}):");
        for interval in intervals {
            let mut delays = Vec::new();
            for seed in 0..200 {
                let mut rng = ChaCha8Rng::seed_from_u64(1000 + seed);
                let roller = rng.gen_range(0..6);
                let time = rng.gen_range(5.0..40.0);
                let config = SimulatedPlantConfig {
                    failures_at: vec![TimedFailure { roller, time }],
                    speed_factors: speed_errors(&mut rng),
                    seed,
                    ..profile.clone()
                };
                let mut detector =
                    FailureDetector::new(6, detector_for(&config, interval)).unwrap();
                let mut plant = SimulatedPlant::new(&truss, config).unwrap();
                detector.reset(plant.encoders()).unwrap();
                let periods = ((time + interval) / DT) as usize + 20;
                drive(
                    &mut plant,
                    &mut [&mut detector],
                    periods,
                    &mut rng,
                    Some(roller),
                    None,
                );
                delays.push(
                    detector
                        .detections()
                        .iter()
                        .find(|d| d.roller == roller && d.time >= time)
                        .map(|d| d.time - time),
                );
            }
            let found: Vec<f64> = delays.iter().flatten().copied().collect();
            let mean = found.iter().sum::<f64>() / found.len() as f64;
            let max = found.iter().copied().fold(0.0, f64::max);
            let late = found.iter().filter(|&&d| d > interval + DT + 1e-9).count();
            println!(
            "  T = {interval} s: detected {}/200, delay mean {mean:.2} s, max {max:.2} s, {late} beyond T + Δt = {:.1} s",
            found.len(),
            interval + DT
        );
        }
    }
    let profiles = [
        ("hardware-like", hardware_like()),
        (
            "quantisation only",
            SimulatedPlantConfig {
                encoder_step: 1e-4,
                ..SimulatedPlantConfig::default()
            },
        ),
        ("σ = 1 mm, τ = 0.2 s", noisy),
    ];
    let (seeds, periods) = (10, 10_000);
    println!(
        "false alarms, fault-free ({seeds} seeds × {periods} periods × 6 rollers per profile):"
    );
    for (name, profile) in &profiles {
        let settings: Vec<(f64, f64)> = intervals
            .iter()
            .flat_map(|&t| [(t, 5.0), (t, 3.0), (t, 2.0)])
            .collect();
        let mut alarms = vec![0; settings.len()];
        for seed in 0..seeds {
            let mut rng = ChaCha8Rng::seed_from_u64(2000 + seed);
            let mut speed_factors = speed_errors(&mut rng);
            speed_factors[5].factor = 0.66;
            let config = SimulatedPlantConfig {
                speed_factors,
                seed,
                ..profile.clone()
            };
            let mut detectors: Vec<FailureDetector> = settings
                .iter()
                .map(|&(interval, z)| {
                    let c = DetectorConfig {
                        confidence: z,
                        ..detector_for(&config, interval)
                    };
                    FailureDetector::new(6, c).unwrap()
                })
                .collect();
            let mut plant = SimulatedPlant::new(&truss, config).unwrap();
            for d in &mut detectors {
                d.reset(plant.encoders()).unwrap();
            }
            let mut refs: Vec<&mut FailureDetector> = detectors.iter_mut().collect();
            drive(&mut plant, &mut refs, periods, &mut rng, None, Some(2));
            for (a, d) in alarms.iter_mut().zip(&detectors) {
                *a += d.detections().len();
            }
        }
        let cells: Vec<String> = settings
            .iter()
            .zip(&alarms)
            .map(|(&(t, z), a)| format!("T={t} z={z}: {a}"))
            .collect();
        println!("  {name}: {}", cells.join(", "));
    }
    println!("closed loop, R1 fails at 10 s (10 seeds):");
    let default_deviation = DetectorConfig::default().min_factor_deviation;
    let settings = [
        (1.0, default_deviation),
        (2.0, default_deviation),
        (4.0, default_deviation),
        (2.0, 0.0),
        (2.0, 0.1),
    ];
    for (k, &(interval, deviation)) in settings.iter().enumerate() {
        let config = TableConfig {
            seeds: 10,
            detection: Some(DetectorConfig {
                interval,
                min_factor_deviation: deviation,
                ..DetectorConfig::default()
            }),
            ..TableConfig::default()
        };
        let rows = run_table(&truss, &config, &|| {}).unwrap();
        // The paper's rows do not depend on the detector: print them once.
        for r in rows.iter().skip(if k == 0 { 0 } else { 10 }) {
            println!(
                "  T = {interval} s, |f−1| ≥ {deviation}  {:<22} {:<5} RMSE {:5.1} ± {:4.1} mm, completed {}/10, detected {:?}, delay mean {:?} max {:?} s, false alarms {:?}, min σ_crit {:.3}",
                r.condition,
                r.variant,
                r.rmse_mean_mm,
                r.rmse_std_mm,
                r.completed,
                r.detected,
                r.detection_delay_mean_s.map(|v| (v * 100.0).round() / 100.0),
                r.detection_delay_max_s.map(|v| (v * 100.0).round() / 100.0),
                r.false_alarms,
                r.barrier_min
            );
        }
    }
}
