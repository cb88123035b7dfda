//! The per-step context shared by every piece: the state, the period and the kinematic
//! quantities at x_k computed once per step.

use std::sync::{Arc, Mutex, OnceLock};

use nalgebra::{DMatrix, DVector};
use truss_model::{RigiditySpectrum, SpectrumOptions, Truss};

use crate::{CsrMatrix, OptError, Result};

/// What changes from one control step to the next.
#[derive(Debug, Clone, PartialEq)]
pub struct StepInput {
    /// Current pose x_k (D·N, m).
    pub x: DVector<f64>,
    /// Control period Δt (s). Default 0.5.
    pub dt: f64,
    /// Commanded target-vertex velocity b_move (D, m/s), read by the motion pieces.
    pub target_velocity: DVector<f64>,
}

impl StepInput {
    /// A step input with the Default period Δt = 0.5 s.
    pub fn new(x: DVector<f64>, target_velocity: DVector<f64>) -> Self {
        Self {
            x,
            dt: crate::defaults::DT,
            target_velocity,
        }
    }
}

/// Quantities at x_k (docs/conventions.md §2), computed once per step by [`crate::Problem::set_state`].
#[derive(Debug, Clone)]
pub struct StepContext<'a> {
    /// The truss.
    pub truss: &'a Truss,
    /// Pose x_k (D·N, m).
    pub x: DVector<f64>,
    /// Period Δt (s).
    pub dt: f64,
    /// Commanded target velocity b_move (D, m/s).
    pub target_velocity: DVector<f64>,
    /// R(x_k) (N_L × D·N), dense: computed with the context on small trusses, on first use
    /// ([`StepContext::rigidity`]) on the large-truss path, where the pieces read
    /// [`StepContext::rigidity_rows`] instead.
    rigidity: OnceLock<DMatrix<f64>>,
    /// (Bᵀ)⁺ R(x_k) (active rollers × D·N), dense, as `rigidity` ([`StepContext::inverse_kinematics`]).
    inverse_kinematics: OnceLock<DMatrix<f64>>,
    /// The unit edge vectors n_e at x_k (D per edge): the entries of R(x_k), bit for bit.
    units: Vec<f64>,
    /// L(x_k) (N_L, m).
    pub lengths: DVector<f64>,
    /// ΔL = L(x_k) − L_0 (N_L, m).
    pub delta_lengths: DVector<f64>,
    /// The spectrum of R(x_k), present when some piece asked for it
    /// ([`StepContext::spectrum`], [`StepContext::spectrum_values`]).
    spectrum: Option<RigiditySpectrum>,
    /// The barrier's last predicted pose and its spectrum at this step (sparse path only),
    /// keyed bitwise on ẋ: see [`PredictionMemo`].
    pub(crate) prediction_memo: PredictionMemo,
    /// The barrier's last inactivity certificate at this step (dense path), keyed bitwise on
    /// ẋ like the prediction memo: see [`BoundMemo`].
    pub(crate) bound_memo: BoundMemo,
    /// The barrier's prediction buffers ([`PredictScratch`]).
    pub(crate) predict_scratch: ScratchCell<PredictScratch>,
    /// R(x_k) by rows, built on first use ([`StepContext::rigidity_rows`]).
    rigidity_rows: OnceLock<CsrMatrix>,
    /// (Bᵀ)⁺R(x_k) by rows, built on first use ([`StepContext::inverse_kinematics_rows`]).
    inverse_kinematics_rows: OnceLock<CsrMatrix>,
    /// The columns each roller's row of (Bᵀ)⁺R can occupy ([`inverse_kinematics_pattern`]),
    /// when the caller cached them for the truss.
    pub(crate) ik_pattern: Option<Arc<Vec<Vec<usize>>>>,
}

