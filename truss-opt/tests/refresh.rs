//! `Problem::set_state` on a small truss moves the previous step's context to the new state
//! in place (`StepContext::refresh`). The data it assembles must be those of a problem that
//! has never held a state (whose context is built afresh by `StepContext::with_warm_start`),
//! bit for bit, along a sequence of states; and a rejected input must behave as documented.

mod common;

use nalgebra::{DMatrix, DVector};
use truss_opt::StepInput;

fn bits_m(m: &DMatrix<f64>) -> Vec<u64> {
    m.iter().map(|x| x.to_bits()).collect()
}

fn bits_v(v: &DVector<f64>) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Everything a backend or the verification reads from the assembled problem and its
/// context, as bits.
fn data(p: &truss_opt::Problem) -> Vec<Vec<u64>> {
    let ctx = p.context().expect("assembled");
    let spectrum = ctx.spectrum().expect("the barrier asks for the spectrum");
    let mut d = vec![
        bits_m(p.p()),
        bits_v(p.q()),
        bits_m(p.a_eq()),
        bits_v(p.b_eq()),
        bits_m(p.a_ineq()),
        bits_v(p.b_ineq()),
        bits_v(&ctx.x),
        bits_v(&ctx.lengths),
        bits_v(&ctx.delta_lengths),
        bits_m(ctx.rigidity()),
        bits_m(ctx.inverse_kinematics()),
        bits_v(&spectrum.sigma),
        vec![ctx.sigma_crit().expect("σ_crit").to_bits()],
    ];
    d.extend(spectrum.u.iter().map(bits_v));
    d.extend(spectrum.v.iter().map(bits_v));
    d
}

#[test]
fn refreshed_context_equals_a_fresh_one_bit_for_bit() {
    for preset in ["testbed-2d", "octahedron-3d"] {
        let t = truss_model::named(preset).expect("preset");
        let mut kept = common::default_problem(&t);
        for k in 0..8 {
            common::state(&mut kept, k);
            let mut fresh = common::default_problem(&t);
            common::state(&mut fresh, k);
            assert_eq!(data(&kept), data(&fresh), "{preset}, state {k}");
            // The barrier's rows at a nonzero ẋ read the refreshed memos and buffers.
            let z = DVector::from_fn(kept.num_vars(), |i, _| 1e-3 * ((i + k) as f64).cos());
            let n_g = kept.num_nonlinear();
            let (mut g1, mut g2) = (DVector::zeros(n_g), DVector::zeros(n_g));
            let (mut j1, mut j2) = (
                DMatrix::zeros(n_g, kept.num_vars()),
                DMatrix::zeros(n_g, kept.num_vars()),
            );
            kept.nonlinear(&z, &mut g1, &mut j1).expect("rows");
            fresh.nonlinear(&z, &mut g2, &mut j2).expect("rows");
            assert_eq!(bits_v(&g1), bits_v(&g2), "{preset}, state {k}: g");
            assert_eq!(bits_m(&j1), bits_m(&j2), "{preset}, state {k}: ∂g/∂z");
        }
    }
}

#[test]
fn rejected_input_keeps_the_state_and_a_degenerate_pose_clears_it() {
    let t = truss_model::named("testbed-2d").expect("preset");
    let mut p = common::default_problem(&t);
    common::state(&mut p, 0);
    let before = data(&p);
    // A NaN pose fails the context's checks: the previous state stays.
    let nan = DVector::from_element(t.num_coords(), f64::NAN);
    assert!(p
        .set_state(&StepInput::new(nan, DVector::zeros(2)))
        .is_err());
    assert!(p.is_assembled());
    assert_eq!(data(&p), before);
    // A pose with two coincident vertices passes the checks but has an edge of zero length:
    // the problem is left without a state, and the next good state assembles afresh.
    let mut x = t.nominal_pose().clone();
    let (a, b) = (t.edges()[0].a, t.edges()[0].b);
    for axis in 0..t.dim() {
        x[t.coord(b, axis)] = x[t.coord(a, axis)];
    }
    assert!(p.set_state(&StepInput::new(x, DVector::zeros(2))).is_err());
    assert!(!p.is_assembled());
    common::state(&mut p, 0);
    assert_eq!(data(&p), before);
}
