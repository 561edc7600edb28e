//! Full mode's scalar EKF updates in block floating point (docs/block-ekf.md derives every
//! constant below): the covariance as 32-bit integers on one power of two per state, the state's
//! change as 64-bit integers on the same powers, so an update costs integer multiplications
//! (one `smull` each on the Cortex-M4) instead of soft-float calls, and host and MCU agree bit
//! for bit. [`Block`] holds a frame's updates; [`Ekf::update_ln_f32`] is the fallback and the
//! reference.

use super::ekf::{Ekf, IC, IPSI, IX, IY, IZ, N, Row, Update};
use super::fault::{self, Fault};
use crate::ieee::{sf, sfv};

/// Fraction bits of an f32 significand, the implicit bit included.
const F32_SIGNIFICAND_BITS: i32 = 24;
/// f32's exponent bias.
const F32_EXPONENT_BIAS: i32 = 127;
/// A normal f32 with biased exponent `e` and integer significand `m` (implicit bit included)
/// is `m · 2^(e - F32_SIGNIFICAND_EXP)`.
const F32_SIGNIFICAND_EXP: i32 = F32_EXPONENT_BIAS + F32_SIGNIFICAND_BITS - 1;
/// Extra left shift of a diagonal entry's significand: `q_ii = m 2^5` or `m 2^6`, in
/// `[2^28, 2^30)` (28 bits or more relative to each standard deviation, two bits of headroom).
const DIAG_HEADROOM: i32 = 6;
/// Bits of a loaded diagonal entry: `q_ii < 2^Q_BITS`, and `|q_ij| < 2^Q_BITS` off it
/// (positive semi-definite `P`).
const Q_BITS: i32 = F32_SIGNIFICAND_BITS + DIAG_HEADROOM;
/// `P_ij = q_ij 2^(f_i + f_j - P_EXP)`.
const P_EXP: i32 = F32_SIGNIFICAND_EXP + DIAG_HEADROOM;
/// `pack`'s offset: the biased exponent of `n 2^e` for `n` in `[2^31, 2^32)` is
/// `e + 31 + bias`, less the one that the rounded significand's implicit bit carries in.
const PACK_EXP: i32 = F32_EXPONENT_BIAS + 31 - 1;
/// `y_i = acc_i 2^(f_i + T - Y_EXP)` (`P`'s exponent and the Jacobian's significands).
const Y_EXP: i32 = P_EXP + F32_SIGNIFICAND_EXP;
/// `h P hᵀ = 2^(2T + sa - HPH_EXP) Σ_j Y_j A_j`.
const HPH_EXP: i32 = Y_EXP + F32_SIGNIFICAND_EXP;
/// Fraction bits of `B_i = A_i c 2^B_FRACTION_BITS` in the downdate `(B_i A_j) >> B_FRACTION_BITS`.
const B_FRACTION_BITS: i32 = 30;
/// `B_i = (A_i m_c) >> (B_SHIFT_EXP - e_c - 2T - 2 sa)` from `1 / S = m_c 2^(e_c - 150)`.
const B_SHIFT_EXP: i32 = HPH_EXP + F32_SIGNIFICAND_EXP - B_FRACTION_BITS;
/// The top bit of the largest `|A_i|` (`A_i` in `[2^29, 2^30)`, so `A_i² c <= q_ii < 2^30`
/// keeps `B_i` below `2^31`).
const A_TOP_BIT: i32 = Q_BITS - 1;
/// A row whose `q_ii` falls below this (a quarter of a loaded diagonal's least, `2^(Q_BITS - 2)`)
/// is scaled back up by an exact shift.
const RENORMALISE_BELOW: i32 = 1 << (Q_BITS - 4);
/// One unit of a state change is at most `2^-STATE_UNIT_BITS` of the state's standard deviation.
const STATE_UNIT_BITS: i32 = 25;
/// The state change's unit relative to the covariance's power of two: `dx_i = d_i 2^(f_i + KX)`.
/// A standard deviation is `√q_ii 2^(f_i - P_EXP / 2)` with `√q_ii` in `[2^13, 2^15)`
/// (`q_ii` in `[RENORMALISE_BELOW, 2^Q_BITS)`), so a unit is `2^-25..2^-27` of it.
const KX: i32 = -P_EXP / 2 + (Q_BITS - 4) / 2 - STATE_UNIT_BITS;
/// Largest state change the block form holds, units: beyond (2^36 units, ~2^10 standard
/// deviations) the f32 update takes over; it keeps the integer dot products (`|Y| < 2^24`, six
/// terms) below 2^63.
const D_LIMIT: u64 = 1 << 36;
/// Largest left shift of a gain step `A_i m_a` (`|A_i m_a| < 2^(Q_BITS + 24)`) below 2^62.
const GAIN_STEP_MAX_SHIFT: i32 = 62 - Q_BITS - F32_SIGNIFICAND_BITS;

// The derivation's figures (docs/block-ekf.md), checked at compile time.
const _: () = {
    assert!(F32_SIGNIFICAND_EXP == 150 && P_EXP == 156 && PACK_EXP == 157);
    assert!(Y_EXP == 306 && HPH_EXP == 456 && B_SHIFT_EXP == 576 && A_TOP_BIT == 29);
    assert!(RENORMALISE_BELOW == 1 << 26 && KX == -90 && GAIN_STEP_MAX_SHIFT == 8);
};