/// Buffers of the barrier's kinematic prediction on small trusses (its inactivity
/// certificate, [`crate::Barrier`]): ẋ, the lengths L(x_k) + Δt R(x_k) ẋ, x⁺ and the Newton
/// realisation's workspace, kept with the context so that the steady state allocates nothing.
#[derive(Debug, Default)]
pub(crate) struct PredictScratch {
    pub(crate) xdot: DVector<f64>,
    pub(crate) lengths: DVector<f64>,
    pub(crate) xp: DVector<f64>,
    pub(crate) realise: truss_model::RealiseScratch,
    /// The column norms of R(x_k) − R(x⁺) (the Weyl bound's scratch).
    pub(crate) columns: Vec<f64>,
}

/// A scratch value shared behind a lock by one context: a clone of the context gets a fresh
/// one (scratch holds no state between uses), and a caller that finds it in use works on a
/// fresh one of its own ([`ScratchCell::with`]).
#[derive(Default)]
pub(crate) struct ScratchCell<T>(Mutex<T>);

impl<T: Default> Clone for ScratchCell<T> {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl<T> std::fmt::Debug for ScratchCell<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ScratchCell")
    }
}

impl<T: Default> ScratchCell<T> {
    /// Run `f` on the scratch value; on a fresh one when the lock is held (another thread
    /// using a shared context) or poisoned.
    pub(crate) fn with<R>(&self, f: impl FnOnce(&mut T) -> R) -> R {
        match self.0.try_lock() {
            Ok(mut guard) => f(&mut guard),
            Err(_) => f(&mut T::default()),
        }
    }
}

/// Whether two vectors are equal bit for bit (same length, every entry's bits equal): the key
/// comparison of the barrier's memos, and its same-pose test.
pub(crate) fn bitwise_equal(a: &DVector<f64>, b: &DVector<f64>) -> bool {
    bitwise_equal_slices(a.as_slice(), b.as_slice())
}

/// [`bitwise_equal`] on slices.
pub(crate) fn bitwise_equal_slices(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b.iter())
            .all(|(x, y)| x.to_bits() == y.to_bits())
}

/// The key of a barrier memo entry: the barrier setting, its cluster width and the candidate
/// ẋ, all compared bitwise ([`MemoKey::matches`]).
#[derive(Debug, Clone)]
pub(crate) struct MemoKey {
    /// The barrier setting that produced the entry ([`crate::Prediction::name`]).
    prediction: crate::Prediction,
    /// The barrier's cluster width, bitwise.
    cluster_tol_bits: u64,
    /// The candidate ẋ (D·N).
    xdot: DVector<f64>,
}

impl MemoKey {
    /// The key of an evaluation at `xdot` by a barrier with these settings.
    pub(crate) fn new(prediction: crate::Prediction, cluster_tol: f64, xdot: DVector<f64>) -> Self {
        Self {
            prediction,
            cluster_tol_bits: cluster_tol.to_bits(),
            xdot,
        }
    }

    /// Whether a lookup with these settings at `xdot` is this key.
    fn matches(
        &self,
        prediction: crate::Prediction,
        cluster_tol: f64,
        xdot: &DVector<f64>,
    ) -> bool {
        self.matches_slice(prediction, cluster_tol, xdot.as_slice())
    }

    /// [`Self::matches`] with ẋ as a slice.
    fn matches_slice(&self, prediction: crate::Prediction, cluster_tol: f64, xdot: &[f64]) -> bool {
        self.prediction == prediction
            && self.cluster_tol_bits == cluster_tol.to_bits()
            && bitwise_equal_slices(self.xdot.as_slice(), xdot)
    }
}

/// One remembered barrier evaluation: the key (prediction, cluster width, ẋ) and what the
/// barrier computed from it, x⁺ and the spectrum of R(x⁺).
#[derive(Debug, Clone)]
pub(crate) struct MemoEntry {
    /// What the entry was computed for.
    pub(crate) key: MemoKey,
    /// The predicted pose x⁺(ẋ).
    pub(crate) xp: Arc<DVector<f64>>,
    /// The spectrum of R(x⁺) the barrier rows were computed from (shared, not copied: the
    /// barrier, the verification and the next step's warm start read the same one).
    pub(crate) spectrum: Arc<RigiditySpectrum>,
}

