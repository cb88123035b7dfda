//! Parametric truss families for scaling studies, each checked rigid at construction.
//!
//! - [`strip`]: a 2D strip of `n` (odd) triangles: a bottom row of (n+1)/2 upward unit
//!   triangles joined at their base corners, braced by a second row of (n−1)/2 triangles
//!   whose bases are the segments between the bottom row's apexes. Minimally rigid
//!   (N_L = 2N − 3); `strip(3)` is the testbed's shape.
//! - [`lattice`]: a 2D triangular lattice of side `k`: the k(k+1)/2 upward unit triangles of a
//!   side-k triangle. Over-braced for k ≥ 3 (J by least squares).
//! - [`octahedron_chain`]: `n` octahedra stacked face to face; the first is the
//!   `octahedron-3d` preset, each further one adds three vertices and three tubes on the faces
//!   that hold its top edges. Minimally rigid (N_L = 3N − 6).
//!
//! In every generated tube the corners are listed (base-left, base-right, apex) and the apex
//! roller is passive, as in the testbed.

use crate::{ModelError, Result, Truss, TrussBuilder};

fn bad(generator: &str, reason: impl Into<String>) -> ModelError {
    ModelError::BadGenerator {
        generator: generator.into(),
        reason: reason.into(),
    }
}

/// A 2D strip of `n` unit triangles (`n` odd, 1 ≤ n ≤ 1001). Vertices: b0…bm along the base,
/// t0…t(m−1) apexes of the bottom row, u0…u(m−2) apexes of the second row (m = (n+1)/2).
/// Fixed: b0 in x and y, bm in y; target: the last vertex (the rightmost second-row apex, or
/// t0 when n = 1).
pub fn strip(n: usize) -> Result<Truss> {
    if n == 0 || n % 2 == 0 || n > 1001 {
        return Err(bad(
            "strip",
            format!("n = {n}: the triangle count must be odd, 1 to 1001"),
        ));
    }
    let m = n.div_ceil(2);
    let h = 3f64.sqrt() / 2.0;
    let mut b = TrussBuilder::new(format!("strip-{n}"), 2);
    for i in 0..=m {
        b = b.vertex(format!("b{i}"), &[i as f64, 0.0]);
    }
    for i in 0..m {
        b = b.vertex(format!("t{i}"), &[i as f64 + 0.5, h]);
    }
    for i in 0..m.saturating_sub(1) {
        b = b.vertex(format!("u{i}"), &[i as f64 + 1.0, 2.0 * h]);
    }
    for i in 0..m {
        let (l, r, a) = (format!("b{i}"), format!("b{}", i + 1), format!("t{i}"));
        b = b.triangle([&l, &r, &a], &[&a]);
    }
    for i in 0..m.saturating_sub(1) {
        let (l, r, a) = (format!("t{i}"), format!("t{}", i + 1), format!("u{i}"));
        b = b.triangle([&l, &r, &a], &[&a]);
    }
    let target = if m >= 2 {
        format!("u{}", m - 2)
    } else {
        "t0".to_string()
    };
    b.fix("b0", 0)
        .fix("b0", 1)
        .fix(&format!("b{m}"), 1)
        .target(&target)
        .build()
}

/// A 2D triangular lattice of side `k` (1 ≤ k ≤ 40): vertex `v{r}_{c}` in row r (0 at the
/// base) and column c (0 ≤ c ≤ k − r), tubes on the k(k+1)/2 upward triangles. Fixed: v0_0 in
/// x and y, v0_k in y; target: the apex v{k}_0.
pub fn lattice(k: usize) -> Result<Truss> {
    if k == 0 || k > 40 {
        return Err(bad("lattice", format!("side k = {k}: must be 1 to 40")));
    }
    let h = 3f64.sqrt() / 2.0;
    let mut b = TrussBuilder::new(format!("lattice-{k}"), 2);
    for r in 0..=k {
        for c in 0..=(k - r) {
            b = b.vertex(
                format!("v{r}_{c}"),
                &[c as f64 + 0.5 * r as f64, r as f64 * h],
            );
        }
    }
    for r in 0..k {
        for c in 0..(k - r) {
            let (l, rt, a) = (
                format!("v{r}_{c}"),
                format!("v{r}_{}", c + 1),
                format!("v{}_{c}", r + 1),
            );
            b = b.triangle([&l, &rt, &a], &[&a]);
        }
    }
    b.fix("v0_0", 0)
        .fix("v0_0", 1)
        .fix(&format!("v0_{k}"), 1)
        .target(&format!("v{k}_0"))
        .build()
}