/// `(B_i A_j) >> B_FRACTION_BITS`, rounded: one downdate term `A_i A_j c`.
#[inline(always)]
fn b_times_a(b: i64, a: i32) -> i32 {
    ((b * i64::from(a) + (1 << (B_FRACTION_BITS - 1))) >> B_FRACTION_BITS) as i32
}

/// `n · 2^e` as f32 for `n` with bit 31 set (`n` in `[2^31, 2^32)`), rounded to nearest even,
/// signed by `sign` (bit 31); zero below the normal range, infinite above it.
#[inline(always)]
fn pack(sign: u32, n: u32, e: i32) -> f32 {
    // Biased exponent less one: the implicit bit of the rounded significand adds it back.
    let eb = e + PACK_EXP;
    let t = n >> 8;
    let t = t + (((n & 0xff) + (t & 1) + 0x7f) >> 8);
    if eb < 0 {
        return f32::from_bits(sign);
    }
    if eb > 253 {
        return f32::from_bits(sign | 0x7f80_0000);
    }
    f32::from_bits(sign | (((eb as u32) << 23) + t))
}

/// `q · 2^e` as f32 (rounded to nearest even).
#[inline(always)]
fn i32_scaled(q: i32, e: i32) -> f32 {
    if q == 0 {
        return 0.0;
    }
    let m = q.unsigned_abs();
    let lz = m.leading_zeros();
    pack((q as u32) & 0x8000_0000, m << lz, e - lz as i32)
}

/// `a · 2^e` as f32 (rounded to nearest even: the bits below the top 32 are a sticky bit).
#[inline(always)]
fn i64_scaled(a: i64, e: i32) -> f32 {
    if a == 0 {
        return 0.0;
    }
    let m = a.unsigned_abs();
    let lz = m.leading_zeros();
    let n = m << lz;
    let top = (n >> 32) as u32 | u32::from(n as u32 != 0);
    pack(((a >> 32) as u32) & 0x8000_0000, top, e - lz as i32 + 32)
}

/// `v · 2^(P_EXP - f)` rounded to an integer for the f32 bit pattern `b` of `v` (zero and
/// subnormal: 0), or `None` when it is infinite or NaN or does not fit below `2^31`.
#[inline(always)]
fn to_fixed(b: u32, f: i32) -> Option<i32> {
    let e = ((b >> 23) & 0xff) as i32;
    if e == 0 {
        return Some(0);
    }
    if e == 0xff {
        return None;
    }
    let m = ((b & 0x7f_ffff) | 0x80_0000) as i32;
    let sh = e + DIAG_HEADROOM - f;
    let v = if sh >= 0 {
        // A 24-bit significand shifted by more than this reaches bit 31.
        if sh > 31 - F32_SIGNIFICAND_BITS {
            return None;
        }
        m << sh
    } else if sh < -F32_SIGNIFICAND_BITS {
        0
    } else {
        let s = -sh;
        (m + (1 << (s - 1))) >> s
    };
    Some(if b >> 31 != 0 { -v } else { v })
}

/// The covariance in block floating point: `P_ij = q[i][j] · 2^(f[i] + f[j] - P_EXP)` with
/// `f[i] = (e_i + 1) / 2` for the biased exponent `e_i` of `P_ii` when loaded, so `q[i][i]` is
/// in `[2^28, 2^30)` and, `P` being positive semi-definite, `|q[i][j]| < 2^30`. Updates only
/// shrink the diagonal; a row whose `q[i][i]` falls below `2^26` is scaled back up by a power
/// of two (exact shifts).
#[derive(Debug, Clone, Copy)]
struct FixedP {
    q: [[i32; N]; N],
    f: [i32; N],
}

impl FixedP {
    /// The block form of `P` (upper triangle read, mirrored) written into `self`, or `false`
    /// when a diagonal entry is not positive, normal and finite or an entry does not fit (in
    /// place: the 324-byte block is never moved).
    #[inline(always)]
    fn load(&mut self, p: &[[f32; N]; N]) -> bool {
        for i in 0..N {
            let b = p[i][i].to_bits();
            // Positive normal finite: biased exponent 1..=254, sign clear.
            if b.wrapping_sub(0x0080_0000) >= 0x7f00_0000 {
                return false;
            }
            self.f[i] = ((b >> 23) as i32 + 1) >> 1;
        }
        for i in 0..N {
            let fi = self.f[i];
            for j in i..N {
                let Some(v) = to_fixed(p[i][j].to_bits(), fi + self.f[j]) else {
                    return false;
                };
                self.q[i][j] = v;
                self.q[j][i] = v;
            }
        }
        true
    }

    /// Writes the entries between `touched` rows into `p` (f32, rounded to nearest even), the
    /// variances at least `1e-12`.
    fn store(&self, touched: &[bool; N], p: &mut [[f32; N]; N]) {
        use crate::ieee::gt;
        for i in 0..N {
            if !touched[i] {
                continue;
            }
            let d = i32_scaled(self.q[i][i], 2 * self.f[i] - P_EXP);
            // Round-off must never make a variance non-positive.
            p[i][i] = if gt(d, 1e-12) { d } else { 1e-12 };
            for j in (i + 1)..N {
                if touched[j] {
                    let v = i32_scaled(self.q[i][j], self.f[i] + self.f[j] - P_EXP);
                    p[i][j] = v;
                    p[j][i] = v;
                }
            }
        }
    }