/// The barrier's memo of its last (ẋ → x⁺, spectrum of R(x⁺)) at one step, shared by the
/// clones of a context. Its entries are what the barrier itself computed (never a backend's numbers), and a lookup hits only on a bit-identical
/// ẋ with the same prediction and cluster width, so a hit returns exactly what a recomputation
/// would (both are the same deterministic computation).
#[derive(Debug, Clone, Default)]
pub(crate) struct PredictionMemo(Arc<Mutex<Option<MemoEntry>>>);

impl PredictionMemo {
    /// The entry for this key, if it is the remembered one.
    pub(crate) fn get(
        &self,
        prediction: crate::Prediction,
        cluster_tol: f64,
        xdot: &DVector<f64>,
    ) -> Option<Arc<RigiditySpectrum>> {
        let guard = self.0.lock().ok()?;
        let e = guard.as_ref()?;
        e.key
            .matches(prediction, cluster_tol, xdot)
            .then(|| Arc::clone(&e.spectrum))
    }

    /// The remembered pose x⁺ and its spectrum, whatever ẋ produced them.
    pub(crate) fn last(&self) -> Option<(Arc<DVector<f64>>, Arc<RigiditySpectrum>)> {
        let guard = self.0.lock().ok()?;
        guard
            .as_ref()
            .map(|e| (Arc::clone(&e.xp), Arc::clone(&e.spectrum)))
    }

    /// Forget the entry: in place when no clone of the context shares this memo, else by a
    /// fresh memo (the clone keeps the old one).
    pub(crate) fn clear_or_replace(&mut self) {
        match Arc::get_mut(&mut self.0) {
            Some(m) => match m.get_mut() {
                Ok(e) => *e = None,
                Err(_) => *self = Self::default(),
            },
            None => *self = Self::default(),
        }
    }

    /// Remember one evaluation (replacing the previous one).
    pub(crate) fn put(&self, entry: MemoEntry) {
        // A poisoned lock only means another thread panicked mid-update: just skip the memo.
        if let Ok(mut guard) = self.0.lock() {
            *guard = Some(entry);
        }
    }
}

/// The barrier's last inactivity certificate at one step ([`crate::Barrier`], module docs,
/// "Inactivity certificate"): the key (prediction, cluster width, ẋ) and the proven lower bound
/// on σ_crit(R(x⁺(ẋ))). Shared by the clones of a context; a lookup hits only on a
/// bit-identical ẋ with the same prediction and cluster width.
#[derive(Debug, Clone, Default)]
pub(crate) struct BoundMemo(Arc<Mutex<Option<BoundEntry>>>);

/// One remembered certificate ([`BoundMemo`]).
#[derive(Debug, Clone)]
pub(crate) struct BoundEntry {
    /// What the bound was proven for.
    pub(crate) key: MemoKey,
    /// A proven lower bound on σ_crit(R(x⁺(ẋ))).
    pub(crate) sigma_lower: f64,
    /// False once the memo was cleared for a new step: the entry is kept only so that its ẋ
    /// buffer is reused ([`BoundMemo::put_from`]), and never matches.
    pub(crate) live: bool,
}

impl BoundMemo {
    /// The remembered lower bound for this key, if it is the remembered one.
    pub(crate) fn get(
        &self,
        prediction: crate::Prediction,
        cluster_tol: f64,
        xdot: &[f64],
    ) -> Option<f64> {
        let guard = self.0.lock().ok()?;
        let e = guard.as_ref()?;
        (e.live && e.key.matches_slice(prediction, cluster_tol, xdot)).then_some(e.sigma_lower)
    }

