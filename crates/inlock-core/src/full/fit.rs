//! Calibration of the physical model by nonlinear least squares (Levenberg–Marquardt) on the log
//! amplitudes of a calibration run under the reference — the same run the paper's curve fit
//! uses. Host path: f64, allocation-free (the normal equations are fixed-size), so it also runs
//! `no_std`.
//!
//! Parameters: per LED `ln gamma`, the width as `1 / (2 sigma²)`, `n_x, n_y` and the
//! coefficients of its pattern spline; PD B and C body positions `(x, y)` (A is the body origin by definition); relative
//! responsivity `ln g` of B and C; the coefficients of the response spline common to the
//! photodiodes ([`super::shape`]); optionally one additive offset per channel (which also takes
//! up the part of reflected and ambient light that is constant over the run). The spline
//! coefficients carry a weak ridge prior (the two corrections are nearly interchangeable when
//! the receiver is level: LED1 looks straight down, so its off-axis angle is the photodiodes'
//! incidence angle), and how many spline intervals are used is chosen on held-out frames
//! ([`ShapeOrders::Validate`]). The LED positions on the beacon are taken as given. Residuals are
//! weighted by a noise model `var(ln V) = noise_rel² + (noise_abs / V)²`, itself re-estimated
//! from the residuals between passes; outliers beyond `outlier_sigma` are dropped from the
//! second pass on.

use super::config::ModelCalibration;
use super::model::{ModelParams, Shape, axis_from_xy, ln_amplitude, rotate, rotation};
use super::shape::{SPLINE_MAX_COEFFS, SPLINE_MAX_INTERVALS};
use super::verdict::{Bins, MIN_STATIC_PAIRS, ModelVerdict, NoiseLaw, NoiseSource, judge};
use crate::types::{MAX_LEDS, PD_COUNT};

/// One calibration sample: the reference pose at an optical frame and its amplitudes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelSample {
    /// Reference position of PD A in the world frame, m.
    pub position_m: [f32; 3],
    /// Reference orientation body → world, `[w, x, y, z]`.
    pub q_wxyz: [f32; 4],
    /// Measured amplitudes `[pd][led]`, V (NaN = not measured).
    pub amplitude_v: [[f32; MAX_LEDS]; PD_COUNT],
    /// Optical frame this sample belongs to. With [`FitOptions::profile_common_gain`],
    /// consecutive samples of one frame (e.g. one per LED slot under time multiplexing) share
    /// one common-mode beacon gain.
    pub frame: u32,
    /// The reference stood still here (a static dwell of the calibration run): consecutive
    /// such samples of a channel measure the noise at a fixed pose ([`super::verdict`]).
    pub still: bool,
}

/// What the fit may adjust and how it treats the data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Fit one additive offset per channel.
    pub fit_offsets: bool,
    /// Fit the body positions of PDs B and C.
    pub fit_pd_positions: bool,
    /// Fit the relative responsivity of PDs B and C.
    pub fit_pd_gains: bool,
    /// Levenberg–Marquardt iterations per pass.
    pub max_iterations: u32,
    /// Amplitudes at or above this are saturated and skipped, V.
    pub saturation_v: f32,
    /// Amplitudes at or below this are skipped, V.
    pub min_amplitude_v: f32,
    /// Channels whose normalised residual exceeds this are outliers (from the second pass on).
    pub outlier_sigma: f64,
    /// The beacon's common-mode gain drifts (LED power): give every frame its own common log
    /// gain, eliminated in closed form (profiled out) so only the shape of the amplitude
    /// pattern fits the geometry; the absolute gains are then set from the mean gain over the
    /// run (a drift averages out over a long calibration run).
    pub profile_common_gain: bool,
    /// How many shape terms the LED patterns and the photodiode response get.
    pub shape_orders: ShapeOrders,
    /// Which part of the fitted channel offsets the calibration keeps for the runs it serves:
    /// the verdict judges the model as those runs will use it.
    pub carried_offsets: CarriedOffsets,
}

/// What a calibration keeps of its fitted per-channel offsets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CarriedOffsets {
    /// All of them (the calibration run's own demodulator offsets included).
    Fitted,
    /// Their run-invariant part, the room's indirect light ([`super::carried`]).
    RunInvariant,
    /// None (every run's offsets learnt afresh by the estimator's offset states).
    Zero,
}

/// How many spline intervals the LED-pattern and photodiode-response corrections get.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShapeOrders {
    /// Exactly these (LED pattern intervals, response intervals), each at most
    /// `SPLINE_MAX_INTERVALS`; `(0, 0)` is eq. 1's Gaussian and cosine.
    Fixed(u8, u8),
    /// Chosen on held-out frames: starting from eq. 1, one rung of [`INTERVAL_LADDER`] at a
    /// time (for the patterns or for the response, whichever does better) up to the top; the
    /// richer model is kept only where it lowers the held-out cost clearly
    /// ([`VALIDATION_GAIN`]) below the best simpler one.
    Validate,
}

/// The interval counts [`ShapeOrders::Validate`] tries, in order.
pub const INTERVAL_LADDER: [usize; 5] = [0, 1, 2, 4, SPLINE_MAX_INTERVALS];

/// Every `HOLDOUT_EVERY`-th block of `HOLDOUT_BLOCK` frames is held out when choosing the
/// shape orders (blocks, not single frames: neighbouring frames see nearly the same pose).
pub const HOLDOUT_BLOCK: u32 = 50;
/// See [`HOLDOUT_BLOCK`].
pub const HOLDOUT_EVERY: u32 = 4;
/// A richer shape is kept when it lowers the held-out cost (sum of squared normalised residuals)
/// by more than this fraction of it plus [`VALIDATION_GAIN_MIN`]: a term that only fits noise
/// changes the held-out cost by about its own chi-square (one per parameter), far less.
pub const VALIDATION_GAIN: f64 = 2e-3;
/// See [`VALIDATION_GAIN`].
pub const VALIDATION_GAIN_MIN: f64 = 25.0;
/// Weight of the shape terms' ridge prior (a standard deviation of `1 / sqrt(RIDGE)` in `ln V`
/// at the edge of the corrections' range): negligible beside the data, it only settles the
/// directions the data leave undetermined.
const RIDGE: f64 = 1.0;

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            fit_offsets: true,
            fit_pd_positions: true,
            fit_pd_gains: true,
            max_iterations: 40,
            saturation_v: 3.25,
            min_amplitude_v: 0.01,
            outlier_sigma: 5.0,
            profile_common_gain: false,
            shape_orders: ShapeOrders::Validate,
            carried_offsets: CarriedOffsets::Fitted,
        }
    }
}

/// Why a model fit failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelFitError {
    /// Fewer usable channel samples than twice the parameter count.
    NotEnoughSamples {
        /// Usable channel samples found.
        found: u32,
        /// Needed.
        needed: u32,
    },
    /// The normal equations were singular (the run does not excite every parameter).
    Singular,
    /// The fit produced non-finite or unphysical parameters.
    Diverged,
}

