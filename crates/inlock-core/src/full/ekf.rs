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
//! that is non-zero in `x, y, z, yaw`, the common gain and the channel's offset only, applied
//! sequentially with the symmetric update.
#![allow(non_snake_case)]

use super::fault::{self, Fault};
use crate::ieee::{Sf32, sf, sf_mat_mut, sf_vec_mut, sfv};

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

/// One scalar measurement of a log amplitude: its Jacobian row, non-zero over x, y, z, yaw
/// (`h`), the common log gain (1: it enters every log amplitude with unit weight) and the offset
/// state `i_off` of the channel's photodiode (`h_off`); its variance `r`; and its gate (the
/// update is rejected at `nu² / S > gate`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Row {
    /// Over x, y, z and yaw.
    pub h: [f32; 4],
    /// The offset state of the channel's photodiode.
    pub i_off: usize,
    /// Over that offset state.
    pub h_off: f32,
    /// Measurement variance.
    pub r: f32,
    /// Innovation gate on `nu² / S`.
    pub gate: f32,
}

impl Row {
    /// The state indices of the row's non-zeros, in the order of [`Row::values`].
    #[inline(always)]
    pub fn indices(&self) -> [usize; 6] {
        [IX, IY, IZ, IPSI, IC, self.i_off]
    }

    /// The row's non-zeros.
    #[inline(always)]
    pub fn values(&self) -> [f32; 6] {
        let h = self.h;
        [h[0], h[1], h[2], h[3], 1.0, self.h_off]
    }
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
    /// exactly symmetric and costs about half of the dense product. Arithmetic in [`Sf32`] (the
    /// IEEE operations inlined: cheaper than the soft-float calls on the MCU).
    pub fn propagate(&mut self, g: &[GEntry], q: &[f32; N]) {
        // The filter's transition (rows x, y, z, c from columns yaw, v, c) has k >= i in every
        // entry and no entry writing the row / column k another entry reads: then both passes
        // run in place on P and the first only over the upper triangle (all that the result
        // and the second pass read), with the same operations in the same order on every
        // entry used (the same bits as the dense form, checked in the tests).
        let in_place = g
            .iter()
            .all(|e| e.k >= e.i && g.iter().all(|o| core::ptr::eq(o, e) || o.i != e.k));
        if !in_place {
            return self.propagate_dense(g, q);
        }
        let P = sf_mat_mut(&mut self.P);
        for e in g {
            let (i, k, g) = (e.i as usize, e.k as usize, sf(e.g));
            for c in i..N {
                P[i][c] += g * P[k][c];
            }
        }
        for e in g {
            let (i, k, g) = (e.i as usize, e.k as usize, sf(e.g));
            // A test-only injected bug (`super::fault`): compiled away outside the tests.
            let g = if fault::on(Fault::PropagateSign) {
                -g
            } else {
                g
            };
            for r in 0..=i {
                P[r][i] += g * P[r][k];
            }
        }
        add_noise_mirrored(P, q);
    }

    /// [`Ekf::propagate`] for any sparse `G` (two copies of P).
    fn propagate_dense(&mut self, g: &[GEntry], q: &[f32; N]) {
        let mut A = self.P;
        let (P, A) = (sf_mat_mut(&mut self.P), sf_mat_mut(&mut A));
        for e in g {
            let (i, k, g) = (e.i as usize, e.k as usize, sf(e.g));
            for c in 0..N {
                A[i][c] += g * P[k][c];
            }
        }
        let mut B = *A;
        for e in g {
            let (i, k, g) = (e.i as usize, e.k as usize, sf(e.g));
            for r in 0..=i {
                B[r][i] += g * A[r][k];
            }
        }
        add_noise_mirrored(&mut B, q);
        *P = B;
    }