    /// Scales row and column `i` up by `2^k` (`f[i]` down by `k`) so that `q[i][i]` is back in
    /// `[2^28, 2^30)`: returns `k` (0 when it already was), `None` (nothing changed) if an entry
    /// would not fit.
    fn renormalise(&mut self, i: usize) -> Option<i32> {
        let d = self.q[i][i];
        // The top bit of q_ii moved to bit Q_BITS - 1 or Q_BITS - 2 by an even shift.
        let k = (d.leading_zeros() as i32 - (32 - Q_BITS)) / 2;
        if k <= 0 {
            return Some(0);
        }
        for j in 0..N {
            if j != i && self.q[i][j].unsigned_abs() >> (Q_BITS - k) != 0 {
                return None;
            }
        }
        for j in 0..N {
            if j != i {
                let v = self.q[i][j] << k;
                self.q[i][j] = v;
                self.q[j][i] = v;
            }
        }
        self.q[i][i] = d << (2 * k);
        self.f[i] -= k;
        Some(k)
    }
}

/// A sequence of scalar updates ([`Block::update_ln`], [`Block::update_ln_residual`]) with the
/// covariance held in block floating point from the first to the last: loaded from `P` when the
/// block is opened ([`Ekf::block`]) and written back (the rows the updates changed) when it is
/// dropped, so a frame's updates convert `P` once instead of once per update. The state's change
/// is held the same way, as integers on the covariance's powers of two (`dx_i = d_i 2^(f_i + KX)`,
/// about 2^-26 of the state's standard deviation per unit), and added to the f32 state once, when
/// the block is dropped: the updates add integers instead of rounding nine f32 sums each, and the
/// innovation of a row at the current state is one integer dot product
/// ([`Block::update_ln_residual`]). [`Block::x`] and [`Block::covariance`] give the current state
/// and `P`.
#[derive(Debug)]
pub struct Block<'a> {
    ekf: &'a mut Ekf,
    fp: FixedP,
    /// The block form holds the covariance (otherwise the f32 updates run on `ekf.P`).
    fixed: bool,
    /// Rows the updates changed since the block form was loaded.
    touched: [bool; N],
    /// The state when the block was opened (the updates' innovations are taken from it).
    x_open: [f32; N],
    /// The state change since the block form was loaded, units `2^(f_i + KX)`.
    d: [i64; N],
    /// A fallback to the f32 update wrote the state since the block was opened.
    rebased: bool,
}

impl Ekf {
    /// Opens a block of updates (see [`Block`]); inlined so the block is built in place.
    #[inline(always)]
    pub fn block(&mut self) -> Block<'_> {
        let x_open = self.x;
        let mut b = Block {
            ekf: self,
            fp: FixedP {
                q: [[0; N]; N],
                f: [0; N],
            },
            fixed: false,
            touched: [false; N],
            x_open,
            d: [0; N],
            rebased: false,
        };
        b.fixed = b.fp.load(&b.ekf.P);
        b
    }
}

/// How a block update gets its innovation.
#[derive(Debug, Clone, Copy)]
enum Innovation {
    /// Given.
    Given(f32),
    /// `r - h (x - x_open)`: the row's residual at the block's opening state, moved to the
    /// current state (the row includes the common gain's 1 and the offset's `h_off`).
    Residual(f32),
}

