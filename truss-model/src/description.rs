//! [`TrussDescription`]: a truss written as a TOML file (format: `docs/truss-format.md`).
//!
//! The description is plain data mirroring the file; [`TrussDescription::into_truss`] feeds it
//! through [`TrussBuilder`], so a file is validated exactly like a preset or a generated truss
//! and every rejection is a typed [`ModelError`] naming the offending item.
//!
//! ```
//! use truss_model::TrussDescription;
//! let truss = TrussDescription::from_toml_str(r#"
//!     name = "one-tube"
//!     dim = 2
//!     target = "C"
//!     fixed = ["A.x", "A.y", "B.y"]
//!     [[vertex]]
//!     label = "A"
//!     position = [0.0, 0.0]
//!     [[vertex]]
//!     label = "B"
//!     position = [1.0, 0.0]
//!     [[vertex]]
//!     label = "C"
//!     position = [0.5, 0.8]
//!     [[triangle]]
//!     corners = ["A", "B", "C"]
//!     passive = ["C"]
//! "#)?.into_truss()?;
//! assert_eq!(truss.num_rollers(), 2);
//! # Ok::<(), truss_model::ModelError>(())
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{ModelError, PhysicalLimits, Result, Truss, TrussBuilder};

/// Axis names of a fixed-coordinate spec, by axis index.
const AXES: [&str; 3] = ["x", "y", "z"];

/// Name given to a truss whose description has no `name` and did not come from a file.
const UNNAMED: &str = "unnamed";

/// A truss description as read from (or written to) a TOML file.
///
/// Keys other than the ones below are rejected, so a misspelt key is an error rather than a
/// silently ignored setting. Lengths and positions are in metres, speeds in m/s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrussDescription {
    /// Name of the truss. Absent: the file stem ([`TrussDescription::from_file`]) or
    /// `"unnamed"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Spatial dimension D: 2 or 3.
    pub dim: usize,
    /// Label of the target vertex (the one the motion constraint moves). Required; absent is
    /// [`ModelError::Empty`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<String>,
    /// Pinned coordinates as `"LABEL.AXIS"` with AXIS one of `x`, `y`, `z`: exactly
    /// D(D+1)/2 of them (3 in 2D, 6 in 3D), one row of A_fixed each, in this order.
    #[serde(default)]
    pub fixed: Vec<String>,
    /// Physical limits; absent keys take the [`PhysicalLimits`] defaults.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limits: Option<LimitsDescription>,
    /// Vertices (joint centres) in index order; TOML `[[vertex]]`.
    #[serde(default, rename = "vertex")]
    pub vertices: Vec<VertexDescription>,
    /// Triangles (tubes) in order T1, T2, …; TOML `[[triangle]]`.
    #[serde(default, rename = "triangle")]
    pub triangles: Vec<TriangleDescription>,
}

/// One `[[vertex]]` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VertexDescription {
    /// Unique label, used everywhere else in the file and in messages.
    pub label: String,
    /// Nominal position of the joint centre, D coordinates, m.
    pub position: Vec<f64>,
}

/// One `[[triangle]]` entry: a tube through three vertices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriangleDescription {
    /// The three corner labels in tube order (a, b, c): edges (a,b), (b,c), (c,a).
    pub corners: Vec<String>,
    /// Corners whose roller is passive; every other corner has an active roller.
    #[serde(default)]
    pub passive: Vec<String>,
}

/// The optional `[limits]` table. Every key may be omitted.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsDescription {
    /// Shortest tube segment, m (default 0.15).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length_min: Option<f64>,
    /// Longest tube segment, m (default unbounded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length_max: Option<f64>,
    /// Largest roller speed |ḋ_i|, m/s (default 0.1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roller_speed_max: Option<f64>,
}

impl LimitsDescription {
    /// The limits with absent keys replaced by the defaults.
    pub fn resolve(&self) -> PhysicalLimits {
        let d = PhysicalLimits::default();
        PhysicalLimits {
            length_min: self.length_min.unwrap_or(d.length_min),
            length_max: self.length_max.unwrap_or(d.length_max),
            roller_speed_max: self.roller_speed_max.unwrap_or(d.roller_speed_max),
        }
    }
}

impl From<&PhysicalLimits> for LimitsDescription {
    /// All limits written out, except an unbounded `length_max`, which is left out.
    fn from(l: &PhysicalLimits) -> Self {
        Self {
            length_min: Some(l.length_min),
            length_max: l.length_max.is_finite().then_some(l.length_max),
            roller_speed_max: Some(l.roller_speed_max),
        }
    }
}

