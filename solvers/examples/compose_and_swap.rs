//! Compose the paper's step problem from pieces, then solve it with every backend: swapping
//! the backend is the one line `solvers::backend(name)`.
//!
//! Run: `cargo run -p truss-solvers --example compose_and_swap`

use solvers::truss_opt::{
    Barrier, BrokenRollers, LoopClosure, Motion, NlpSolver, Problem, RigidBody, RollerSpeedLimit,
    StepInput,
};
use truss_model::{nalgebra::DVector, testbed_2d};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let truss = testbed_2d();
    // The paper's problem (Eq. 11) with R1 broken, plus a roller speed limit from the hardware.
    let mut problem = Problem::new(&truss)
        .with(Motion::all_axes())
        .with(RigidBody)
        .with(LoopClosure)
        .with(BrokenRollers::new(vec![0]))
        .with(Barrier::default())
        .with(RollerSpeedLimit::default());
    problem.set_state(&StepInput::new(
        truss.nominal_pose().clone(),
        DVector::from_vec(vec![0.02, 0.01]),
    ))?;

    println!(
        "{:<16} {:<10} {:>12} {:>6} {:>10} {:>12}",
        "backend", "status", "objective", "iter", "time_us", "ḋ_R1 (m/s)"
    );
    for name in solvers::available() {
        let mut solver: Box<dyn NlpSolver> = solvers::backend(name)?; // <- the one line to change
        let s = solver.solve(&problem, None)?;
        println!(
            "{:<16} {:<10} {:>12.6e} {:>6} {:>10.1} {:>12.1e}",
            name,
            s.status.as_str(),
            s.objective,
            s.iterations,
            s.solve_time.as_secs_f64() * 1e6,
            s.roller_velocities[0]
        );
    }
    Ok(())
}