impl Block<'_> {
    /// The current state.
    pub fn x(&self) -> [f32; N] {
        let mut x = self.ekf.x;
        if self.fixed {
            self.add_change(&mut x);
        }
        x
    }

    /// `x += d 2^(f + KX)` where `d` is not zero.
    fn add_change(&self, x: &mut [f32; N]) {
        for i in 0..N {
            if self.d[i] != 0 {
                x[i] = (sf(x[i]) + sf(i64_scaled(self.d[i], self.fp.f[i] + KX))).get();
            }
        }
    }

    /// The current covariance (f32, as it will be written back).
    pub fn covariance(&self) -> [[f32; N]; N] {
        let mut p = self.ekf.P;
        if self.fixed {
            self.fp.store(&self.touched, &mut p);
        }
        p
    }

    fn flush(&mut self) {
        if self.fixed {
            self.fp.store(&self.touched, &mut self.ekf.P);
            let mut x = self.ekf.x;
            self.add_change(&mut x);
            self.ekf.x = x;
        }
        self.touched = [false; N];
        self.d = [0; N];
    }

    /// [`Ekf::update_ln`] within the block.
    pub fn update_ln(
        &mut self,
        nu: f32,
        h: &[f32; 4],
        i_off: usize,
        h_off: f32,
        r: f32,
        gate: f32,
    ) -> Update {
        let row = Row {
            h: *h,
            i_off,
            h_off,
            r,
            gate,
        };
        self.update(Innovation::Given(nu), &row).0
    }

    /// [`Ekf::update_ln`] within the block with the innovation taken at the current state:
    /// `nu = res - h (x - x_open)` for the row's residual `res` at the state the block was
    /// opened with (`h` over x, y, z, yaw, 1 for the common gain, `h_off` for the offset state
    /// `i_off`; the yaw change unwrapped). Returns the outcome and `nu`.
    pub fn update_ln_residual(
        &mut self,
        res: f32,
        h: &[f32; 4],
        i_off: usize,
        h_off: f32,
        r: f32,
        gate: f32,
    ) -> (Update, f32) {
        let row = Row {
            h: *h,
            i_off,
            h_off,
            r,
            gate,
        };
        self.update(Innovation::Residual(res), &row)
    }

    /// `res - h (x - x_open)` in f32 (the fallback's innovation).
    fn residual_f32(&self, res: f32, row: &Row) -> f32 {
        let (x, x0) = (self.x(), &self.x_open);
        let (i_off, h_off) = (row.i_off.min(N - 1), row.h_off);
        let (x, x0, h) = (sfv(x), sfv(*x0), sfv(row.h));
        let dx = |i: usize| x[i] - x0[i];
        let dpsi = sf(super::solve::wrap(dx(IPSI).get()));
        let hdx = h[0] * dx(IX) + h[1] * dx(IY) + h[2] * dx(IZ) + h[3] * dpsi;
        let hdx = hdx + dx(IC) + sf(h_off) * dx(i_off);
        (sf(res) - hdx).get()
    }

    fn update(&mut self, innov: Innovation, row: &Row) -> (Update, f32) {
        if self.fixed {
            // The integer innovation needs the change since the opening in `d` alone.
            let innov = match innov {
                Innovation::Residual(res) if self.rebased => {
                    Innovation::Given(self.residual_f32(res, row))
                }
                other => other,
            };
            let u = fixed_update(&mut self.d, &mut self.fp, &mut self.touched, innov, row);
            if let Some(u) = u {
                return u;
            }
            // The block form cannot take this update: f32 for it, then reload.
            self.flush();
            let nu = self.nu_f32(innov, row);
            let u = self.f32_update(nu, row);
            self.rebased = true;
            self.fixed = self.fp.load(&self.ekf.P);
            return (u, nu);
        }
        let nu = self.nu_f32(innov, row);
        self.rebased = true;
        (self.f32_update(nu, row), nu)
    }

    /// The fallback: [`Ekf::update_ln_f32`] on the f32 state and covariance.
    fn f32_update(&mut self, nu: f32, row: &Row) -> Update {
        let Row {
            h,
            i_off,
            h_off,
            r,
            gate,
        } = *row;
        self.ekf.update_ln_f32(nu, &h, i_off, h_off, r, gate)
    }

    fn nu_f32(&self, innov: Innovation, row: &Row) -> f32 {
        match innov {
            Innovation::Given(nu) => nu,
            Innovation::Residual(res) => self.residual_f32(res, row),
        }
    }
}

impl Drop for Block<'_> {
    fn drop(&mut self) {
        self.flush();
    }
}

