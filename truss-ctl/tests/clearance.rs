//! The clearance piece: no pose of a sweep or of a closed-loop run that carries it has two
//! non-adjacent tubes closer than the clearance, measured here with a formula of its own
//! (segment intersection by orientation tests, else the smallest endpoint-to-segment
//! distance), not with the piece's closest-point code.

#![allow(clippy::unwrap_used)]

use nalgebra::DVector;
use truss_ctl::analysis::{sweep_direction, SweepConfig};
use truss_ctl::{
    Controller, ControllerConfig, Estimator, ForwardKinematicsEstimator, Plant, SimulatedPlant,
    SimulatedPlantConfig,
};
use truss_model::Truss;

const CLEARANCE: f64 = 0.05;

/// The piece aims at c plus its margin (5 mm) to absorb its linearisation error, so the tubes
/// keep c itself; the tolerance is rounding only.
const TOL: f64 = 1e-9;

fn point_segment(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p.0 - a.0 - t * dx).powi(2) + (p.1 - a.1 - t * dy).powi(2)).sqrt()
}

fn orient(a: (f64, f64), b: (f64, f64), c: (f64, f64)) -> f64 {
    (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0)
}

/// Distance between planar segments a–b and c–d.
fn segment_distance(a: (f64, f64), b: (f64, f64), c: (f64, f64), d: (f64, f64)) -> f64 {
    let (o1, o2, o3, o4) = (
        orient(a, b, c),
        orient(a, b, d),
        orient(c, d, a),
        orient(c, d, b),
    );
    if o1 * o2 < 0.0 && o3 * o4 < 0.0 {
        return 0.0;
    }
    point_segment(a, c, d)
        .min(point_segment(b, c, d))
        .min(point_segment(c, a, b))
        .min(point_segment(d, a, b))
}

/// The smallest distance between edges sharing no joint at pose x, with the pair.
fn min_clearance(truss: &Truss, x: &DVector<f64>) -> (f64, usize, usize) {
    let p = |v: usize| (x[2 * v], x[2 * v + 1]);
    let e = truss.edges();
    let mut best = (f64::INFINITY, 0, 0);
    for i in 0..e.len() {
        for j in i + 1..e.len() {
            let shared = [e[j].a, e[j].b]
                .iter()
                .any(|v| *v == e[i].a || *v == e[i].b);
            if shared {
                continue;
            }
            let d = segment_distance(p(e[i].a), p(e[i].b), p(e[j].a), p(e[j].b));
            if d < best.0 {
                best = (d, i, j);
            }
        }
    }
    best
}

fn testbed() -> Truss {
    truss_model::preset("testbed-2d").unwrap()
}

#[test]
fn the_independent_distance_agrees_with_the_piece_on_random_segments() {
    // Two independent formulas for the same quantity: a cross-check of both.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for _ in 0..2000 {
        let mut v = || DVector::from_vec(vec![rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)]);
        let (a, b, c, d) = (v(), v(), v(), v());
        let (s, t) = solvers::truss_opt::closest_parameters(&a, &b, &c, &d);
        let piece = ((&a + (&b - &a) * s) - (&c + (&d - &c) * t)).norm();
        let mine = segment_distance((a[0], a[1]), (b[0], b[1]), (c[0], c[1]), (d[0], d[1]));
        assert!((piece - mine).abs() < 1e-12, "{piece} vs {mine}");
    }
}

/// Sweep direction `k` of 36 with the step cap `cap` (None: to its own stop).
fn sweep_end(clearance: Option<f64>, k: usize, cap: Option<usize>) -> (usize, DVector<f64>) {
    let config = SweepConfig {
        directions: 36,
        clearance,
        max_steps: cap,
        ..SweepConfig::default()
    };
    let d = sweep_direction(&testbed(), &config, &[], k).unwrap();
    (d.steps, d.end_pose)
}

#[test]
fn without_the_piece_tubes_cross_along_250_degrees() {
    // The control experiment: the property below is not vacuous on these directions.
    let truss = testbed();
    let (_, x) = sweep_end(None, 25, None);
    let (d, i, j) = min_clearance(&truss, &x);
    assert!(d < CLEARANCE, "edges {i} and {j} keep {d} m");
}

#[test]
fn no_pose_of_a_sweep_with_the_piece_comes_closer_than_the_clearance() {
    let truss = testbed();
    for k in [23, 25] {
        // The sweep is deterministic, so the sweep capped at s periods ends at its s-th pose:
        // every pose is visited by capping at each s.
        let (steps, _) = sweep_end(Some(CLEARANCE), k, None);
        assert!(steps > 10, "{}°: {steps} periods", k * 10);
        for s in 0..=steps {
            let (_, x) = sweep_end(Some(CLEARANCE), k, Some(s));
            let (d, i, j) = min_clearance(&truss, &x);
            assert!(
                d >= CLEARANCE - TOL,
                "{}°, period {s}: edges {i} and {j} are {d:.4} m apart",
                k * 10
            );
        }
    }
}