impl core::fmt::Display for ModelFitError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ModelFitError::NotEnoughSamples { found, needed } => write!(
                f,
                "not enough usable channel samples: {found} found, {needed} needed"
            ),
            ModelFitError::Singular => write!(
                f,
                "normal equations singular: the calibration run does not excite every model parameter"
            ),
            ModelFitError::Diverged => write!(
                f,
                "model fit diverged (non-finite or unphysical parameters)"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ModelFitError {}

pub(super) const NP: usize =
    4 * MAX_LEDS + 4 + 2 + MAX_LEDS * PD_COUNT + MAX_LEDS * SPLINE_MAX_COEFFS + SPLINE_MAX_COEFFS;

#[derive(Clone, Copy)]
struct Layout {
    n: usize,
    active: [bool; NP],
}

/// Which samples a pass visits (by frame block, see [`HOLDOUT_BLOCK`]).
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Subset {
    All,
    Train,
    Held,
}

impl Subset {
    fn keeps(self, frame: u32) -> bool {
        let held = (frame / HOLDOUT_BLOCK) % HOLDOUT_EVERY == HOLDOUT_EVERY - 1;
        match self {
            Subset::All => true,
            Subset::Train => !held,
            Subset::Held => held,
        }
    }
}

impl Layout {
    fn led(i: usize) -> usize {
        4 * i
    }
    fn pd_pos(j: usize) -> Option<usize> {
        // B -> 12, 13; C -> 14, 15
        if j == 0 {
            None
        } else {
            Some(4 * MAX_LEDS + 2 * (j - 1))
        }
    }
    fn pd_gain(j: usize) -> Option<usize> {
        if j == 0 {
            None
        } else {
            Some(4 * MAX_LEDS + 4 + (j - 1))
        }
    }
    fn offset(j: usize, i: usize) -> usize {
        4 * MAX_LEDS + 6 + j * MAX_LEDS + i
    }
    fn pattern(i: usize, m: usize) -> usize {
        4 * MAX_LEDS + 6 + PD_COUNT * MAX_LEDS + i * SPLINE_MAX_COEFFS + m
    }
    fn response(m: usize) -> usize {
        4 * MAX_LEDS + 6 + PD_COUNT * MAX_LEDS + MAX_LEDS * SPLINE_MAX_COEFFS + m
    }
    fn is_shape(k: usize) -> bool {
        k >= Self::pattern(0, 0)
    }
    /// Activates the coefficients of `pattern`-interval splines for every used LED and of a
    /// `response`-interval response spline.
    fn set_orders(&mut self, pattern: usize, response: usize) {
        let coeffs = |n: usize| if n == 0 { 0 } else { n + 3 };
        for i in 0..MAX_LEDS {
            for m in 0..SPLINE_MAX_COEFFS {
                self.active[Self::pattern(i, m)] = i < self.n && m < coeffs(pattern);
            }
        }
        for m in 0..SPLINE_MAX_COEFFS {
            self.active[Self::response(m)] = m < coeffs(response);
        }
    }
}

/// `init` with splines of these interval counts (the coefficients come from the parameter
/// vector).
fn with_orders(init: &ModelParams, pattern: usize, response: usize) -> ModelParams {
    let mut p = *init;
    for led in p.leds.iter_mut() {
        led.pattern.intervals = pattern as u8;
    }
    p.pd_response.intervals = response as u8;
    p
}

/// Zeroes the coefficients of the LED patterns (`pattern`) and / or of the response.
fn clear_shape(v: &mut [f64; NP], pattern: bool, response: bool) {
    for m in 0..SPLINE_MAX_COEFFS {
        if pattern {
            for i in 0..MAX_LEDS {
                v[Layout::pattern(i, m)] = 0.0;
            }
        }
        if response {
            v[Layout::response(m)] = 0.0;
        }
    }
}

pub(super) fn pack(p: &ModelParams) -> [f64; NP] {
    let mut v = [0.0f64; NP];
    for i in 0..MAX_LEDS {
        let l = &p.leds[i];
        v[Layout::led(i)] = libm::log(f64::from(l.gamma_v_m2.max(1e-9)));
        v[Layout::led(i) + 1] = width_curvature(f64::from(l.sigma_rad));
        v[Layout::led(i) + 2] = f64::from(l.axis_xy[0]);
        v[Layout::led(i) + 3] = f64::from(l.axis_xy[1]);
    }
    for j in 1..PD_COUNT {
        if let Some(k) = Layout::pd_pos(j) {
            v[k] = f64::from(p.pd_body_m[j][0]);
            v[k + 1] = f64::from(p.pd_body_m[j][1]);
        }
        if let Some(k) = Layout::pd_gain(j) {
            v[k] = libm::log(f64::from(p.pd_gain[j].max(1e-9)) / f64::from(p.pd_gain[0].max(1e-9)));
        }
    }
    for j in 0..PD_COUNT {
        for i in 0..MAX_LEDS {
            v[Layout::offset(j, i)] = f64::from(p.offset_v[j][i]);
        }
    }
    for i in 0..MAX_LEDS {
        for m in 0..SPLINE_MAX_COEFFS {
            v[Layout::pattern(i, m)] = f64::from(p.leds[i].pattern.coefficients[m]);
        }
    }
    for m in 0..SPLINE_MAX_COEFFS {
        v[Layout::response(m)] = f64::from(p.pd_response.coefficients[m]);
    }
    v
}

fn unpack(v: &[f64; NP], base: &ModelParams) -> ModelParams {
    let mut p = *base;
    for i in 0..MAX_LEDS {
        p.leds[i].gamma_v_m2 = libm::exp(v[Layout::led(i)]) as f32;
        p.leds[i].sigma_rad = width_of_curvature(v[Layout::led(i) + 1]) as f32;
        p.leds[i].axis_xy = [v[Layout::led(i) + 2] as f32, v[Layout::led(i) + 3] as f32];
    }
    p.pd_gain[0] = 1.0;
    for j in 1..PD_COUNT {
        if let Some(k) = Layout::pd_pos(j) {
            p.pd_body_m[j][0] = v[k] as f32;
            p.pd_body_m[j][1] = v[k + 1] as f32;
        }
        if let Some(k) = Layout::pd_gain(j) {
            p.pd_gain[j] = libm::exp(v[k]) as f32;
        }
    }
    for j in 0..PD_COUNT {
        for i in 0..MAX_LEDS {
            p.offset_v[j][i] = v[Layout::offset(j, i)] as f32;
        }
    }
    for i in 0..MAX_LEDS {
        for m in 0..SPLINE_MAX_COEFFS {
            p.leds[i].pattern.coefficients[m] = v[Layout::pattern(i, m)] as f32;
        }
    }
    for m in 0..SPLINE_MAX_COEFFS {
        p.pd_response.coefficients[m] = v[Layout::response(m)] as f32;
    }
    p
}

/// The fit's width parameter: the Gaussian's curvature `k = 1 / (2 sigma²)` in `ln V`, in which
/// `ln V` is linear like in the gains and the spline coefficients. In `sigma` the fit was
/// ill-conditioned: the width and the pattern spline trade off, and once `sigma` ran wide its
/// derivative vanished and the fit could not bring it back.
fn width_curvature(sigma: f64) -> f64 {
    0.5 / (sigma * sigma).max(1e-12)
}

/// [`width_curvature`]'s inverse.
fn width_of_curvature(k: f64) -> f64 {
    libm::sqrt(0.5 / k.max(1e-12))
}

/// Sample geometry precomputed in f64.
#[derive(Default, Clone, Copy)]
pub(super) struct Geo {
    pub(super) pos: [f64; 3],
    pub(super) r: [[f64; 3]; 3],
    pub(super) normal: [f64; 3],
}

fn geo(s: &ModelSample) -> Geo {
    let q = [
        f64::from(s.q_wxyz[0]),
        f64::from(s.q_wxyz[1]),
        f64::from(s.q_wxyz[2]),
        f64::from(s.q_wxyz[3]),
    ];
    let n = libm::sqrt(q.iter().map(|v| v * v).sum::<f64>()).max(1e-12);
    let r = rotation([q[0] / n, q[1] / n, q[2] / n, q[3] / n]);
    Geo {
        pos: [
            f64::from(s.position_m[0]),
            f64::from(s.position_m[1]),
            f64::from(s.position_m[2]),
        ],
        normal: [r[0][2], r[1][2], r[2][2]],
        r,
    }
}

/// The geometry of a group's samples ([`for_each_group`]: at most one per LED).
fn group_geos(group: &[ModelSample]) -> [Geo; MAX_LEDS] {
    let mut geos = [Geo::default(); MAX_LEDS];
    for (g, smp) in geos.iter_mut().zip(group) {
        *g = geo(smp);
    }
    geos
}

/// Photodiode j's position in the world frame for parameter vector `v`.
fn pd_world(v: &[f64; NP], base: &ModelParams, g: &Geo, j: usize) -> [f64; 3] {
    let b = match Layout::pd_pos(j) {
        Some(k) => [v[k], v[k + 1], f64::from(base.pd_body_m[j][2])],
        None => [
            f64::from(base.pd_body_m[0][0]),
            f64::from(base.pd_body_m[0][1]),
            f64::from(base.pd_body_m[0][2]),
        ],
    };
    let lever = rotate(&g.r, b);
    [
        g.pos[0] + lever[0],
        g.pos[1] + lever[1],
        g.pos[2] + lever[2],
    ]
}

/// LED i's off-axis angle and photodiode j's incidence angle (rad) for parameter vector `v`.
fn angles(v: &[f64; NP], base: &ModelParams, g: &Geo, j: usize, i: usize) -> (f64, f64) {
    let pd = pd_world(v, base, g, j);
    let lp = base.leds[i].position_m;
    let d = [
        pd[0] - f64::from(lp[0]),
        pd[1] - f64::from(lp[1]),
        pd[2] - f64::from(lp[2]),
    ];
    let dd = libm::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).max(1e-12);
    let k0 = Layout::led(i);
    let axis = axis_from_xy(v[k0 + 2], v[k0 + 3]);
    let cos = |a: [f64; 3]| ((a[0] * d[0] + a[1] * d[1] + a[2] * d[2]) / dd).clamp(-1.0, 1.0);
    let n = g.normal;
    (
        libm::acos(cos(axis)),
        libm::acos(cos([-n[0], -n[1], -n[2]])),
    )
}

