//! The full-mode EKF: state `[x, y, z, yaw, c, v, o_A, o_B, o_C]` — position of PD A in the
//! world frame (m), heading (rad), the beacon's common-mode log gain `c` (LED power drift: it
//! multiplies every amplitude alike, so it would otherwise read as a height change), the robot's
//! forward speed (m/s) and each photodiode's additive amplitude offset (V: the demodulator's,
//! different every run; `o / V` in `ln V` changes with the amplitude as the robot moves, which
//! makes it observable, and left out it bends height and heading by centimetres). The lateral velocity of PD A follows from the differential-drive kinematics
//! (yaw rate times the configured mount offset), and the yaw-rate bias is tracked outside the
//! filter by an integral loop on the heading corrections: each extra state costs ~15 % per
//! frame on the Cortex-M4.
//!
//! Cost matters on the soft-float Cortex-M4, so both steps exploit sparsity: the transition is
//! `F = I + G` with at most eight non-zeros in `G`, propagated as `P + G P + P Gᵀ + G P Gᵀ` in
//! two sparse passes; measurements are scalar (one log amplitude at a time) with a Jacobian row
//! that is non-zero in `x, y, z, yaw` only, applied sequentially with the symmetric update.
#![allow(non_snake_case)]

use super::model::{fadd, fmul, fsub};

/// State dimension.
pub const N: usize = 9;
/// State indices.
pub const IX: usize = 0;
/// y index.
pub const IY: usize = 1;
/// z index.
pub const IZ: usize = 2;
/// Heading index.
pub const IPSI: usize = 3;
/// Common-mode log gain index.
pub const IC: usize = 4;
/// Forward speed index.
pub const IV: usize = 5;
/// Index of photodiode A's additive offset (B and C follow), V.
pub const IO: usize = 6;

/// Filter state and covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ekf {
    /// State vector.
    pub x: [f32; N],
    /// Covariance, symmetric.
    pub P: [[f32; N]; N],
}

/// One non-zero of `G = F - I`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GEntry {
    /// Row.
    pub i: u8,
    /// Column.
    pub k: u8,
    /// Value.
    pub g: f32,
}

/// Outcome of a scalar update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Update {
    /// Applied.
    Used,
    /// Rejected by the innovation gate.
    Gated,
    /// Numerically unusable (non-positive innovation variance).
    Degenerate,
}

impl Ekf {
    /// A filter at `x` with diagonal covariance `var`.
    pub fn new(x: [f32; N], var: [f32; N]) -> Self {
        let mut P = [[0.0; N]; N];
        for i in 0..N {
            P[i][i] = var[i];
        }
        Ekf { x, P }
    }

    /// Covariance prediction `P <- F P Fᵀ + diag(q)` for `F = I + G` (sparse `G`).
    ///
    /// `A = F P` row by row, then only the upper triangle of `B = A Fᵀ` (column `c` of `B` is
    /// column `c` of `A` plus `g · A[:, k]` for every entry `(c, k, g)`), mirrored: the result is
    /// exactly symmetric and costs about half of the dense product. Products by [`fmul`] (the
    /// IEEE product, inlined: cheaper than the soft-float call on the MCU).
    pub fn propagate(&mut self, g: &[GEntry], q: &[f32; N]) {
        let mut A = self.P;
        for e in g {
            let (i, k) = (e.i as usize, e.k as usize);
            for c in 0..N {
                A[i][c] = fadd(A[i][c], fmul(e.g, self.P[k][c]));
            }
        }
        let mut B = A;
        for e in g {
            let (i, k) = (e.i as usize, e.k as usize);
            for r in 0..=i {
                B[r][i] = fadd(B[r][i], fmul(e.g, A[r][k]));
            }
        }
        for r in 0..N {
            B[r][r] = fadd(B[r][r], q[r]);
            for c in (r + 1)..N {
                B[c][r] = B[r][c];
            }
        }
        self.P = B;
    }

    /// Scalar update with innovation `nu`, Jacobian row over `(x, y, z, yaw)` = `h`, `1` for
    /// the common log gain `c` (it enters every log amplitude with unit weight) and `h_off` for
    /// the offset state `i_off` of the channel's photodiode, variance `r`, gated at `nu² / S > gate`.
    ///
    /// Cost on the soft-float MCU, where it dominates a frame: `P hᵀ` from the six non-zeros of
    /// the row (five with `h_off = 0`, which also leaves untouched the rows of `P hᵀ` that are
    /// exactly zero: the offset states before they are learnt), one division, and the upper
    /// triangle of the symmetric rank-1 downdate, mirrored. Products by [`fmul`] (the IEEE
    /// product inlined) and sums by [`fadd`] / [`fsub`], tests by integer compares on the bit
    /// patterns: the same bits as the plain expressions, for a fraction of their cost.
    pub fn update_ln(
        &mut self,
        nu: f32,
        h: &[f32; 4],
        i_off: usize,
        h_off: f32,
        r: f32,
        gate: f32,
    ) -> Update {
        use crate::quat::{bits, gt, gt_finite, opaque};
        let i_off = i_off.min(N - 1);
        let use_off = bits(h_off) << 1 != 0;
        let mut pht = [0.0f32; N];
        for (row, out) in self.P.iter().zip(pht.iter_mut()) {
            let p = fadd(
                fadd(
                    fadd(
                        fadd(fmul(row[0], h[0]), fmul(row[1], h[1])),
                        fmul(row[2], h[2]),
                    ),
                    fmul(row[3], h[3]),
                ),
                row[IC],
            );
            *out = if use_off {
                fadd(p, fmul(row[i_off], opaque(h_off)))
            } else {
                p
            };
        }
        let s = fadd(
            fadd(
                fadd(
                    fadd(fmul(h[0], pht[0]), fmul(h[1], pht[1])),
                    fmul(h[2], pht[2]),
                ),
                fmul(h[3], pht[3]),
            ),
            pht[IC],
        );
        let s = if use_off {
            fadd(s, fmul(opaque(h_off), pht[i_off]))
        } else {
            s
        };
        let s = fadd(s, r);
        if !gt_finite(s, 0.0) {
            return Update::Degenerate;
        }
        let inv_s = 1.0 / s;
        if gt(fmul(fmul(nu, nu), inv_s), gate) {
            return Update::Gated;
        }
        let a = fmul(nu, inv_s);
        // Rows of P hᵀ that are exactly zero change neither the state nor P.
        let mut live = [false; N];
        for (l, p) in live.iter_mut().zip(pht.iter()) {
            *l = bits(*p) << 1 != 0;
        }
        for i in 0..N {
            if live[i] {
                self.x[i] = fadd(self.x[i], fmul(pht[i], a));
            }
        }
        for i in 0..N {
            if !live[i] {
                continue;
            }
            let ki = fmul(pht[i], inv_s);
            let d = fsub(self.P[i][i], fmul(ki, pht[i]));
            // Round-off must never make a variance non-positive.
            self.P[i][i] = if gt(d, 1e-12) { d } else { 1e-12 };
            for j in (i + 1)..N {
                if live[j] {
                    let v = fsub(self.P[i][j], fmul(ki, pht[j]));
                    self.P[i][j] = v;
                    self.P[j][i] = v;
                }
            }
        }
        Update::Used
    }

    /// True when the state and covariance are finite.
    pub fn finite(&self) -> bool {
        self.x.iter().all(|v| v.is_finite())
            && self.P.iter().all(|r| r.iter().all(|v| v.is_finite()))
    }
}
