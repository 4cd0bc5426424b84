//! Fitting a sampled real signal as a sum of exponentially damped sinusoids.
//!
//! # Model
//!
//! Samples `x_n`, `n = 0..N`, taken at times `t_n = t0 + n·dt` (`t0` is the time of the
//! first sample) are approximated by
//!
//! ```text
//! x(t) ≈ mean + Σ_k A_k · e^{−Γ_k (t − t0)} · cos(ω_k (t − t0) + φ_k)
//! ```
//!
//! Units follow the caller: `dt` and the record length are in the caller's time unit,
//! `ω` is in radians per time unit, `Γ` in 1/time unit, `Q = ω / (2Γ)`, amplitudes in the
//! signal's unit, phases in radians in `[−π, π]` referred to `t0`.
//!
//! # Method (matrix pencil, Hua & Sarkar 1990)
//!
//! 1. Validation, scaling by `max |x|` (so huge or tiny inputs cannot overflow), optional
//!    removal of the sample mean.
//! 2. Decimation when `N > max_samples`: `D = ceil(N / max_samples)`, each decimated
//!    sample is the plain average of `D` consecutive samples (a boxcar low-pass), trailing
//!    `N mod D` samples are not used for the estimation (they are used in the residual).
//!    The block average of a damped exponential `z^n` is again a damped exponential,
//!    `G(s)·(z^D)^m` with the exactly known boxcar gain `G(s) = (1/D) Σ_{k<D} e^{s k dt}`,
//!    `s = −Γ + iω`; this gain is built into the least-squares basis, so amplitudes and
//!    phases refer to the original samples without bias. Decimation lowers the usable
//!    band to `|ω| < π/(D·dt)`; content above it is attenuated by the boxcar but can
//!    alias. The Hankel matrix is thereby bounded by about `(2/9)·max_samples²` entries.
//! 3. Hankel matrix `Y` of size `(N_d − L) × (L + 1)`, `Y[i][j] = y[i + j]`, with the pencil
//!    parameter `L = round(pencil_fraction · N_d)`; its SVD (nalgebra, right singular
//!    vectors only).
//! 4. Model order `M` (see below); `V` = the first `M` right singular vectors,
//!    `V1` = `V` without its last row, `V2` = `V` without its first row; the poles `z_k`
//!    are the eigenvalues of the least-squares pencil `V1⁺ V2` (formed in closed form,
//!    since `V1ᵀV1 = I − v vᵀ` with `v` the last row of `V`; eigenvalues from the real
//!    Schur form). `s_k = ln(z_k)/(D·dt)` gives `ω_k = Im s_k`, `Γ_k = −Re s_k`.
//!    nalgebra's SVD can return an inaccurate factorisation without reporting it for
//!    some tolerances (its issues #1072, #1172), so every SVD and the Schur form are
//!    checked (reconstruction / invariant-subspace residual) and recomputed with another
//!    convergence tolerance if the check fails, with a verified symmetric
//!    eigen-decomposition of the normal matrix as the last resort;
//!    `FitError::Numerical` only if all attempts fail.
//! 5. Pole screening: for a real signal the poles come in conjugate pairs, only the member
//!    with `ω > 0` is kept; real positive poles become non-oscillating modes reported with
//!    `ω = 0`; real negative poles (a pure Nyquist-rate alternation) and zero poles are
//!    dropped; growing poles are unphysical and dropped when they would grow by more than
//!    `e^{0.1}` over the record (`Γ·T < −0.1`, `T = N·dt`). Two real poles closer than
//!    `|Γ_a − Γ_b|·T < 0.01` are replaced by one slow conjugate pair (`ω = |Γ_a − Γ_b|/2`,
//!    mean `Γ`), which spans the same functions `e^{−Γt}, t·e^{−Γt}` to first order with a
//!    well-conditioned basis; poles closer than `|s_a − s_b|·T < 1e−6` are merged. A linear
//!    drift is a double pole at `z = 1` and therefore shows up as such a slow pair with
//!    less than one cycle per record (`ω·T < 2π`) and a large amplitude (about
//!    slope/ω); filter such modes by `ω·T` if they are not wanted.
//! 6. Amplitudes and phases by linear least squares (nalgebra SVD solve, columns
//!    normalised, relative singular-value cut 1e−12) on the real basis
//!    `Re h, −Im h` (pairs) or `h` (real poles), `h(m) = G(s) e^{s m D dt}`.
//!    A mode whose own Hankel singular value `|c|·‖(z^D)^i‖·‖(z^D)^j‖` (`c` its complex
//!    coefficient per exponential, norms over the Hankel rows and columns) is below half
//!    the order threshold `τ` is spurious; it is removed and the least squares is redone.
//! 7. Per-mode error (see below) and the residual.
//!
//! # Model-order rule
//!
//! With the singular values `σ_1 ≥ σ_2 ≥ …` of the Hankel matrix, a threshold
//! `τ = max(rank_tolerance · σ_1, noise_factor · σ_noise)` is formed, where `σ_noise` is
//! the median of the singular values beyond the largest order that could ever be used
//! (`σ_k` for `k > min(max_order, K/2)`, `K` their count; only when at least 16 such
//! values exist, otherwise `σ_noise = 0`). For white noise those tail values sit at the
//! noise level, so `noise_factor` says how far above the noise a component must stand to
//! be believed, while `rank_tolerance` is the numerical rank cut for clean signals.
//! `M` is the number of `σ_k > τ`, capped by `min(max_order, L, N_d − L)`. A real
//! sinusoid needs two exponentials, so an odd `M` is rounded up by one (when the cap
//! allows): the extra dimension is either the missing conjugate partner of a pair cut in
//! half, or a surplus pole that the amplitude pruning of step 6 removes again.
//!
//! # Per-mode error
//!
//! `Mode::error` is a harminv-like relative error of the complex frequency `ω − iΓ`:
//! `error = sqrt(var ω + var Γ) / max(|ω − iΓ|, 1/T)`, where the variances are the
//! first-order (Gauss–Newton / Cramér–Rao-type) covariance `s² (JᵀJ)⁻¹` of all model
//! parameters (ω, Γ and the two linear coefficients of every mode), `J` the Jacobian of
//! the model at the decimated sample times and `s² = RSS/(N_d − P)` the residual variance
//! per decimated sample. It is a one-standard-deviation estimate that assumes white
//! residuals: it is at rounding level for clean signals, grows linearly with the noise,
//! and is large for modes that only fit noise. A tiny ridge (1e−10 on the unit-diagonal
//! normal matrix) keeps it defined when a parameter is not identifiable; it is `∞` when
//! there are not more samples than parameters.

use nalgebra::{Complex, DMatrix, DVector, Schur, SymmetricEigen, SVD};
use std::fmt;