/// One update in block floating point with its innovation, or `None` (nothing changed) when
/// the block form cannot take the Jacobian or the state change.
///
/// With `y = P hᵀ`: `y_i = 2^(f_i - P_EXP) Σ_j q_ij z_j` for `z_j = h_j 2^(f_j)`, the `z_j`
/// as integers `Y_j` on one power of two `2^(T - F32_SIGNIFICAND_EXP)`, so `y_i = acc_i 2^(f_i + T - Y_EXP)`
/// for `acc_i = Σ_j q_ij Y_j` (64-bit), shifted by `sa` to `A_i` in `[2^29, 2^30)` for the
/// largest. `S = hᵀ P h + r` with `hᵀ P h = 2^(2T + sa - HPH_EXP) Σ_j Y_j A_j`, and the downdate
/// `q_ij -= A_i A_j c`, `c = 2^(2T + 2 sa - HPH_EXP) / S`, as `(B_i A_j) >> B_FRACTION_BITS` with
/// `B_i = A_i c 2^B_FRACTION_BITS` (below `2^31`: `A_i² c <= q_ii < 2^30` by Cauchy–Schwarz, and the
/// largest `A_i` is at least `2^29`; checked).
///
/// The state change `dx_i = d_i 2^(f_i + KX)`: the update adds `y_i a` (`a = nu / S`) to `d_i`
/// as `A_i m_a 2^(T + sa + e_a - HPH_EXP - KX)` (`a = m_a 2^(e_a - F32_SIGNIFICAND_EXP)`), one rounding, and
/// `h dx = 2^(T - F32_SIGNIFICAND_EXP + KX) Σ_k Y_k d_k` for a residual innovation (`h_k 2^(f_k) = Y_k 2^(T - F32_SIGNIFICAND_EXP)`).
fn fixed_update(
    dx: &mut [i64; N],
    fp: &mut FixedP,
    touched: &mut [bool; N],
    innov: Innovation,
    row: &Row,
) -> Option<(Update, f32)> {
    let (i_off, r, gate) = (row.i_off, row.r, row.gate);
    if !(IC < i_off && i_off < N) {
        return None;
    }
    // |d| below the limit keeps every sum of products below 2^63.
    if dx.iter().fold(0u64, |m, v| m | v.unsigned_abs()) >= D_LIMIT {
        return None;
    }
    // The row's non-zeros: x, y, z, yaw, the common gain (1) and the channel's offset.
    let idx = row.indices();
    // Test-only injected bugs (`super::fault`): compiled away outside the tests.
    let idx = if fault::on(Fault::UpdateIndex) {
        [IX, IY, IY, IPSI, IC, i_off]
    } else {
        idx
    };
    let terms = if fault::on(Fault::UpdateDroppedTerm) {
        5
    } else {
        6
    };
    let hb = row.values().map(f32::to_bits);
    // t_k = e(h_k) + f of its state; T the largest of the non-zero ones.
    let mut t = [0i32; 6];
    let mut tmax = i32::MIN;
    for k in 0..6 {
        let e = ((hb[k] >> 23) & 0xff) as i32;
        if e == 0xff {
            return None;
        }
        // Zero and subnormal entries count as zero.
        if e != 0 {
            t[k] = e + fp.f[idx[k]];
            tmax = tmax.max(t[k]);
        }
    }
    let mut y = [0i32; 6];
    if tmax != i32::MIN {
        for k in 0..6 {
            let e = (hb[k] >> 23) & 0xff;
            if e == 0 {
                continue;
            }
            let m = ((hb[k] & 0x7f_ffff) | 0x80_0000) as i32;
            let s = tmax - t[k];
            let v = if s == 0 {
                m
            } else if s > 24 {
                0
            } else {
                (m + (1 << (s - 1))) >> s
            };
            y[k] = if hb[k] >> 31 != 0 { -v } else { v };
        }
    } else {
        tmax = 0;
    }
    let nu = match innov {
        Innovation::Given(nu) => nu,
        Innovation::Residual(res) => {
            // |Y| < 2^24, |d| < 2^36, six terms.
            let mut hd = 0i64;
            for k in 0..6 {
                hd += i64::from(y[k]) * dx[idx[k]];
            }
            (sf(res) - sf(i64_scaled(hd, tmax - F32_SIGNIFICAND_EXP + KX))).get()
        }
    };
    let q = &fp.q;
    // acc_i = Σ_k q[i][idx_k] Y_k: |q| < 2^31, |Y| < 2^24, six terms.
    // (Built in place: a zeroed array filled afterwards costs a memset per update.)
    let acc: [i64; N] = core::array::from_fn(|i| {
        let row = &q[i];
        let mut s = 0i64;
        for k in 0..terms {
            s += i64::from(row[idx[k]]) * i64::from(y[k]);
        }
        s
    });
    let amax = acc.iter().fold(0u64, |m, a| m | a.unsigned_abs());
    // A_i = acc_i 2^-sa, the largest in [2^29, 2^30) (or all zero).
    let sa = if amax == 0 {
        0
    } else {
        63 - A_TOP_BIT - amax.leading_zeros() as i32
    };
    let mut a_fix = [0i32; N];
    for (o, a) in a_fix.iter_mut().zip(acc.iter()) {
        *o = if sa <= 0 {
            (*a << -sa) as i32
        } else {
            ((*a + (1i64 << (sa - 1))) >> sa) as i32
        };
    }
    let mut shs = 0i64;
    for k in 0..6 {
        shs += i64::from(y[k]) * i64::from(a_fix[idx[k]]);
    }
    let s = sf(i64_scaled(shs, 2 * tmax + sa - HPH_EXP)) + sf(r);
    if !s.gt_finite(0.0) {
        return Some((Update::Degenerate, nu));
    }
    let inv_s = sf(1.0) / s;
    if sf(nu) * sf(nu) * inv_s > sf(gate) {
        return Some((Update::Gated, nu));
    }
    // B_i = A_i · inv_s · 2^(2T + 2 sa - HPH_EXP + B_FRACTION_BITS), from the significand of
    // inv_s.
    let cb = inv_s.get().to_bits();
    let ec = ((cb >> 23) & 0xff) as i32;
    if ec == 0 || ec == 0xff {
        return None;
    }
    let mc = i64::from((cb & 0x7f_ffff) | 0x80_0000);
    let sb = B_SHIFT_EXP - ec - 2 * tmax - 2 * sa;
    if !(1..63).contains(&sb) {
        return None;
    }
    let mut b_fix = [0i32; N];
    for (o, a) in b_fix.iter_mut().zip(a_fix.iter()) {
        let v = (i64::from(*a) * mc + (1i64 << (sb - 1))) >> sb;
        if v.unsigned_abs() >= 1 << 31 {
            return None;
        }
        *o = v as i32;
    }
    let a = (sf(nu) * inv_s).get();
    let ab = a.to_bits();
    let ea = ((ab >> 23) & 0xff) as i32;
    // A non-finite gain (a NaN innovation) is the f32 update's to propagate.
    if ea == 0xff {
        return None;
    }
    // d_i += A_i m_a 2^sx (|A_i m_a| < 2^54): up to GAIN_STEP_MAX_SHIFT bits of left shift fit.
    let sx = tmax + sa + ea - HPH_EXP - KX;
    if sx > GAIN_STEP_MAX_SHIFT {
        return None;
    }
    // Nothing can fail from here on.
    if ea != 0 {
        let ma = i64::from((ab & 0x7f_ffff) | 0x80_0000);
        let ma = if ab >> 31 != 0 { -ma } else { ma };
        for i in 0..N {
            if a_fix[i] != 0 {
                let p = i64::from(a_fix[i]) * ma;
                dx[i] += if sx >= 0 {
                    p << sx
                } else if sx > -63 {
                    (p + (1i64 << (-sx - 1))) >> -sx
                } else {
                    0
                };
            }
        }
    }
    let q = &mut fp.q;
    for i in 0..N {
        if a_fix[i] == 0 {
            continue;
        }
        touched[i] = true;
        let bi = i64::from(b_fix[i]);
        let d = q[i][i].wrapping_sub(b_times_a(bi, a_fix[i]));
        // Round-off must never make a variance non-positive.
        q[i][i] = d.max(1);
        for j in (i + 1)..N {
            if a_fix[j] != 0 {
                let c = b_times_a(bi, a_fix[j]);
                let v = q[i][j].wrapping_sub(c);
                q[i][j] = v;
                q[j][i] = v;
            }
        }
    }
    for i in 0..N {
        if a_fix[i] != 0 && fp.q[i][i] < RENORMALISE_BELOW {
            // The state change's unit follows f_i: scaling the row up by 2^k scales d_i too.
            let k = if dx[i].unsigned_abs() < D_LIMIT {
                fp.renormalise(i)
            } else {
                None
            };
            match k {
                Some(k) => dx[i] <<= k,
                // Only a covariance far from positive definite (or a state change beyond the
                // limit) gets here: the row keeps its scale (fewer bits; the bounds above are
                // checked on every update).
                None => return Some((Update::Used, nu)),
            }
        }
    }
    Some((Update::Used, nu))
}

