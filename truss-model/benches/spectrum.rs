//! Criterion benchmarks of the rigidity spectrum, dense (nalgebra SVD of R) against sparse
//! (faer sparse Cholesky of the deflated RᵀR + s·I, block inverse iteration), cold and warm
//! started, on strips, octahedron chains and lattices of growing size. The dense/sparse
//! crossover [`truss_model::SPARSE_MIN_COORDS`] is read off these numbers
//! (docs/performance.md).
//!
//! `cargo bench -p truss-model --bench spectrum` (filter as usual, e.g. `-- strip`).

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::DVector;
use truss_model::{named, RigiditySpectrum, SpectrumMethod, SpectrumOptions};

fn spectrum(c: &mut Criterion) {
    let names = [
        "testbed-2d",
        "octahedron-3d",
        "strip-5",
        "strip-11",
        "strip-21",
        "strip-31",
        "strip-51",
        "strip-101",
        "strip-301",
        "strip-1001",
        "octahedron-chain-4",
        "octahedron-chain-8",
        "octahedron-chain-16",
        "octahedron-chain-64",
        "lattice-4",
        "lattice-8",
        "lattice-20",
    ];
    let mut group = c.benchmark_group("spectrum");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(200))
        .measurement_time(Duration::from_millis(800));
    for name in names {
        let Ok(truss) = named(name) else { continue };
        let n = truss.num_coords();
        // A generic pose near nominal (deterministic).
        let x =
            truss.nominal_pose() + DVector::from_fn(n, |i, _| 0.01 * ((i * 7 + 3) as f64).sin());
        let near = &x + DVector::from_fn(n, |i, _| 1e-4 * ((i * 5 + 1) as f64).cos());
        let label = format!("{name} (DN = {n})");
        // The dense SVD beyond a few hundred coordinates takes seconds: skip it there.
        if n <= 700 {
            let dense = SpectrumOptions {
                method: Some(SpectrumMethod::Dense),
                ..SpectrumOptions::default()
            };
            group.bench_function(format!("{label}/dense"), |b| {
                b.iter(|| RigiditySpectrum::with_options(&truss, black_box(&x), &dense))
            });
        }
        let sparse = SpectrumOptions {
            method: Some(SpectrumMethod::Sparse),
            ..SpectrumOptions::default()
        };
        group.bench_function(format!("{label}/sparse-cold"), |b| {
            b.iter(|| RigiditySpectrum::with_options(&truss, black_box(&x), &sparse))
        });
        if let Ok(previous) = RigiditySpectrum::with_options(&truss, &x, &sparse) {
            let warm = SpectrumOptions {
                warm_start: Some(&previous),
                ..sparse
            };
            group.bench_function(format!("{label}/sparse-warm"), |b| {
                b.iter(|| RigiditySpectrum::with_options(&truss, black_box(&near), &warm))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, spectrum);
criterion_main!(benches);
