//! Position EKF (MODEL.md §7, paper eqs. 49–58): state `X = [x, v_x, y, v_y]` with the velocity
//! in the robot's own frame, prediction by eqs. 51–53, the six measurements of eq. 49 with the
//! observation model of eqs. 54–55 and the Jacobian of eq. 57 (full) or eq. 58 (paper).
//!
//! The measurement noise is diagonal, so the six measurements are processed one scalar at a
//! time: no matrix inverse, no Cholesky. All six rows are linearised at the prior state, and
//! each scalar innovation is corrected for the state change made by the rows before it
//! (`ν = z - h(X0) - H (X - X0)`), which makes the sequence exactly the batch EKF update. Each
//! scalar update uses the Joseph form, evaluated on the upper triangle and mirrored, so P stays
//! exactly symmetric. H has at most two non-zeros (x and y columns), F is sparse; both are
//! exploited.
#![allow(non_snake_case)]

use crate::config::{EkfConfig, Jacobian};
use crate::types::PD_COUNT;

/// 4×4 covariance, row-major.
pub type Mat4 = [[f32; 4]; 4];

/// Result of one scalar update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScalarUpdate {
    /// Applied.
    Applied,
    /// Rejected by the innovation gate.
    Gated,
    /// Skipped: non-finite values or a non-positive innovation variance.
    Invalid,
}

/// The EKF state and covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ekf {
    /// `[x (m), v_x (m/s), y (m), v_y (m/s)]`.
    pub x: [f32; 4],
    /// Covariance of `x`.
    pub P: Mat4,
}

/// Per-frame constants of the observation model: photodiode offsets rotated by the heading,
/// and `1/(z + z_j)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// `c x_j - s y_j` per photodiode, m.
    pub ox: [f32; PD_COUNT],
    /// `s x_j + c y_j` per photodiode, m.
    pub oy: [f32; PD_COUNT],
    /// `1 / (z + z_j)` per photodiode, 1/m.
    pub inv_dz: [f32; PD_COUNT],
}

impl Observation {
    /// Builds the constants for heading `(c, s)` and the photodiode A height `z_m` (< 0).
    pub fn new(pd_body_m: &[[f32; 3]; PD_COUNT], c: f32, s: f32, z_m: f32) -> Self {
        let mut o = Observation {
            ox: [0.0; PD_COUNT],
            oy: [0.0; PD_COUNT],
            inv_dz: [0.0; PD_COUNT],
        };
        for j in 0..PD_COUNT {
            let [xj, yj, zj] = pd_body_m[j];
            o.ox[j] = c * xj - s * yj;
            o.oy[j] = s * xj + c * yj;
            o.inv_dz[j] = 1.0 / (z_m + zj);
        }
        o
    }
}

impl Ekf {
    /// A filter at `(x, y)` at rest with the configured initial variances.
    pub fn new(x_m: f32, y_m: f32, cfg: &EkfConfig) -> Self {
        let (pp, pv) = (cfg.init_position_var_m2, cfg.init_velocity_var_m2_s2);
        Ekf {
            x: [x_m, 0.0, y_m, 0.0],
            P: [
                [pp, 0.0, 0.0, 0.0],
                [0.0, pv, 0.0, 0.0],
                [0.0, 0.0, pp, 0.0],
                [0.0, 0.0, 0.0, pv],
            ],
        }
    }

    /// True when the state and covariance are finite and the covariance diagonal positive.
    pub fn is_healthy(&self) -> bool {
        self.x.iter().all(|v| v.is_finite())
            && self.P.iter().flatten().all(|v| v.is_finite())
            && (0..4).all(|i| self.P[i][i] > 0.0)
    }

