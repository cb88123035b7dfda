//! TOML description (filled in below)
/// Placeholder replaced by the description module.
pub struct TrussDescription;