impl TrussDescription {
    /// Parse a description from TOML text. Syntax errors, wrong types, missing `dim` and
    /// unknown keys are [`ModelError::Parse`] with a one-line message giving line and column.
    /// The truss itself is not validated until [`Self::into_truss`].
    pub fn from_toml_str(text: &str) -> Result<Self> {
        toml::from_str(text).map_err(|e| ModelError::Parse {
            message: parse_message(text, &e),
        })
    }

    /// Read, parse and validate a description file. An unreadable file is [`ModelError::Io`]
    /// with the path; a parse error names the path too. Without a `name` key the truss is named
    /// after the file stem.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Truss> {
        let path = path.as_ref();
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::Io {
            path: shown.clone(),
            message: e.to_string(),
        })?;
        let mut description = Self::from_toml_str(&text).map_err(|e| match e {
            ModelError::Parse { message } => ModelError::Parse {
                message: format!("{shown}: {message}"),
            },
            other => other,
        })?;
        if description.name.is_none() {
            description.name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        }
        description.into_truss()
    }

    /// Validate the description and build the truss through [`TrussBuilder`].
    ///
    /// Checked here, before the builder: each triangle lists exactly three corners
    /// ([`ModelError::DegenerateTriangle`]) and each fixed spec has the form `LABEL.AXIS`
    /// with AXIS in `x`, `y`, `z` ([`ModelError::BadFixedCoordinate`]). Everything else
    /// (labels, geometry, rigidity, limits, NaN) is the builder's validation.
    pub fn into_truss(self) -> Result<Truss> {
        let name = self.name.unwrap_or_else(|| UNNAMED.to_string());
        let mut builder = TrussBuilder::new(name, self.dim);
        for v in &self.vertices {
            builder = builder.vertex(v.label.as_str(), &v.position);
        }
        for (t, tri) in self.triangles.iter().enumerate() {
            let corners = match tri.corners.as_slice() {
                [a, b, c] => [a.as_str(), b.as_str(), c.as_str()],
                other => {
                    return Err(ModelError::DegenerateTriangle {
                        triangle: t + 1,
                        reason: format!("it lists {} corners, a tube has exactly 3", other.len()),
                    })
                }
            };
            let passive: Vec<&str> = tri.passive.iter().map(String::as_str).collect();
            builder = builder.triangle(corners, &passive);
        }
        for spec in &self.fixed {
            let (vertex, axis) = parse_fixed(spec)?;
            builder = builder.fix(vertex, axis);
        }
        if let Some(target) = &self.target {
            builder = builder.target(target);
        }
        if let Some(limits) = &self.limits {
            builder = builder.limits(limits.resolve());
        }
        builder.build()
    }

    /// The description of an existing truss: `from_truss(t).into_truss()` rebuilds `t`
    /// exactly (same labels, order, nominal pose, rollers, fixed coordinates and limits).
    pub fn from_truss(truss: &Truss) -> Self {
        let labels = truss.labels();
        let x = truss.nominal_pose();
        let vertices = labels
            .iter()
            .enumerate()
            .map(|(i, label)| VertexDescription {
                label: label.clone(),
                position: truss.position(x, i).to_vec(),
            })
            .collect();
        let triangles = truss
            .triangles()
            .iter()
            .map(|t| TriangleDescription {
                corners: t.vertices.iter().map(|&v| labels[v].clone()).collect(),
                passive: (0..3)
                    .filter(|&k| !t.active[k])
                    .map(|k| labels[t.vertices[k]].clone())
                    .collect(),
            })
            .collect();
        let fixed = truss
            .fixed()
            .iter()
            .map(|f| format!("{}.{}", labels[f.vertex], AXES[f.axis]))
            .collect();
        Self {
            name: Some(truss.name().to_string()),
            dim: truss.dim(),
            target: Some(labels[truss.target()].clone()),
            fixed,
            limits: Some(LimitsDescription::from(truss.limits())),
            vertices,
            triangles,
        }
    }
}

/// Split `"LABEL.AXIS"` at its last dot into a label and an axis index.
fn parse_fixed(spec: &str) -> Result<(&str, usize)> {
    let Some((vertex, axis)) = spec.rsplit_once('.') else {
        return Err(ModelError::BadFixedCoordinate {
            vertex: spec.to_string(),
            axis: "?".into(),
            reason: "expected LABEL.AXIS, e.g. \"V1.x\"".into(),
        });
    };
    match AXES.iter().position(|&a| a == axis) {
        Some(k) => Ok((vertex, k)),
        None => Err(ModelError::BadFixedCoordinate {
            vertex: vertex.to_string(),
            axis: axis.to_string(),
            reason: "the axis must be x, y or z".into(),
        }),
    }
}

/// Longest excerpt of the offending source line quoted in a parse message (characters).
const EXCERPT_CHARS: usize = 60;