#[cfg(test)]
mod tests {
    use super::super::ekf::tests::{covariance, jacobian};
    use super::super::ekf::{IO, Update};
    use super::*;

    use crate::testing::XorShift as Rng;

    #[test]
    fn block_floating_point_update_matches_f32() {
        let mut rng = Rng(0x1234_5678_9abc_def1);
        let mut worst = 0.0f64;
        for case in 0..4000 {
            let learnt = case % 4 != 0;
            let p = covariance(&mut rng, learnt);
            let x: [f32; N] = core::array::from_fn(|_| rng.sym_f32());
            let h = jacobian(&mut rng);
            let h_off = if learnt {
                1.0 / (0.05 + rng.sym_f32().abs())
            } else {
                0.0
            };
            let nu = rng.sym_f32() * 0.05;
            let i_off = IO + case % 3;
            let mut a = Ekf { x, P: p };
            let mut b = a;
            let ua = a.update_ln(nu, &h, i_off, h_off, 1e-4, 1e9);
            let ub = b.update_ln_f32(nu, &h, i_off, h_off, 1e-4, 1e9);
            assert_eq!(ua, ub);
            for i in 0..N {
                // State: the gain times the innovation, to f32 rounding of P hᵀ (relative
                // 2^-24 per term, a few terms) relative to the step's size.
                let step = (f64::from(b.x[i]) - f64::from(x[i])).abs();
                let dx = (f64::from(a.x[i]) - f64::from(b.x[i])).abs();
                assert!(
                    dx <= 1e-5 * step + 1e-6 * f64::from(x[i].abs()) + 1e-12,
                    "x[{i}] {dx:e}"
                );
                for j in 0..N {
                    // Covariance: relative to sqrt(P_ii P_jj) of the prior, the error of f32
                    // sums of a few terms (~1e-7) in either form.
                    let norm = (f64::from(p[i][i]) * f64::from(p[j][j])).sqrt();
                    let e = (f64::from(a.P[i][j]) - f64::from(b.P[i][j])).abs() / norm;
                    worst = worst.max(e);
                    assert!(
                        e < 2e-6,
                        "P[{i}][{j}] {} vs {} ({e:e})",
                        a.P[i][j],
                        b.P[i][j]
                    );
                    assert_eq!(a.P[i][j].to_bits(), a.P[j][i].to_bits());
                }
            }
            if !learnt {
                // Uncoupled offset rows are left exactly as they were.
                for i in IO..N {
                    assert_eq!(a.x[i].to_bits(), x[i].to_bits());
                    for j in 0..N {
                        assert_eq!(a.P[i][j].to_bits(), p[i][j].to_bits());
                    }
                }
            }
        }
        assert!(worst > 0.0);
    }