    /// Prediction (eqs. 51, 53) over `dt_s` with heading `(c, s)`; velocities are a random walk
    /// with spectral density `q` ((m/s)²/s). `P ← F P Fᵀ + Q`, written out for the sparse F.
    pub fn predict(&mut self, dt_s: f32, c: f32, s: f32, q_m2_s3: f32) {
        let a = c * dt_s;
        let b = s * dt_s;
        let [x, vx, y, vy] = self.x;
        self.x = [x + a * vx - b * vy, vx, y + b * vx + a * vy, vy];
        let P = &self.P;
        // M = F P: rows 1 and 3 unchanged.
        let mut M = *P;
        for k in 0..4 {
            M[0][k] = P[0][k] + a * P[1][k] - b * P[3][k];
            M[2][k] = P[2][k] + b * P[1][k] + a * P[3][k];
        }
        // P' = M Fᵀ: columns 1 and 3 unchanged; upper triangle, mirrored.
        let mut N = M;
        for i in 0..4 {
            N[i][0] = M[i][0] + a * M[i][1] - b * M[i][3];
            N[i][2] = M[i][2] + b * M[i][1] + a * M[i][3];
        }
        let qd = q_m2_s3 * dt_s;
        N[1][1] += qd;
        N[3][3] += qd;
        for i in 0..4 {
            for j in 0..i {
                let v = 0.5 * (N[i][j] + N[j][i]);
                N[i][j] = v;
                N[j][i] = v;
            }
        }
        self.P = N;
    }

    /// One scalar update with a measurement row `H` that is non-zero only in the x (index 0)
    /// and y (index 2) columns: `hx`, `hy`. `nu` is the innovation, `r` its noise variance,
    /// `gate_sigma` the gate (0 = off). Joseph form:
    /// `P ← (I - K H) P (I - K H)ᵀ + K r Kᵀ = P - K uᵀ - u Kᵀ + S K Kᵀ` with `u = P Hᵀ`,
    /// `S = H P Hᵀ + r`.
    pub fn update_scalar(
        &mut self,
        hx: f32,
        hy: f32,
        nu: f32,
        r: f32,
        gate_sigma: f32,
    ) -> ScalarUpdate {
        let P = &self.P;
        let u = [
            hx * P[0][0] + hy * P[0][2],
            hx * P[1][0] + hy * P[1][2],
            hx * P[2][0] + hy * P[2][2],
            hx * P[3][0] + hy * P[3][2],
        ];
        let S = hx * u[0] + hy * u[2] + r;
        if !(S > 0.0) || !S.is_finite() || !nu.is_finite() {
            return ScalarUpdate::Invalid;
        }
        if gate_sigma > 0.0 && nu * nu > gate_sigma * gate_sigma * S {
            return ScalarUpdate::Gated;
        }
        let inv_s = 1.0 / S;
        let K = [u[0] * inv_s, u[1] * inv_s, u[2] * inv_s, u[3] * inv_s];
        // S K - u is ~0 for the optimal gain; keeping it makes the update the Joseph form for
        // the gain actually computed (rounding included).
        let w = [
            S * K[0] - u[0],
            S * K[1] - u[1],
            S * K[2] - u[2],
            S * K[3] - u[3],
        ];
        let mut Pn = self.P;
        for i in 0..4 {
            for j in i..4 {
                let v = self.P[i][j] + K[i] * w[j] - u[i] * K[j];
                Pn[i][j] = v;
                Pn[j][i] = v;
            }
        }
        self.P = Pn;
        for i in 0..4 {
            self.x[i] += K[i] * nu;
        }
        ScalarUpdate::Applied
    }

