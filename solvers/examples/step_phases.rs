//! Times the phases of one control step (assembly, backend call, verification) on a named
//! truss at its nominal pose, the controller's problem with σ_min = ½ σ_crit(nominal):
//! `cargo run --release -p truss-solvers --example step_phases -- strip-101 sqp-clarabel 21`.
//! Medians in µs on stdout. For profiling (perf, callgrind) and docs/performance.md. The
//! verification is the one `NlpSolver::solve` makes (`Solution::verified_with`: the pieces'
//! independent measures and the KKT stationarity measure; until session 12 it was the
//! independent measures alone).
//!
//! Arguments: truss, backend, timed steps, prediction (`kinematic` | `euler`), spectrum method
//! (`auto` | `dense` | `sparse`), path (`fixed` | `closed-loop` | `drift`). `fixed` solves the same
//! step at the nominal pose every time; `closed-loop` moves the pose along the solutions,
//! x_{k+1} = realise(L(x_k) + Δt R(x_k) ẋ*) (least squares on over-braced trusses; the exact kinematics of the commanded motion, which
//! is also the barrier's kinematic prediction of the step), so that the warm starts across steps
//! are measured on moving poses, not on a repeated one; `drift` adds to those lengths a roller
//! error Bᵀ δd, |δd_i| ≤ 1 µm changing every step (a plant that is not the model), so that the
//! next pose is never exactly the predicted one.

use std::time::Instant;

use nalgebra::DVector;
use solvers::truss_opt::{
    Barrier, BrokenRollers, LengthRateObjective, LoopClosure, Motion, Prediction, Problem,
    RigidBody, StepInput,
};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map_or("strip-101", String::as_str);
    let backend = args.get(2).map_or("sqp-clarabel", String::as_str);
    let repeats: usize = args.get(3).map_or(Ok(21), |s| s.parse())?;
    let prediction = match args.get(4).map(String::as_str) {
        Some("euler") => Prediction::Euler,
        _ => Prediction::Kinematic,
    };
    let mut truss = solvers::truss_opt::truss_model::named(name)?;
    if let Some(m) = args.get(5) {
        truss.set_spectrum_method(m.parse()?);
    }
    let closed_loop = match args.get(6).map(String::as_str) {
        None | Some("fixed") => None,
        Some("closed-loop") => Some(false),
        Some("drift") => Some(true),
        Some(other) => {
            return Err(format!("unknown path {other:?}: fixed, closed-loop or drift").into())
        }
    };
    let barrier = Barrier::relative(&truss, 0.5, 0.2)?.with_prediction(prediction);
    let mut problem = Problem::new(&truss)
        .with_objective(LengthRateObjective::default())
        .with(Motion::all_axes())
        .with(RigidBody)
        .with(LoopClosure)
        .with(BrokenRollers::new(vec![]))
        .with(barrier);
    let mut v = vec![0.02, 0.01, 0.0];
    v.truncate(truss.dim());
    let mut input = StepInput::new(truss.nominal_pose().clone(), DVector::from_vec(v));
    let mut solver = solvers::backend(backend)?;
    let (mut assembly, mut call, mut verify, mut whole) = (vec![], vec![], vec![], vec![]);
    let mut last = None;
    for k in 0..repeats + 1 {
        let t0 = Instant::now();
        problem.set_state(&input)?;
        let t1 = Instant::now();
        let start = DVector::zeros(problem.num_vars());
        let raw = solver.solve_raw(&problem, &start)?;
        let t2 = Instant::now();
        // The verification a solve makes (`NlpSolver::solve`): the independent row measures
        // and the KKT stationarity measure.
        let settings = solvers::truss_opt::SolverSettings::default();
        let verified = solvers::truss_opt::Solution::verified_with(
            &problem,
            raw.clone(),
            t2 - t1,
            backend,
            settings.verify_tol,
            settings.kkt_tol,
        )?;
        let t3 = Instant::now();
        let violations = verified.violations;
        if k > 0 {
            assembly.push((t1 - t0).as_secs_f64() * 1e6);
            call.push((t2 - t1).as_secs_f64() * 1e6);
            verify.push((t3 - t2).as_secs_f64() * 1e6);
            whole.push((t3 - t0).as_secs_f64() * 1e6);
        }
        if let Some(drift) = closed_loop {
            let ctx = problem.context()?;
            let xdot = raw.z.rows(0, truss.num_coords()).into_owned();
            let mut lengths = &ctx.lengths + truss.rigidity_times(&ctx.x, &xdot)? * input.dt;
            if drift {
                let error = DVector::from_fn(truss.num_rollers(), |i, _| {
                    1e-6 * ((i * 7 + k * 13) as f64).sin()
                });
                lengths += truss.roller_matrix() * error;
            }
            // Over-braced trusses (the lattices) realise in the least-squares sense, as the
            // plant and the barrier's prediction do.
            input.x = truss.realise_least_squares(&lengths, &input.x)?;
        }
        last = Some((raw, violations));
    }
    let (raw, violations) = last.ok_or("no repeats")?;
    let worst = violations.iter().map(|v| v.worst).fold(0.0, f64::max);
    println!(
        "{name} {backend} {prediction:?} {} n={} status={:?} it={} worst={worst:.1e} | assembly {:.0} call {:.0} verify {:.0} whole {:.0} µs",
        match closed_loop {
            None => "fixed",
            Some(false) => "closed-loop",
            Some(true) => "drift",
        },
        problem.num_vars(),
        raw.status,
        raw.iterations,
        median(assembly),
        median(call),
        median(verify),
        median(whole)
    );
    Ok(())
}