/// `n` unit octahedra stacked face to face (1 ≤ n ≤ 200). Layer j (0…n) is a unit triangle
/// at height 0.1 + j·√(2/3), alternately pointing as the preset's bottom and top faces; vertex
/// labels `n{j}_{c}`. Fixed as the preset (first layer); target: the last vertex of the top
/// layer. `octahedron_chain(1)` has the preset's geometry and tubes.
pub fn octahedron_chain(n: usize) -> Result<Truss> {
    if n == 0 || n > 200 {
        return Err(bad(
            "octahedron-chain",
            format!("n = {n}: must be 1 to 200"),
        ));
    }
    let s3 = 3f64.sqrt();
    let dz = (2.0f64 / 3.0).sqrt();
    let even = [[0.0, 0.0], [1.0, 0.0], [0.5, s3 / 2.0]];
    let odd = [[0.5, -s3 / 6.0], [0.0, s3 / 3.0], [1.0, s3 / 3.0]];
    let mut b = TrussBuilder::new(format!("octahedron-chain-{n}"), 3);
    for j in 0..=n {
        let layer = if j % 2 == 0 { &even } else { &odd };
        for (c, p) in layer.iter().enumerate() {
            b = b.vertex(format!("n{j}_{c}"), &[p[0], p[1], 0.1 + j as f64 * dz]);
        }
    }
    let v = |j: usize, c: usize| format!("n{j}_{c}");
    // Octahedron 0 is the preset: (n1,n2,n4), (n1,n5,n3), (n3,n6,n2), (n4,n6,n5) with
    // n1..n3 = layer 0 corners 0..2 and n4..n6 = layer 1 corners 0..2.
    let (a, bb, c, d, e, f) = (v(0, 0), v(0, 1), v(0, 2), v(1, 0), v(1, 1), v(1, 2));
    b = b
        .triangle([&a, &bb, &d], &[&a])
        .triangle([&a, &e, &c], &[&a])
        .triangle([&c, &f, &bb], &[&f])
        .triangle([&d, &f, &e], &[&f]);
    // Octahedron j ≥ 1 (layers j, j+1): its bottom face's edges already belong to the tubes of
    // octahedron j − 1, so it gets three tubes, each a top edge plus the bottom corner at unit
    // distance from both of its ends (found by distance, valid for both layer orientations).
    let mut layers = Vec::new();
    for j in 0..=n {
        let layer = if j % 2 == 0 { even } else { odd };
        layers.push(layer);
    }
    for j in 1..n {
        for c in 0..3 {
            let (t0, t1) = (c, (c + 1) % 3);
            let (p0, p1) = (layers[j + 1][t0], layers[j + 1][t1]);
            let apex = (0..3)
                .find(|&q| {
                    let w = layers[j][q];
                    let d0 = (w[0] - p0[0]).powi(2) + (w[1] - p0[1]).powi(2) + dz * dz;
                    let d1 = (w[0] - p1[0]).powi(2) + (w[1] - p1[1]).powi(2) + dz * dz;
                    (d0 - 1.0).abs() < 1e-9 && (d1 - 1.0).abs() < 1e-9
                })
                .ok_or_else(|| bad("octahedron-chain", "internal geometry error"))?;
            let (x0, x1, xa) = (v(j + 1, t0), v(j + 1, t1), v(j, apex));
            b = b.triangle([&x0, &x1, &xa], &[&xa]);
        }
    }
    b.fix(&v(0, 0), 0)
        .fix(&v(0, 0), 1)
        .fix(&v(0, 0), 2)
        .fix(&v(0, 1), 1)
        .fix(&v(0, 1), 2)
        .fix(&v(0, 2), 2)
        .target(&v(n, 2))
        .build()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strip_counts_are_minimally_rigid() {
        for n in [1, 3, 5, 21, 201] {
            let t = strip(n).unwrap();
            assert_eq!(t.num_triangles(), n);
            assert_eq!(t.num_edges(), 2 * t.num_vertices() - 3, "strip({n})");
        }
        assert!(strip(4).is_err());
    }

    #[test]
    fn strip_three_has_testbed_geometry() {
        let s = strip(3).unwrap();
        let t = crate::testbed_2d();
        let mut a: Vec<f64> = s.nominal_lengths().iter().cloned().collect();
        let mut b: Vec<f64> = t.nominal_lengths().iter().cloned().collect();
        a.sort_by(f64::total_cmp);
        b.sort_by(f64::total_cmp);
        assert_eq!(a, b);
        let rel = (s.sigma_crit(s.nominal_pose()).unwrap()
            - t.sigma_crit(t.nominal_pose()).unwrap())
        .abs();
        assert!(rel < 1e-9);
    }

    #[test]
    fn lattice_and_chain_build() {
        for k in [1, 2, 3, 6] {
            let t = lattice(k).unwrap();
            assert_eq!(t.num_triangles(), k * (k + 1) / 2);
        }
        for n in [1, 2, 3, 8] {
            let t = octahedron_chain(n).unwrap();
            assert_eq!(t.num_triangles(), 4 + 3 * (n - 1));
            assert_eq!(t.num_edges(), 3 * t.num_vertices() - 6);
            assert!(t.nominal_lengths().iter().all(|l| (l - 1.0).abs() < 1e-9));
        }
    }

    #[test]
    fn chain_of_one_matches_the_preset() {
        let c = octahedron_chain(1).unwrap();
        let p = crate::octahedron_3d();
        assert!((c.nominal_pose() - p.nominal_pose()).norm() < 1e-12);
        assert_eq!(c.roller_matrix(), p.roller_matrix());
    }
}