    /// Remember the certificate `sigma_lower` for (prediction, cluster width, ẋ), replacing
    /// the previous one in place (its ẋ buffer reused when the length matches, so that the
    /// steady state allocates nothing).
    pub(crate) fn put_from(
        &self,
        prediction: crate::Prediction,
        cluster_tol: f64,
        xdot: &[f64],
        sigma_lower: f64,
    ) {
        // A poisoned lock only means another thread panicked mid-update: just skip the memo.
        let Ok(mut guard) = self.0.lock() else {
            return;
        };
        match guard.as_mut() {
            Some(e) if e.key.xdot.len() == xdot.len() => {
                e.key.prediction = prediction;
                e.key.cluster_tol_bits = cluster_tol.to_bits();
                e.key.xdot.as_mut_slice().copy_from_slice(xdot);
                e.sigma_lower = sigma_lower;
                e.live = true;
            }
            _ => {
                *guard = Some(BoundEntry {
                    key: MemoKey::new(prediction, cluster_tol, DVector::from_column_slice(xdot)),
                    sigma_lower,
                    live: true,
                });
            }
        }
    }

    /// Forget the entry, as [`PredictionMemo::clear_or_replace`] (in place it is only marked
    /// dead, so that its buffer is reused).
    pub(crate) fn clear_or_replace(&mut self) {
        match Arc::get_mut(&mut self.0) {
            Some(m) => match m.get_mut() {
                Ok(Some(e)) => e.live = false,
                Ok(None) => {}
                Err(_) => *self = Self::default(),
            },
            None => *self = Self::default(),
        }
    }
}

impl<'a> StepContext<'a> {
    /// Compute the context at `input`; the spectrum only when `with_spectrum`.
    pub fn new(truss: &'a Truss, input: &StepInput, with_spectrum: bool) -> Result<Self> {
        Self::with_warm_start(truss, input, with_spectrum, &[])
    }

    /// [`Self::new`] with earlier spectra to start from on the sparse path: `warm` lists
    /// (pose, spectrum of this truss at that pose) pairs ([`crate::Problem::set_state`] passes
    /// the previous step's spectrum at x_{k−1} and the barrier's last one at its predicted x⁺,
    /// which on exact kinematics is the next pose). A sparse spectrum at exactly x_k (every
    /// coordinate equal) that is complete for [`truss_model::SPARSE_CLUSTER_TOL`] is taken as it
    /// is, so the pairing of poses and spectra must be right; otherwise the one whose pose is
    /// nearest x_k (max norm) only starts the block iteration. The dense SVD ignores them all, so small
    /// trusses are unchanged bit for bit; on the sparse path the result does not depend on the
    /// start beyond the spectrum's residual tolerance ([`truss_model::sparse`]).
    pub fn with_warm_start(
        truss: &'a Truss,
        input: &StepInput,
        with_spectrum: bool,
        warm: &[(&DVector<f64>, &RigiditySpectrum)],
    ) -> Result<Self> {
        Self::check_input(truss, input)?;
        let units = truss.unit_edge_vectors(&input.x)?;
        let lengths = truss.edge_lengths(&input.x)?;
        // Small trusses: the dense R(x_k) and (Bᵀ)⁺R (block by block, one small block per tube,
        // truss_model::RollerBlocks) now, as before. The large-truss path builds them only if a
        // piece asks (an O((D·N)²) matrix each; the built-in pieces read the sparse rows).
        let (rigidity, inverse_kinematics) = (OnceLock::new(), OnceLock::new());
        if !truss.uses_sparse() {
            let r = truss.rigidity_matrix(&input.x)?;
            let _ = inverse_kinematics.set(truss.roller_pinv_times(&r)?);
            let _ = rigidity.set(r);
        }
        let delta_lengths = &lengths - truss.nominal_lengths();
        // Small trusses: the dense SVD of R(x_k) (with its vectors: the SVD without them gives
        // values that differ in the last bits, which the workspace goldens see).
        let spectrum = match (with_spectrum, rigidity.get()) {
            (false, _) => None,
            (true, Some(r)) if !truss.uses_sparse() => {
                Some(RigiditySpectrum::from_matrix(truss, &input.x, r.clone())?)
            }
            (true, _) => Some(Self::large_spectrum(truss, input, warm)?),
        };
        Ok(Self {
            truss,
            x: input.x.clone(),
            dt: input.dt,
            target_velocity: input.target_velocity.clone(),
            rigidity,
            inverse_kinematics,
            units,
            lengths,
            delta_lengths,
            spectrum,
            prediction_memo: PredictionMemo::default(),
            bound_memo: BoundMemo::default(),
            predict_scratch: ScratchCell::default(),
            rigidity_rows: OnceLock::new(),
            inverse_kinematics_rows: OnceLock::new(),
            ik_pattern: None,
        })
    }

