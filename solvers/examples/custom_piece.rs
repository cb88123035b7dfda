//! Add a constraint piece of your own: a floor the target vertex may not cross within the next
//! period. Every backend honours it and the verifier measures it.
//!
//! Run: `cargo run -p truss-solvers --example custom_piece`

use solvers::truss_opt::{
    ConstraintSet, LinearRowsMut, Problem, Result, RowCounts, StepContext, StepInput, VarLayout,
};
use truss_model::{nalgebra::DVector, testbed_2d};

/// y_target(x_k) + Δt ẏ_target ≥ height, as the linear row −Δt ẏ_target ≤ y_target − height.
#[derive(Debug)]
struct Floor {
    height: f64,
}

impl ConstraintSet for Floor {
    fn name(&self) -> &str {
        "floor"
    }
    fn counts(&self, _: &StepContext) -> Result<RowCounts> {
        Ok(RowCounts {
            ineq: 1,
            ..Default::default()
        })
    }
    fn linear(
        &self,
        ctx: &StepContext,
        vars: &VarLayout,
        _: LinearRowsMut<'_>,
        mut ineq: LinearRowsMut<'_>,
    ) -> Result<()> {
        let t = ctx.truss;
        let y = t.coord(t.target(), 1);
        ineq.a[(0, vars.xdot.start + y)] = -ctx.dt;
        ineq.b[0] = ctx.x[y] - self.height;
        Ok(())
    }
}

fn main() -> std::result::Result<(), Box<dyn std::error::Error>> {
    let truss = testbed_2d();
    let y0 = truss.nominal_pose()[truss.coord(truss.target(), 1)];
    // Soft motion straight down, with a floor 1 cm below the target: the robot descends 1 cm
    // in this period instead of the 2.5 cm commanded.
    let mut problem = Problem::paper(&truss, vec![]).with(Floor { height: y0 - 0.01 });
    problem.remove("motion");
    let mut problem = problem.with(solvers::truss_opt::SoftMotion::default());
    problem.set_state(&StepInput::new(
        truss.nominal_pose().clone(),
        DVector::from_vec(vec![0.0, -0.05]),
    ))?;
    for name in solvers::available() {
        let s = solvers::backend(name)?.solve(&problem, None)?;
        let ydot = s.xdot[truss.coord(truss.target(), 1)];
        println!(
            "{name:<16} {:<10} target descends {:.4} m this period (floor violation {:.1e})",
            s.status.as_str(),
            -ydot * 0.5,
            s.violation_of("floor").unwrap_or(f64::NAN)
        );
    }
    Ok(())
}
