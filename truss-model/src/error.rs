//! The one error type of truss-model: every malformed or physically impossible truss
//! description, and every pose at which a kinematic quantity does not exist.

use thiserror::Error;

/// Why a truss description was rejected, or why a kinematic quantity could not be computed.
///
/// Each variant names the offending item with the labels the user wrote (vertex labels,
/// 1-based triangle and roller numbers), so the message alone locates the problem.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ModelError {
    /// The dimension is neither 2 nor 3.
    #[error("unsupported dimension {dim}: a truss lives in 2 or 3 dimensions")]
    UnsupportedDimension {
        /// The dimension given.
        dim: usize,
    },
    /// A vertex has the wrong number of coordinates.
    #[error("vertex {vertex} has {got} coordinates, expected {expected}")]
    CoordinateCount {
        /// Vertex label.
        vertex: String,
        /// Coordinates expected (the dimension).
        expected: usize,
        /// Coordinates given.
        got: usize,
    },
    /// A coordinate, length or parameter is NaN or infinite.
    #[error("{what} is not finite")]
    NonFinite {
        /// What carried the bad value (e.g. "vertex V3 coordinate y").
        what: String,
    },
    /// Two vertices share a label.
    #[error("vertex label {label} is used twice")]
    DuplicateVertex {
        /// The repeated label.
        label: String,
    },
    /// A triangle, fixed coordinate or target names a vertex that does not exist.
    #[error("{context} refers to unknown vertex {vertex}")]
    UnknownVertex {
        /// Where the reference appeared (e.g. "triangle T2").
        context: String,
        /// The unknown label.
        vertex: String,
    },
    /// Two triangles (or one triangle twice) use the same vertex pair as an edge.
    #[error("edge {a}-{b} appears in both triangle T{first} and triangle T{second}: edges are never shared between tubes")]
    DuplicateEdge {
        /// First vertex label of the edge.
        a: String,
        /// Second vertex label of the edge.
        b: String,
        /// 1-based triangle that first used the edge.
        first: usize,
        /// 1-based triangle that used it again.
        second: usize,
    },
    /// A triangle repeats a vertex or has (near) zero area.
    #[error("triangle T{triangle} is degenerate: {reason}")]
    DegenerateTriangle {
        /// 1-based triangle number.
        triangle: usize,
        /// Repeated vertex or collinear corners.
        reason: String,
    },
    /// A triangle's passive-corner specification is not a corner of it.
    #[error("triangle T{triangle}: passive corner {vertex} is not one of its vertices")]
    PassiveNotInTriangle {
        /// 1-based triangle number.
        triangle: usize,
        /// The label given.
        vertex: String,
    },
    /// No roller of the truss is active, so nothing can move.
    #[error("the truss has no active roller")]
    NoActiveRoller,
    /// A vertex belongs to no triangle.
    #[error("vertex {vertex} belongs to no triangle")]
    IsolatedVertex {
        /// Vertex label.
        vertex: String,
    },
    /// The number of fixed coordinates does not remove exactly the rigid-body modes.
    #[error("{got} fixed coordinates given, a {dim}D truss needs exactly {expected}")]
    WrongFixedCount {
        /// Dimension of the truss.
        dim: usize,
        /// D(D+1)/2.
        expected: usize,
        /// Number given.
        got: usize,
    },
    /// A fixed coordinate names an axis beyond the dimension, or is listed twice.
    #[error("fixed coordinate {vertex}.{axis} is invalid: {reason}")]
    BadFixedCoordinate {
        /// Vertex label.
        vertex: String,
        /// Axis name as given.
        axis: String,
        /// Out of range or repeated.
        reason: String,
    },
    /// The fixed coordinates do not pin every rigid-body motion (e.g. all on one line).
    #[error("the fixed coordinates do not remove every rigid-body motion ([R; A_fixed] has rank {rank} < {needed})")]
    FixedDoNotPin {
        /// Rank found.
        rank: usize,
        /// Rank needed (D·N).
        needed: usize,
    },
    /// The framework is not infinitesimally rigid at its nominal pose.
    #[error("the truss is not infinitesimally rigid: rigidity matrix rank {rank} < {needed}")]
    NotRigid {
        /// Rank of R at the nominal pose.
        rank: usize,
        /// D·N − D(D+1)/2.
        needed: usize,
    },
    /// A nominal edge length violates the physical limits.
    #[error("edge {a}-{b} has nominal length {length} m outside [{min}, {max}] m")]
    EdgeOutsideLimits {
        /// First vertex label.
        a: String,
        /// Second vertex label.
        b: String,
        /// Nominal length (m).
        length: f64,
        /// L_min (m).
        min: f64,
        /// L_max (m).
        max: f64,
    },
    /// A physical limit is non-positive or inconsistent.
    #[error("invalid limit {name} = {value}: {reason}")]
    BadLimit {
        /// Limit name.
        name: String,
        /// Value given.
        value: f64,
        /// Why it is rejected.
        reason: String,
    },
    /// The truss has no vertices or no triangles.
    #[error("the truss is empty: {what}")]
    Empty {
        /// What is missing.
        what: String,
    },
    /// A vector or matrix has the wrong size.
    #[error("{what} has size {got}, expected {expected}")]
    SizeMismatch {
        /// What was passed.
        what: String,
        /// Expected size.
        expected: usize,
        /// Size given.
        got: usize,
    },
    /// A pose contains NaN or infinity.
    #[error("pose coordinate {index} is not finite")]
    NonFinitePose {
        /// 0-based index into x.
        index: usize,
    },
    /// Two joints coincide, so an edge direction is undefined.
    #[error("edge {a}-{b} has zero length at this pose")]
    ZeroLengthEdge {
        /// First vertex label.
        a: String,
        /// Second vertex label.
        b: String,
    },
    /// [R; A_fixed] is singular at this pose (the truss has lost rigidity).
    #[error("[R; A_fixed] is singular at this pose (smallest singular value {sigma:.3e}): the truss is not rigid here")]
    SingularPose {
        /// Smallest singular value found.
        sigma: f64,
    },
    /// A roller number is out of range.
    #[error("roller R{label} does not exist (the truss has {count} active rollers)")]
    UnknownRoller {
        /// 1-based label given.
        label: usize,
        /// Number of active rollers.
        count: usize,
    },
    /// A preset name is unknown.
    #[error("unknown preset {name:?}; valid presets: {valid}")]
    UnknownPreset {
        /// Name given.
        name: String,
        /// Comma-separated valid names.
        valid: String,
    },
    /// An unknown rigidity-spectrum method name.
    #[error("unknown spectrum method {name:?}; valid methods: auto, dense, sparse")]
    UnknownSpectrumMethod {
        /// Name given.
        name: String,
    },
    /// A generator parameter is out of range.
    #[error("generator {generator}: {reason}")]
    BadGenerator {
        /// Generator name.
        generator: String,
        /// What is wrong.
        reason: String,
    },
    /// A description file could not be parsed.
    #[error("cannot parse truss description: {message}")]
    Parse {
        /// Parser message, flattened to one line.
        message: String,
    },
    /// A description file could not be read.
    #[error("cannot read {path}: {message}")]
    Io {
        /// File path.
        path: String,
        /// OS message.
        message: String,
    },
    /// A vector of edge lengths has no realisation as joint positions.
    #[error("edge lengths have no realisation: {reason}")]
    NoRealisation {
        /// Why (triangle inequality, Newton divergence, singular pose).
        reason: String,
    },
    /// The offset-model geometry has no solution (inset larger than the triangle allows).
    #[error("offset model: triangle T{triangle} has no tube triangle for inset r = {r} m")]
    OffsetInfeasible {
        /// 1-based triangle number.
        triangle: usize,
        /// Inset distance (m).
        r: f64,
    },
}

/// Result alias of truss-model.
pub type Result<T> = std::result::Result<T, ModelError>;