/// Fewest samples accepted.
const MIN_SAMPLES: usize = 8;
/// Smallest accepted `max_samples` (keeps at least 16 decimated samples).
const MIN_MAX_SAMPLES: usize = 32;
/// Tail singular values needed for a noise-floor estimate.
const NOISE_TAIL_MIN: usize = 16;
/// Poles growing by more than `e^{GROWTH_MARGIN}` over the record are dropped.
const GROWTH_MARGIN: f64 = 0.1;
/// Two real poles closer than `MERGE_TOL / T` become one slow conjugate pair.
const MERGE_TOL: f64 = 1e-2;
/// Poles closer than `SAME_TOL / T` are numerically the same and are merged.
const SAME_TOL: f64 = 1e-6;
/// A mode whose own Hankel singular value is below `PRUNE_FACTOR · τ` is removed.
const PRUNE_FACTOR: f64 = 0.5;
/// Relative singular-value cut of the least-squares solve.
const LS_RCOND: f64 = 1e-12;
/// nalgebra's SVD can return an inaccurate factorisation without reporting failure,
/// notably for nearly rank-deficient matrices with a tight convergence tolerance
/// (nalgebra issues #1072, #1172); every decomposition here is therefore verified and
/// retried with the next, looser tolerance (which deflates tiny singular values to 0).
const SVD_EPS: [f64; 3] = [5.0 * f64::EPSILON, 1e-12, 1e-10];
/// Invariant-subspace residual (relative to `‖Y‖²_F`) of a Hankel SVD that is taken as
/// is, and the largest one accepted after all attempts (a backward error of the data of
/// order 1e−9, far below any measurement noise).
const SUBSPACE_GOOD: f64 = 1e-12;
const SUBSPACE_ACCEPT: f64 = 1e-9;
/// Ridge added to the unit-diagonal normal matrix of the error estimate.
const RIDGE: f64 = 1e-10;
/// Relative accuracy demanded from a verified decomposition.
const CHECK_TOL: f64 = 1e-10;

/// One fitted mode: `x(t) ≈ Σ amplitude·e^{−gamma (t−t0)}·cos(omega (t−t0) + phase)`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Mode {
    /// Angular frequency in rad per time unit, `≥ 0`; `0` for a non-oscillating decay.
    pub omega: f64,
    /// Decay rate in 1/time unit (envelope `e^{−gamma t}`).
    pub gamma: f64,
    /// Quality factor `omega / (2 gamma)`, `f64::INFINITY` if `gamma <= 0`.
    pub q: f64,
    /// Amplitude at the first sample, in signal units, `≥ 0`.
    pub amplitude: f64,
    /// Phase at the first sample in radians, `[−π, π]` (`0` or `π` when `omega == 0`).
    pub phase: f64,
    /// Relative one-sigma error of the complex frequency, see the module documentation.
    pub error: f64,
}

/// Result of [`fit_damped_sinusoids`].
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    /// Fitted modes, sorted by amplitude, largest first.
    pub modes: Vec<Mode>,
    /// Model order used in the pencil: number of complex exponentials (a sinusoid
    /// counts two). Poles later dropped, merged or pruned are not in `modes`.
    pub order: usize,
    /// `rms(signal − mean − model) / rms(signal − mean)` over all samples
    /// (`mean = 0` without mean removal); `0` for an identically zero signal.
    pub residual: f64,
    /// All singular values of the (decimated) Hankel matrix, in signal units, descending.
    pub singular_values: Vec<f64>,
    /// The mean that was removed (`0` when `remove_mean` is off).
    pub mean: f64,
    /// Decimation factor `D` that was applied (`1`: none).
    pub decimation: usize,
}

/// Options of [`fit_damped_sinusoids`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitOptions {
    /// Cap on the model order (number of complex exponentials).
    pub max_order: usize,
    /// Pencil parameter `L / N`, in `(0, 1)`.
    pub pencil_fraction: f64,
    /// Numerical rank cut: keep `σ_k > rank_tolerance · σ_1`, in `[0, 1)`.
    pub rank_tolerance: f64,
    /// Keep `σ_k > noise_factor · σ_noise` (see the module documentation), `≥ 0`.
    pub noise_factor: f64,
    /// Subtract the sample mean before fitting.
    pub remove_mean: bool,
    /// Longer inputs are decimated by block averaging to at most this many samples
    /// (`≥ 32`); bounds the Hankel matrix to about `(2/9)·max_samples²` entries.
    pub max_samples: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            max_order: 40,
            pencil_fraction: 1.0 / 3.0,
            rank_tolerance: 1e-9,
            noise_factor: 5.0,
            remove_mean: true,
            max_samples: 1000,
        }
    }
}

/// Why a fit was refused or failed.
#[derive(Clone, Debug, PartialEq)]
pub enum FitError {
    /// The signal has no samples.
    Empty,
    /// Fewer samples than the method needs.
    TooShort { len: usize, min: usize },
    /// A sample is NaN or infinite.
    NonFinite { index: usize },
    /// The time step is not a positive finite number (or the record length overflows).
    InvalidTimeStep(f64),
    /// An option is out of range.
    InvalidOption(&'static str),
    /// A decomposition did not converge or failed its accuracy check.
    Numerical(&'static str),
}

impl fmt::Display for FitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FitError::Empty => write!(f, "empty signal"),
            FitError::TooShort { len, min } => {
                write!(f, "signal too short: {len} samples, need at least {min}")
            }
            FitError::NonFinite { index } => write!(f, "non-finite sample at index {index}"),
            FitError::InvalidTimeStep(dt) => {
                write!(f, "time step must be positive and finite, got {dt}")
            }
            FitError::InvalidOption(what) => write!(f, "invalid fit option: {what}"),
            FitError::Numerical(what) => write!(f, "numerical failure: {what}"),
        }
    }
}

impl std::error::Error for FitError {}

/// A pole in continuous time: `s = −gamma + i·omega`; `omega == 0` is a single real
/// exponential, `omega > 0` a conjugate pair (a real sinusoid).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Pole {
    omega: f64,
    gamma: f64,
}

impl Pole {
    fn is_real(&self) -> bool {
        self.omega == 0.0
    }
    fn s(&self) -> Complex<f64> {
        Complex::new(-self.gamma, self.omega)
    }
    /// Real least-squares columns (and Jacobian amplitude parameters) of this pole.
    fn n_linear(&self) -> usize {
        if self.is_real() {
            1
        } else {
            2
        }
    }
}

/// Sampling of the decimated sequence: sample `m` averages original samples
/// `m·decim .. (m+1)·decim`.
#[derive(Clone, Copy, Debug)]
struct Grid {
    dt: f64,
    decim: usize,
}

impl Grid {
    fn time(&self, m: usize) -> f64 {
        (m * self.decim) as f64 * self.dt
    }
    /// Boxcar gain `G(s) = (1/D) Σ_{k<D} e^{s k dt}` and its derivative `dG/ds`.
    fn gain(&self, s: Complex<f64>) -> (Complex<f64>, Complex<f64>) {
        let mut g = Complex::new(0.0, 0.0);
        let mut dg = Complex::new(0.0, 0.0);
        for k in 0..self.decim {
            let tk = k as f64 * self.dt;
            let e = (s * tk).exp();
            g += e;
            dg += e * tk;
        }
        let d = self.decim as f64;
        (g / d, dg / d)
    }
}

/// Linear coefficients of one pole: `(p, q)` with `p + i q = A e^{iφ}` for a pair,
/// `(κ, 0)` with `κ = ±A` for a real pole.
type Coef = [f64; 2];

fn iteration_budget(dim: usize) -> usize {
    100 * dim + 100
}

fn check_options(opts: &FitOptions) -> Result<(), FitError> {
    if opts.max_order == 0 {
        return Err(FitError::InvalidOption("max_order must be at least 1"));
    }
    let f = opts.pencil_fraction;
    if !(f.is_finite() && f > 0.0 && f < 1.0) {
        return Err(FitError::InvalidOption(
            "pencil_fraction must lie in (0, 1)",
        ));
    }
    let r = opts.rank_tolerance;
    if !(r.is_finite() && (0.0..1.0).contains(&r)) {
        return Err(FitError::InvalidOption("rank_tolerance must lie in [0, 1)"));
    }
    if !(opts.noise_factor.is_finite() && opts.noise_factor >= 0.0) {
        return Err(FitError::InvalidOption(
            "noise_factor must be finite and >= 0",
        ));
    }
    if opts.max_samples < MIN_MAX_SAMPLES {
        return Err(FitError::InvalidOption("max_samples must be at least 32"));
    }
    Ok(())
}

