//! Certification of a candidate of the reachability program (see [`crate::analysis::reach`]): a
//! configuration of the tubes with the failed rollers at exactly zero, within every limit,
//! on the ray, and on the nominal branch.

use nalgebra::DVector;
use truss_model::Truss;

use super::program::{branch_reference, Setup};
use super::types::{Certified, ReachStart};

/// Certify the candidate pose `x` reached from `start` (see the module docs).
pub(super) fn certify(
    setup: &Setup,
    start: &ReachStart,
    x: &DVector<f64>,
) -> Result<Certified, String> {
    let truss = setup.truss;
    let tol = setup.config.tolerance;
    let lengths = truss.edge_lengths(x).map_err(|e| e.to_string())?;
    let d = setup.rollers_of(x)?;
    let tube = truss.nominal_lengths() + truss.roller_matrix() * &d;
    let off_tube = (&tube - &lengths).amax();
    if off_tube > 1e3 * tol {
        return Err(format!(
            "not a configuration of the tubes (|L − (L₀ + Bᵀd)| = {off_tube:.1e} m)"
        ));
    }
    let mut anchor = x.clone();
    for f in truss.fixed() {
        let i = truss.coord(f.vertex, f.axis);
        anchor[i] = truss.nominal_pose()[i];
    }
    let pose = setup.realise(&d, &anchor)?;
    let (holds, sigma) = setup.holds(&pose)?;
    if !holds {
        return Err(format!(
            "σ_crit {sigma:.6}, a length, a triangle margin or the clearance violates the limits"
        ));
    }
    let p = truss.target_position(&pose);
    let off = setup.off_ray(&p);
    if off > 10.0 * tol {
        return Err(format!("the target is {off:.1e} m off the ray"));
    }
    if let Some(why) = other_branch(truss, &pose) {
        return Err(why);
    }
    // The branch: a continuous path of the robot from the start to this pose, either the
    // straight line in x (each point's tube configuration realised from the previous one) or
    // the straight roller segment.
    let segment_feasible = match follow(setup, start, x, &d, &pose, true) {
        Ok(feasible) => feasible,
        Err(first) => follow(setup, start, x, &d, &pose, false)
            .map_err(|second| format!("{first}; {second}"))?,
    };
    Ok(Certified {
        reach: setup.radial(&p),
        end: (p[0], p[1]),
        sigma,
        rollers: d,
        pose,
        segment_feasible,
    })
}

/// Follow a path from `start` to the candidate (`x` as the program returned it, its tube
/// configuration `d` and realisation `pose`): the straight line from the start pose to `x`
/// (`in_x`) or the straight roller segment from the start's d to `d`, realising every point
/// from the previous one. Ok(whether every point held σ_min and the limits) when the path
/// ends on `pose`; Err when it has no realisation or ends on another realisation.
fn follow(
    setup: &Setup,
    start: &ReachStart,
    x: &DVector<f64>,
    d: &DVector<f64>,
    pose: &DVector<f64>,
    in_x: bool,
) -> Result<bool, String> {
    let what = if in_x { "line" } else { "roller segment" };
    let span = (d - &start.rollers).amax().max((x - &start.pose).amax());
    let pieces = ((span / setup.config.segment_step).ceil() as usize).max(1);
    let mut along = start.pose.clone();
    let mut feasible = true;
    for s in 1..=pieces {
        let f = s as f64 / pieces as f64;
        let ds = if s == pieces {
            d.clone()
        } else if in_x {
            setup.rollers_of(&(&start.pose + (x - &start.pose) * f))?
        } else {
            &start.rollers + (d - &start.rollers) * f
        };
        along = setup
            .realise(&ds, &along)
            .map_err(|e| format!("the {what} from the start has no realisation: {e}"))?;
        if s < pieces {
            feasible &= setup.holds(&along)?.0;
        }
    }
    let branch = (&along - pose).amax();
    if branch > 1e3 * setup.config.tolerance {
        return Err(format!(
            "the {what} from the start ends on another realisation of the same tube lengths \
             ({branch:.2e} m away)"
        ));
    }
    Ok(feasible)
}

/// Why `pose` is not on the nominal branch by an invariant of every path that keeps the
/// truss rigid, or `None`: the sign of det K (K = [R; A_fixed], square trusses) and, in 2D,
/// the orientation of every triangle (a triangle flips only through a flat, non-rigid pose).
fn other_branch(truss: &Truss, pose: &DVector<f64>) -> Option<String> {
    if let (Some(d0), Ok(r)) = (branch_reference(truss), truss.rigidity_matrix(pose)) {
        let k = truss.constraint_matrix(&r);
        if k.determinant() * d0 <= 0.0 {
            return Some("det [R; A_fixed] has the other sign than at the nominal pose".into());
        }
    }
    if truss.dim() == 2 {
        let x0 = truss.nominal_pose();
        let signed = |x: &DVector<f64>, t: &TriangleCorners| {
            let (a, b, c) = (
                truss.position(x, t[0]),
                truss.position(x, t[1]),
                truss.position(x, t[2]),
            );
            (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        };
        for (i, t) in truss.triangles().iter().enumerate() {
            if signed(pose, &t.vertices) * signed(x0, &t.vertices) <= 0.0 {
                return Some(format!("triangle T{} is flipped", i + 1));
            }
        }
    }
    None
}

/// Vertex indices of a triangle.
type TriangleCorners = [usize; 3];
