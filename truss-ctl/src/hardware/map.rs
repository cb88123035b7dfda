//! Which bus address drives which roller: the roller map (a TOML side file, docs/hardware.md)
//! resolved against the bus's identification handshake.
//!
//! ```toml
//! [[roller]]
//! roller = 1              # R1 (1-based, as in the paper)
//! address = 17            # bus address of its node
//! counts_per_metre = 10112.5   # calibrated; the handshake's value when left out
//! invert = false          # true when the motor or encoder is wired the other way round
//! ```
//!
//! Without a map, the handshake's rollers are R1, R2, … in the order the bridge lists them,
//! with the firmware's counts per metre and no inversion.

use std::path::Path;

use serde::Deserialize;

use super::protocol::RollerId;
use super::HardwareError;

/// One `[[roller]]` entry of the map file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RollerMapEntry {
    /// Roller label, 1-based (R1 is 1).
    pub roller: usize,
    /// Bus address of its node.
    pub address: u8,
    /// Calibrated encoder counts per metre (overrides the handshake's).
    #[serde(default)]
    pub counts_per_metre: Option<f64>,
    /// The positive roller direction of docs/conventions.md is the node's negative one.
    #[serde(default)]
    pub invert: bool,
}

/// The map file: one entry per active roller.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RollerMapFile {
    /// The rollers.
    #[serde(default)]
    pub roller: Vec<RollerMapEntry>,
}

impl RollerMapFile {
    /// Read and parse a map file.
    pub fn from_file(path: &Path) -> Result<Self, HardwareError> {
        let text = std::fs::read_to_string(path).map_err(|e| HardwareError::Io {
            what: format!("read roller map {}", path.display()),
            message: e.to_string(),
        })?;
        Self::parse(&text).map_err(|e| match e {
            HardwareError::Map(m) => HardwareError::Map(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// Parse the TOML text of a map.
    pub fn parse(text: &str) -> Result<Self, HardwareError> {
        toml::from_str(text).map_err(|e| HardwareError::Map(super::one_line(&e.to_string())))
    }
}

/// How the loop talks to one active roller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RollerChannel {
    /// Bus address.
    pub address: u8,
    /// Counts per metre in use (> 0).
    pub counts_per_metre: f64,
    /// Whether the node's direction is reversed.
    pub invert: bool,
}

impl RollerChannel {
    /// The sign that maps roller-convention quantities to node quantities.
    pub fn sign(&self) -> f64 {
        if self.invert {
            -1.0
        } else {
            1.0
        }
    }
}

/// Resolve the channels of `rollers` active rollers from the handshake `ident` and an optional
/// map. Every roller must have exactly one channel, every address must exist on the bus and
/// be used once, counts per metre must be finite and positive.
pub fn resolve(
    rollers: usize,
    ident: &[RollerId],
    map: Option<&RollerMapFile>,
) -> Result<Vec<RollerChannel>, HardwareError> {
    for (k, id) in ident.iter().enumerate() {
        if ident[..k].iter().any(|o| o.address == id.address) {
            return Err(HardwareError::Handshake(format!(
                "the bus lists address {} twice",
                id.address
            )));
        }
    }
    let Some(map) = map else {
        if ident.len() != rollers {
            return Err(HardwareError::Map(format!(
                "the bus has {} rollers, the truss {rollers}: give a roller map (--map)",
                ident.len()
            )));
        }
        return Ok(ident
            .iter()
            .map(|id| RollerChannel {
                address: id.address,
                counts_per_metre: f64::from(id.counts_per_metre),
                invert: false,
            })
            .collect());
    };
    let mut channels: Vec<Option<RollerChannel>> = vec![None; rollers];
    for e in &map.roller {
        if e.roller == 0 || e.roller > rollers {
            return Err(HardwareError::Map(format!(
                "roller {} does not exist (the truss has R1…R{rollers})",
                e.roller
            )));
        }
        let id = ident
            .iter()
            .find(|id| id.address == e.address)
            .ok_or_else(|| {
                HardwareError::Map(format!(
                    "R{} is mapped to address {}, which is not on the bus",
                    e.roller, e.address
                ))
            })?;
        let cpm = e.counts_per_metre.unwrap_or(f64::from(id.counts_per_metre));
        if !(cpm.is_finite() && cpm > 0.0) {
            return Err(HardwareError::Map(format!(
                "R{}: counts_per_metre {cpm} must be finite and > 0",
                e.roller
            )));
        }
        if channels.iter().flatten().any(|c| c.address == e.address) {
            return Err(HardwareError::Map(format!(
                "address {} is mapped to two rollers",
                e.address
            )));
        }
        let slot = &mut channels[e.roller - 1];
        if slot.is_some() {
            return Err(HardwareError::Map(format!("R{} is listed twice", e.roller)));
        }
        *slot = Some(RollerChannel {
            address: e.address,
            counts_per_metre: cpm,
            invert: e.invert,
        });
    }
    channels
        .into_iter()
        .enumerate()
        .map(|(i, c)| c.ok_or_else(|| HardwareError::Map(format!("R{} has no entry", i + 1))))
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn ids(addrs: &[u8]) -> Vec<RollerId> {
        addrs
            .iter()
            .map(|&address| RollerId {
                address,
                counts_per_metre: 1000,
            })
            .collect()
    }

    #[test]
    fn a_map_permutes_addresses_and_overrides_calibration() {
        let map = RollerMapFile::parse(
            "[[roller]]\nroller = 2\naddress = 5\n[[roller]]\nroller = 1\naddress = 7\ncounts_per_metre = 1010.5\ninvert = true\n",
        )
        .unwrap();
        let c = resolve(2, &ids(&[5, 7]), Some(&map)).unwrap();
        assert_eq!(c[0].address, 7);
        assert_eq!(c[0].counts_per_metre, 1010.5);
        assert_eq!(c[0].sign(), -1.0);
        assert_eq!(c[1].address, 5);
        assert_eq!(c[1].counts_per_metre, 1000.0);
    }

    #[test]
    fn bad_maps_are_one_line_errors() {
        let cases = [
            ("[[roller]]\nroller = 3\naddress = 5\n", "does not exist"),
            ("[[roller]]\nroller = 1\naddress = 9\n", "not on the bus"),
            ("[[roller]]\nroller = 1\naddress = 5\n", "R2 has no entry"),
            (
                "[[roller]]\nroller = 1\naddress = 5\n[[roller]]\nroller = 2\naddress = 5\n",
                "two rollers",
            ),
            ("[[roller]]\nroller = 1\naddres = 5\n", "unknown field"),
        ];
        for (text, want) in cases {
            let e = RollerMapFile::parse(text)
                .and_then(|m| resolve(2, &ids(&[5, 7]), Some(&m)))
                .unwrap_err()
                .to_string();
            assert!(e.contains(want) && !e.contains('\n'), "{text:?}: {e}");
        }
        assert!(resolve(3, &ids(&[5, 7]), None).is_err());
    }
}