    /// Move this context to `input` in place, reusing its buffers: the same context as
    /// [`Self::new`]`(self.truss, input, with_spectrum)` bit for bit, without allocating once
    /// the buffers have the truss's sizes (the dense SVD of R(x_k) excepted, which allocates
    /// inside nalgebra). Small trusses only (the dense path, where [`Self::with_warm_start`]
    /// ignores warm spectra); on the large-truss path, or when the context was built for
    /// another truss size, it is rebuilt by [`Self::new`].
    ///
    /// The barrier's memos are cleared in place when this context holds the only reference to
    /// them, and replaced by fresh ones when a clone shares them (a clone keeps its own
    /// step's entries). An input that fails the checks of [`Self::with_warm_start`] (pose,
    /// period, target velocity) leaves the context unchanged; on a later error it is left in
    /// an unspecified state: rebuild it (as [`crate::Problem::set_state`] does) before using
    /// it again.
    pub fn refresh(&mut self, input: &StepInput, with_spectrum: bool) -> Result<()> {
        Self::check_input(self.truss, input)?;
        self.refresh_checked(input, with_spectrum)
    }

    /// [`Self::refresh`] for an input that passed [`Self::check_input`] (the caller checked
    /// it, before giving up anything it would keep on a rejected input).
    pub(crate) fn refresh_checked(&mut self, input: &StepInput, with_spectrum: bool) -> Result<()> {
        let truss = self.truss;
        if truss.uses_sparse() || self.x.len() != truss.num_coords() {
            *self = Self::new(truss, input, with_spectrum)?;
            return Ok(());
        }
        truss.unit_edge_vectors_into(&input.x, &mut self.units)?;
        truss.edge_lengths_into(&input.x, &mut self.lengths)?;
        let mut r = self.rigidity.take().unwrap_or_else(|| DMatrix::zeros(0, 0));
        truss.rigidity_matrix_into(&input.x, &mut r)?;
        let mut ik = self
            .inverse_kinematics
            .take()
            .unwrap_or_else(|| DMatrix::zeros(0, 0));
        truss.roller_pinv_times_into(&r, &mut ik)?;
        let _ = self.inverse_kinematics.set(ik);
        // ΔL = L(x_k) − L_0, entry by entry (as `&lengths - nominal`).
        if self.delta_lengths.len() != self.lengths.len() {
            self.delta_lengths = DVector::zeros(self.lengths.len());
        }
        self.delta_lengths.copy_from(&self.lengths);
        self.delta_lengths -= truss.nominal_lengths();
        if with_spectrum {
            // In place: no allocation once warm (RigiditySpectrum::recompute_from_matrix's
            // DenseSvd, nalgebra's SVD bit for bit).
            match &mut self.spectrum {
                Some(spectrum) => spectrum.recompute_from_matrix(truss, &input.x, &r)?,
                None => {
                    self.spectrum = Some(RigiditySpectrum::from_matrix(truss, &input.x, r.clone())?)
                }
            }
        } else {
            self.spectrum = None;
        }
        let _ = self.rigidity.set(r);
        self.x.copy_from(&input.x);
        self.dt = input.dt;
        if self.target_velocity.len() != input.target_velocity.len() {
            self.target_velocity = input.target_velocity.clone();
        } else {
            self.target_velocity.copy_from(&input.target_velocity);
        }
        self.prediction_memo.clear_or_replace();
        self.bound_memo.clear_or_replace();
        self.rigidity_rows = OnceLock::new();
        self.inverse_kinematics_rows = OnceLock::new();
        self.ik_pattern = None;
        Ok(())
    }