/// Fit `signal` (sampled every `dt`) as a sum of damped sinusoids; see the module
/// documentation for the method, the order rule and the error estimate.
pub fn fit_damped_sinusoids(signal: &[f64], dt: f64, opts: &FitOptions) -> Result<Fit, FitError> {
    check_options(opts)?;
    let n = signal.len();
    if n == 0 {
        return Err(FitError::Empty);
    }
    if n < MIN_SAMPLES {
        return Err(FitError::TooShort {
            len: n,
            min: MIN_SAMPLES,
        });
    }
    if let Some(index) = signal.iter().position(|x| !x.is_finite()) {
        return Err(FitError::NonFinite { index });
    }
    let record = n as f64 * dt;
    if !(dt.is_finite() && dt > 0.0 && record.is_finite()) {
        return Err(FitError::InvalidTimeStep(dt));
    }

    let decim = if n > opts.max_samples {
        n.div_ceil(opts.max_samples)
    } else {
        1
    };
    let scale = signal.iter().fold(0.0_f64, |m, &x| m.max(x.abs()));
    if scale == 0.0 {
        return Ok(empty_fit(0.0, 0.0, decim));
    }
    let mean_scaled = if opts.remove_mean {
        signal.iter().map(|&x| x / scale).sum::<f64>() / n as f64
    } else {
        0.0
    };
    let y = |k: usize| signal[k] / scale - mean_scaled;
    let energy: f64 = (0..n).map(|k| y(k) * y(k)).sum();
    if energy == 0.0 {
        return Ok(empty_fit(mean_scaled * scale, 0.0, decim));
    }

    let nd = n / decim;
    let yd: Vec<f64> = (0..nd)
        .map(|m| (0..decim).map(|k| y(m * decim + k)).sum::<f64>() / decim as f64)
        .collect();
    let grid = Grid { dt, decim };

    // Hankel matrix and its SVD.
    let l = ((opts.pencil_fraction * nd as f64).round() as usize).clamp(1, nd - 2);
    let rows = nd - l;
    let cols = l + 1;
    let hankel = DMatrix::from_fn(rows, cols, |i, j| yd[i + j]);
    let n_sv = rows.min(cols);
    let cap = opts.max_order.min(l).min(rows).min(n_sv);
    let (sv, v_t, order) = hankel_svd(&hankel, opts, cap)?;
    let tau = order_threshold(&sv, opts);

    let mut poles = if order == 0 {
        Vec::new()
    } else {
        let vm = DMatrix::from_fn(cols, order, |j, k| v_t[(k, j)]);
        let z = pencil_eigenvalues(&vm)?;
        let poles = screen_poles(&z, grid, record);
        merge_poles(poles, record)
    };

    // Amplitudes, with pruning of spurious modes.
    let mut coefs = Vec::new();
    while !poles.is_empty() {
        coefs = solve_linear(&yd, &poles, grid)?;
        let keep: Vec<bool> = poles
            .iter()
            .zip(&coefs)
            .map(|(p, c)| hankel_weight(p, c, grid, rows, cols) >= PRUNE_FACTOR * tau)
            .collect();
        if keep.iter().all(|&k| k) {
            break;
        }
        let mut it = keep.iter();
        poles.retain(|_| *it.next().unwrap_or(&false));
        coefs.clear();
    }

    let errors = mode_errors(&yd, &poles, &coefs, grid, record)?;
    let mut modes: Vec<Mode> = poles
        .iter()
        .zip(&coefs)
        .zip(&errors)
        .map(|((p, c), &error)| make_mode(p, c, error))
        .collect();

    // Residual over all original samples, in scaled units.
    let mut rss = 0.0;
    for k in 0..n {
        let r = y(k) - model_at(&modes, k as f64 * dt);
        rss += r * r;
    }
    let residual = (rss / energy).sqrt();

    for m in &mut modes {
        m.amplitude *= scale;
    }
    modes.sort_by(|a, b| b.amplitude.total_cmp(&a.amplitude));

    Ok(Fit {
        modes,
        order,
        residual,
        singular_values: sv.iter().map(|s| s * scale).collect(),
        mean: mean_scaled * scale,
        decimation: decim,
    })
}

fn empty_fit(mean: f64, residual: f64, decimation: usize) -> Fit {
    Fit {
        modes: Vec::new(),
        order: 0,
        residual,
        singular_values: Vec::new(),
        mean,
        decimation,
    }
}

/// SVD of the Hankel matrix (right singular vectors only) and the model order, verified:
/// `Σσ² = ‖Y‖²_F`, orthonormal leading vectors `V` and `‖(I − VVᵀ) YᵀY V‖ ≤ tol·‖Y‖²_F`
/// for the `order` vectors used (`tol = SUBSPACE_GOOD`). If no SVD attempt passes, the
/// eigen-decomposition of `YᵀY` is tried (it resolves only `σ_k ≳ 1e−8 σ_1`, enough as
/// a last resort) and the best candidate is used if within `SUBSPACE_ACCEPT`.
fn hankel_svd(
    hankel: &DMatrix<f64>,
    opts: &FitOptions,
    cap: usize,
) -> Result<(Vec<f64>, DMatrix<f64>, usize), FitError> {
    let n_sv = hankel.nrows().min(hankel.ncols());
    let frob2 = hankel.norm_squared();
    // (order, invariant-subspace residual / ‖Y‖²_F) of a candidate decomposition.
    let assess = |sv: &[f64], v_t: &DMatrix<f64>| -> Option<(usize, f64)> {
        if sv.len() != n_sv || sv.iter().any(|s| !s.is_finite()) {
            return None;
        }
        let tau = order_threshold(sv, opts);
        let mut order = sv.iter().take_while(|&&s| s > tau).count().min(cap);
        if order % 2 == 1 && order < cap {
            order += 1;
        }
        let sum2: f64 = sv.iter().map(|s| s * s).sum();
        if (sum2 - frob2).abs() > CHECK_TOL * frob2 {
            return None;
        }
        if order == 0 {
            return Some((0, 0.0));
        }
        let vm = v_t.rows(0, order).transpose();
        let orth = (vm.tr_mul(&vm) - DMatrix::<f64>::identity(order, order)).norm();
        if orth > CHECK_TOL {
            return None;
        }
        // Invariant-subspace residual: insensitive to rotations inside clusters of nearly
        // equal singular values, which the pencil does not care about.
        let g = hankel.tr_mul(&(hankel * &vm));
        let resid = (&g - &vm * vm.tr_mul(&g)).norm() / frob2;
        resid.is_finite().then_some((order, resid))
    };
    let mut best: Option<(Vec<f64>, DMatrix<f64>, usize, f64)> = None;
    let mut consider = |sv: Vec<f64>, v_t: DMatrix<f64>| -> bool {
        let Some((order, resid)) = assess(&sv, &v_t) else {
            return false;
        };
        if best.as_ref().is_none_or(|b| resid < b.3) {
            best = Some((sv, v_t, order, resid));
        }
        resid <= SUBSPACE_GOOD
    };
    let mut done = false;
    for eps in SVD_EPS {
        let Some(svd) = SVD::try_new(hankel.clone(), false, true, eps, iteration_budget(n_sv))
        else {
            continue;
        };
        let Some(v_t) = svd.v_t else {
            continue;
        };
        let sv: Vec<f64> = svd.singular_values.iter().copied().collect();
        if consider(sv, v_t) {
            done = true;
            break;
        }
    }
    let fallback = if done {
        None
    } else {
        sym_eigen_descending(&hankel.tr_mul(hankel))
    };
    if let Some((lambda, vecs)) = fallback {
        let sv: Vec<f64> = lambda
            .iter()
            .take(n_sv)
            .map(|l| l.max(0.0).sqrt())
            .collect();
        consider(sv, vecs.columns(0, n_sv).transpose());
    }
    match best {
        Some((sv, v_t, order, resid)) if resid <= SUBSPACE_ACCEPT => Ok((sv, v_t, order)),
        _ => Err(FitError::Numerical("SVD of the Hankel matrix failed")),
    }
}

