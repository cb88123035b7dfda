//! Where a control step allocates: N periods of `Controller::step_into` on one of the bench's
//! testbed-2d cases, for a heap profiler (docs/performance.md, "Allocations per step").
//!
//! ```sh
//! CARGO_PROFILE_RELEASE_DEBUG=line-tables-only cargo build --release -p truss-ctl \
//!     --features bench --example alloc_sites
//! valgrind --tool=dhat --dhat-out-file=dhat.100.json target/release/examples/alloc_sites 100
//! valgrind --tool=dhat --dhat-out-file=dhat.200.json target/release/examples/alloc_sites 200
//! ```
//!
//! The difference of the two profiles per call site, divided by 100, is the steady state per
//! period (the warm-up and setup cancel). Arguments: periods (default 100), case index in
//! `bench_cases` order (0 = nominal, 1 = near-boundary; default 0), backend (default
//! sqp-clarabel).

use std::error::Error;

use truss_ctl::bench::{bench_cases, BenchOptions};
use truss_ctl::control::controller::{ControlStep, Controller};

fn main() -> Result<(), Box<dyn Error>> {
    let mut args = std::env::args().skip(1);
    let periods: usize = args.next().map(|a| a.parse()).transpose()?.unwrap_or(100);
    let which: usize = args.next().map(|a| a.parse()).transpose()?.unwrap_or(0);
    let backend = args.next().unwrap_or_else(|| "sqp-clarabel".into());
    let truss = truss_model::named("testbed-2d")?;
    let mut options = BenchOptions::new(&truss);
    options.failures.clear();
    let mut reference = truss_ctl::bench::reference_backend()?;
    let cases = bench_cases(&truss, &options, reference.as_mut())?;
    let case = cases
        .get(which)
        .ok_or_else(|| format!("no case {which}: there are {}", cases.len()))?;
    let config = &options.track.controller;
    let solver = solvers::backend(&backend)?;
    let mut controller = Controller::new(&truss, config.clone(), solver, case.failures.clone())?;
    let goal = truss.target_position(&case.x) + &case.velocity * config.dt;
    let mut out = ControlStep::empty();
    for _ in 0..20 {
        controller.step_into(&case.x, &goal, &mut out);
    }
    let mut halted = 0;
    for _ in 0..periods {
        controller.step_into(&case.x, &goal, &mut out);
        halted += usize::from(out.halted);
    }
    eprintln!(
        "{}: {periods} periods of {backend}, {halted} halted",
        case.label()
    );
    Ok(())
}
