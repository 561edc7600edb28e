//! The pose error a fitted model's residual structure causes: the verdict's measure of harm.
//!
//! A model error is a bias of the log amplitudes that stays while the pose changes little. The
//! estimator averages its frames over its memory, so what such a bias does to it is a pose bias:
//! over windows of [`WINDOW_FRAMES`] consecutive frames of the calibration run, the one pose
//! shift `δ = (x, y, z, yaw)` whose predicted change of `ln V` best explains the residuals,
//! weighted by the measured noise (each frame's common gain profiled out, as the fit does).
//! That least-squares shift holds the residuals' noise too; its variance per window,
//! `(Hᵀ W H)⁻¹`, is known, and subtracting it from the mean square leaves the part the model
//! error causes (`E δ² = bias² + var`).

use super::fit::{
    Entry, FitOptions, GROUP_MAX, Geo, ModelSample, NP, Noise, Subset, predict, variance_ln,
    visit_inlier_groups,
};
use super::model::ModelParams;
use super::verdict::PoseBias;
use crate::linalg::solve_spd;

/// Frames per window: about a second at 33 Hz, the order of full mode's memory of the pose (its
/// position settles within a second of a step).
pub const WINDOW_FRAMES: u32 = 33;
/// Central-difference step of the pose, m and rad: `ln V` is smooth at this scale (its curvature
/// is below 10 per m², a truncation error of 1e-8), and round-off in f64 stays near 1e-12.
const STEP: f64 = 1e-4;

/// `g` shifted by `d` along pose component `k` (x, y, z in the world frame, then yaw about the
/// world's vertical through PD A, the reference point).
fn shifted(g: &Geo, k: usize, d: f64) -> Geo {
    let mut s = *g;
    if k < 3 {
        s.pos[k] += d;
    } else {
        let (c, sn) = (libm::cos(d), libm::sin(d));
        for col in 0..3 {
            let (x, y) = (g.r[0][col], g.r[1][col]);
            s.r[0][col] = c * x - sn * y;
            s.r[1][col] = sn * x + c * y;
        }
        s.normal = [s.r[0][2], s.r[1][2], s.r[2][2]];
    }
    s
}

/// `d ln V / d pose` of one channel, or `None` where the model gives no light nearby.
fn gradient(v: &[f64; NP], init: &ModelParams, g: &Geo, e: &Entry) -> Option<[f64; 4]> {
    let mut h = [0.0; 4];
    for (k, hk) in h.iter_mut().enumerate() {
        let up = predict(v, init, &shifted(g, k, STEP), e.j, e.i)?;
        let down = predict(v, init, &shifted(g, k, -STEP), e.j, e.i)?;
        if !(up > 0.0 && down > 0.0) {
            return None;
        }
        *hk = (libm::log(up) - libm::log(down)) / (2.0 * STEP);
    }
    Some(h)
}

/// Normal equations of one window.
#[derive(Default)]
struct Window {
    a: [[f64; 4]; 4],
    b: [f64; 4],
    rows: u32,
}

/// Mean squares over the windows.
#[derive(Default)]
struct Sums {
    /// Σ (δ² − var) / var per component.
    excess: [f64; 4],
    /// Σ 1 / var per component.
    information: [f64; 4],
    windows: u32,
}

/// Fewest channel rows for a window to count: twice the four unknowns.
const MIN_WINDOW_ROWS: u32 = 8;