/// Verified eigen-decomposition of a symmetric matrix, eigenvalues in descending order
/// with the eigenvectors as matching columns.
fn sym_eigen_descending(g: &DMatrix<f64>) -> Option<(Vec<f64>, DMatrix<f64>)> {
    let n = g.nrows();
    let gnorm = g.norm();
    let eig = SymmetricEigen::try_new(g.clone(), 5.0 * f64::EPSILON, iteration_budget(n))?;
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let lambda: Vec<f64> = idx.iter().map(|&i| eig.eigenvalues[i]).collect();
    let vecs = DMatrix::from_fn(n, n, |r, c| eig.eigenvectors[(r, idx[c])]);
    let resid =
        (g * &vecs - &vecs * DMatrix::from_diagonal(&DVector::from_vec(lambda.clone()))).norm();
    let orth = (vecs.tr_mul(&vecs) - DMatrix::<f64>::identity(n, n)).norm();
    let ok =
        resid <= CHECK_TOL * gnorm && orth <= CHECK_TOL && lambda.iter().all(|l| l.is_finite());
    ok.then_some((lambda, vecs))
}

/// The order threshold `τ` of the module documentation.
fn order_threshold(sv: &[f64], opts: &FitOptions) -> f64 {
    let sigma1 = sv.first().copied().unwrap_or(0.0);
    let start = opts.max_order.min(sv.len() / 2);
    let tail = &sv[start..];
    let floor = if tail.len() >= NOISE_TAIL_MIN {
        // `sv` is sorted descending, so the median is the middle element.
        let mid = tail.len() / 2;
        if tail.len() % 2 == 1 {
            tail[mid]
        } else {
            0.5 * (tail[mid - 1] + tail[mid])
        }
    } else {
        0.0
    };
    (opts.rank_tolerance * sigma1).max(opts.noise_factor * floor)
}

/// Eigenvalues of `V1⁺ V2` for the orthonormal signal-subspace basis `vm` (`(L+1) × M`).
///
/// With `V1ᵀV1 = I − v vᵀ` (`v` the last row of `vm`, orthonormal columns), the
/// least-squares solution is `V1⁺ V2 = A + v (vᵀ A) / (1 − vᵀv)`, `A = V1ᵀ V2`
/// (Sherman–Morrison), so no further factorisation is needed.
fn pencil_eigenvalues(vm: &DMatrix<f64>) -> Result<Vec<Complex<f64>>, FitError> {
    let (cols, order) = vm.shape();
    let l = cols - 1;
    let v1 = vm.rows(0, l);
    let v2 = vm.rows(1, l);
    let last = vm.row(l).transpose();
    let denom = 1.0 - last.norm_squared();
    let f = if denom > 1e-8 {
        let a = v1.tr_mul(&v2);
        &a + &last * (last.tr_mul(&a) / denom)
    } else {
        // The subspace (nearly) contains the last unit vector, V1 is rank deficient:
        // minimum-norm least squares instead of the closed form.
        verified_solve(&v1.into_owned(), &v2.into_owned())?
    };
    if f.iter().any(|x| !x.is_finite()) {
        return Err(FitError::Numerical("non-finite pencil matrix"));
    }
    let fnorm = f.norm();
    for eps in SVD_EPS {
        let Some(schur) = Schur::try_new(f.clone(), eps, iteration_budget(order)) else {
            continue;
        };
        let (q, t) = schur.unpack();
        let recon = (&q * &t * q.transpose() - &f).norm();
        let orth = (q.tr_mul(&q) - DMatrix::<f64>::identity(order, order)).norm();
        // Quasi-triangular: nothing below the subdiagonal, no two adjacent subdiagonal
        // entries (2×2 blocks only).
        let small = CHECK_TOL * fnorm.max(1.0);
        let below = (0..order).all(|j| ((j + 2)..order).all(|i| t[(i, j)].abs() <= small));
        let blocks =
            (1..order.saturating_sub(1)).all(|i| t[(i, i - 1)] == 0.0 || t[(i + 1, i)] == 0.0);
        let shape_ok = below && blocks;
        if recon <= CHECK_TOL * fnorm.max(1.0) && orth <= CHECK_TOL && shape_ok {
            return Ok(schur_eigenvalues(&t));
        }
    }
    Err(FitError::Numerical("Schur decomposition failed"))
}

