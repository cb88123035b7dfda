//! [`SimulatedPlantConfig`]: the disturbances and numerics of a simulated plant, checked by
//! [`SimulatedPlantConfig::validate`] before a plant is built.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use super::PlantError;

/// The most substeps per period a plant accepts: each is one Newton realisation, so more
/// would turn a typo into a run that never ends, and 10⁴ already resolves a 0.5 s period
/// into 50 µs steps, far below any motor time constant.
pub const MAX_SUBSTEPS: usize = 10_000;

/// The loosest realisation tolerance a plant accepts (m): a pose whose tube lengths miss
/// their targets by more than a millimetre is not a realisation of them.
pub const MAX_REALISE_TOLERANCE: f64 = 1e-3;

/// A roller running slower (or faster) than commanded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedFactor {
    /// 0-based roller index (R6 is 5).
    pub roller: usize,
    /// Ratio of actual to commanded steady-state speed (e.g. 0.66); finite and ≥ 0.
    pub factor: f64,
}

/// A roller that works until `time` and is failed from then on (mid-run failure injection).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimedFailure {
    /// 0-based roller index (R1 is 0).
    pub roller: usize,
    /// Simulated time t_f (s) at which the roller stops; finite and ≥ 0 (0 is the same as
    /// listing it in [`SimulatedPlantConfig::failed`]).
    pub time: f64,
}

/// An edge whose tube bows, so its joints are closer than the tube is long.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeBowing {
    /// 0-based edge index (docs/conventions.md §1 edge order).
    pub edge: usize,
    /// Fraction of the tube length lost: joint distance = (1 − fraction)·tube length;
    /// in [0, 1).
    pub fraction: f64,
}

/// Configuration of a [`SimulatedPlant`](super::SimulatedPlant). Every field has a default (`#[serde(default)]`),
/// so `{}` is an ideal robot: no failure, no lag, exact noiseless encoders, straight tubes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimulatedPlantConfig {
    /// 0-based indices of failed rollers: they never move. Default none.
    pub failed: Vec<usize>,
    /// Rollers that fail mid-run, at a given time (at most one entry per roller). Default
    /// none.
    pub failures_at: Vec<TimedFailure>,
    /// Per-roller speed factors (at most one per roller). Default none (factor 1).
    pub speed_factors: Vec<SpeedFactor>,
    /// First-order motor lag time constant τ (s), ≥ 0. Default 0 (no lag).
    pub motor_time_constant: f64,
    /// Encoder quantisation step q (m), ≥ 0. Default 0 (no quantisation).
    pub encoder_step: f64,
    /// Standard deviation σ of Gaussian encoder noise (m), ≥ 0. Default 0 (no noise).
    pub encoder_noise: f64,
    /// Seed of the ChaCha8 RNG drawing the encoder noise. Default 0.
    pub seed: u64,
    /// Bowed edges (at most one entry per edge). Default none.
    pub bowing: Vec<EdgeBowing>,
    /// Integration and realisation substeps per control period, in
    /// [1, [`MAX_SUBSTEPS`]]. Default 10.
    pub substeps: usize,
    /// Realisation tolerance: max |L(x) − L*| (m) of each realised pose, in
    /// (0, [`MAX_REALISE_TOLERANCE`]]. Default 1e-12.
    pub realise_tolerance: f64,
    /// The hardware effects beyond the above (compliance, bowing growth, back-driven failed
    /// rollers, velocity-loop dead band and droop, backlash). Default: all off.
    pub effects: HardwareEffects,
}

/// A constant external force on one vertex (N), e.g. the weight of an end effector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VertexLoad {
    /// 0-based vertex index (V6 is 5).
    pub vertex: usize,
    /// Force on the vertex (N), one entry per dimension; finite.
    pub force: Vec<f64>,
}

/// An edge whose bowing grows with use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BowingGrowth {
    /// 0-based edge index (docs/conventions.md §1 edge order).
    pub edge: usize,
    /// Bowing fraction gained per metre of tube length change the edge goes through (1/m),
    /// finite and ≥ 0.
    pub rate: f64,
}