/// One-line parse message: "line L, column C (`source line`): what went wrong".
fn parse_message(text: &str, error: &toml::de::Error) -> String {
    let what = one_line(error.message());
    let Some(start) = error.span().map(|s| s.start) else {
        return what;
    };
    let before = text.get(..start).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    let source = text[line_start..].lines().next().unwrap_or("").trim();
    if source.is_empty() {
        format!("line {line}, column {column}: {what}")
    } else {
        let mut excerpt: String = source.chars().take(EXCERPT_CHARS).collect();
        if source.chars().count() > EXCERPT_CHARS {
            excerpt.push('…');
        }
        format!("line {line}, column {column} (`{excerpt}`): {what}")
    }
}

/// Join the non-empty lines of a (possibly multi-line) message with "; ".
fn one_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn round_trip(truss: &Truss) -> Truss {
        let text = toml::to_string(&TrussDescription::from_truss(truss)).unwrap();
        TrussDescription::from_toml_str(&text)
            .unwrap()
            .into_truss()
            .unwrap()
    }

    #[test]
    fn presets_and_generators_survive_a_toml_round_trip() {
        for name in [
            "testbed-2d",
            "octahedron-3d",
            "strip-5",
            "lattice-3",
            "octahedron-chain-2",
        ] {
            let t = crate::named(name).unwrap();
            assert_eq!(round_trip(&t), t, "{name}");
        }
    }

    fn shipped(file: &str) -> Truss {
        let path = format!("{}/../docs/trusses/{file}", env!("CARGO_MANIFEST_DIR"));
        TrussDescription::from_file(&path).unwrap()
    }

    #[test]
    fn shipped_examples_equal_the_presets() {
        for (file, preset) in [
            ("testbed-2d.toml", crate::testbed_2d()),
            ("octahedron-3d.toml", crate::octahedron_3d()),
        ] {
            let t = shipped(file);
            assert_eq!(t.name(), preset.name());
            assert_eq!(t.labels(), preset.labels(), "{file}");
            assert_eq!(t.triangles(), preset.triangles(), "{file}");
            assert_eq!(t.edges(), preset.edges(), "{file}");
            assert_eq!(t.rollers(), preset.rollers(), "{file}");
            assert_eq!(t.fixed(), preset.fixed(), "{file}");
            assert_eq!(t.target(), preset.target(), "{file}");
            assert_eq!(t.limits(), preset.limits(), "{file}");
            assert_eq!(t.roller_matrix(), preset.roller_matrix(), "{file}");
            let dx = (t.nominal_pose() - preset.nominal_pose()).amax();
            assert!(dx <= 1e-12, "{file}: nominal pose differs by {dx:e} m");
        }
    }

    #[test]
    fn kite_example_is_rigid_with_margin() {
        let t = shipped("kite-2d.toml");
        assert_eq!((t.num_triangles(), t.num_rollers()), (3, 6));
        assert_eq!(t.labels()[t.target()], "nose");
        let sigma = t.sigma_crit(t.nominal_pose()).unwrap();
        assert!(sigma > 0.05, "σ_crit = {sigma}");
        let j = t.jacobian(t.nominal_pose()).unwrap();
        assert!(crate::manipulability(&t.task_jacobian(&j.matrix)) > 0.0);
    }

    #[test]
    fn custom_limits_survive_a_round_trip() {
        let limits = PhysicalLimits {
            length_min: 0.2,
            length_max: 2.5,
            roller_speed_max: 0.05,
        };
        let t = crate::testbed_2d();
        let mut d = TrussDescription::from_truss(&t);
        d.limits = Some(LimitsDescription::from(&limits));
        let built = d.into_truss().unwrap();
        assert_eq!(*built.limits(), limits);
        assert_eq!(*round_trip(&built).limits(), limits);
    }

    #[test]
    fn integer_coordinates_are_accepted() {
        let d = TrussDescription::from_toml_str(
            "dim = 2\n[[vertex]]\nlabel = \"A\"\nposition = [1, 2]\n",
        )
        .unwrap();
        assert_eq!(d.vertices[0].position, vec![1.0, 2.0]);
    }

    #[test]
    fn parse_messages_are_one_line_with_a_location() {
        let e = TrussDescription::from_toml_str("name = \"t\"\ndim = \"two\"\n").unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, ModelError::Parse { .. }));
        assert!(!msg.contains('\n') && msg.contains("line 2"), "{msg}");
    }

    #[test]
    fn fixed_specs_split_at_the_last_dot() {
        assert_eq!(parse_fixed("a.b.z").unwrap(), ("a.b", 2));
        assert!(matches!(
            parse_fixed("V1"),
            Err(ModelError::BadFixedCoordinate { .. })
        ));
    }
}