    #[test]
    fn a_block_of_updates_matches_sequential_f32_updates() {
        let mut rng = Rng(0x005e_ed0f_b10c);
        for case in 0..500 {
            let p = covariance(&mut rng, case % 5 != 0);
            let x: [f32; N] = core::array::from_fn(|_| rng.sym_f32());
            let mut a = Ekf { x, P: p };
            let mut b = a;
            let mut blk = a.block();
            let mut steps = [0.0f32; N];
            for k in 0..6 {
                let before = b.x;
                let h = jacobian(&mut rng);
                let h_off = if case % 5 != 0 {
                    2.0 + rng.sym_f32()
                } else {
                    0.0
                };
                let i_off = IO + k % 3;
                let res = rng.sym_f32() * 0.05;
                // Odd rows give the innovation, even rows the residual at the opening state
                // (the estimator's form), taken to the block's current state: checked against
                // the same in f64.
                let (ua, ub) = if k % 2 == 1 {
                    let ua = blk.update_ln(res, &h, i_off, h_off, 1e-4, 1e9);
                    (ua, b.update_ln_f32(res, &h, i_off, h_off, 1e-4, 1e9))
                } else {
                    let xa = blk.x();
                    let nonzeros = Row {
                        h,
                        i_off,
                        h_off,
                        r: 1e-4,
                        gate: 1e9,
                    };
                    let (row, idx) = (nonzeros.values(), nonzeros.indices());
                    let terms = idx.map(|i| f64::from(xa[i]) - f64::from(x[i]));
                    let hdx: f64 = (0..6).map(|k| f64::from(row[k]) * terms[k]).sum();
                    let size: f64 = (0..6).map(|k| (f64::from(row[k]) * terms[k]).abs()).sum();
                    let (ua, nu_a) = blk.update_ln_residual(res, &h, i_off, h_off, 1e-4, 1e9);
                    // The integer dot product: each term's h to 2^-24 of the largest one's
                    // (aligned), its state change to 2^-25 of a standard deviation (and the
                    // block state's own f32 rounding, 2^-24 of |x|, in the reference).
                    let xround: f64 = (0..6)
                        .map(|k| (f64::from(row[k]) * f64::from(xa[idx[k]])).abs() * 6e-8)
                        .sum();
                    let tol = 4e-7 * size + xround + 1e-7 * f64::from(res).abs() + 1e-12;
                    let e = (f64::from(nu_a) - (f64::from(res) - hdx)).abs();
                    assert!(e <= tol, "{case}/{k}: nu {nu_a:e}, error {e:e} > {tol:e}");
                    (ua, b.update_ln_f32(nu_a, &h, i_off, h_off, 1e-4, 1e9))
                };
                assert_eq!(ua, ub);
                // The state is current within the block: the f32 path's state to the rounding
                // of the gains, which the earlier updates' covariance round-off (~1e-6
                // relative) also moves: 1e-4 of the steps so far (a wrong power of two in the
                // block form would be off by 50 % or more).
                for i in 0..N {
                    steps[i] += (b.x[i] - before[i]).abs();
                    let d = (blk.x()[i] - b.x[i]).abs();
                    assert!(
                        d <= 1e-4 * steps[i] + 1e-7,
                        "{case} x{i}: {d:e} of {:e}",
                        steps[i]
                    );
                }
            }
            let mid = blk.covariance();
            drop(blk);
            assert_eq!(mid, a.P);
            for i in 0..N {
                for j in 0..N {
                    let norm = (f64::from(p[i][i]) * f64::from(p[j][j])).sqrt();
                    let e = (f64::from(a.P[i][j]) - f64::from(b.P[i][j])).abs() / norm;
                    // Six updates: six times the tolerance of one.
                    assert!(e < 1.2e-5, "{case} P[{i}][{j}] {e:e}");
                }
            }
        }
    }

    /// The scalar update in f64 (the reference): row `h` over x, y, z, yaw, 1 for the common
    /// gain, `h_off` at `i_off`.
    fn update_f64(x: &mut [f64; N], p: &mut [[f64; N]; N], row: &[f64; N], nu: f64, r: f64) {
        let ph: [f64; N] = core::array::from_fn(|i| (0..N).map(|j| p[i][j] * row[j]).sum());
        let s: f64 = (0..N).map(|i| row[i] * ph[i]).sum::<f64>() + r;
        for i in 0..N {
            x[i] += ph[i] * nu / s;
            for j in 0..N {
                p[i][j] -= ph[i] * ph[j] / s;
            }
        }
    }