/// Unmodelled hardware effects of a [`SimulatedPlant`](super::SimulatedPlant) (module
/// documentation of `plant` for the equations). Every field defaults to "off", and a plant
/// with every effect off is exactly the plant without them (same floating-point operations).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HardwareEffects {
    /// Axial compliance c of the tubes (1/N): a tube segment under tension t (N) is longer
    /// than its rigid length ℓ by c·ℓ·t (i.e. c = 1/(EA)). Finite and ≥ 0; 0 = rigid.
    pub compliance: f64,
    /// External loads the tube forces balance (at most one entry per vertex). Default none.
    pub loads: Vec<VertexLoad>,
    /// Bowing already in the tubes when the run starts (plastic deformation from earlier
    /// use, at most one entry per edge): the same shortening as
    /// [`SimulatedPlantConfig::bowing`], composed with it multiplicatively
    /// (β_e = (1 − f_config)(1 − f_effects)). Default none.
    pub bowing: Vec<EdgeBowing>,
    /// Edges whose bowing grows with use (at most one entry per edge). Default none.
    pub bowing_growth: Vec<BowingGrowth>,
    /// Back-drive slip s of failed rollers, in [0, 1]: a failed roller is dragged by its tube
    /// at s times the mean displacement rate of the other rollers on the same tube. 0 = stuck.
    pub failed_slip: f64,
    /// Velocity-loop dead band δ (m/s), ≥ 0: a motor commanded u reaches |u| − δ (nothing
    /// below δ), the static friction of the drive. 0 = none.
    pub dead_band: f64,
    /// Speed-dependent velocity error η (s/m), ≥ 0: the motor's steady speed is reduced by
    /// the factor (1 − η|u|) (clamped at 0), a loop losing authority at speed. 0 = none.
    pub speed_droop: f64,
    /// Backlash b (m) between motor (encoder side) and tube, ≥ 0: after a reversal the motor
    /// travels b before the tube follows. 0 = none.
    pub backlash: f64,
}

impl Default for HardwareEffects {
    fn default() -> Self {
        Self {
            compliance: 0.0,
            loads: Vec::new(),
            bowing: Vec::new(),
            bowing_growth: Vec::new(),
            failed_slip: 0.0,
            dead_band: 0.0,
            speed_droop: 0.0,
            backlash: 0.0,
        }
    }
}

impl HardwareEffects {
    /// Whether the tubes deflect under load (compliance > 0 and a non-zero load).
    pub fn compliant(&self) -> bool {
        self.compliance > 0.0 && self.loads.iter().any(|l| l.force.iter().any(|&f| f != 0.0))
    }

    /// Whether the velocity loop shapes the command (dead band or droop).
    pub fn shapes_command(&self) -> bool {
        self.dead_band > 0.0 || self.speed_droop > 0.0
    }

    /// The steady speed a unit-factor motor reaches under command `u` (m/s):
    /// sign(u)·max(|u| − δ, 0)·max(1 − η|u|, 0); exactly `u` when both effects are off.
    pub fn shaped_command(&self, u: f64) -> f64 {
        if !self.shapes_command() {
            return u;
        }
        let a = u.abs();
        let moving = (a - self.dead_band).max(0.0);
        let droop = (1.0 - self.speed_droop * a).max(0.0);
        u.signum() * moving * droop
    }