/// Predicted amplitude (with offset) of channel (j, i) for parameter vector `v`.
pub(super) fn predict(
    v: &[f64; NP],
    base: &ModelParams,
    g: &Geo,
    j: usize,
    i: usize,
) -> Option<f64> {
    let pd = pd_world(v, base, g, j);
    let led = &base.leds[i];
    let lp = [
        f64::from(led.position_m[0]),
        f64::from(led.position_m[1]),
        f64::from(led.position_m[2]),
    ];
    let k0 = Layout::led(i);
    let axis = axis_from_xy(v[k0 + 2], v[k0 + 3]);
    // A step to a pattern that does not fall off the axis loses the LED's channels, so the
    // fit's steps keep `k` positive.
    let k = v[k0 + 1];
    if !(k > 0.0) {
        return None;
    }
    let ln_gain = v[k0] + Layout::pd_gain(j).map_or(0.0, |kk| v[kk]);
    let mut shape = Shape::<f64>::none();
    shape.pattern.0 = base.leds[i].pattern.used_intervals();
    shape.response.0 = base.pd_response.used_intervals();
    for m in 0..SPLINE_MAX_COEFFS {
        shape.pattern.1[m] = v[Layout::pattern(i, m)];
        shape.response.1[m] = v[Layout::response(m)];
    }
    let l = ln_amplitude(lp, axis, ln_gain, k, &shape, pd, g.normal)?;
    Some(libm::exp(l) + v[Layout::offset(j, i)])
}

/// Most parameters one channel depends on.
const RELEVANT_MAX: usize = 8 + 2 * SPLINE_MAX_COEFFS;

fn relevant(lay: &Layout, j: usize, i: usize, out: &mut [usize; RELEVANT_MAX]) -> usize {
    let mut n = 0;
    let mut push = |k: usize, n: &mut usize| {
        if lay.active[k] {
            out[*n] = k;
            *n += 1;
        }
    };
    for d in 0..4 {
        push(Layout::led(i) + d, &mut n);
    }
    if let Some(k) = Layout::pd_pos(j) {
        push(k, &mut n);
        push(k + 1, &mut n);
    }
    if let Some(k) = Layout::pd_gain(j) {
        push(k, &mut n);
    }
    push(Layout::offset(j, i), &mut n);
    for m in 0..SPLINE_MAX_COEFFS {
        push(Layout::pattern(i, m), &mut n);
        push(Layout::response(m), &mut n);
    }
    n
}

struct Pass {
    cost: f64,
    used: u32,
    rejected: u32,
    /// Σ (group common log gain × group size), for the absolute scale.
    scale_sum: f64,
    scale_n: f64,
}

pub(super) struct Noise {
    rel2: f64,
    abs2: f64,
    cutoff: f64,
}

impl Noise {
    /// A noise law `rel² + abs² / V²` and outlier cutoff (normalised residual).
    #[cfg(test)]
    pub(super) fn new(rel2: f64, abs2: f64, cutoff: f64) -> Self {
        Noise { rel2, abs2, cutoff }
    }

    fn weight(&self, vm: f64) -> f64 {
        1.0 / libm::sqrt(self.rel2 + self.abs2 / (vm * vm))
    }
}

fn usable(vm: f32, o: &FitOptions) -> bool {
    vm.is_finite() && vm > o.min_amplitude_v && vm < o.saturation_v
}

/// Weighted residual `w (ln V_meas - ln V_pred)` or `None` when unusable / outlier.
fn residual(
    v: &[f64; NP],
    base: &ModelParams,
    g: &Geo,
    vm: f64,
    j: usize,
    i: usize,
    noise: &Noise,
) -> Option<f64> {
    let pv = predict(v, base, g, j, i)?;
    if !(pv > 1e-9) {
        return None;
    }
    let r = noise.weight(vm) * (libm::log(vm) - libm::log(pv));
    if r.is_finite() { Some(r) } else { None }
}

/// Most channel samples one profiling group holds (3 per LED and photodiode).
pub(super) const GROUP_MAX: usize = 2 * PD_COUNT * MAX_LEDS;

/// One usable channel of a group: unweighted log residual (after the group's common gain),
/// weight, and where it came from.
#[derive(Clone, Copy, Default)]
pub(super) struct Entry {
    pub(super) r: f64,
    w: f64,
    pub(super) vm: f64,
    pub(super) s: usize,
    pub(super) j: usize,
    pub(super) i: usize,
}