    /// Residual rows in a block that falls back to the f32 update midway (a row on an index the
    /// block form does not take: flushed, updated in f32, reloaded, the later residuals taken
    /// from the rebased state) and with measurements precise enough to shrink variances by
    /// 2^4 and more in one update (rows renormalised, their state change shifted with them):
    /// against the same updates in f64, the block's innovations and states are no further off
    /// than the plain f32 filter's (plus the f32 rounding of the state itself).
    #[test]
    fn residual_rows_survive_fallbacks_and_renormalisation() {
        let mut rng = Rng(0x00fa_11ba_c4ed);
        let mut renormalised = 0;
        let (mut worst_block, mut worst_f32) = (0.0f64, 0.0f64);
        for case in 0..400 {
            let p = covariance(&mut rng, true);
            let x: [f32; N] = core::array::from_fn(|_| rng.sym_f32());
            let mut a = Ekf { x, P: p };
            let mut b = a;
            let mut xe = x.map(f64::from);
            let mut pe = p.map(|row| row.map(f64::from));
            // Precise rows: r far below h P h^T shrinks the variances along h by orders.
            let r = if case % 2 == 0 { 1e-4 } else { 1e-6 };
            let mut blk = a.block();
            for k in 0..6 {
                let h = jacobian(&mut rng);
                let h_off = 2.0 + rng.sym_f32();
                // Row 2 on x's index as its "offset": the block form refuses it.
                let i_off = if k == 2 { IX } else { IO + k % 3 };
                let mut row = [0.0f64; N];
                for i in 0..4 {
                    row[i] = f64::from(h[i]);
                }
                row[IC] = 1.0;
                row[i_off] += f64::from(h_off);
                let res = rng.sym_f32() * 0.05;
                // The exact innovation at the exact state.
                let nu_e = f64::from(res)
                    - (0..N)
                        .map(|i| row[i] * (xe[i] - f64::from(x[i])))
                        .sum::<f64>();
                let q_before = blk.fp.q;
                let x_now = blk.x();
                let (ua, nu_a) = blk.update_ln_residual(res, &h, i_off, h_off, r, 1e9);
                // The innovation's error is the state's (h times it) plus the f32 rounding of
                // a six-term dot product and a difference (a few ulp of the terms).
                let by_state: f64 = (0..N)
                    .map(|i| (row[i] * (f64::from(x_now[i]) - xe[i])).abs())
                    .sum();
                let size: f64 = (0..N)
                    .map(|i| (row[i] * (f64::from(x_now[i]) - f64::from(x[i]))).abs())
                    .sum::<f64>()
                    + f64::from(res).abs();
                let e_nu = (f64::from(nu_a) - nu_e).abs();
                assert!(
                    e_nu <= by_state + 4e-7 * size + 1e-12,
                    "{case}/{k}: nu error {e_nu:e} > {by_state:e} + {:e}",
                    4e-7 * size
                );
                if (0..N).any(|i| blk.fp.q[i][i] > q_before[i][i]) {
                    renormalised += 1;
                }
                let nu_b = {
                    let dx = |i: usize| f64::from(b.x[i]) - f64::from(x[i]);
                    (f64::from(res) - (0..N).map(|i| row[i] * dx(i)).sum::<f64>()) as f32
                };
                assert_eq!(ua, b.update_ln_f32(nu_b, &h, i_off, h_off, r, 1e9));
                update_f64(&mut xe, &mut pe, &row, nu_e, f64::from(r));
                let xa = blk.x();
                // Errors against f64 relative to the state's standard deviation; the f32
                // rounding of the state itself (2^-24 |x|) allowed on top.
                for i in 0..N {
                    let sd = pe[i][i].max(1e-30).sqrt();
                    let round = 6e-8 * xe[i].abs();
                    let ea = ((f64::from(xa[i]) - xe[i]).abs() - round).max(0.0) / sd;
                    let eb = ((f64::from(b.x[i]) - xe[i]).abs() - round).max(0.0) / sd;
                    worst_block = worst_block.max(ea);
                    worst_f32 = worst_f32.max(eb);
                }
            }
        }
        std::println!(
            "worst state error / sd: block {worst_block:.2e}, f32 {worst_f32:.2e}; {renormalised} renormalising updates"
        );
        // No further off than f32 (a wrong power of two would be off by the whole step, ~1 sd).
        assert!(
            worst_block <= 2.0 * worst_f32 + 1e-6,
            "{worst_block:e} vs {worst_f32:e}"
        );
        // The precise half renormalises rows.
        assert!(renormalised > 100, "{renormalised}");
    }

    #[test]
    fn block_floating_point_gates_and_falls_back() {
        let mut rng = Rng(0x0bad_cafe_f00d_d00d);
        let p = covariance(&mut rng, true);
        let h = [1.0, -2.0, 3.0, 0.1];
        // Gated: nothing changes.
        let mut a = Ekf { x: [0.0; N], P: p };
        assert_eq!(a.update_ln(10.0, &h, IO, 2.0, 1e-4, 9.0), Update::Gated);
        assert_eq!(a.P, p);
        // A zero variance has no block form: the f32 update runs, bit for bit.
        let mut p0 = p;
        for k in 0..N {
            p0[IO][k] = 0.0;
            p0[k][IO] = 0.0;
        }
        let mut a = Ekf { x: [0.5; N], P: p0 };
        let mut b = a;
        assert_eq!(
            a.update_ln(0.01, &h, IO + 1, 2.0, 1e-4, 9.0),
            b.update_ln_f32(0.01, &h, IO + 1, 2.0, 1e-4, 9.0)
        );
        assert_eq!(a, b);
    }

    #[test]
    fn scaled_conversions_are_exact_where_representable() {
        for q in [
            1i32,
            -1,
            3,
            1 << 28,
            -(1 << 29) - 12345,
            i32::MAX,
            i32::MIN + 1,
            0x00ff_ffff,
        ] {
            for e in [-156i32, -40, 0, 20] {
                let want = f64::from(q) * 2f64.powi(e);
                let got = i32_scaled(q, e);
                // Below the normal range the result is flushed to zero.
                let want = if want.abs() < f64::from(f32::MIN_POSITIVE) {
                    0.0
                } else {
                    want
                };
                assert_eq!(got, want as f32, "{q} 2^{e}");
            }
        }
        for a in [1i64, -7, 1 << 40, -(1 << 53) - 1, i64::MAX / 3] {
            let want = (a as f64) * 2f64.powi(-100);
            // f64 holds 53 bits: the f32 rounding of the exact value, where f64 is exact.
            if a.unsigned_abs() < 1 << 53 {
                assert_eq!(i64_scaled(a, -100), want as f32, "{a}");
            }
        }
        // to_fixed and back on a diagonal entry is exact (its 24 bits fit).
        for v in [1e-12f32, 3.7e-5, 0.25, 1.0, 12345.678] {
            let f = ((v.to_bits() >> 23) as i32 + 1) >> 1;
            let q = to_fixed(v.to_bits(), 2 * f).unwrap();
            assert!((1 << 28..1 << 30).contains(&q));
            assert_eq!(i32_scaled(q, 2 * f - 156), v);
        }
    }
}