    /// Check the effects against a truss of dimension `dim` with `vertices` vertices and
    /// `edges` edges; the first problem found is the error, naming its field.
    pub fn validate(&self, dim: usize, vertices: usize, edges: usize) -> Result<(), PlantError> {
        check_non_negative("effects.compliance", self.compliance)?;
        let mut loads = IndexField::new("effects.loads", "vertex", vertices);
        for l in &self.loads {
            loads.insert(l.vertex, false)?;
            if l.force.len() != dim {
                return Err(invalid(
                    "effects.loads",
                    format!(
                        "vertex {}: force has {} entries, the truss is {dim}-D",
                        l.vertex,
                        l.force.len()
                    ),
                ));
            }
            if l.force.iter().any(|f| !f.is_finite()) {
                return Err(invalid(
                    "effects.loads",
                    format!("vertex {}: force entries must be finite", l.vertex),
                ));
            }
        }
        let mut bowing = IndexField::new("effects.bowing", "edge", edges);
        for b in &self.bowing {
            bowing.insert(b.edge, false)?;
            if !(b.fraction.is_finite() && (0.0..1.0).contains(&b.fraction)) {
                return Err(invalid(
                    "effects.bowing",
                    format!("edge {}: fraction {} must be in [0, 1)", b.edge, b.fraction),
                ));
            }
        }
        let mut growth = IndexField::new("effects.bowing_growth", "edge", edges);
        for g in &self.bowing_growth {
            growth.insert(g.edge, false)?;
            check_non_negative("effects.bowing_growth", g.rate)?;
        }
        if !(self.failed_slip.is_finite() && (0.0..=1.0).contains(&self.failed_slip)) {
            return Err(invalid(
                "effects.failed_slip",
                format!("{} must be in [0, 1]", self.failed_slip),
            ));
        }
        check_non_negative("effects.dead_band", self.dead_band)?;
        check_non_negative("effects.speed_droop", self.speed_droop)?;
        check_non_negative("effects.backlash", self.backlash)?;
        Ok(())
    }

    /// Bowing growth rate per edge (1/m) of `edges` edges (validated effects).
    pub(super) fn growth_rates(&self, edges: usize) -> DVector<f64> {
        let mut rate = DVector::zeros(edges);
        for g in &self.bowing_growth {
            rate[g.edge] = g.rate;
        }
        rate
    }
}

impl Default for SimulatedPlantConfig {
    fn default() -> Self {
        Self {
            failed: Vec::new(),
            failures_at: Vec::new(),
            speed_factors: Vec::new(),
            motor_time_constant: 0.0,
            encoder_step: 0.0,
            encoder_noise: 0.0,
            seed: 0,
            bowing: Vec::new(),
            substeps: 10,
            realise_tolerance: 1e-12,
            effects: HardwareEffects::default(),
        }
    }
}

fn invalid(field: &'static str, reason: String) -> PlantError {
    PlantError::InvalidConfig { field, reason }
}

fn check_non_negative(field: &'static str, value: f64) -> Result<(), PlantError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("{value} must be finite and ≥ 0")))
    }
}

/// Per-roller tables a plant is built from (0-based roller index).
pub(super) struct RollerTables {
    /// Failed from the start.
    pub failed: Vec<bool>,
    /// Time (s) from which each roller is failed by a [`TimedFailure`]; +∞ if none.
    pub fail_time: Vec<f64>,
    /// Steady-state gain: the speed factor, 0 for a roller failed from the start.
    pub gain: Vec<f64>,
}

/// Indices of one configuration field seen so far, to reject an index out of range or listed
/// twice with a message naming the field.
struct IndexField {
    field: &'static str,
    what: &'static str,
    seen: Vec<bool>,
}

impl IndexField {
    fn new(field: &'static str, what: &'static str, len: usize) -> Self {
        Self {
            field,
            what,
            seen: vec![false; len],
        }
    }

    /// Record index `i`; repeats are an error unless `allow_repeat`.
    fn insert(&mut self, i: usize, allow_repeat: bool) -> Result<(), PlantError> {
        let (field, what, len) = (self.field, self.what, self.seen.len());
        match self.seen.get_mut(i) {
            None => Err(invalid(
                field,
                format!("{what} index {i} out of range (the truss has {len} {what}s)"),
            )),
            Some(true) if !allow_repeat => {
                Err(invalid(field, format!("{what} index {i} is listed twice")))
            }
            Some(seen) => {
                *seen = true;
                Ok(())
            }
        }
    }
}