/// The entries of one group (consecutive samples of one frame). With `o.profile_common_gain`
/// the group's common log gain `c* = Σ w² r / Σ w²` is removed from every residual (twice: the
/// second time without the channels the first pass flagged as outliers). Returns the entries,
/// their count, `c*` and the number rejected.
#[allow(clippy::too_many_arguments)]
fn group_entries(
    v: &[f64; NP],
    base: &ModelParams,
    n: usize,
    group: &[ModelSample],
    geos: &[Geo],
    o: &FitOptions,
    noise: &Noise,
    out: &mut [Entry; GROUP_MAX],
) -> (usize, f64, u32) {
    let unit = Noise {
        rel2: 1.0,
        abs2: 0.0,
        cutoff: f64::INFINITY,
    };
    let mut k = 0;
    let mut rejected = 0;
    for (si, smp) in group.iter().enumerate() {
        for j in 0..PD_COUNT {
            for i in 0..n {
                let vm = smp.amplitude_v[j][i];
                if vm.is_nan() {
                    continue;
                }
                if !usable(vm, o) || k >= GROUP_MAX {
                    rejected += 1;
                    continue;
                }
                let vm = f64::from(vm);
                let Some(r) = residual(v, base, &geos[si], vm, j, i, &unit) else {
                    rejected += 1;
                    continue;
                };
                out[k] = Entry {
                    r,
                    w: noise.weight(vm),
                    vm,
                    s: si,
                    j,
                    i,
                };
                k += 1;
            }
        }
    }
    let mut c = 0.0;
    if o.profile_common_gain {
        let mean = |e: &[Entry]| {
            let (mut a, mut b) = (0.0, 0.0);
            for x in e {
                a += x.w * x.w * x.r;
                b += x.w * x.w;
            }
            if b > 0.0 { a / b } else { 0.0 }
        };
        c = mean(&out[..k]);
        // Drop outliers relative to the first estimate, then re-estimate.
        let mut m = 0;
        for t in 0..k {
            if (out[t].w * (out[t].r - c)).abs() <= noise.cutoff {
                out[m] = out[t];
                m += 1;
            } else {
                rejected += 1;
            }
        }
        k = m;
        if k < 2 {
            return (0, 0.0, rejected + k as u32);
        }
        c = mean(&out[..k]);
        for e in out[..k].iter_mut() {
            e.r -= c;
        }
    } else {
        let mut m = 0;
        for t in 0..k {
            if (out[t].w * out[t].r).abs() <= noise.cutoff {
                out[m] = out[t];
                m += 1;
            } else {
                rejected += 1;
            }
        }
        k = m;
    }
    (k, c, rejected)
}

/// Visits the sample groups: runs of consecutive samples with the same `frame` when profiling
/// the common gain, single samples otherwise.
fn for_each_group(
    samples: &[ModelSample],
    o: &FitOptions,
    sub: Subset,
    mut f: impl FnMut(&[ModelSample]),
) {
    let mut a = 0;
    while a < samples.len() {
        let mut b = a + 1;
        if o.profile_common_gain {
            while b < samples.len() && samples[b].frame == samples[a].frame && b - a < MAX_LEDS {
                b += 1;
            }
        }
        if sub.keeps(samples[a].frame) {
            f(&samples[a..b]);
        }
        a = b;
    }
}

#[allow(clippy::too_many_arguments)]
fn accumulate(
    v: &[f64; NP],
    base: &ModelParams,
    lay: &Layout,
    samples: &[ModelSample],
    o: &FitOptions,
    noise: &Noise,
    sub: Subset,
    jtj: Option<(&mut [[f64; NP]; NP], &mut [f64; NP])>,
) -> Pass {
    let mut pass = Pass {
        cost: 0.0,
        used: 0,
        rejected: 0,
        scale_sum: 0.0,
        scale_n: 0.0,
    };
    let mut normal = jtj;
    let unit = Noise {
        rel2: 1.0,
        abs2: 0.0,
        cutoff: f64::INFINITY,
    };
    let mut entries = [Entry::default(); GROUP_MAX];
    for_each_group(samples, o, sub, |group| {
        let geos = group_geos(group);
        let (k, c, rej) = group_entries(v, base, lay.n, group, &geos, o, noise, &mut entries);
        pass.rejected += rej;
        if k == 0 {
            return;
        }
        pass.scale_sum += c * k as f64;
        pass.scale_n += k as f64;
        for e in &entries[..k] {
            let rw = e.w * e.r;
            pass.cost += rw * rw;
            pass.used += 1;
        }
        let Some((a, b)) = normal.as_mut() else {
            return;
        };
        // Dense Jacobian rows of the unweighted residuals, then the profiled weighted rows.
        let mut jr = [[0.0f64; NP]; GROUP_MAX];
        let mut wmean = [0.0f64; NP];
        let mut w2 = 0.0;
        for (t, e) in entries[..k].iter().enumerate() {
            let g = &geos[e.s];
            let mut idx = [0usize; RELEVANT_MAX];
            let n = relevant(lay, e.j, e.i, &mut idx);
            for &kk in &idx[..n] {
                let h = 1e-6 * (1.0 + v[kk].abs());
                let mut vp = *v;
                vp[kk] += h;
                let mut vn = *v;
                vn[kk] -= h;
                let r0 = e.r;
                let rp = residual(&vp, base, g, e.vm, e.j, e.i, &unit).unwrap_or(r0);
                let rn = residual(&vn, base, g, e.vm, e.j, e.i, &unit).unwrap_or(r0);
                jr[t][kk] = (rp - rn) / (2.0 * h);
            }
            if o.profile_common_gain {
                for kk in 0..NP {
                    wmean[kk] += e.w * e.w * jr[t][kk];
                }
                w2 += e.w * e.w;
            }
        }
        if w2 > 0.0 {
            for m in wmean.iter_mut() {
                *m /= w2;
            }
        }
        for (t, e) in entries[..k].iter().enumerate() {
            let mut row = [0.0f64; NP];
            let mut nz = [0usize; NP];
            let mut cnt = 0;
            for kk in 0..NP {
                let d = e.w * (jr[t][kk] - wmean[kk]);
                if d != 0.0 {
                    row[kk] = d;
                    nz[cnt] = kk;
                    cnt += 1;
                }
            }
            let rw = e.w * e.r;
            for &p in &nz[..cnt] {
                b[p] += row[p] * rw;
                for &q in &nz[..cnt] {
                    a[p][q] += row[p] * row[q];
                }
            }
        }
    });
    // The shape terms' ridge prior: pseudo-residuals sqrt(RIDGE) v_k.
    for k in 0..NP {
        if lay.active[k] && Layout::is_shape(k) {
            pass.cost += RIDGE * v[k] * v[k];
            if let Some((a, b)) = normal.as_mut() {
                a[k][k] += RIDGE;
                b[k] += RIDGE * v[k];
            }
        }
    }
    pass
}

