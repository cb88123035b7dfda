#![doc = include_str!("../README.md")]

mod builder;
mod dense_lu;
mod dense_svd;
mod description;
mod error;
pub mod generators;
mod kinematics;
mod offset;
mod presets;
mod realise;
mod rigidity;
mod roller_blocks;
pub mod sparse;
mod truss;

pub use builder::TrussBuilder;
pub use dense_lu::DenseLu;
pub use dense_svd::{DenseSvd, DenseSvdError};
pub use description::{
    LimitsDescription, TriangleDescription, TrussDescription, VertexDescription,
};
pub use error::{ModelError, Result};
pub use kinematics::{condition_number, manipulability, Jacobian};
pub use nalgebra;
pub use presets::{octahedron_3d, preset, testbed_2d, PRESET_NAMES};
pub use realise::{
    RealiseOptions, RealiseScratch, LSQ_FULL_STEP, LSQ_MAX_ITER, LSQ_NOISE_TOL, LSQ_STEP_TOL,
};
pub use rigidity::{RigiditySpectrum, SpectrumOptions, CLUSTER_TOL};
pub use roller_blocks::RollerBlocks;
pub use sparse::{
    SpectrumMethod, RESIDUAL_TOL, SPARSE_CLUSTER_TOL, SPARSE_MIN_COORDS, STAGNATION_TOL,
    STAGNATION_WINDOW, STALL_FACTOR,
};
pub use truss::{Edge, FixedCoord, PhysicalLimits, Roller, Triangle, Truss};

/// Build a truss from a preset name or a generator spec: `testbed-2d`, `octahedron-3d`,
/// `strip-N`, `lattice-K`, `octahedron-chain-N`.
pub fn named(name: &str) -> Result<Truss> {
    if let Some(n) = name.strip_prefix("strip-") {
        return generators::strip(parse_count(name, n)?);
    }
    if let Some(n) = name.strip_prefix("lattice-") {
        return generators::lattice(parse_count(name, n)?);
    }
    if let Some(n) = name.strip_prefix("octahedron-chain-") {
        return generators::octahedron_chain(parse_count(name, n)?);
    }
    preset(name).map_err(|_| ModelError::UnknownPreset {
        name: name.to_string(),
        valid: format!(
            "{}, strip-N, lattice-K, octahedron-chain-N",
            PRESET_NAMES.join(", ")
        ),
    })
}

fn parse_count(name: &str, n: &str) -> Result<usize> {
    n.parse().map_err(|_| ModelError::BadGenerator {
        generator: name.to_string(),
        reason: format!("{n:?} is not a count"),
    })
}
