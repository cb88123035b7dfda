//! The construction's rank checks on large trusses (crate::sparse::rank) take the same decisions
//! as the dense SVD ranks, which the tests compute here from the geometry themselves: the
//! rigidity matrix from the vertex positions and the edges, and [R; A_fixed] from the fixed
//! coordinates.

use nalgebra::DMatrix;
use truss_model::{ModelError, TrussBuilder, SPARSE_MIN_COORDS};

const H: f64 = 0.866_025_403_784_438_6;

/// A strip of `pairs` lower and `pairs − 1` upper triangles, as `strip-N` builds it, with the
/// given fixed coordinates and optionally one extra triangle hinged on the last bottom joint
/// (sharing only that joint: a mechanism).
struct Spec {
    pairs: usize,
    fixed: Vec<(String, usize)>,
    hinge: bool,
}

type Geometry = (Vec<(String, Vec<f64>)>, Vec<[String; 3]>);

impl Spec {
    fn geometry(&self) -> Geometry {
        let m = self.pairs;
        let mut v = Vec::new();
        for i in 0..=m {
            v.push((format!("b{i}"), vec![i as f64, 0.0]));
        }
        for i in 0..m {
            v.push((format!("t{i}"), vec![i as f64 + 0.5, H]));
        }
        for i in 0..m - 1 {
            v.push((format!("u{i}"), vec![i as f64 + 1.0, 2.0 * H]));
        }
        let mut tri = Vec::new();
        for i in 0..m {
            tri.push([format!("b{i}"), format!("b{}", i + 1), format!("t{i}")]);
        }
        for i in 0..m - 1 {
            tri.push([format!("t{i}"), format!("t{}", i + 1), format!("u{i}")]);
        }
        if self.hinge {
            v.push(("h0".into(), vec![m as f64 + 1.0, 0.0]));
            v.push(("h1".into(), vec![m as f64 + 0.5, -H]));
            tri.push([format!("b{m}"), "h0".into(), "h1".into()]);
        }
        (v, tri)
    }

    fn build(&self) -> truss_model::Result<truss_model::Truss> {
        let (vertices, triangles) = self.geometry();
        let mut b = TrussBuilder::new("test-strip", 2);
        for (label, p) in &vertices {
            b = b.vertex(label.clone(), p);
        }
        for t in &triangles {
            b = b.triangle([&t[0], &t[1], &t[2]], &[&t[2]]);
        }
        for (label, axis) in &self.fixed {
            b = b.fix(label, *axis);
        }
        b.target("t0").build()
    }

    /// (rank R, rank [R; A_fixed], D·N) by dense SVDs of matrices built here.
    fn dense_ranks(&self) -> (usize, usize, usize) {
        let (vertices, triangles) = self.geometry();
        let index = |l: &str| vertices.iter().position(|(m, _)| m == l).unwrap();
        let mut edges: Vec<(usize, usize)> = Vec::new();
        for t in &triangles {
            for (a, b) in [(0, 1), (1, 2), (2, 0)] {
                let (i, j) = (index(&t[a]), index(&t[b]));
                let e = (i.min(j), i.max(j));
                if !edges.contains(&e) {
                    edges.push(e);
                }
            }
        }
        let n = 2 * vertices.len();
        let mut r = DMatrix::zeros(edges.len(), n);
        for (row, &(i, j)) in edges.iter().enumerate() {
            let (pi, pj) = (&vertices[i].1, &vertices[j].1);
            let len = ((pi[0] - pj[0]).powi(2) + (pi[1] - pj[1]).powi(2)).sqrt();
            for k in 0..2 {
                let u = (pi[k] - pj[k]) / len;
                r[(row, 2 * i + k)] = u;
                r[(row, 2 * j + k)] = -u;
            }
        }
        let mut k = r
            .clone()
            .resize_vertically(edges.len() + self.fixed.len(), 0.0);
        for (row, (label, axis)) in self.fixed.iter().enumerate() {
            k[(edges.len() + row, 2 * index(label) + axis)] = 1.0;
        }
        (rank(&r), rank(&k), n)
    }
}

fn rank(m: &DMatrix<f64>) -> usize {
    let sv = m.clone().singular_values();
    let smax = sv.max().max(1.0);
    sv.iter().filter(|&&s| s > 1e-9 * smax).count()
}

fn pinned(m: usize) -> Vec<(String, usize)> {
    vec![("b0".into(), 0), ("b0".into(), 1), (format!("b{m}"), 1)]
}

#[test]
fn large_rigid_strips_pass_as_the_dense_ranks_say() {
    for pairs in [16, 40] {
        let spec = Spec {
            pairs,
            fixed: pinned(pairs),
            hinge: false,
        };
        let (rank_r, rank_k, n) = spec.dense_ranks();
        assert!(
            n >= SPARSE_MIN_COORDS,
            "the sparse checks need {n} ≥ threshold"
        );
        assert_eq!((rank_r, rank_k), (n - 3, n), "the test's own ranks");
        let truss = spec.build().expect("a rigid, pinned strip builds");
        assert!(truss.uses_sparse());
    }
}

#[test]
fn a_hinged_triangle_is_not_rigid_with_the_dense_rank() {
    let spec = Spec {
        pairs: 20,
        fixed: pinned(20),
        hinge: true,
    };
    let (rank_r, _, n) = spec.dense_ranks();
    assert!(n >= SPARSE_MIN_COORDS);
    assert!(rank_r < n - 3, "the test's hinge must be a mechanism");
    match spec.build() {
        Err(ModelError::NotRigid { rank, needed }) => {
            assert_eq!((rank, needed), (rank_r, n - 3));
        }
        other => panic!("expected NotRigid, got {other:?}"),
    }
}

#[test]
fn fixed_coordinates_that_leave_a_rotation_free_are_rejected_with_the_dense_rank() {
    // b0 in x and y and b_m in x: a rotation about b0 moves b_m vertically, unpinned.
    let m = 20;
    let spec = Spec {
        pairs: m,
        fixed: vec![("b0".into(), 0), ("b0".into(), 1), (format!("b{m}"), 0)],
        hinge: false,
    };
    let (rank_r, rank_k, n) = spec.dense_ranks();
    assert_eq!(rank_r, n - 3);
    assert!(rank_k < n, "the test's fixed set must leave a motion free");
    match spec.build() {
        Err(ModelError::FixedDoNotPin { rank, needed }) => {
            assert_eq!((rank, needed), (rank_k, n));
        }
        other => panic!("expected FixedDoNotPin, got {other:?}"),
    }
}

#[test]
fn every_large_generator_builds() {
    for name in ["strip-101", "lattice-10", "octahedron-chain-16"] {
        let t = truss_model::named(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(t.uses_sparse(), "{name}");
    }
}
