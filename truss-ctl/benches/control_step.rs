//! Criterion benchmarks of one control step per backend.
//!
//! Groups are named after the truss and its size, `<truss> (DN = <D·N>)`; inside a group each
//! benchmark is `<backend>/<case>/<what>`:
//!
//! - case: `nominal`, `near-boundary` (σ_crit = 1.2 σ_min, the DTCBF verified active at the
//!   reference backend's solution: slack |h(x⁺) − (1 − α)h(x_k)| ≤ 1e-6), each also with a
//!   failure (`… R1 broken`);
//! - what: `step` = `Problem::set_state` + `NlpSolver::solve` (assembly, backend call,
//!   verification: the controller's step), `solve` = the backend call alone
//!   (`NlpSolver::solve_raw` from zero, what `Solution::solve_time` measures).
//!
//! The group `strip-101 (DN = …)` times the nominal step of a 101-triangle strip (the
//! issue's 100-triangle target). σ_crit there (0.003) is below the default σ_min, so, as in
//! the scaling study, σ_min = ½ σ_crit(nominal): the barrier is in the problem but not
//! binding. Flat sampling, 10 samples: one solve there takes 0.1–2 s.
//!
//! Filter as usual: `cargo bench -p truss-ctl --bench control_step -- nlopt-slsqp`.
//! Measurement times are kept short (1 s per benchmark) so that
//! the whole suite runs in a few minutes on the shared 2-core machine.

use std::hint::black_box;
use std::time::Duration;

use criterion::measurement::WallTime;
use criterion::{criterion_main, BenchmarkGroup, Criterion, SamplingMode};
use nalgebra::DVector;
use truss_ctl::bench::{bench_cases, nominal_case, BenchOptions, StepCase};
use truss_ctl::control::controller::ControllerConfig;
use truss_model::Truss;

fn bench_case(
    group: &mut BenchmarkGroup<'_, WallTime>,
    truss: &Truss,
    case: &StepCase,
    config: &ControllerConfig,
    solver_name: &str,
) {
    let Ok(mut solver) = solvers::backend(solver_name) else {
        return;
    };
    let Ok(mut problem) = case.problem(truss, config) else {
        eprintln!("{}: {} cannot be assembled", truss.name(), case.label());
        return;
    };
    let input = case.input(config.dt);
    let label = case.label();
    group.bench_function(format!("{solver_name}/{label}/step"), |b| {
        b.iter(|| {
            let assembled = problem.set_state(black_box(&input));
            let sol = solver.solve(&problem, None);
            black_box((assembled.is_ok(), sol.map(|s| s.objective).ok()))
        })
    });
    let zero = DVector::zeros(problem.num_vars());
    group.bench_function(format!("{solver_name}/{label}/solve"), |b| {
        b.iter(|| {
            black_box(
                solver
                    .solve_raw(&problem, black_box(&zero))
                    .map(|r| r.iterations)
                    .ok(),
            )
        })
    });
}

fn preset(c: &mut Criterion, name: &str) {
    let Ok(truss) = truss_model::named(name) else {
        eprintln!("unknown truss {name}");
        return;
    };
    let options = BenchOptions::new(&truss);
    let cases = match truss_ctl::bench::report::reference_backend()
        .map_err(|e| e.to_string())
        .and_then(|mut r| bench_cases(&truss, &options, r.as_mut()).map_err(|e| e.to_string()))
    {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{name}: {e}");
            return;
        }
    };
    let mut group = c.benchmark_group(format!("{name} (DN = {})", truss.num_coords()));
    for solver in solvers::available() {
        for case in &cases {
            bench_case(&mut group, &truss, case, &options.track.controller, solver);
        }
    }
    group.finish();
}

fn testbed_2d(c: &mut Criterion) {
    preset(c, "testbed-2d");
}

fn octahedron_3d(c: &mut Criterion) {
    preset(c, "octahedron-3d");
}

fn strip_101(c: &mut Criterion) {
    let Ok(truss) = truss_model::named("strip-101") else {
        return;
    };
    let Ok(case) = nominal_case(&truss, &[]) else {
        return;
    };
    // As in the scaling study: σ_crit(nominal) = 0.003 is below the default σ_min, so the
    // margin is σ_min = ½ σ_crit(nominal) and the barrier is in the problem but not binding.
    let mut config = ControllerConfig::default();
    config.sigma_min = config.sigma_min.min(0.5 * case.sigma_crit);
    let mut group = c.benchmark_group(format!("strip-101 (DN = {})", truss.num_coords()));
    group
        .sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .measurement_time(Duration::from_secs(3));
    for solver in solvers::available() {
        bench_case(&mut group, &truss, &case, &config, solver);
    }
    group.finish();
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(30)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
}

/// Every group (what `criterion_group!` would generate, with a doc comment).
fn benches() {
    let mut c = config().configure_from_args();
    testbed_2d(&mut c);
    octahedron_3d(&mut c);
    strip_101(&mut c);
}

criterion_main!(benches);