    /// Scalar update with innovation `nu`, Jacobian row over `(x, y, z, yaw)` = `h`, `1` for
    /// the common log gain `c` (it enters every log amplitude with unit weight) and `h_off` for
    /// the offset state `i_off` of the channel's photodiode, variance `r`, gated at `nu² / S > gate`.
    ///
    /// Cost on the soft-float MCU, where it dominates a frame: the covariance arithmetic is done
    /// in block floating point (`P_ij = q_ij · 2^(f_i + f_j)` with one power of two per state and
    /// 32-bit integer `q`), where a product is one `smull` instead of a soft-float call; the
    /// state's change is held the same way (see [`Block`](super::block_ekf::Block) and
    /// docs/block-ekf.md), `S` and the gain stay in f32. Integer arithmetic only, so the host and
    /// the MCU agree bit for bit; the result differs from the plain f32 update by
    /// rounding only (the fixed-point entries carry at least 28 bits relative to
    /// `sqrt(P_ii P_jj)`, more than f32's 24). Rows of `P hᵀ` that are exactly zero (the offset
    /// states before they are learnt) change neither the state nor `P`. A covariance the
    /// block form cannot hold (a diagonal entry not positive and normal, an off-diagonal entry
    /// above `4 sqrt(P_ii P_jj)`, a non-finite Jacobian) takes [`Ekf::update_ln_f32`].
    pub fn update_ln(
        &mut self,
        nu: f32,
        h: &[f32; 4],
        i_off: usize,
        h_off: f32,
        r: f32,
        gate: f32,
    ) -> Update {
        // A block of one update: loaded, updated and written back when the block is dropped.
        self.block().update_ln(nu, h, i_off, h_off, r, gate)
    }

    /// [`Ekf::update_ln`] in plain f32 arithmetic (the fallback of the block floating-point
    /// form, and its reference in the tests).
    ///
    /// Cost on the soft-float MCU, where it dominates a frame: `P hᵀ` from the six non-zeros of
    /// the row (five with `h_off = 0`, which also leaves untouched the rows of `P hᵀ` that are
    /// exactly zero: the offset states before they are learnt), one division, and the upper
    /// triangle of the symmetric rank-1 downdate, mirrored. Arithmetic and compares in [`Sf32`]
    /// (the IEEE operations inlined, by integer operations on the bit patterns): the same bits
    /// as the plain expressions, for a fraction of their cost.
    pub fn update_ln_f32(
        &mut self,
        nu: f32,
        h: &[f32; 4],
        i_off: usize,
        h_off: f32,
        r: f32,
        gate: f32,
    ) -> Update {
        let i_off = i_off.min(N - 1);
        let (nu, h, h_off, r, gate) = (sf(nu), sfv(*h), sf(h_off), sf(r), sf(gate));
        let (x, P) = (sf_vec_mut(&mut self.x), sf_mat_mut(&mut self.P));
        let use_off = !h_off.is_zero();
        let mut pht = [sf(0.0); N];
        for (row, out) in P.iter().zip(pht.iter_mut()) {
            let p = row[0] * h[0] + row[1] * h[1] + row[2] * h[2] + row[3] * h[3] + row[IC];
            *out = if use_off {
                p + row[i_off] * h_off.opaque()
            } else {
                p
            };
        }
        let s = h[0] * pht[0] + h[1] * pht[1] + h[2] * pht[2] + h[3] * pht[3] + pht[IC];
        let s = if use_off {
            s + h_off.opaque() * pht[i_off]
        } else {
            s
        };
        let s = s + r;
        if !s.gt_finite(0.0) {
            return Update::Degenerate;
        }
        let inv_s = sf(1.0) / s;
        if nu * nu * inv_s > gate {
            return Update::Gated;
        }
        let a = nu * inv_s;
        // Rows of P hᵀ that are exactly zero change neither the state nor P.
        let mut live = [false; N];
        for (l, p) in live.iter_mut().zip(pht.iter()) {
            *l = !p.is_zero();
        }
        for i in 0..N {
            if live[i] {
                x[i] += pht[i] * a;
            }
        }
        let floor = sf(1e-12);
        for i in 0..N {
            if !live[i] {
                continue;
            }
            let ki = pht[i] * inv_s;
            let d = P[i][i] - ki * pht[i];
            // Round-off must never make a variance non-positive.
            P[i][i] = if d > floor { d } else { floor };
            for j in (i + 1)..N {
                if live[j] {
                    let v = P[i][j] - ki * pht[j];
                    P[i][j] = v;
                    P[j][i] = v;
                }
            }
        }
        Update::Used
    }

