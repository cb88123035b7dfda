use nalgebra::DVector;
use solvers::conformance::{measured_solve, Scenario};
fn sc(name: &str, x: &[f64], v: &[f64], failed: &[usize]) -> Scenario {
    let truss = if name == "strip-5" {
        truss_model::generators::strip(5).unwrap()
    } else {
        truss_model::octahedron_3d()
    };
    Scenario {
        truss_name: name.into(),
        truss,
        x: DVector::from_column_slice(x),
        velocity: DVector::from_column_slice(v),
        failed: failed.to_vec(),
        near_boundary: true,
        barrier_active: true,
    }
}
#[test]
fn diag() {
    let cases = vec![
        sc(
            "strip-5",
            &[
                -9.805160203758637e-17,
                1.3288167905968127e-16,
                1.0931819069419018,
                0.08416981742939257,
                1.6167683028817523,
                0.08121832553765876,
                2.9634791090167645,
                1.6755234938167635e-19,
                0.5280154465586556,
                0.8202831072124503,
                1.4916789344286328,
                1.2854719308437594,
                2.7222023680270246,
                0.42882621507552565,
                1.0840385699355766,
                1.8872085905997513,
                1.7429111457558513,
                1.14075791056611,
            ],
            &[-0.02582839599940583, -0.042812310847440575],
            &[],
        ),
        sc(
            "octahedron-3d",
            &[
                -1.1429617345056199e-17,
                -5.694952380384546e-17,
                0.10000000000000016,
                0.7959921970996968,
                -2.2220274136341847e-16,
                0.10000000000000003,
                0.3665374757669014,
                1.1597784339646795,
                0.10000000000000037,
                0.9860121570323687,
                0.3391416104751271,
                0.9002068988028971,
                -0.32479578850073887,
                0.4387878930758973,
                0.5312253576334082,
                0.9545826793444712,
                0.2259644284167058,
                0.5848283468235008,
            ],
            &[0.0, 0.05, 0.0],
            &[3, 4],
        ),
    ];
    for (i, s) in cases.iter().enumerate() {
        let p = s.problem().unwrap();
        for name in [
            solvers::SQP_CLARABEL,
            solvers::OSQP_LINEARISED,
            solvers::NLOPT_SLSQP,
            solvers::ARGMIN,
        ] {
            if i == 1 && name == solvers::ARGMIN {
                continue;
            }
            let t = std::time::Instant::now();
            match measured_solve(&|| isotruss_tests::make(name), &p, None) {
                Ok(sol) => println!("case {i} {name:16} claimed {:16} status {:16} it {:4} f {:.10e} viol {:.2e} kkt {:.2e} t {:?}",
                        sol.claimed_status.as_str(), sol.status.as_str(), sol.iterations, sol.objective, sol.max_violation, sol.kkt_residual, t.elapsed()),
                Err(e) => println!("case {i} {name}: {e}"),
            }
        }
    }
}
