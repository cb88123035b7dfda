//! Times the barrier-active ("near-boundary") step of `truss bench` phase by phase:
//! `cargo run --release -p truss-ctl --features bench --example near_boundary_phases --
//! testbed-2d sqp-clarabel 500`. The case is the benchmark's own (`bench::cases`), found once
//! with the backend as the reference; then the same step is assembled and solved `repeats`
//! times. Medians in µs and the backend's iteration count on stdout. For profiling (callgrind,
//! perf) and docs/performance.md.

use std::time::Instant;

use nalgebra::DVector;
use truss_ctl::bench::cases::near_boundary_case;
use truss_ctl::control::controller::{build_problem, ControllerConfig};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map_or("testbed-2d", String::as_str);
    let backend = args.get(2).map_or("sqp-clarabel", String::as_str);
    let repeats: usize = args.get(3).map_or(Ok(200), |s| s.parse())?;
    let truss = truss_model::named(name)?;
    let config = ControllerConfig::default();
    let mut solver = solvers::backend(backend)?;
    let case = near_boundary_case(&truss, &[], &config, solver.as_mut())?;
    let own = case.controller(&config);
    let mut problem = build_problem(&truss, &own, &case.failures)?;
    let input = case.input(own.dt);
    let (mut assembly, mut call, mut whole) = (vec![], vec![], vec![]);
    let mut iterations = 0;
    let mut last = None;
    for k in 0..repeats + 1 {
        let t0 = Instant::now();
        problem.set_state(&input)?;
        let t1 = Instant::now();
        let start = DVector::zeros(problem.num_vars());
        let raw = solver.solve_raw(&problem, &start)?;
        let t2 = Instant::now();
        if k > 0 {
            assembly.push((t1 - t0).as_secs_f64() * 1e6);
            call.push((t2 - t1).as_secs_f64() * 1e6);
            whole.push((t2 - t0).as_secs_f64() * 1e6);
        }
        iterations = raw.iterations;
        last = Some(raw);
    }
    let status = last.map(|r| format!("{:?}", r.status)).unwrap_or_default();
    println!(
        "{name} {backend} near-boundary: assembly {:.1} µs, backend call {:.1} µs, \
         assembly + call {:.1} µs; {iterations} iterations, {status}",
        median(assembly),
        median(call),
        median(whole)
    );
    Ok(())
}