    /// The six-measurement update of eqs. 49–58. `r`, `g` and their validity come from
    /// [`crate::measurement::measure`]; `obs` from [`Observation::new`]. Returns
    /// `(applied, gated)` counts.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        obs: &Observation,
        r: &[f32; PD_COUNT],
        r_ok: &[bool; PD_COUNT],
        g: &[f32; PD_COUNT],
        g_ok: &[bool; PD_COUNT],
        cfg: &EkfConfig,
    ) -> (u32, u32) {
        let x0 = self.x;
        let (mut applied, mut gated) = (0u32, 0u32);
        let mut count = |res: ScalarUpdate| match res {
            ScalarUpdate::Applied => applied += 1,
            ScalarUpdate::Gated => gated += 1,
            ScalarUpdate::Invalid => {}
        };
        // Ratio rows (eq. 54–55, 57): r_j = (x + ox_j) / (z + z_j); ∂/∂x = 1/(z + z_j).
        for j in 0..PD_COUNT {
            if r_ok[j] {
                let hx = obs.inv_dz[j];
                let h0 = (x0[0] + obs.ox[j]) * hx;
                let nu = r[j] - h0 - hx * (self.x[0] - x0[0]);
                count(self.update_scalar(hx, 0.0, nu, cfg.ratio_var, cfg.gate_sigma));
            }
        }
        // Range rows: h_j = (dx² + dy²) / (z + z_j)²; ∂/∂x = 2 dx/(z+z_j)², ∂/∂y = 2 dy/(z+z_j)².
        for j in 0..PD_COUNT {
            if g_ok[j] {
                let i2 = obs.inv_dz[j] * obs.inv_dz[j];
                let dx = x0[0] + obs.ox[j];
                let dy = x0[2] + obs.oy[j];
                let h0 = (dx * dx + dy * dy) * i2;
                let hx = match cfg.jacobian {
                    Jacobian::Full => 2.0 * dx * i2,
                    Jacobian::Paper => 0.0,
                };
                let hy = 2.0 * dy * i2;
                // The linearisation correction uses the true derivative in x even in the paper
                // variant only where the row has it: with hx = 0 the row ignores x, as in eq. 58.
                let nu = g[j] - h0 - hx * (self.x[0] - x0[0]) - hy * (self.x[2] - x0[2]);
                count(self.update_scalar(hx, hy, nu, cfg.tan2_var, cfg.gate_sigma));
            }
        }
        (applied, gated)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn is_spd(P: &Mat4) -> bool {
        // Cholesky of a 4×4.
        let mut l = [[0.0f64; 4]; 4];
        for i in 0..4 {
            for j in 0..=i {
                let mut s = P[i][j] as f64;
                for k in 0..j {
                    s -= l[i][k] * l[j][k];
                }
                if i == j {
                    if s <= 0.0 {
                        return false;
                    }
                    l[i][i] = s.sqrt();
                } else {
                    l[i][j] = s / l[j][j];
                }
            }
        }
        true
    }

    #[test]
    fn scalar_sequence_equals_batch_update() {
        // Two scalar updates on a linear model equal the batch update P - P Hᵀ S⁻¹ H P.
        let cfg = Config::paper_default().ekf;
        let mut e = Ekf::new(0.1, -0.2, &cfg);
        e.predict(0.03, 0.8, 0.6, 0.05);
        let p0 = e.P;
        e.update_scalar(0.5, 0.0, 0.01, 1e-3, 0.0);
        e.update_scalar(0.2, 0.7, -0.02, 2e-3, 0.0);
        // Batch in f64.
        let h = [[0.5, 0.0, 0.0, 0.0], [0.2, 0.0, 0.7, 0.0]];
        let rr = [1e-3, 2e-3];
        let p: [[f64; 4]; 4] = core::array::from_fn(|i| core::array::from_fn(|j| p0[i][j] as f64));
        let ph: [[f64; 2]; 4] = core::array::from_fn(|i| {
            core::array::from_fn(|k| (0..4).map(|m| p[i][m] * h[k][m]).sum())
        });
        let mut s = [[0.0f64; 2]; 2];
        for a in 0..2 {
            for b in 0..2 {
                s[a][b] = (0..4).map(|m| h[a][m] * ph[m][b]).sum::<f64>()
                    + if a == b { rr[a] } else { 0.0 };
            }
        }
        let det = s[0][0] * s[1][1] - s[0][1] * s[1][0];
        let si = [
            [s[1][1] / det, -s[0][1] / det],
            [-s[1][0] / det, s[0][0] / det],
        ];
        for i in 0..4 {
            for j in 0..4 {
                let mut v = p[i][j];
                for a in 0..2 {
                    for b in 0..2 {
                        v -= ph[i][a] * si[a][b] * ph[j][b];
                    }
                }
                // f32 vs f64 on entries of size ~1e-2: 1e-6 absolute is ~100 ulp.
                assert!(
                    (e.P[i][j] as f64 - v).abs() < 1e-6,
                    "P[{i}][{j}] {} vs {v}",
                    e.P[i][j]
                );
            }
        }
        assert!(is_spd(&e.P));
    }

    #[test]
    fn gate_rejects_outlier() {
        let cfg = Config::paper_default().ekf;
        let mut e = Ekf::new(0.0, 0.0, &cfg);
        // S = 0.5² · 0.01 + 1e-4 ≈ 2.6e-3, sigma ≈ 0.05: an innovation of 1 is 20 sigma.
        assert_eq!(
            e.update_scalar(0.5, 0.0, 1.0, 1e-4, 5.0),
            ScalarUpdate::Gated
        );
        assert_eq!(
            e.update_scalar(0.5, 0.0, 0.05, 1e-4, 5.0),
            ScalarUpdate::Applied
        );
        assert_eq!(
            e.update_scalar(0.5, 0.0, f32::NAN, 1e-4, 5.0),
            ScalarUpdate::Invalid
        );
    }
}