#[test]
fn no_pose_of_a_closed_loop_run_with_the_piece_comes_closer_than_the_clearance() {
    // Push the target far below the base along 250° on the simulated robot, closed loop.
    let truss = testbed();
    let config = ControllerConfig {
        clearance: Some(CLEARANCE),
        ..ControllerConfig::default()
    };
    let solver = solvers::backend(solvers::DEFAULT_BACKEND).unwrap();
    let mut controller = Controller::new(&truss, config, solver, vec![]).unwrap();
    let mut plant = SimulatedPlant::new(&truss, SimulatedPlantConfig::default()).unwrap();
    let mut est = ForwardKinematicsEstimator::new(&truss, Default::default()).unwrap();
    est.reset(plant.pose(), plant.encoders()).unwrap();
    let theta = 250f64.to_radians();
    let goal = truss.target_position(truss.nominal_pose())
        + DVector::from_vec(vec![theta.cos(), theta.sin()]) * 3.0;
    let mut closest = f64::INFINITY;
    for k in 0..200 {
        let step = controller.step(est.estimate(), &goal);
        plant.apply(&step.command, 0.5).unwrap();
        est.update(&step.xdot, plant.encoders(), 0.5).unwrap();
        // The controller enforces the rows at its estimate: there the clearance holds, up to
        // what the 5 mm margin leaves of the linearisation error under a sustained push
        // (measured: 0.1 mm inside c at worst, period 81; bounded here at 1 mm).
        let (d, i, j) = min_clearance(&truss, est.estimate());
        assert!(
            d >= CLEARANCE - 1e-3,
            "period {k}: estimated edges {i} and {j} are {d:.4} m apart"
        );
        // The true pose is within the estimator's error ε (max over coordinates) of it; a
        // segment distance moves by at most the sum of its two closest points' moves,
        // ≤ 2·√2·ε in the plane, so the truth keeps c − 2√2 ε.
        let eps = (est.estimate() - plant.pose()).amax();
        let (t, i, j) = min_clearance(&truss, plant.pose());
        let bound = d.min(CLEARANCE) - 2.0 * std::f64::consts::SQRT_2 * eps - TOL;
        assert!(
            t >= bound,
            "period {k}: true edges {i} and {j} are {t:.4} m apart (ε {eps:.2e})"
        );
        closest = closest.min(d);
    }
    // The piece was active: the run came to the clearance, not stopped far from it.
    assert!(closest < CLEARANCE + 0.01, "closest approach {closest} m");
    eprintln!("closest approach {closest:.5} m");
}

/// The reachability program along `angle_deg` from the nominal pose, with or without a
/// clearance: the certified pose of its best result.
fn reach_pose(clearance: Option<f64>, angle_deg: f64) -> Option<(f64, DVector<f64>)> {
    use truss_ctl::analysis::{reach_direction, ReachConfig, ReachSource, ReachStart};
    let truss = testbed();
    let config = ReachConfig {
        clearance,
        ..ReachConfig::default()
    };
    let start = ReachStart {
        source: ReachSource::Nominal,
        rollers: DVector::zeros(truss.num_rollers()),
        pose: truss.nominal_pose().clone(),
    };
    let a = angle_deg.to_radians();
    let d = reach_direction(
        &truss,
        &config,
        &[],
        angle_deg,
        (a.cos(), a.sin()),
        &[start],
    )
    .unwrap();
    d.best.map(|b| (d.reach, b.pose))
}

#[test]
fn the_reachability_program_with_the_clearance_keeps_the_tubes_apart() {
    let truss = testbed();
    for angle in [230.0, 250.0] {
        // The control experiment: without the rows the farthest pose has tubes closer than c.
        let (free_reach, x) = reach_pose(None, angle).unwrap();
        let (d, i, j) = min_clearance(&truss, &x);
        assert!(
            d < CLEARANCE,
            "{angle}° without clearance: edges {i} and {j} keep {d} m"
        );
        // With them every pair of edges sharing no joint keeps c, up to the certification
        // tolerance (1e-6), measured here by a formula independent of the program's.
        let (reach, x) = reach_pose(Some(CLEARANCE), angle).unwrap();
        let (d, i, j) = min_clearance(&truss, &x);
        assert!(
            d >= CLEARANCE - 1e-6,
            "{angle}°: edges {i} and {j} are {d:.6} m apart"
        );
        eprintln!("{angle}°: reach {free_reach:.3} m without the clearance, {reach:.3} m with it (closest pair {d:.4} m)");
    }
}