impl SimulatedPlantConfig {
    /// Check the configuration against a truss with `rollers` active rollers and `edges`
    /// edges: indices in range and listed once per field, times, factors, lag and encoder
    /// parameters finite and ≥ 0, substeps in [1, [`MAX_SUBSTEPS`]], a realisation tolerance
    /// in (0, [`MAX_REALISE_TOLERANCE`]], bowing fractions in [0, 1). The first problem found is the error, naming its field.
    pub fn validate(&self, rollers: usize, edges: usize) -> Result<(), PlantError> {
        let mut failed = IndexField::new("failed", "roller", rollers);
        for &i in &self.failed {
            failed.insert(i, true)?;
        }
        let mut failures_at = IndexField::new("failures_at", "roller", rollers);
        for tf in &self.failures_at {
            failures_at.insert(tf.roller, false)?;
            check_non_negative("failures_at", tf.time)?;
        }
        let mut speed_factors = IndexField::new("speed_factors", "roller", rollers);
        for sf in &self.speed_factors {
            speed_factors.insert(sf.roller, false)?;
            check_non_negative("speed_factors", sf.factor)?;
        }
        check_non_negative("motor_time_constant", self.motor_time_constant)?;
        check_non_negative("encoder_step", self.encoder_step)?;
        check_non_negative("encoder_noise", self.encoder_noise)?;
        if !(1..=MAX_SUBSTEPS).contains(&self.substeps) {
            return Err(invalid(
                "substeps",
                format!("{} must be in [1, {MAX_SUBSTEPS}]", self.substeps),
            ));
        }
        if !(self.realise_tolerance.is_finite()
            && self.realise_tolerance > 0.0
            && self.realise_tolerance <= MAX_REALISE_TOLERANCE)
        {
            return Err(invalid(
                "realise_tolerance",
                format!(
                    "{} must be in (0, {MAX_REALISE_TOLERANCE}] m",
                    self.realise_tolerance
                ),
            ));
        }
        let mut bowing = IndexField::new("bowing", "edge", edges);
        for b in &self.bowing {
            bowing.insert(b.edge, false)?;
            if !(b.fraction.is_finite() && (0.0..1.0).contains(&b.fraction)) {
                return Err(invalid(
                    "bowing",
                    format!("edge {}: fraction {} must be in [0, 1)", b.edge, b.fraction),
                ));
            }
        }
        Ok(())
    }

    /// Failure flags, failure times and gains of `rollers` rollers (a validated configuration).
    pub(super) fn roller_tables(&self, rollers: usize) -> RollerTables {
        let mut failed = vec![false; rollers];
        for &i in &self.failed {
            failed[i] = true;
        }
        let mut fail_time = vec![f64::INFINITY; rollers];
        for tf in &self.failures_at {
            fail_time[tf.roller] = tf.time;
        }
        let mut gain = vec![1.0; rollers];
        for sf in &self.speed_factors {
            gain[sf.roller] = sf.factor;
        }
        for (g, &f) in gain.iter_mut().zip(&failed) {
            if f {
                *g = 0.0;
            }
        }
        RollerTables {
            failed,
            fail_time,
            gain,
        }
    }

    /// β_e = 1 − bowing fraction of each of `edges` edges (a validated configuration),
    /// times 1 − the fraction of [`HardwareEffects::bowing`] where it lists the edge.
    pub(super) fn bow_factors(&self, edges: usize) -> DVector<f64> {
        let mut bow = DVector::from_element(edges, 1.0);
        for b in &self.bowing {
            bow[b.edge] = 1.0 - b.fraction;
        }
        for b in &self.effects.bowing {
            bow[b.edge] *= 1.0 - b.fraction;
        }
        bow
    }

    /// Whether any edge is bowed at the start ([`SimulatedPlantConfig::bowing`] or
    /// [`HardwareEffects::bowing`]).
    pub(super) fn bowed(&self) -> bool {
        !self.bowing.is_empty() || !self.effects.bowing.is_empty()
    }
}