impl Sums {
    fn close(&mut self, w: &Window) {
        if w.rows < MIN_WINDOW_ROWS {
            return;
        }
        // The inverse of the normal matrix, column by column: its diagonal is the shift's
        // noise variance, and the shift is `A⁻¹ b`.
        let mut inverse = [[0.0; 4]; 4];
        for (k, col) in inverse.iter_mut().enumerate() {
            let mut unit = [0.0; 4];
            unit[k] = 1.0;
            let Some(c) = solve_spd(&w.a, &unit, 0.0) else {
                return;
            };
            *col = c;
        }
        let var: [f64; 4] = core::array::from_fn(|k| inverse[k][k]);
        if !var.iter().all(|v| *v > 0.0) {
            return;
        }
        // `A⁻¹` is symmetric: its k-th column is its k-th row.
        let shift: [f64; 4] =
            core::array::from_fn(|k| (0..4).map(|t| inverse[k][t] * w.b[t]).sum());
        // Weighted by each window's information: a window that barely sees a component (its
        // variance large) says little about that component's bias, and the estimator, which
        // then leans on its motion model, does not follow it there either.
        for k in 0..4 {
            self.excess[k] += (shift[k] * shift[k] - var[k]) / var[k];
            self.information[k] += 1.0 / var[k];
        }
        self.windows += 1;
    }

    fn bias(&self) -> PoseBias {
        // Information-weighted means: `Σ (δ² − var) / var / Σ 1 / var` estimates the bias² and
        // `windows / Σ 1 / var` the noise variance of one window.
        let info = |k: usize| self.information[k].max(1e-300);
        let b2 = |k: usize| (self.excess[k] / info(k)).max(0.0);
        let var = |k: usize| f64::from(self.windows) / info(k);
        PoseBias {
            horizontal_m: libm::sqrt(b2(0) + b2(1)) as f32,
            height_m: libm::sqrt(b2(2)) as f32,
            heading_rad: libm::sqrt(b2(3)) as f32,
            noise_horizontal_m: libm::sqrt(var(0) + var(1)) as f32,
            noise_height_m: libm::sqrt(var(2)) as f32,
            noise_heading_rad: libm::sqrt(var(3)) as f32,
            windows: self.windows,
        }
    }
}

/// The pose bias the residuals of fit `v` cause, with `measured = (rel², abs²)` the measured
/// noise law weighting them.
pub(super) fn pose_bias(
    v: &[f64; NP],
    init: &ModelParams,
    n: usize,
    samples: &[ModelSample],
    o: &FitOptions,
    noise: &Noise,
    measured: (f64, f64),
) -> PoseBias {
    let mut sums = Sums::default();
    let mut window = Window::default();
    let mut start: Option<u32> = None;
    let mut rows = [([0.0; 4], 0.0, 0.0); GROUP_MAX];
    visit_inlier_groups(
        v,
        init,
        n,
        samples,
        o,
        noise,
        Subset::All,
        &mut |group, geos, entries, _| {
            let frame = group[0].frame;
            match start {
                Some(s) if frame >= s && frame - s < WINDOW_FRAMES => {}
                _ => {
                    sums.close(&window);
                    window = Window::default();
                    start = Some(frame);
                }
            }
            let mut m = 0;
            for e in entries {
                if let Some(h) = gradient(v, init, &geos[e.s], e) {
                    rows[m] = (h, e.r, 1.0 / variance_ln(measured, e.vm));
                    m += 1;
                }
            }
            if m < 2 {
                return;
            }
            if o.profile_common_gain {
                // The frame's common gain is free: only deviations from its weighted mean inform.
                let (mut hm, mut rm, mut wsum) = ([0.0; 4], 0.0, 0.0);
                for (h, r, w) in &rows[..m] {
                    for t in 0..4 {
                        hm[t] += w * h[t];
                    }
                    rm += w * r;
                    wsum += w;
                }
                for (h, r, _) in rows[..m].iter_mut() {
                    for t in 0..4 {
                        h[t] -= hm[t] / wsum;
                    }
                    *r -= rm / wsum;
                }
            }
            for (h, r, w) in &rows[..m] {
                for p in 0..4 {
                    for q in 0..4 {
                        window.a[p][q] += w * h[p] * h[q];
                    }
                    window.b[p] += w * h[p] * r;
                }
                window.rows += 1;
            }
        },
    );
    sums.close(&window);
    sums.bias()
}