/// One Levenberg–Marquardt pass to convergence. Returns the iterations run.
fn lm(
    v: &mut [f64; NP],
    base: &ModelParams,
    lay: &Layout,
    samples: &[ModelSample],
    o: &FitOptions,
    noise: &Noise,
    sub: Subset,
) -> Result<u32, ModelFitError> {
    let mut lambda = 1e-3;
    let mut a = [[0.0f64; NP]; NP];
    let mut b = [0.0f64; NP];
    let mut cur = accumulate(v, base, lay, samples, o, noise, sub, Some((&mut a, &mut b)));
    let mut it = 0;
    while it < o.max_iterations {
        it += 1;
        let mut aa = a;
        let mut bb = [0.0f64; NP];
        let mut any_singular = false;
        for k in 0..NP {
            if lay.active[k] {
                if !(a[k][k] > 0.0) {
                    any_singular = true;
                }
                aa[k][k] = a[k][k] * (1.0 + lambda) + 1e-12;
                bb[k] = -b[k];
            } else {
                for t in 0..NP {
                    aa[k][t] = 0.0;
                    aa[t][k] = 0.0;
                }
                aa[k][k] = 1.0;
            }
        }
        if any_singular {
            return Err(ModelFitError::Singular);
        }
        let Some(step) = crate::linalg::solve_spd(&aa, &bb, 0.0) else {
            return Err(ModelFitError::Singular);
        };
        let mut trial = *v;
        for k in 0..NP {
            trial[k] += step[k];
        }
        let t = accumulate(&trial, base, lay, samples, o, noise, sub, None);
        // Compare on the same sample set size: a step that loses channels is not an improvement.
        if t.used >= cur.used && t.cost < cur.cost {
            let rel = (cur.cost - t.cost) / cur.cost.max(1e-30);
            *v = trial;
            lambda = (lambda * 0.3).max(1e-9);
            a = [[0.0; NP]; NP];
            b = [0.0; NP];
            cur = accumulate(v, base, lay, samples, o, noise, sub, Some((&mut a, &mut b)));
            if rel < 1e-10 {
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e10 {
                break;
            }
        }
    }
    if v.iter().all(|x| x.is_finite()) {
        Ok(it)
    } else {
        Err(ModelFitError::Diverged)
    }
}

/// Re-estimates `var(ln V) = rel² + abs² / V²` from the unweighted residuals (linear least
/// squares in `1 / V²`).
#[allow(clippy::too_many_arguments)]
fn estimate_noise(
    v: &[f64; NP],
    base: &ModelParams,
    n: usize,
    samples: &[ModelSample],
    o: &FitOptions,
    cutoff_sigma: f64,
    prior: (f64, f64),
    sub: Subset,
) -> (f64, f64) {
    let unit = Noise {
        rel2: 1.0,
        abs2: 0.0,
        cutoff: f64::INFINITY,
    };
    let (mut s1, mut sx, mut sxx, mut sy, mut sxy) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
    let nz = Noise {
        rel2: prior.0,
        abs2: prior.1,
        cutoff: cutoff_sigma,
    };
    let mut entries = [Entry::default(); GROUP_MAX];
    let _ = &unit;
    for_each_group(samples, o, sub, |group| {
        let geos = group_geos(group);
        let (k, _, _) = group_entries(v, base, n, group, &geos, o, &nz, &mut entries);
        // Removing the group's mean takes one degree of freedom from its k residuals.
        let dof = if o.profile_common_gain && k > 1 {
            k as f64 / (k as f64 - 1.0)
        } else {
            1.0
        };
        for e in &entries[..k] {
            let x = 1.0 / (e.vm * e.vm);
            // Weighted least squares: var(r²) ∝ (E r²)², so weight by the prior variance⁻².
            let ev = prior.0 + prior.1 * x;
            let wt = 1.0 / (ev * ev);
            let y = e.r * e.r * dof;
            s1 += wt;
            sx += wt * x;
            sxx += wt * x * x;
            sy += wt * y;
            sxy += wt * x * y;
        }
    });
    let det = s1 * sxx - sx * sx;
    let (mut a, mut b) = if det.abs() > 1e-30 {
        ((sy * sxx - sx * sxy) / det, (s1 * sxy - sx * sy) / det)
    } else {
        (sy / s1.max(1.0), 0.0)
    };
    if b < 0.0 {
        b = 0.0;
        a = sy / s1.max(1.0);
    }
    if a < 0.0 {
        a = 0.0;
        b = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    }
    (a.max(1e-10), b.max(0.0))
}

/// The fit proper on `sub`: a pass under a nominal noise model, then two passes each after
/// re-estimating the noise from the residuals, with outliers cut. Returns the final noise model
/// and the iterations run.
fn fit_passes(
    v: &mut [f64; NP],
    init: &ModelParams,
    lay: &Layout,
    samples: &[ModelSample],
    o: &FitOptions,
    sub: Subset,
) -> Result<(Noise, u32), ModelFitError> {
    let mut noise = Noise {
        rel2: 0.01 * 0.01,
        abs2: 0.003 * 0.003,
        cutoff: f64::INFINITY,
    };
    let mut iterations = lm(v, init, lay, samples, o, &noise, sub)?;
    for _ in 0..2 {
        // Iteratively reweighted; gross outliers (occlusions during calibration) are cut at
        // `outlier_sigma` of the current noise model.
        let mut nm = (noise.rel2, noise.abs2);
        for _ in 0..4 {
            nm = estimate_noise(v, init, lay.n, samples, o, 2.0 * o.outlier_sigma, nm, sub);
        }
        let (rel2, abs2) = nm;
        noise = Noise {
            rel2,
            abs2,
            cutoff: o.outlier_sigma,
        };
        iterations += lm(v, init, lay, samples, o, &noise, sub)?;
    }
    Ok((noise, iterations))
}

/// Held-out cost of parameters `v`: the squared normalised residuals of the held-out frames, an
/// outlier counted at the cutoff (so that rejecting a channel is no gain).
fn held_out_cost(
    v: &[f64; NP],
    init: &ModelParams,
    n: usize,
    samples: &[ModelSample],
    o: &FitOptions,
    noise: &Noise,
) -> f64 {
    let mut cost = 0.0;
    visit_inlier_groups(
        v,
        init,
        n,
        samples,
        o,
        noise,
        Subset::Held,
        &mut |_, _, entries, rej| {
            for e in entries {
                cost += (e.w * e.r) * (e.w * e.r);
            }
            cost += f64::from(rej) * noise.cutoff * noise.cutoff;
        },
    );
    cost
}

/// Rewrites the spline whose coefficients sit at `at(0..)` from `from` to `to` intervals
/// without changing it: `to = 2 from` by the uniform cubic B-spline's subdivision rule (a
/// midpoint between two coefficients, `(c0 + 6 c1 + c2) / 8` at each old one); from zero
/// intervals, the zero spline.
fn refine(v: &mut [f64; NP], from: usize, to: usize, at: impl Fn(usize) -> usize) {
    let mut c = [0.0f64; SPLINE_MAX_COEFFS];
    if from > 0 && to == 2 * from {
        let old: [f64; SPLINE_MAX_COEFFS] = core::array::from_fn(|m| v[at(m)]);
        for (j, cj) in c.iter_mut().enumerate().take(to + 3) {
            let k = j / 2;
            *cj = if j % 2 == 0 {
                0.5 * (old[k] + old[k + 1])
            } else {
                // j = 2k' - 1 with k' = k + 1.
                (old[k] + 6.0 * old[k + 1] + old[k + 2]) / 8.0
            };
        }
    }
    for (m, cm) in c.iter().enumerate() {
        v[at(m)] = *cm;
    }
}

/// Chooses the spline intervals on held-out frames: fits eq. 1 on the training frames, then
/// moves one rung up [`INTERVAL_LADDER`] at a time — for every LED's pattern or for the
/// response, whichever lowers the held-out cost more — to the top of the ladder, and keeps the
/// simplest model whose held-out cost no richer one beats clearly. Climbing on past a rung
/// that does not pay matters: a sharp knee in a pattern gains little from 4 intervals and much
/// from 8, so stopping at the first rung without a gain left its structure in the residuals.
/// Leaves `v` at the chosen model's training fit (the final fit's starting point).
fn select_orders(
    v: &mut [f64; NP],
    init: &ModelParams,
    lay: &mut Layout,
    samples: &[ModelSample],
    o: &FitOptions,
) -> Result<(usize, usize), ModelFitError> {
    lay.set_orders(0, 0);
    let base = with_orders(init, 0, 0);
    let (noise, _) = fit_passes(v, &base, lay, samples, o, Subset::Train)?;
    // The held-out cost is weighed by the noise measured from frame pairs (independent of the
    // model, so every candidate is judged on one scale that a model error does not inflate).
    let (law, _) = measure_noise(v, &base, lay.n, samples, o, &noise);
    let (rel2, abs2) = law.solve();
    let judge_noise = Noise {
        rel2: rel2.max(1e-10),
        abs2,
        cutoff: o.outlier_sigma,
    };
    let mut best = held_out_cost(v, &base, lay.n, samples, o, &judge_noise);
    // Rungs of the ladder: `rung` and `cur` where the climb is, `kept` and `v` the best so far.
    let mut rung = (0usize, 0usize);
    let mut kept = rung;
    let mut cur = *v;
    loop {
        let mut round: Option<(f64, (usize, usize), [f64; NP])> = None;
        for cand in [(rung.0 + 1, rung.1), (rung.0, rung.1 + 1)] {
            if cand.0 >= INTERVAL_LADDER.len() || cand.1 >= INTERVAL_LADDER.len() {
                continue;
            }
            let (np, nr) = (INTERVAL_LADDER[cand.0], INTERVAL_LADDER[cand.1]);
            let mut trial = cur;
            // The finer spline starts as the coarser one, exactly (knot insertion).
            if cand.0 != rung.0 {
                for i in 0..MAX_LEDS {
                    refine(&mut trial, INTERVAL_LADDER[rung.0], np, |m| {
                        Layout::pattern(i, m)
                    });
                }
            }
            if cand.1 != rung.1 {
                refine(&mut trial, INTERVAL_LADDER[rung.1], nr, Layout::response);
            }
            lay.set_orders(np, nr);
            let base = with_orders(init, np, nr);
            // One pass under the eq. 1 fit's noise model: the orders compare on one scale.
            if lm(&mut trial, &base, lay, samples, o, &noise, Subset::Train).is_err() {
                continue;
            }
            let c = held_out_cost(&trial, &base, lay.n, samples, o, &judge_noise);

            if c.is_finite() && round.as_ref().is_none_or(|r| c < r.0) {
                round = Some((c, cand, trial));
            }
        }
        let Some((c, cand, trial)) = round else {
            break;
        };
        if best - c > VALIDATION_GAIN * best + VALIDATION_GAIN_MIN {
            best = c;
            kept = cand;
            *v = trial;
        }
        rung = cand;
        cur = trial;
    }
    let orders = (INTERVAL_LADDER[kept.0], INTERVAL_LADDER[kept.1]);
    lay.set_orders(orders.0, orders.1);
    Ok(orders)
}

/// A visitor of [`visit_inlier_groups`]: a group's samples, their geometry, the inlier entries
/// and the number of channels rejected.
pub(super) type InlierGroupVisitor<'a> =
    dyn FnMut(&[ModelSample], &[Geo; MAX_LEDS], &[Entry], u32) + 'a;

/// Visits the groups of `sub` ([`for_each_group`]) with their samples' geometry, the inlier
/// entries of the fit `v` ([`group_entries`]) and the number of channels rejected.
#[allow(clippy::too_many_arguments)]
pub(super) fn visit_inlier_groups(
    v: &[f64; NP],
    init: &ModelParams,
    n: usize,
    samples: &[ModelSample],
    o: &FitOptions,
    noise: &Noise,
    sub: Subset,
    f: &mut InlierGroupVisitor<'_>,
) {
    let mut entries = [Entry::default(); GROUP_MAX];
    for_each_group(samples, o, sub, |group| {
        let geos = group_geos(group);
        let (k, _, rejected) = group_entries(v, init, n, group, &geos, o, noise, &mut entries);
        f(group, &geos, &entries[..k], rejected);
    });
}

/// Visits the inliers of the fit `v` with their residual scaled for the degree of freedom their
/// frame's common gain took.
fn visit_inliers(
    v: &[f64; NP],
    init: &ModelParams,
    n: usize,
    samples: &[ModelSample],
    o: &FitOptions,
    noise: &Noise,
    f: &mut dyn FnMut(&ModelSample, &Geo, &Entry, f64),
) {
    visit_inlier_groups(
        v,
        init,
        n,
        samples,
        o,
        noise,
        Subset::All,
        &mut |group, geos, entries, _| {
            let k = entries.len();
            let scale = if o.profile_common_gain && k > 1 {
                libm::sqrt(k as f64 / (k as f64 - 1.0))
            } else {
                1.0
            };
            for e in entries {
                f(&group[e.s], &geos[e.s], e, e.r * scale);
            }
        },
    );
}

/// The noise law measured from pairs of consecutive samples of one channel (static pairs when
/// there are [`MIN_STATIC_PAIRS`] of them, else every pair), weighted by the fit's noise law.
fn measure_noise(
    v: &[f64; NP],
    init: &ModelParams,
    n: usize,
    samples: &[ModelSample],
    o: &FitOptions,
    noise: &Noise,
) -> (NoiseLaw, NoiseSource) {
    let visit = |f: &mut dyn FnMut(&ModelSample, &Geo, &Entry, f64)| {
        visit_inliers(v, init, n, samples, o, noise, f)
    };
    // The noise law from consecutive pairs, weighted by the fit's noise law.
    let (mut still, mut moving) = (NoiseLaw::default(), NoiseLaw::default());
    let mut last: [[Option<(ModelSample, f64, f64)>; MAX_LEDS]; PD_COUNT] =
        [[None; MAX_LEDS]; PD_COUNT];
    visit(&mut |smp, _, e, r| {
        let prev = last[e.j][e.i].replace((*smp, r, e.vm));
        let Some((p, rp, vp)) = prev else {
            return;
        };
        // Consecutive: within two sample strides of frames (an occluded sample breaks a run).
        if smp.frame <= p.frame || smp.frame - p.frame > 4 {
            return;
        }
        let x = 0.5 * (1.0 / (e.vm * e.vm) + 1.0 / (vp * vp));
        let ev = noise.rel2 + noise.abs2 * x;
        let y = 0.5 * (r - rp) * (r - rp);
        let law = if smp.still && p.still {
            &mut still
        } else {
            &mut moving
        };
        law.add(x, y, 1.0 / (ev * ev));
    });
    if still.n >= MIN_STATIC_PAIRS {
        return (still, NoiseSource::StaticDwells);
    }
    // The static pairs measure the same noise.
    moving.merge(&still);
    let source = if moving.n >= MIN_STATIC_PAIRS {
        NoiseSource::FrameDifferences
    } else {
        NoiseSource::Unmeasured
    };
    (moving, source)
}

/// The variance of `ln V` at amplitude `vm` under the noise law `(rel², abs²)`.
pub(super) fn variance_ln(law: (f64, f64), vm: f64) -> f64 {
    (law.0 + law.1 / (vm * vm)).max(1e-12)
}

/// The verdict on fitted parameters `v` ([`super::verdict`]): the noise measured from pairs of
/// consecutive samples of one channel (static ones when there are enough), then the inliers'
/// residuals against it, overall and in angle bins.
fn judge_fit(
    v: &[f64; NP],
    init: &ModelParams,
    n: usize,
    samples: &[ModelSample],
    o: &FitOptions,
    noise: &Noise,
    orders: (usize, usize),
) -> ModelVerdict {
    let visit = |f: &mut dyn FnMut(&ModelSample, &Geo, &Entry, f64)| {
        visit_inliers(v, init, n, samples, o, noise, f)
    };
    let (law, source) = measure_noise(v, init, n, samples, o, noise);
    let measured = law.solve();
    // Pass 2: residuals against the measured noise.
    let mut bins = Bins::new();
    visit(&mut |_, g, e, r| {
        let var = variance_ln(measured, e.vm);
        let (theta, phi) = angles(v, init, g, e.j, e.i);
        bins.add(e.i, theta, phi, r, var);
    });
    let bias = super::pose_bias::pose_bias(v, init, n, samples, o, noise, measured);
    judge(measured, source, law.n, &bins, orders, bias)
}

/// Adds to every channel of each photodiode the one common offset that best fits the
/// residuals of `v` (weighted least squares of `r = d / V`, linearised, repeated once for its
/// curvature): what the estimator's per-photodiode offset state learns in a run.
fn relearn_pd_offsets(
    v: &mut [f64; NP],
    init: &ModelParams,
    n: usize,
    samples: &[ModelSample],
    o: &FitOptions,
    noise: &Noise,
) {
    for _ in 0..2 {
        let mut num = [0.0f64; PD_COUNT];
        let mut den = [0.0f64; PD_COUNT];
        visit_inliers(v, init, n, samples, o, noise, &mut |_, _, e, _| {
            // ln(V_meas) - ln(V_pred + d) = r - d / V_pred, V_pred ~ V_meas.
            let x = e.w * e.w / e.vm;
            num[e.j] += x * e.r;
            den[e.j] += x / e.vm;
        });
        for j in 0..PD_COUNT {
            if den[j] > 0.0 {
                let d = num[j] / den[j];
                for i in 0..n {
                    v[Layout::offset(j, i)] += d;
                }
            }
        }
    }
}

/// Fits the physical model to calibration samples, starting from `init` (the nominal geometry).
///
/// With [`ShapeOrders::Validate`], when the validated orders leave structure versus angle in
/// the residuals (the verdict's [`VerdictReason::StructureVersusAngle`](super::verdict::VerdictReason)),
/// the richer pattern orders of [`INTERVAL_LADDER`] are fitted afresh in turn and the first the
/// verdict passes is kept: a held-out cost summed over all angles can miss a knee that a few
/// degrees' bin shows; when none does, the simpler orders are fitted afresh too. Residuals above
/// the noise at validated orders get the other orders ([`retry_other_orders`]). The richer fit
/// is judged on its own data like any other; with at most `SPLINE_MAX_COEFFS` coefficients per
/// LED against thousands of samples, what it absorbs of the noise is far below the verdict's
/// limits.
pub fn fit_model(
    samples: &[ModelSample],
    init: &ModelParams,
    o: &FitOptions,
) -> Result<ModelCalibration, ModelFitError> {
    let cal = fit_model_at(samples, init, o)?;
    if !matches!(o.shape_orders, ShapeOrders::Validate) {
        return Ok(cal);
    }
    Ok(retry_other_orders(
        cal,
        |c| c.verdict,
        |pattern, response| {
            let richer = FitOptions {
                shape_orders: ShapeOrders::Fixed(pattern, response),
                ..*o
            };
            fit_model_at(samples, init, &richer).ok()
        },
    ))
}

/// [`fit_model`]'s retry, fitting other orders afresh with `fit_at` and keeping the first the
/// verdict passes (otherwise `first` stands):
/// - when `first`'s verdict finds structure versus angle: each richer pattern order of
///   [`INTERVAL_LADDER`], the response order kept, then the simpler ones from the simplest,
///   then every order without a response correction;
/// - when its residuals are above the noise although a shape correction was chosen: every
///   other order with a pattern correction, from the simplest, the response order kept and
///   then without a response correction. Validation judges each order by a training fit; the
///   final fit at the chosen orders can still end in a trap the others avoid
///   (`docs/design-notes.md`, "3 m at 0.5 m/s", and "The width as a curvature").
fn retry_other_orders<C>(
    first: C,
    verdict_of: impl Fn(&C) -> Option<ModelVerdict>,
    mut fit_at: impl FnMut(u8, u8) -> Option<C>,
) -> C {
    use super::verdict::VerdictReason;
    let Some(v) = verdict_of(&first) else {
        return first;
    };
    let (p0, r0) = (v.pattern_intervals, v.response_intervals);
    let structure = v.reason == VerdictReason::StructureVersusAngle;
    let residuals = v.reason == VerdictReason::ResidualsAboveNoise && (p0 > 0 || r0 > 0);
    if !structure && !residuals {
        return first;
    }
    let ladder = || INTERVAL_LADDER.iter().map(|&k| k as u8).filter(|&k| k > 0);
    // Structure asks for a richer shape first; then, as for residuals above the noise, every
    // other order from the simplest (the final fit at a rich order can end in a trap that a
    // simpler one avoids).
    let richer = ladder()
        .filter(move |&k| structure && k > p0)
        .map(move |k| (k, r0));
    let simpler_or_any = ladder()
        .filter(move |&k| !structure || k < p0)
        .map(move |k| (k, r0));
    let no_response = (r0 > 0).then(ladder).into_iter().flatten().map(|k| (k, 0));
    richer
        .chain(simpler_or_any)
        .chain(no_response)
        .filter(|&orders| orders != (p0, r0))
        .filter_map(|(p, r)| fit_at(p, r))
        .find(|alt| verdict_of(alt).is_some_and(|v| v.adequate))
        .unwrap_or(first)
}

/// [`fit_model`] at the orders `o` gives or validates, without the richer retries.
fn fit_model_at(
    samples: &[ModelSample],
    init: &ModelParams,
    o: &FitOptions,
) -> Result<ModelCalibration, ModelFitError> {
    let n = init.leds_used();
    let mut lay = Layout {
        n,
        active: [false; NP],
    };
    for i in 0..n {
        for d in 0..4 {
            lay.active[Layout::led(i) + d] = true;
        }
        if o.fit_offsets {
            for j in 0..PD_COUNT {
                lay.active[Layout::offset(j, i)] = true;
            }
        }
    }
    for j in 1..PD_COUNT {
        if let (true, Some(k)) = (o.fit_pd_positions, Layout::pd_pos(j)) {
            lay.active[k] = true;
            lay.active[k + 1] = true;
        }
        if let (true, Some(k)) = (o.fit_pd_gains, Layout::pd_gain(j)) {
            lay.active[k] = true;
        }
    }
    let np = lay.active.iter().filter(|a| **a).count() as u32;
    let usable_count = samples
        .iter()
        .map(|s| {
            (0..PD_COUNT)
                .map(|j| (0..n).filter(|&i| usable(s.amplitude_v[j][i], o)).count() as u32)
                .sum::<u32>()
        })
        .sum::<u32>();
    if usable_count < 2 * np + 10 {
        return Err(ModelFitError::NotEnoughSamples {
            found: usable_count,
            needed: 2 * np + 10,
        });
    }
    let mut v = pack(init);
    // The shapes are learnt afresh (an interval count is a basis of its own).
    clear_shape(&mut v, true, true);
    let (pattern, response) = match o.shape_orders {
        ShapeOrders::Fixed(l, p) => (
            usize::from(l).min(SPLINE_MAX_INTERVALS),
            usize::from(p).min(SPLINE_MAX_INTERVALS),
        ),
        ShapeOrders::Validate => select_orders(&mut v, init, &mut lay, samples, o)?,
    };
    lay.set_orders(pattern, response);
    let init = &with_orders(init, pattern, response);
    let (noise, iterations) = fit_passes(&mut v, init, &lay, samples, o, Subset::All)?;
    if o.profile_common_gain {
        // Absolute gains: the frames' common log gains average to zero over the run.
        let p = accumulate(&v, init, &lay, samples, o, &noise, Subset::All, None);
        if p.scale_n > 0.0 {
            let m = p.scale_sum / p.scale_n;
            for i in 0..n {
                v[Layout::led(i)] += m;
            }
        }
    }
    let params = unpack(&v, init);
    if params
        .leds
        .iter()
        .take(n)
        .any(|l| !(l.sigma_rad > 0.0 && l.gamma_v_m2 > 0.0))
    {
        return Err(ModelFitError::Diverged);
    }
    // Residual report per channel, unweighted (after the frame's common gain when profiled),
    // inliers of the final pass.
    let mut sum_ln = [[0.0f64; MAX_LEDS]; PD_COUNT];
    let mut sum_v = [[0.0f64; MAX_LEDS]; PD_COUNT];
    let mut cnt = [[0u32; MAX_LEDS]; PD_COUNT];
    let mut used = 0u32;
    let mut rejected = 0u32;
    visit_inlier_groups(
        &v,
        init,
        n,
        samples,
        o,
        &noise,
        Subset::All,
        &mut |_, _, entries, rej| {
            rejected += rej;
            for e in entries {
                sum_ln[e.j][e.i] += e.r * e.r;
                let dv = e.vm * (1.0 - libm::exp(-e.r));
                sum_v[e.j][e.i] += dv * dv;
                cnt[e.j][e.i] += 1;
                used += 1;
            }
        },
    );
    let mut cal = ModelCalibration::nominal(params);
    cal.noise_rel = libm::sqrt(noise.rel2) as f32;
    cal.noise_abs_v = libm::sqrt(noise.abs2) as f32;
    for j in 0..PD_COUNT {
        for i in 0..n {
            let c = f64::from(cnt[j][i].max(1));
            cal.residual_rms_ln[j][i] = libm::sqrt(sum_ln[j][i] / c) as f32;
            cal.residual_rms_v[j][i] = libm::sqrt(sum_v[j][i] / c) as f32;
        }
    }
    cal.samples_used = used;
    cal.samples_rejected = rejected;
    cal.iterations = iterations;
    // The model as the runs it serves will use it: the carried offsets, and per photodiode one
    // common offset learnt afresh (as the estimator's offset states learn each run's).
    let carried = match o.carried_offsets {
        CarriedOffsets::Fitted => params.offset_v,
        CarriedOffsets::RunInvariant => super::carried::run_invariant_offsets(&params.offset_v, n),
        CarriedOffsets::Zero => [[0.0; MAX_LEDS]; PD_COUNT],
    };
    cal.params.offset_v = carried;
    let mut vj = v;
    if o.carried_offsets != CarriedOffsets::Fitted {
        for j in 0..PD_COUNT {
            for i in 0..n {
                vj[Layout::offset(j, i)] = f64::from(carried[j][i]);
            }
        }
        relearn_pd_offsets(&mut vj, init, n, samples, o, &noise);
    }
    cal.verdict = Some(judge_fit(
        &vj,
        init,
        n,
        samples,
        o,
        &noise,
        (pattern, response),
    ));
    Ok(cal)
}

#[cfg(test)]
mod retry_tests {
    use super::super::verdict::{AngleBin, NoiseSource, VerdictReason};
    use super::*;
    use std::vec::Vec;

    /// A fit at `pattern` intervals, judged by `reason`.
    fn fit(pattern: u8, response: u8, reason: VerdictReason) -> ModelVerdict {
        ModelVerdict {
            adequate: reason == VerdictReason::Fits,
            reason,
            noise_source: NoiseSource::StaticDwells,
            noise_pairs: 1000,
            measured_noise_rel: 0.01,
            measured_noise_abs_v: 0.002,
            residual_to_noise: 1.1,
            worst_bin: AngleBin::default(),
            bins: 12,
            pattern_intervals: pattern,
            response_intervals: response,
            pose_bias: Default::default(),
        }
    }

    /// Runs the retry from `first` in a world where the pattern orders in `adequate_from` and up
    /// fit; returns the kept fit's pattern order and the orders tried.
    fn retry(first: ModelVerdict, adequate_from: u8) -> (u8, Vec<(u8, u8)>) {
        retry_where(first, |p| p >= adequate_from)
    }

    /// [`retry`] in a world where the pattern orders `fits` accepts fit.
    fn retry_where(first: ModelVerdict, fits: impl Fn(u8) -> bool) -> (u8, Vec<(u8, u8)>) {
        let mut tried = Vec::new();
        let kept = retry_other_orders(
            Some(first),
            |c| *c,
            |p, r| {
                tried.push((p, r));
                let reason = if fits(p) {
                    VerdictReason::Fits
                } else {
                    VerdictReason::StructureVersusAngle
                };
                Some(Some(fit(p, r, reason)))
            },
        );
        (kept.map_or(0, |v| v.pattern_intervals), tried)
    }

    #[test]
    fn structure_climbs_the_pattern_ladder_to_the_first_adequate_fit() {
        let top = SPLINE_MAX_INTERVALS as u8;
        let (kept, tried) = retry(fit(1, 2, VerdictReason::StructureVersusAngle), 4);
        assert_eq!(kept, 4);
        // Richer orders only, the response order kept, stopping at the first adequate fit.
        assert_eq!(tried, [(2, 2), (4, 2)]);
        // Nothing fits: every richer order is tried and the first fit stands.
        let (kept, tried) = retry(fit(1, 0, VerdictReason::StructureVersusAngle), u8::MAX);
        assert_eq!(kept, 1);
        assert_eq!(tried.last(), Some(&(top, 0)));
        // Nothing richer fits: the simpler orders from the simplest, then without a response
        // correction.
        let (kept, tried) = retry(fit(2, 1, VerdictReason::StructureVersusAngle), u8::MAX);
        assert_eq!(kept, 2);
        assert_eq!(
            tried,
            [(4, 1), (top, 1), (1, 1), (1, 0), (2, 0), (4, 0), (top, 0)]
        );
    }

    #[test]
    fn structure_at_the_top_of_the_ladder_tries_the_simpler_orders() {
        let top = SPLINE_MAX_INTERVALS as u8;
        // Only orders 2 to 4 fit (a trap at the top): the simplest adequate one is kept.
        let (kept, tried) = retry_where(fit(top, 0, VerdictReason::StructureVersusAngle), |p| {
            (2..=4).contains(&p)
        });
        assert_eq!(kept, 2);
        assert_eq!(tried, [(1, 0), (2, 0)]);
    }

    #[test]
    fn residuals_above_the_noise_try_every_other_order_from_the_simplest() {
        let top = SPLINE_MAX_INTERVALS as u8;
        // Every other order fits: the simplest is kept.
        let (kept, tried) = retry(fit(top, 1, VerdictReason::ResidualsAboveNoise), 1);
        assert_eq!((kept, tried), (1, std::vec![(1, 1)]));
        // Nothing fits: the response order kept, then without a response correction; the
        // chosen orders themselves are not fitted again, and the first fit stands.
        let (kept, tried) = retry(fit(4, 1, VerdictReason::ResidualsAboveNoise), u8::MAX);
        assert_eq!(kept, 4);
        assert_eq!(
            tried,
            [(1, 1), (2, 1), (top, 1), (1, 0), (2, 0), (4, 0), (top, 0)]
        );
    }

    #[test]
    fn other_verdicts_are_not_retried() {
        for (first, reason) in [
            ((1, 0), VerdictReason::Fits),
            ((1, 0), VerdictReason::NoiseUnmeasured),
            // No shape correction chosen: the Gaussian and the cosine are what was asked for.
            ((0, 0), VerdictReason::ResidualsAboveNoise),
        ] {
            let (kept, tried) = retry(fit(first.0, first.1, reason), 0);
            assert_eq!((kept, tried.len()), (first.0, 0), "{reason:?}");
        }
    }
}