    /// The checks of [`Self::with_warm_start`] on the input: a valid pose, a positive finite
    /// period and a finite target velocity of the truss's dimension.
    pub(crate) fn check_input(truss: &Truss, input: &StepInput) -> Result<()> {
        truss.check_pose(&input.x)?;
        if !(input.dt.is_finite() && input.dt > 0.0) {
            return Err(OptError::InvalidParameter {
                name: "dt".into(),
                value: input.dt,
                reason: "the period must be positive and finite".into(),
            });
        }
        if input.target_velocity.len() != truss.dim() {
            return Err(OptError::SizeMismatch {
                what: "target velocity".into(),
                expected: truss.dim(),
                got: input.target_velocity.len(),
            });
        }
        if input.target_velocity.iter().any(|v| !v.is_finite()) {
            return Err(OptError::NonFinite {
                what: "target velocity".into(),
            });
        }
        Ok(())
    }

    /// The spectrum at x_k on the large-truss path: a warm spectrum at exactly x_k taken as it
    /// is, else the sparse method started from the nearest warm one, else from scratch
    /// ([`Self::with_warm_start`]).
    fn large_spectrum(
        truss: &Truss,
        input: &StepInput,
        warm: &[(&DVector<f64>, &RigiditySpectrum)],
    ) -> Result<RigiditySpectrum> {
        let n = truss.num_coords();
        let usable: Vec<(f64, &RigiditySpectrum)> = warm
            .iter()
            .filter(|(x, w)| x.len() == n && w.v.iter().all(|v| v.len() == n))
            .map(|(x, w)| ((*x - &input.x).amax(), *w))
            .collect();
        let same = usable.iter().find(|(d, w)| {
            *d == 0.0
                && w.method() == truss_model::SpectrumMethod::Sparse
                && w.is_complete_for(truss_model::SPARSE_CLUSTER_TOL)
        });
        let nearest = usable
            .iter()
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, w)| *w);
        Ok(match (same, nearest) {
            (Some((_, w)), _) => (*w).clone(),
            (None, Some(w)) => RigiditySpectrum::with_options(
                truss,
                &input.x,
                &SpectrumOptions {
                    warm_start: Some(w),
                    ..SpectrumOptions::default()
                },
            )?,
            (None, None) => RigiditySpectrum::new(truss, &input.x)?,
        })
    }

    /// R(x_k), dense (N_L × D·N). On the large-truss path it is built on first use (an
    /// O((D·N)²) matrix; the built-in pieces read [`StepContext::rigidity_rows`] there).
    pub fn rigidity(&self) -> &DMatrix<f64> {
        self.rigidity.get_or_init(|| self.dense_rigidity())
    }

    /// (Bᵀ)⁺ R(x_k), dense (active rollers × D·N): ḋ = this · ẋ. On the large-truss path built
    /// on first use, as [`StepContext::rigidity`].
    pub fn inverse_kinematics(&self) -> &DMatrix<f64> {
        self.inverse_kinematics.get_or_init(|| {
            // Edge by edge over R's nonzeros (the same numbers bit for bit as block by block).
            self.truss
                .roller_pinv_times_rigidity(self.rigidity())
                .unwrap_or_else(|_| DMatrix::zeros(self.truss.num_rollers(), self.x.len()))
        })
    }

    /// R(x_k) from the unit edge vectors (the pose was checked, and every edge has a positive
    /// length, when the context was built; the zero fallback is unreachable).
    fn dense_rigidity(&self) -> DMatrix<f64> {
        let (truss, dim) = (self.truss, self.truss.dim());
        let mut r = DMatrix::zeros(truss.num_edges(), truss.num_coords());
        for (e, edge) in truss.edges().iter().enumerate() {
            for k in 0..dim {
                let n = self.units[dim * e + k];
                r[(e, dim * edge.a + k)] = n;
                r[(e, dim * edge.b + k)] = -n;
            }
        }
        r
    }

    /// The entry of R(x_k) at (edge e, column `col`) for a column of one of e's two vertices.
    pub(crate) fn rigidity_entry(&self, e: usize, vertex_is_a: bool, k: usize) -> f64 {
        let n = self.units[self.truss.dim() * e + k];
        if vertex_is_a {
            n
        } else {
            -n
        }
    }

    /// R(x_k) in compressed rows (row e: the 2D entries ±n_e in the columns of its two
    /// vertices), for the sparse assembly. Built on first use from the unit edge vectors in
    /// O(N_L·D); its values are those of the dense matrix bit for bit.
    pub fn rigidity_rows(&self) -> &CsrMatrix {
        self.rigidity_rows.get_or_init(|| {
            let (truss, dim) = (self.truss, self.truss.dim());
            let m = truss.num_edges();
            let mut out = CsrMatrix {
                nrows: m,
                ncols: truss.num_coords(),
                rowptr: Vec::with_capacity(m + 1),
                colval: Vec::with_capacity(2 * dim * m),
                nzval: Vec::with_capacity(2 * dim * m),
            };
            out.rowptr.push(0);
            for (e, edge) in truss.edges().iter().enumerate() {
                let (lo, hi) = (edge.a.min(edge.b), edge.a.max(edge.b));
                for v in [lo, hi] {
                    for k in 0..dim {
                        out.colval.push(dim * v + k);
                        out.nzval.push(self.rigidity_entry(e, v == edge.a, k));
                    }
                }
                out.rowptr.push(out.colval.len());
            }
            out
        })
    }

    /// (Bᵀ)⁺R(x_k) in compressed rows, for the sparse assembly. (Bᵀ)⁺ is block diagonal over
    /// the groups of edges that rollers join (one tube each, [`truss_model::RollerBlocks`]),
    /// so roller i's row can be nonzero only in the columns of the vertices of its group's
    /// edges; only those entries of [`StepContext::inverse_kinematics`] are read and stored, zeros
    /// included (its values bit for bit, a pattern that does not change with the pose), O(rollers · group size) instead of a pass over the dense matrix.
    pub fn inverse_kinematics_rows(&self) -> &CsrMatrix {
        self.inverse_kinematics_rows.get_or_init(|| {
            let computed;
            let pattern = match &self.ik_pattern {
                Some(p) => p.as_slice(),
                None => {
                    computed = inverse_kinematics_pattern(self.truss);
                    computed.as_slice()
                }
            };
            if let Some(dense) = self.inverse_kinematics.get() {
                return CsrMatrix::gather(dense, |i| &pattern[i]);
            }
            self.inverse_kinematics_rows_from_units(pattern)
        })
    }

    /// (Bᵀ)⁺R(x_k) on `pattern` (per roller, its ascending columns) without the dense matrix:
    /// each entry sums w·v over the edges ascending, as [`truss_model::Truss::roller_pinv_times_rigidity`]
    /// does into the dense matrix, so the values are the same bit for bit.
    fn inverse_kinematics_rows_from_units(&self, pattern: &[Vec<usize>]) -> CsrMatrix {
        let (truss, dim) = (self.truss, self.truss.dim());
        let rollers = truss.num_rollers();
        let mut rowptr = Vec::with_capacity(rollers + 1);
        rowptr.push(0);
        for cols in pattern.iter().take(rollers) {
            rowptr.push(rowptr[rowptr.len() - 1] + cols.len());
        }
        let colval: Vec<usize> = pattern.iter().take(rollers).flatten().copied().collect();
        let mut nzval = vec![0.0; colval.len()];
        let weights = truss.roller_pinv_edge_weights();
        for (e, edge) in truss.edges().iter().enumerate() {
            for (vertex, is_a) in [(edge.a, true), (edge.b, false)] {
                for k in 0..dim {
                    let c = dim * vertex + k;
                    let v = self.rigidity_entry(e, is_a, k);
                    if v == 0.0 {
                        continue;
                    }
                    for &(i, w) in &weights[e] {
                        let row = &colval[rowptr[i]..rowptr[i + 1]];
                        if let Ok(at) = row.binary_search(&c) {
                            nzval[rowptr[i] + at] += w * v;
                        }
                    }
                }
            }
        }
        CsrMatrix {
            nrows: rollers,
            ncols: truss.num_coords(),
            rowptr,
            colval,
            nzval,
        }
    }

    /// Whether this step takes the large-truss (sparse) path: the truss's
    /// [`truss_model::SpectrumMethod`] resolved by size is sparse (D·N ≥
    /// [`truss_model::SPARSE_MIN_COORDS`] under `Auto`). Below it every assembly and
    /// verification step is the dense one, bit for bit as before.
    pub fn is_sparse(&self) -> bool {
        self.truss.uses_sparse()
    }

    /// The spectrum at x_k (error if no piece asked for it).
    pub fn spectrum(&self) -> Result<&RigiditySpectrum> {
        self.spectrum
            .as_ref()
            .ok_or_else(|| OptError::InconsistentPiece {
                piece: "context".into(),
                reason: "spectrum requested by a piece that did not declare needs_spectrum".into(),
            })
    }

    /// The non-structural singular values of R(x_k), ascending (error if no piece asked for
    /// the spectrum); computing nothing.
    pub fn spectrum_values(&self) -> Result<&DVector<f64>> {
        Ok(&self.spectrum()?.sigma)
    }

    /// σ_crit(R(x_k)) ([`Self::spectrum_values`]).
    pub fn sigma_crit(&self) -> Result<f64> {
        self.spectrum_values()?
            .iter()
            .next()
            .copied()
            .ok_or(OptError::Model(truss_model::ModelError::SingularPose {
                sigma: 0.0,
            }))
    }

    /// The size of the cluster at σ_crit(x_k) for relative width `rel_tol`
    /// ([`RigiditySpectrum::cluster`]) when the context's values count all of it: always on
    /// small trusses (every value), on the large-truss path up to the width the sparse
    /// spectrum was computed for; `None` beyond it.
    pub fn spectrum_cluster(&self, rel_tol: f64) -> Result<Option<usize>> {
        let s = self.spectrum()?;
        Ok(s.is_complete_for(rel_tol).then(|| s.cluster(rel_tol)))
    }

    /// The spectrum if some piece asked for it (`None` otherwise): for warm starts.
    pub fn spectrum_if_computed(&self) -> Option<&RigiditySpectrum> {
        self.spectrum.as_ref()
    }
}