    /// True when the state and covariance are finite.
    pub fn finite(&self) -> bool {
        // The largest magnitude's bits below infinity's: integer operations (`is_finite` is a
        // soft-float compare per entry on the MCU).
        let top = self
            .x
            .iter()
            .chain(self.P.iter().flatten())
            .map(|v| v.to_bits() & 0x7fff_ffff)
            .max()
            .unwrap_or(0);
        top < 0x7f80_0000
    }
}

/// The last step of both propagations: `diag(q)` added, the upper triangle mirrored below.
#[inline(always)]
fn add_noise_mirrored(P: &mut [[Sf32; N]; N], q: &[f32; N]) {
    for r in 0..N {
        P[r][r] += sf(q[r]);
        for c in (r + 1)..N {
            P[c][r] = P[r][c];
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    use crate::testing::XorShift as Rng;

    /// A covariance like the filter's: `L Lᵀ` with state scales from centimetres (position)
    /// to millivolts (offsets) and strong correlations; the offset rows uncoupled when `learnt`
    /// is false (as before the offsets are learnt).
    pub(crate) fn covariance(rng: &mut Rng, learnt: bool) -> [[f32; N]; N] {
        let scale = [0.02f32, 0.03, 0.05, 0.02, 0.01, 0.1, 2e-3, 3e-3, 1e-3];
        let mut l = [[0.0f64; N]; N];
        for i in 0..N {
            for j in 0..=i {
                let coupled = learnt || (i < IO) == (j < IO);
                if coupled {
                    l[i][j] = f64::from(rng.sym_f32()) * f64::from(scale[i]);
                }
            }
            l[i][i] = l[i][i].abs() + 0.05 * f64::from(scale[i]);
        }
        let mut p = [[0.0f32; N]; N];
        for i in 0..N {
            for j in 0..N {
                let s: f64 = (0..N).map(|k| l[i][k] * l[j][k]).sum();
                p[i][j] = s as f32;
            }
        }
        p
    }

    /// A Jacobian row over x, y, z and yaw of the filter's magnitudes (per metre and radian).
    pub(crate) fn jacobian(rng: &mut Rng) -> [f32; 4] {
        [
            rng.sym_f32() * 3.0,
            rng.sym_f32() * 3.0,
            rng.sym_f32() * 5.0,
            rng.sym_f32() * 0.3,
        ]
    }

    #[test]
    fn in_place_propagation_is_the_dense_one_bit_for_bit() {
        let mut rng = Rng(0x0123_4567_89ab_cdef);
        let ge = |i: usize, k: usize, g: f32| GEntry {
            i: i as u8,
            k: k as u8,
            g,
        };
        for case in 0..500 {
            let p = covariance(&mut rng, case % 2 == 0);
            let q: [f32; N] = core::array::from_fn(|_| 1e-6 * rng.sym_f32().abs());
            // The estimator's transition, and one that needs the dense form (row IPSI is
            // written and read).
            let filter = [
                ge(IX, IPSI, rng.sym_f32() * 0.02),
                ge(IX, IV, rng.sym_f32() * 0.03),
                ge(IY, IPSI, rng.sym_f32() * 0.02),
                ge(IY, IV, rng.sym_f32() * 0.03),
                ge(IZ, IV, rng.sym_f32() * 0.01),
                ge(IC, IC, -0.001),
            ];
            let other = [ge(IX, IPSI, 0.01), ge(IPSI, IV, 0.02), ge(IV, IX, 0.5)];
            for g in [&filter[..], &other[..]] {
                let mut a = Ekf { x: [0.0; N], P: p };
                let mut b = a;
                a.propagate(g, &q);
                b.propagate_dense(g, &q);
                for i in 0..N {
                    for j in 0..N {
                        assert_eq!(a.P[i][j].to_bits(), b.P[i][j].to_bits(), "{case} {i} {j}");
                    }
                }
            }
        }
    }
}