/// Minimum-norm least-squares solution of `a x = b` by a verified SVD (relative
/// singular-value cut `LS_RCOND`).
fn verified_solve(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<DMatrix<f64>, FitError> {
    let anorm = a.norm();
    let budget = iteration_budget(a.nrows().min(a.ncols()));
    for eps in SVD_EPS {
        let Some(svd) = SVD::try_new(a.clone(), true, true, eps, budget) else {
            continue;
        };
        let smax = svd.singular_values.max();
        let Ok(x) = svd.solve(b, smax * LS_RCOND) else {
            continue;
        };
        let Ok(recon) = svd.recompose() else {
            continue;
        };
        if (recon - a).norm() <= CHECK_TOL * anorm && x.iter().all(|v| v.is_finite()) {
            return Ok(x);
        }
    }
    // Last resort: normal equations by a verified symmetric eigen-decomposition, with
    // the cut on eigenvalues (squared singular values) at 1e−14 of the largest.
    if let Some((lambda, vecs)) = sym_eigen_descending(&a.tr_mul(a)) {
        let lmax = lambda.first().copied().unwrap_or(0.0);
        let mut proj = vecs.tr_mul(&a.tr_mul(b));
        for (k, l) in lambda.iter().enumerate() {
            let inv = if *l > 1e-14 * lmax { 1.0 / l } else { 0.0 };
            proj.row_mut(k).scale_mut(inv);
        }
        let x = vecs * proj;
        if x.iter().all(|v| v.is_finite()) {
            return Ok(x);
        }
    }
    Err(FitError::Numerical("least-squares solve failed"))
}

/// Eigenvalues of a real quasi-triangular (real Schur) matrix; 2×2 blocks with a
/// non-negative discriminant (possible through rounding) give two real eigenvalues.
fn schur_eigenvalues(t: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let dim = t.nrows();
    let mut out = Vec::with_capacity(dim);
    let mut m = 0;
    while m < dim {
        if m + 1 < dim && t[(m + 1, m)] != 0.0 {
            let (a, b, c, d) = (t[(m, m)], t[(m, m + 1)], t[(m + 1, m)], t[(m + 1, m + 1)]);
            let half_tr = 0.5 * (a + d);
            let half_diff = 0.5 * (a - d);
            let disc = half_diff * half_diff + b * c;
            if disc < 0.0 {
                let im = (-disc).sqrt();
                out.push(Complex::new(half_tr, im));
                out.push(Complex::new(half_tr, -im));
            } else {
                let r = disc.sqrt();
                out.push(Complex::new(half_tr + r, 0.0));
                out.push(Complex::new(half_tr - r, 0.0));
            }
            m += 2;
        } else {
            out.push(Complex::new(t[(m, m)], 0.0));
            m += 1;
        }
    }
    out
}

/// Discrete poles of the decimated sequence to continuous-time poles, with the screening
/// of step 5 of the module documentation (except merging).
fn screen_poles(z: &[Complex<f64>], grid: Grid, record: f64) -> Vec<Pole> {
    let step = grid.decim as f64 * grid.dt;
    let mut poles = Vec::new();
    for w in z {
        if !(w.re.is_finite() && w.im.is_finite()) || w.im < 0.0 {
            continue; // conjugate partner, or garbage
        }
        if w.im == 0.0 && w.re <= 0.0 {
            continue; // Nyquist alternation or zero pole
        }
        let ln_r = w.norm().ln();
        if !ln_r.is_finite() {
            continue;
        }
        let gamma = -ln_r / step;
        let omega = w.im.atan2(w.re) / step;
        if !(gamma.is_finite() && omega.is_finite()) || gamma * record < -GROWTH_MARGIN {
            continue;
        }
        poles.push(Pole { omega, gamma });
    }
    poles
}

/// Treatment of near-coincident poles (step 5 of the module documentation).
fn merge_poles(poles: Vec<Pole>, record: f64) -> Vec<Pole> {
    let pair_tol = MERGE_TOL / record;
    let same_tol = SAME_TOL / record;
    let (mut reals, mut rest): (Vec<Pole>, Vec<Pole>) = poles.into_iter().partition(Pole::is_real);
    reals.sort_by(|a, b| a.gamma.total_cmp(&b.gamma));
    let mut i = 0;
    while i < reals.len() {
        let p = reals[i];
        match reals.get(i + 1) {
            Some(q) if (q.gamma - p.gamma).abs() < pair_tol => {
                // Two real exponentials this close span ≈ {e^{−Γt}, t·e^{−Γt}}, as does
                // a slow conjugate pair, whose basis is well conditioned.
                rest.push(Pole {
                    omega: 0.5 * (q.gamma - p.gamma).abs(),
                    gamma: 0.5 * (p.gamma + q.gamma),
                });
                i += 2;
            }
            _ => {
                rest.push(p);
                i += 1;
            }
        }
    }
    let mut out: Vec<(Pole, f64)> = Vec::new(); // (running mean, count)
    for mut p in rest {
        if p.omega < same_tol {
            p.omega = 0.0;
        }
        let hit = out
            .iter_mut()
            .find(|(q, _)| q.is_real() == p.is_real() && (q.s() - p.s()).norm() < same_tol);
        match hit {
            Some((q, count)) => {
                let c = *count;
                q.omega = (q.omega * c + p.omega) / (c + 1.0);
                q.gamma = (q.gamma * c + p.gamma) / (c + 1.0);
                *count += 1.0;
            }
            None => out.push((p, 1.0)),
        }
    }
    out.into_iter().map(|(p, _)| p).collect()
}

/// Basis function `h(m) = G(s) e^{s t_m}` on the decimated grid.
fn basis(pole: &Pole, grid: Grid, nd: usize) -> Vec<Complex<f64>> {
    let s = pole.s();
    let (g, _) = grid.gain(s);
    (0..nd).map(|m| g * (s * grid.time(m)).exp()).collect()
}

/// Linear least squares for the coefficients of all poles (step 6).
fn solve_linear(yd: &[f64], poles: &[Pole], grid: Grid) -> Result<Vec<Coef>, FitError> {
    let nd = yd.len();
    let ncols: usize = poles.iter().map(Pole::n_linear).sum();
    let mut a = DMatrix::zeros(nd, ncols);
    let mut col = 0;
    for p in poles {
        let h = basis(p, grid, nd);
        for (m, hm) in h.iter().enumerate() {
            a[(m, col)] = hm.re;
            if !p.is_real() {
                a[(m, col + 1)] = -hm.im;
            }
        }
        col += p.n_linear();
    }
    let norms: Vec<f64> = (0..ncols)
        .map(|j| {
            let nrm = a.column(j).norm();
            if nrm > 0.0 && nrm.is_finite() {
                nrm
            } else {
                1.0
            }
        })
        .collect();
    for (j, nrm) in norms.iter().enumerate() {
        a.column_mut(j).unscale_mut(*nrm);
    }
    if a.iter().any(|x| !x.is_finite()) {
        return Err(FitError::Numerical("non-finite least-squares basis"));
    }
    let b = DMatrix::from_column_slice(nd, 1, yd);
    let x = verified_solve(&a, &b)?;
    let mut coefs = Vec::with_capacity(poles.len());
    let mut col = 0;
    for p in poles {
        let c0 = x[col] / norms[col];
        let c1 = if p.is_real() {
            0.0
        } else {
            x[col + 1] / norms[col + 1]
        };
        coefs.push([c0, c1]);
        col += p.n_linear();
    }
    Ok(coefs)
}

/// The mode's own Hankel singular value `|c|·‖w^i‖·‖w^j‖` (step 6).
fn hankel_weight(pole: &Pole, coef: &Coef, grid: Grid, rows: usize, cols: usize) -> f64 {
    let (g, _) = grid.gain(pole.s());
    let per_exp = if pole.is_real() {
        coef[0].abs()
    } else {
        0.5 * coef[0].hypot(coef[1])
    };
    let r2 = (-2.0 * pole.gamma * grid.decim as f64 * grid.dt).exp();
    let geo = |len: usize| {
        let mut sum = 0.0;
        let mut term = 1.0;
        for _ in 0..len {
            sum += term;
            term *= r2;
        }
        sum.sqrt()
    };
    per_exp * g.norm() * geo(rows) * geo(cols)
}

/// Per-mode relative errors from the linearised covariance (module documentation).
fn mode_errors(
    yd: &[f64],
    poles: &[Pole],
    coefs: &[Coef],
    grid: Grid,
    record: f64,
) -> Result<Vec<f64>, FitError> {
    let nd = yd.len();
    let n_par: usize = poles.iter().map(|p| 2 * p.n_linear()).sum();
    if poles.is_empty() {
        return Ok(Vec::new());
    }
    if nd <= n_par {
        return Ok(vec![f64::INFINITY; poles.len()]);
    }
    let mut jac = DMatrix::zeros(nd, n_par);
    let mut model = vec![0.0; nd];
    let mut col = 0;
    for (p, c) in poles.iter().zip(coefs) {
        let s = p.s();
        let (g, dg) = grid.gain(s);
        let amp = Complex::new(c[0], c[1]);
        for (m, model_m) in model.iter_mut().enumerate() {
            let t = grid.time(m);
            let e = (s * t).exp();
            let h = g * e;
            let dh = (dg + g * t) * e; // d h / d s
            if p.is_real() {
                *model_m += c[0] * h.re;
                jac[(m, col)] = h.re;
                jac[(m, col + 1)] = -c[0] * dh.re; // d/dγ = −d/ds
            } else {
                *model_m += (amp * h).re;
                jac[(m, col)] = h.re;
                jac[(m, col + 1)] = -h.im;
                jac[(m, col + 2)] = (amp * Complex::i() * dh).re; // d/dω = i d/ds
                jac[(m, col + 3)] = -(amp * dh).re;
            }
        }
        col += 2 * p.n_linear();
    }
    let rss: f64 = yd.iter().zip(&model).map(|(y, f)| (y - f) * (y - f)).sum();
    let s2 = rss / (nd - n_par) as f64;

    let mut jtj = jac.tr_mul(&jac);
    if jtj.iter().any(|x| !x.is_finite()) {
        return Err(FitError::Numerical("non-finite Jacobian"));
    }
    let d: Vec<f64> = (0..n_par).map(|i| jtj[(i, i)].sqrt()).collect();
    for i in 0..n_par {
        for j in 0..n_par {
            let dij = d[i] * d[j];
            jtj[(i, j)] = if dij > 0.0 { jtj[(i, j)] / dij } else { 0.0 };
        }
    }
    // A small ridge keeps the factorisation defined when some parameter is not
    // identifiable (e.g. amplitude and ω of a mode with far less than one cycle per
    // record); such parameters then get a huge variance instead of failing the fit.
    for i in 0..n_par {
        jtj[(i, i)] += RIDGE;
    }
    let Some(chol) = jtj.cholesky() else {
        return Ok(vec![f64::INFINITY; poles.len()]);
    };
    let cov = chol.inverse();
    let var = |i: usize| {
        if d[i] > 0.0 {
            s2 * cov[(i, i)].max(0.0) / (d[i] * d[i])
        } else {
            f64::INFINITY
        }
    };

    let mut errors = Vec::with_capacity(poles.len());
    let mut col = 0;
    for p in poles {
        let v = if p.is_real() {
            var(col + 1)
        } else {
            var(col + 2) + var(col + 3)
        };
        let scale = p.s().norm().max(1.0 / record);
        errors.push(v.sqrt() / scale);
        col += 2 * p.n_linear();
    }
    Ok(errors)
}

fn make_mode(p: &Pole, c: &Coef, error: f64) -> Mode {
    let (amplitude, phase) = if p.is_real() {
        (
            c[0].abs(),
            if c[0] < 0.0 {
                std::f64::consts::PI
            } else {
                0.0
            },
        )
    } else {
        (c[0].hypot(c[1]), c[1].atan2(c[0]))
    };
    let q = if p.gamma > 0.0 {
        p.omega / (2.0 * p.gamma)
    } else {
        f64::INFINITY
    };
    Mode {
        omega: p.omega,
        gamma: p.gamma,
        q,
        amplitude,
        phase,
        error,
    }
}

fn model_at(modes: &[Mode], t: f64) -> f64 {
    modes
        .iter()
        .map(|m| m.amplitude * (-m.gamma * t).exp() * (m.omega * t + m.phase).cos())
        .sum()
}

/// The model evaluated at the sample times `t = k·dt`, `k = 0..n` (first sample at
/// `t0 = 0`), without the removed mean (add `Fit::mean` to compare with the signal).
pub fn evaluate(modes: &[Mode], n: usize, dt: f64) -> Vec<f64> {
    (0..n).map(|k| model_at(modes, k as f64 * dt)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// splitmix64 with Box–Muller normals; deterministic test noise.
    struct Rng(u64);

    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        fn uniform(&mut self) -> f64 {
            // in (0, 1]
            ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (u1, u2) = (self.uniform(), self.uniform());
            (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
        }
    }

    /// (amplitude, omega, gamma, phase)
    fn synth(modes: &[(f64, f64, f64, f64)], n: usize, dt: f64) -> Vec<f64> {
        (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                modes
                    .iter()
                    .map(|&(a, w, g, p)| a * (-g * t).exp() * (w * t + p).cos())
                    .sum()
            })
            .collect()
    }

    fn add_noise(x: &mut [f64], rms: f64, seed: u64) {
        let mut rng = Rng(seed);
        for v in x {
            *v += rms * rng.normal();
        }
    }

    fn nearest(fit: &Fit, omega: f64) -> &Mode {
        fit.modes
            .iter()
            .min_by(|a, b| (a.omega - omega).abs().total_cmp(&(b.omega - omega).abs()))
            .expect("no modes")
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    fn phase_diff(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(2.0 * std::f64::consts::PI);
        d.min(2.0 * std::f64::consts::PI - d)
    }

    const TAU: f64 = 2.0 * std::f64::consts::PI;

    /// Test 1: one damped cosine, no noise. The model is exact, so everything is limited
    /// by rounding (~1e-13 observed); 1e-6 is the required accuracy and still catches
    /// any systematic error: a phase referred to the wrong sample would be off by
    /// ω·dt = 0.155 rad, a Γ from a mis-scaled time axis by a factor.
    #[test]
    fn single_damped_cosine_exact() {
        let (a, w, g, p) = (1.3, 3.1, 0.05, 0.7);
        let (dt, n) = (0.05, 800);
        let x = synth(&[(a, w, g, p)], n, dt);
        let fit = fit_damped_sinusoids(&x, dt, &FitOptions::default()).unwrap();
        let m = &fit.modes[0];
        assert!(rel(m.omega, w) < 1e-6, "{m:?}");
        assert!(rel(m.gamma, g) < 1e-6, "{m:?}");
        assert!(rel(m.amplitude, a) < 1e-6, "{m:?}");
        assert!(phase_diff(m.phase, p) < 1e-6 * p, "{m:?}");
        assert!(rel(m.q, w / (2.0 * g)) < 1e-6, "{m:?}");
        // Clean signal: the error estimate and the residual sit at rounding level.
        assert!(m.error < 1e-8, "{m:?}");
        assert!(fit.residual < 1e-8, "{}", fit.residual);
        assert_eq!(fit.decimation, 1);
    }

    /// Test 1b: the same with 8000 samples, decimated by 8. The boxcar gain is built into
    /// the basis exactly, so the decimated fit is as exact as test 1; without the gain
    /// correction the amplitude would be low by |G| ≈ 1 − (ωdt)²(D²−1)/24 ≈ 1e-3 and
    /// the phase off by ω·dt·(D−1)/2 ≈ 0.05 rad, both far outside 1e-6.
    #[test]
    fn decimated_fit_is_unbiased() {
        let (a, w, g, p) = (1.3, 3.1, 0.05, 0.7);
        let (dt, n) = (0.005, 8000);
        let x = synth(&[(a, w, g, p)], n, dt);
        let fit = fit_damped_sinusoids(&x, dt, &FitOptions::default()).unwrap();
        assert_eq!(fit.decimation, 8);
        let m = &fit.modes[0];
        assert!(rel(m.omega, w) < 1e-6, "{m:?}");
        assert!(rel(m.gamma, g) < 1e-6, "{m:?}");
        assert!(rel(m.amplitude, a) < 1e-6, "{m:?}");
        assert!(phase_diff(m.phase, p) < 1e-6 * p, "{m:?}");
        // Residual over all 8000 original samples, not only the decimated ones.
        assert!(fit.residual < 1e-8, "{}", fit.residual);
    }

    /// Test 2: two modes plus white noise of rms 1e-3 (dt = 0.02, T = 40, decimated by 2).
    /// The Cramér–Rao scale for the weak, fast-decaying mode is σ_ω ≈ σ_Γ ≈ 3e-4 rad/unit
    /// (≈ 3e-5 relative in ω, 0.06 % in Γ); 1e-3 relative in ω and 5 % in Γ are the
    /// required bounds, > 10σ, so they only fail on a real defect (a missed or biased
    /// mode). The error estimate is also checked against the actual deviation: within
    /// 6 of its sigmas (it is a 1-σ estimate of a 2-D quantity; the matrix pencil is
    /// not fully efficient, so the actual scatter can exceed the bound somewhat).
    #[test]
    fn two_modes_with_noise() {
        let truth = [(1.0, 3.0, 0.1, 0.3), (0.3, 9.0, 0.5, -1.0)];
        let (dt, n) = (0.02, 2000);
        let mut x = synth(&truth, n, dt);
        add_noise(&mut x, 1e-3, 2);
        let fit = fit_damped_sinusoids(&x, dt, &FitOptions::default()).unwrap();
        for &(a, w, g, _) in &truth {
            let m = nearest(&fit, w);
            assert!(rel(m.omega, w) < 1e-3, "{m:?}");
            assert!(rel(m.gamma, g) < 0.05, "{m:?}");
            assert!(rel(m.amplitude, a) < 0.05, "{m:?}");
            let dev = (m.omega - w).hypot(m.gamma - g) / w.hypot(g);
            assert!(
                dev < 6.0 * m.error,
                "deviation {dev:e} vs error {:e}",
                m.error
            );
        }
        // Amplitude order: the strong mode first.
        assert!(rel(fit.modes[0].omega, 3.0) < 1e-3);
        // The residual is the noise: 1e-3 against a signal rms of about 0.11.
        assert!(fit.residual < 0.02, "{}", fit.residual);
    }

    /// Test 3: a mode plus a constant offset and a linear drift, with noise 1e-4, mean
    /// removed. After mean removal the drift is a double pole at z = 1; it must come
    /// out as slow modes with less than one cycle per record (ω·T < 2π), never as an
    /// oscillation near the true ω, and the dominant oscillating mode (largest
    /// amplitude among ω·T ≥ 2π) must be the true one. Tolerances: noise 1e-4 gives
    /// σ_ω ~ 1e-6; 1e-4 relative in ω and Γ and 1e-3 in amplitude leave a wide margin
    /// and fail if the drift leaks into the mode (leaving the drift unmodelled biases
    /// the amplitude by ~6e-3 and the phase by ~1e-2 rad).
    #[test]
    fn drift_does_not_fake_a_mode() {
        let (a, w, g, p) = (1.0, 3.1, 0.05, 0.7);
        let (dt, n) = (0.05, 800);
        let record = n as f64 * dt;
        for noise in [0.0, 1e-4] {
            let mut x = synth(&[(a, w, g, p)], n, dt);
            for (k, v) in x.iter_mut().enumerate() {
                *v += 0.5 + 0.01 * k as f64 * dt;
            }
            add_noise(&mut x, noise, 3);
            let fit = fit_damped_sinusoids(&x, dt, &FitOptions::default()).unwrap();
            let near: Vec<&Mode> = fit
                .modes
                .iter()
                .filter(|m| (m.omega - w).abs() < 0.5 * w)
                .collect();
            assert_eq!(near.len(), 1, "{:?}", fit.modes);
            for m in &fit.modes {
                assert!(
                    std::ptr::eq(m, near[0]) || m.omega * record < TAU,
                    "spurious oscillation {m:?}"
                );
            }
            let m = fit.modes.iter().find(|m| m.omega * record >= TAU).unwrap();
            assert!(rel(m.omega, w) < 1e-4, "{m:?}");
            assert!(rel(m.gamma, g) < 1e-4, "{m:?}");
            assert!(rel(m.amplitude, a) < 1e-3, "{m:?}");
            assert!(phase_diff(m.phase, p) < 1e-3, "{m:?}");
            // The drift is modelled, not left in the residual (0.31 if it were).
            assert!(fit.residual < 1e-3, "{}", fit.residual);
            assert!((fit.mean - (0.5 + 0.01 * 0.5 * (n - 1) as f64 * dt)).abs() < 0.01);
        }
    }

    /// Test 4: pure white noise. A fit must not claim a confident mode: nothing may be
    /// reported with an error below 1e-2 (the kind of filter harminv users apply), and
    /// the model must not explain the noise (residual ≥ 0.95, i.e. < 10 % of the
    /// variance). With the noise floor switched off (`noise_factor = 0`) the order rule
    /// takes 40 exponentials that fit noise with errors down to ~4e-4, so the assertion
    /// can fail (see the control test below).
    #[test]
    fn pure_noise_claims_nothing() {
        for seed in 10..15 {
            let mut x = vec![0.0; 2000];
            add_noise(&mut x, 1.0, seed);
            let fit = fit_damped_sinusoids(&x, 0.02, &FitOptions::default()).unwrap();
            assert!(fit.residual >= 0.95, "seed {seed}: {}", fit.residual);
            for m in &fit.modes {
                assert!(m.error >= 1e-2, "seed {seed}: confident noise mode {m:?}");
            }
        }
    }

    /// Control for test 4: without the noise floor the same assertion is violated.
    #[test]
    fn pure_noise_without_noise_floor_would_fail() {
        let mut x = vec![0.0; 2000];
        add_noise(&mut x, 1.0, 10);
        let opts = FitOptions {
            noise_factor: 0.0,
            ..FitOptions::default()
        };
        let fit = fit_damped_sinusoids(&x, 0.02, &opts).unwrap();
        assert!(fit.modes.iter().any(|m| m.error < 1e-2), "{:?}", fit.modes);
    }

    /// Test 5: bad input is an error, never a panic.
    #[test]
    fn bad_input_is_an_error() {
        let o = FitOptions::default();
        let good = synth(&[(1.0, 3.0, 0.1, 0.0)], 100, 0.05);
        assert_eq!(fit_damped_sinusoids(&[], 0.1, &o), Err(FitError::Empty));
        assert!(matches!(
            fit_damped_sinusoids(&good[..7], 0.1, &o),
            Err(FitError::TooShort { len: 7, min: 8 })
        ));
        let mut bad = good.clone();
        bad[42] = f64::NAN;
        assert_eq!(
            fit_damped_sinusoids(&bad, 0.1, &o),
            Err(FitError::NonFinite { index: 42 })
        );
        bad[42] = f64::INFINITY;
        assert!(matches!(
            fit_damped_sinusoids(&bad, 0.1, &o),
            Err(FitError::NonFinite { index: 42 })
        ));
        for dt in [0.0, -0.1, f64::NAN, f64::INFINITY, f64::MAX] {
            assert!(
                matches!(
                    fit_damped_sinusoids(&good, dt, &o),
                    Err(FitError::InvalidTimeStep(_))
                ),
                "dt = {dt}"
            );
        }
        let bad_opts = [
            FitOptions {
                max_order: 0,
                ..o.clone()
            },
            FitOptions {
                pencil_fraction: 0.0,
                ..o.clone()
            },
            FitOptions {
                pencil_fraction: 1.0,
                ..o.clone()
            },
            FitOptions {
                pencil_fraction: f64::NAN,
                ..o.clone()
            },
            FitOptions {
                rank_tolerance: -1.0,
                ..o.clone()
            },
            FitOptions {
                rank_tolerance: f64::NAN,
                ..o.clone()
            },
            FitOptions {
                noise_factor: f64::INFINITY,
                ..o.clone()
            },
            FitOptions {
                max_samples: 31,
                ..o.clone()
            },
        ];
        for opts in &bad_opts {
            assert!(
                matches!(
                    fit_damped_sinusoids(&good, 0.05, opts),
                    Err(FitError::InvalidOption(_))
                ),
                "{opts:?}"
            );
        }
        // Messages exist and the type is a std error.
        let e: Box<dyn std::error::Error> = Box::new(FitError::TooShort { len: 3, min: 8 });
        assert!(e.to_string().contains("3 samples"));
    }

    /// Degenerate but valid input: no panic, sensible results.
    #[test]
    fn degenerate_inputs() {
        let o = FitOptions::default();
        // All zero, and constant with the mean removed: nothing to fit.
        let fit = fit_damped_sinusoids(&[0.0; 50], 0.1, &o).unwrap();
        assert!(fit.modes.is_empty() && fit.residual == 0.0);
        let fit = fit_damped_sinusoids(&[2.5; 50], 0.1, &o).unwrap();
        assert!(fit.modes.is_empty() && fit.mean == 2.5);
        // Exactly the minimum length, and a short noisy record.
        let x = synth(&[(1.0, 1.0, 0.1, 0.2)], 8, 0.3);
        let fit = fit_damped_sinusoids(&x, 0.3, &o).unwrap();
        assert!(rel(fit.modes[0].omega, 1.0) < 1e-6, "{:?}", fit.modes);
        let mut x = synth(&[(1.0, 1.0, 0.1, 0.2)], 9, 0.3);
        add_noise(&mut x, 0.3, 5);
        assert!(fit_damped_sinusoids(&x, 0.3, &o).is_ok());
        // Huge and tiny scales do not overflow; the fit scales with the signal.
        for scale in [1e300, 1e-300] {
            let x: Vec<f64> = synth(&[(1.0, 3.1, 0.05, 0.7)], 800, 0.05)
                .iter()
                .map(|v| v * scale)
                .collect();
            let fit = fit_damped_sinusoids(&x, 0.05, &o).unwrap();
            assert!(rel(fit.modes[0].amplitude, scale) < 1e-6, "{:?}", fit.modes);
            assert!(rel(fit.modes[0].omega, 3.1) < 1e-6);
        }
        // A pure decay is reported with omega = 0.
        let x: Vec<f64> = (0..400)
            .map(|k| -2.0 * (-0.3 * k as f64 * 0.05).exp())
            .collect();
        let opts = FitOptions {
            remove_mean: false,
            ..o.clone()
        };
        let fit = fit_damped_sinusoids(&x, 0.05, &opts).unwrap();
        let m = &fit.modes[0];
        assert_eq!(m.omega, 0.0);
        assert!(
            rel(m.gamma, 0.3) < 1e-6 && rel(m.amplitude, 2.0) < 1e-6,
            "{m:?}"
        );
        assert!(phase_diff(m.phase, std::f64::consts::PI) < 1e-12);
        assert_eq!(m.q, 0.0);
    }

    /// Robustness: many small random inputs and options, none may panic, and every
    /// returned fit must be finite where it claims to be.
    #[test]
    fn random_inputs_never_panic() {
        let mut rng = Rng(99);
        for case in 0..300 {
            let n = 8 + (rng.next_u64() % 120) as usize;
            let kind = case % 5;
            let x: Vec<f64> = (0..n)
                .map(|k| match kind {
                    0 => rng.normal(),
                    1 => {
                        if k % 2 == 0 {
                            1.0
                        } else {
                            -1.0
                        }
                    }
                    2 => (k as f64 * 0.7).sin() * 1e200,
                    3 => {
                        if k < n / 2 {
                            0.0
                        } else {
                            rng.normal()
                        }
                    }
                    _ => (k as f64 * 2.9).cos() + 1e-9 * rng.normal(),
                })
                .collect();
            let opts = FitOptions {
                max_order: 1 + (rng.next_u64() % 12) as usize,
                pencil_fraction: 0.05 + 0.9 * rng.uniform(),
                remove_mean: case % 2 == 0,
                max_samples: 32 + (rng.next_u64() % 64) as usize,
                ..FitOptions::default()
            };
            let dt = 1e-3 + rng.uniform();
            match fit_damped_sinusoids(&x, dt, &opts) {
                Ok(fit) => {
                    assert!(fit.residual.is_finite(), "case {case}: {fit:?}");
                    for m in &fit.modes {
                        assert!(m.omega >= 0.0 && m.omega.is_finite(), "case {case}: {m:?}");
                        assert!(
                            m.gamma.is_finite() && m.amplitude >= 0.0,
                            "case {case}: {m:?}"
                        );
                        assert!(!m.error.is_nan(), "case {case}: {m:?}");
                    }
                }
                Err(FitError::Numerical(_)) => {}
                Err(e) => panic!("case {case}: unexpected {e}"),
            }
        }
    }

    /// Test 6: the error estimate scales with the noise. It is linear in the noise rms
    /// to first order, so a factor 100 in noise must give a factor near 100 in error;
    /// [30, 300] allows for the randomness of a single realisation (the residual
    /// variance of ~800 samples is itself accurate to a few %) and still fails for an
    /// estimate that ignores the noise or scales with its square. The low-noise error
    /// must also be small in absolute terms (σ_ω/ω ~ 1e-6 expected at noise 1e-4).
    #[test]
    fn error_grows_with_noise() {
        let (dt, n) = (0.05, 800);
        let clean = synth(&[(1.0, 3.1, 0.05, 0.7)], n, dt);
        let error_at = |rms: f64| {
            let mut x = clean.clone();
            add_noise(&mut x, rms, 4);
            let fit = fit_damped_sinusoids(&x, dt, &FitOptions::default()).unwrap();
            let m = nearest(&fit, 3.1);
            let dev = (m.omega - 3.1).hypot(m.gamma - 0.05) / 3.1f64.hypot(0.05);
            (m.error, dev)
        };
        let (lo, dev_lo) = error_at(1e-4);
        let (hi, dev_hi) = error_at(1e-2);
        let ratio = hi / lo;
        assert!((30.0..300.0).contains(&ratio), "{lo:e} {hi:e}");
        assert!(lo < 1e-5, "{lo:e}");
        // ... and it is a fair estimate of the actual deviation.
        assert!(
            dev_lo < 6.0 * lo && dev_hi < 6.0 * hi,
            "{dev_lo:e} {dev_hi:e}"
        );
    }

    /// Test 7: evaluate() reproduces the test-1 signal. The fit is exact to ~1e-13, so
    /// 1e-8 (absolute, signal amplitude 1.3) is safe and fails for any wrong phase or
    /// time-origin convention in `evaluate`.
    #[test]
    fn evaluate_reproduces_signal() {
        let (dt, n) = (0.05, 800);
        let x = synth(&[(1.3, 3.1, 0.05, 0.7)], n, dt);
        let fit = fit_damped_sinusoids(&x, dt, &FitOptions::default()).unwrap();
        let y = evaluate(&fit.modes, n, dt);
        assert_eq!(y.len(), n);
        let worst = x
            .iter()
            .zip(&y)
            .map(|(a, b)| (a - b - fit.mean).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-8, "{worst:e}");
    }

    /// Timing of an 8000-sample fit (run with `--ignored --nocapture`).
    #[test]
    #[ignore]
    fn timing_8000_samples() {
        let (dt, n) = (0.005, 8000);
        let mut x = synth(&[(1.0, 3.0, 0.1, 0.3), (0.3, 9.0, 0.5, -1.0)], n, dt);
        add_noise(&mut x, 1e-3, 6);
        let mut times = Vec::new();
        for _ in 0..7 {
            let t0 = std::time::Instant::now();
            let fit = fit_damped_sinusoids(&x, dt, &FitOptions::default()).unwrap();
            times.push(t0.elapsed().as_secs_f64());
            assert!(!fit.modes.is_empty());
        }
        times.sort_by(f64::total_cmp);
        eprintln!(
            "8000 samples: min {:.1} ms, median {:.1} ms, max {:.1} ms",
            times[0] * 1e3,
            times[3] * 1e3,
            times[6] * 1e3
        );
    }
}