/// The coordinates (columns of R) of `vertices`, ascending and distinct.
fn vertex_columns(dim: usize, vertices: &[usize]) -> Vec<usize> {
    let mut v = vertices.to_vec();
    v.sort_unstable();
    v.dedup();
    v.iter()
        .flat_map(|&a| (0..dim).map(move |k| dim * a + k))
        .collect()
}

/// For each roller, the columns its row of (Bᵀ)⁺R(x) can occupy at any pose: the coordinates of
/// the vertices of the edges its group of roller-joined edges holds ((Bᵀ)⁺ is block diagonal
/// over those groups, [`truss_model::RollerBlocks`]), ascending. Depends on the truss only.
pub(crate) fn inverse_kinematics_pattern(truss: &Truss) -> Vec<Vec<usize>> {
    let edges = truss.edges();
    // Union–find over the edges: a roller joins its two edges.
    let mut parent: Vec<usize> = (0..edges.len()).collect();
    fn root(parent: &mut [usize], mut e: usize) -> usize {
        while parent[e] != e {
            parent[e] = parent[parent[e]];
            e = parent[e];
        }
        e
    }
    for r in truss.rollers() {
        let (a, b) = (root(&mut parent, r.edge_out), root(&mut parent, r.edge_in));
        if a != b {
            parent[a.max(b)] = a.min(b);
        }
    }
    let mut group_vertices: Vec<Vec<usize>> = vec![Vec::new(); edges.len()];
    for (e, edge) in edges.iter().enumerate() {
        let g = root(&mut parent, e);
        group_vertices[g].push(edge.a);
        group_vertices[g].push(edge.b);
    }
    truss
        .rollers()
        .iter()
        .map(|r| {
            let g = root(&mut parent, r.edge_out);
            vertex_columns(truss.dim(), &group_vertices[g])
        })
        .collect()
}
