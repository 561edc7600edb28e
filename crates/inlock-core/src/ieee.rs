//! Bit-exact IEEE-754 single precision by integer operations, for the soft-float Cortex-M4.
//!
//! On the MCU every f32 operation is a library call (`__aeabi_fmul`, `__aeabi_fadd`,
//! `__aeabi_fcmpgt`, ...). The functions here compute the same bits (round to nearest, ties to
//! even; NaN and signed zeros as IEEE-754 has them) with integer operations inlined at the call
//! site, cheaper than the call, and take the ordinary operation for the rare operands their
//! fast path does not cover. Host and MCU therefore agree bit for bit, and each function is
//! checked against the native operation in the tests below.
//!
//! [`Sf32`] wraps an f32 so that `+ - * <` are these operations: the estimator's arithmetic
//! reads like its equations and costs what the hand-inlined calls cost. Division, negation and
//! square roots stay the ordinary ones (a negation is a sign flip; there is no cheaper exact
//! division or square root).

use core::cmp::Ordering;
use core::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// `x`, hidden from the optimiser. LLVM treats a soft-float operation as cheap and executes
/// both arms of a short branch followed by a select, which would make every skipped product
/// below cost its full soft-float call anyway; an opaque operand in each arm keeps the
/// branch (cost: a store and a load, only on the arm taken).
#[inline(always)]
pub fn opaque(x: f32) -> f32 {
    core::hint::black_box(x)
}

/// The bit pattern of `x`, hidden from the optimiser: LLVM turns bit tests on floats back
/// into soft-float compares (`x.to_bits() << 1 == 0` into `x == 0.0`, a library call),
/// and `f32::is_finite` is itself a float compare.
#[inline(always)]
pub fn bits(x: f32) -> u32 {
    core::hint::black_box(x.to_bits())
}

/// `x.is_finite()` by integer test of the exponent.
#[inline(always)]
pub fn finite(x: f32) -> bool {
    bits(x) & 0x7f80_0000 != 0x7f80_0000
}

/// `lo < x && x.is_finite()` for `lo` +0.0 or positive finite, by integer compare (positive
/// floats order like their bit patterns; negatives and NaN fall outside the interval).
#[inline(always)]
pub fn gt_finite(x: f32, lo: f32) -> bool {
    let b = bits(x);
    b > lo.to_bits() && b < 0x7f80_0000
}

/// Ordering key of a non-NaN bit pattern: integers that order like the floats (-0 just
/// below +0).
#[inline(always)]
fn order_key(b: u32) -> i32 {
    let i = b as i32;
    i ^ ((((i >> 31) as u32) >> 1) as i32)
}

/// `x > t` exactly as IEEE-754 (false when either is NaN, `+0 > -0` false), by integer
/// operations: a soft-float compare is a library call on the MCU.
#[inline(always)]
pub fn gt(x: f32, t: f32) -> bool {
    let (a, b) = (bits(x), bits(t));
    let (ma, mb) = (a & 0x7fff_ffff, b & 0x7fff_ffff);
    if ma > 0x7f80_0000 || mb > 0x7f80_0000 || (ma | mb) == 0 {
        return false;
    }
    order_key(a) > order_key(b)
}

/// `x >= t` exactly as IEEE-754 (false when either is NaN, `-0 >= +0` true).
#[inline(always)]
pub fn ge(x: f32, t: f32) -> bool {
    let (a, b) = (bits(x), bits(t));
    let (ma, mb) = (a & 0x7fff_ffff, b & 0x7fff_ffff);
    if ma > 0x7f80_0000 || mb > 0x7f80_0000 {
        return false;
    }
    (ma | mb) == 0 || order_key(a) >= order_key(b)
}

/// `2 x`, exactly, by incrementing the exponent (a soft-float multiplication is a
/// library call on the MCU; LLVM turns `2.0 * x` into `x + x`, which costs more). Zero,
/// subnormal, overflowing and non-finite inputs take the ordinary multiplication.
#[inline]
pub fn twice(x: f32) -> f32 {
    let b = x.to_bits();
    if ((b >> 23) & 0xff).wrapping_sub(1) < 253 {
        f32::from_bits(b + (1 << 23))
    } else {
        x * opaque(2.0)
    }
}

/// `x / 2`, exactly, by decrementing the exponent where the result stays normal (otherwise
/// the ordinary multiplication by 0.5).
#[inline]
pub fn half(x: f32) -> f32 {
    let b = x.to_bits();
    if ((b >> 23) & 0xff).wrapping_sub(2) < 253 {
        f32::from_bits(b - (1 << 23))
    } else {
        x * opaque(0.5)
    }
}

/// `a * b`, exactly as IEEE-754 (round to nearest, ties to even) — the same bits as the
/// hardware or soft-float multiplication — by integer operations inlined at the call site: on
/// the soft-float Cortex-M4 this fast path (one `umull`) is shorter than the library call
/// `__aeabi_fmul` and saves the call (`cargo xtask mcu-bench` measures the steps that use it).
/// Operands that are zero, subnormal, infinite or NaN, and results that underflow, take the
/// ordinary multiplication (an overflow rounds to infinity here as there).
/// Checked bit for bit against the native multiplication in the unit tests.
#[inline(always)]
pub fn fmul(a: f32, b: f32) -> f32 {
    // Plain `to_bits` (no black box, which would cost a store and a load per operand): these
    // range tests stay integer compares (checked in the disassembly).
    let (x, y) = (a.to_bits(), b.to_bits());
    // Both operands normal and finite: twice the bits, less the smallest normal's, below 254
    // binades.
    if (x << 1).wrapping_sub(1 << 24) < 254 << 24 && (y << 1).wrapping_sub(1 << 24) < 254 << 24 {
        let (ex, ey) = ((x >> 23) & 0xff, (y >> 23) & 0xff);
        // Significands with the implicit bit at bit 31: the product is in [2^62, 2^64).
        let mx = (x << 8) | 0x8000_0000;
        let my = (y << 8) | 0x8000_0000;
        let p = u64::from(mx) * u64::from(my);
        // High word with the low word folded into a sticky bit.
        let mut hi = (p >> 32) as u32 | u32::from(p as u32 != 0);
        let top = hi >> 31;
        hi <<= 1 - top;
        // Biased exponent of the result minus one (the implicit bit of `m` adds it back).
        let eb = (ex + ey + top).wrapping_sub(128);
        let m = hi >> 8;
        // Round to nearest even on the 8 bits below the significand.
        let m = m + (((hi & 0xff) + (m & 1) + 0x7f) >> 8);
        if eb <= 253 {
            return f32::from_bits(((x ^ y) & 0x8000_0000) | ((eb << 23) + m));
        }
    }
    // A zero times a finite number is the zero of the product's sign (exact; the geometry
    // has many exact zeros: a level tilt, PD A at the origin).
    let (zx, zy) = (x << 1 == 0, y << 1 == 0);
    if (zx && (y << 1) < 0xff00_0000) || (zy && (x << 1) < 0xff00_0000) {
        return f32::from_bits((x ^ y) & 0x8000_0000);
    }
    a * opaque(b)
}

/// `a + b`, exactly as IEEE-754 (round to nearest, ties to even), by integer operations inlined
/// at the call site (the soft-float `__aeabi_fadd` / `__aeabi_fsub` calls cost ~60 / ~70
/// instructions on the Cortex-M4). Operands that are zero, subnormal, infinite or NaN, and
/// results that underflow or overflow, take the ordinary addition. Checked bit for bit against
/// the native addition in the unit tests.
#[inline(always)]
pub fn fadd(a: f32, b: f32) -> f32 {
    let (x, y) = (a.to_bits(), b.to_bits());
    if (x << 1).wrapping_sub(1 << 24) < 254 << 24 && (y << 1).wrapping_sub(1 << 24) < 254 << 24 {
        // The operand of larger magnitude first.
        let (hi, lo) = if (x << 1) >= (y << 1) { (x, y) } else { (y, x) };
        let eh = (hi >> 23) & 0xff;
        let sh = eh - ((lo >> 23) & 0xff);
        if sh > 25 {
            // |lo| < ulp(hi) / 4: the sum rounds to hi.
            return f32::from_bits(hi);
        }
        // Significands at bits 29..6 (6 guard bits, 2 bits of headroom).
        let mh = ((hi << 8) | 0x8000_0000) >> 2;
        let ml0 = ((lo << 8) | 0x8000_0000) >> 2;
        // Aligned, with the bits shifted out folded into a sticky bit.
        let t = ml0 >> sh;
        let ml = t | u32::from(t << sh != ml0);
        let (v, e) = if (x ^ y) >> 31 == 0 {
            let v = mh + ml;
            if v >= 1 << 30 {
                ((v >> 1) | (v & 1), eh + 1)
            } else {
                (v, eh)
            }
        } else {
            let v = mh - ml;
            if v == 0 {
                return 0.0;
            }
            // v < 2^30; a shift by more than one only after an exact cancellation (sh <= 1).
            let s = v.leading_zeros() - 2;
            (v << s, eh.wrapping_sub(s))
        };
        let m = v >> 6;
        let m = m + (((v & 0x3f) + (m & 1) + 0x1f) >> 6);
        let eb = e.wrapping_sub(1);
        if eb <= 253 {
            return f32::from_bits((hi & 0x8000_0000) | ((eb << 23) + m));
        }
    }
    // A zero operand and a finite one: the other operand (exact), or for two zeros +0 unless
    // both are -0 (round to nearest).
    let (fx, fy) = ((x << 1) < 0xff00_0000, (y << 1) < 0xff00_0000);
    if fx && fy {
        if y << 1 == 0 {
            return f32::from_bits(if x << 1 == 0 { x & y } else { x });
        }
        if x << 1 == 0 {
            return f32::from_bits(y);
        }
    }
    a + opaque(b)
}

/// `a - b` by [`fadd`] (the sign flip is exact).
#[inline(always)]
pub fn fsub(a: f32, b: f32) -> f32 {
    fadd(a, -b)
}

/// `v.clamp(-lim, lim)` for `lim > 0` by integer compares on the bit patterns (a soft-float
/// compare is a call): the same result for every `v`, NaN included.
#[inline(always)]
pub fn clamp_sym(v: f32, lim: f32) -> f32 {
    let (b, l) = (v.to_bits(), lim.to_bits());
    let m = b & 0x7fff_ffff;
    if m > l && m <= 0x7f80_0000 {
        f32::from_bits((b & 0x8000_0000) | l)
    } else {
        v
    }
}

/// `v.max(0.0)` as `libm::fmaxf` computes it (NaN → 0, `-0` stays) by integer compares.
#[inline(always)]
pub fn max0(v: f32) -> f32 {
    let b = bits(v);
    if b > 0x8000_0000 || b & 0x7fff_ffff > 0x7f80_0000 {
        0.0
    } else {
        v
    }
}

/// The arithmetic [`add_nz`] and [`lin2`] are written over: plain `f32` (the ordinary
/// operations, soft-float calls on the MCU) or [`Sf32`] (the inlined ones).
pub trait Arith: Copy + Add<Output = Self> + Mul<Output = Self> {
    /// Zero.
    const ZERO: Self;
    /// The value, hidden from the optimiser ([`opaque`]).
    fn opaque(self) -> Self;
    /// Whether the value is ±0, by an integer test on its hidden bit pattern.
    fn is_zero(self) -> bool;
}

impl Arith for f32 {
    const ZERO: Self = 0.0;
    #[inline(always)]
    fn opaque(self) -> Self {
        opaque(self)
    }
    #[inline(always)]
    fn is_zero(self) -> bool {
        bits(self) << 1 == 0
    }
}

impl Arith for Sf32 {
    const ZERO: Self = Sf32(0.0);
    #[inline(always)]
    fn opaque(self) -> Self {
        Sf32(opaque(self.0))
    }
    #[inline(always)]
    fn is_zero(self) -> bool {
        Sf32::is_zero(self)
    }
}

/// `a + b` where `b` comes from [`lin2`] on geometry constants: skipped when `b` is ±0.
#[inline(always)]
pub fn add_nz<T: Arith>(a: T, b: T) -> T {
    if b.is_zero() { a } else { a + b.opaque() }
}

/// `a x + b y` where `x`, `y` are constants of the geometry: a product whose constant is ±0 is
/// skipped (on the soft-float MCU each saves a multiplication and an addition). Same value as
/// the plain expression for finite `a`, `b`, up to the sign of a zero result.
#[inline(always)]
pub fn lin2<T: Arith>(a: T, x: T, b: T, y: T) -> T {
    match (x.is_zero(), y.is_zero()) {
        (true, true) => T::ZERO,
        (true, false) => b * y.opaque(),
        (false, true) => a * x.opaque(),
        (false, false) => a * x.opaque() + b * y,
    }
}

/// An f32 whose `+ - *` are [`fadd`], [`fsub`], [`fmul`] and whose comparisons are [`gt`] /
/// [`ge`]: the same bits as the plain f32 expression, at the cost of the integer operations
/// (the product inlined, the sum and difference one call each).
/// `/`, unary `-` and [`Sf32::sqrt`] are the ordinary operations.
#[repr(transparent)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sf32(pub f32);

/// `Sf32(v)`, short for constants in expressions.
#[inline(always)]
pub const fn sf(v: f32) -> Sf32 {
    Sf32(v)
}

impl Sf32 {
    /// The plain value.
    #[inline(always)]
    pub const fn get(self) -> f32 {
        self.0
    }
    /// Square root (`libm::sqrtf`).
    #[inline(always)]
    pub fn sqrt(self) -> Self {
        Sf32(libm::sqrtf(self.0))
    }
    /// `2 x`, exactly ([`twice`]).
    #[inline(always)]
    pub fn twice(self) -> Self {
        Sf32(twice(self.0))
    }
    /// `x / 2`, exactly ([`half`]).
    #[inline(always)]
    pub fn half(self) -> Self {
        Sf32(half(self.0))
    }
    /// Neither infinite nor NaN ([`finite`]).
    #[inline(always)]
    pub fn finite(self) -> bool {
        finite(self.0)
    }
    /// `lo < x` and finite ([`gt_finite`]).
    #[inline(always)]
    pub fn gt_finite(self, lo: f32) -> bool {
        gt_finite(self.0, lo)
    }
    /// Clamped to `[-lim, lim]` ([`clamp_sym`]).
    #[inline(always)]
    pub fn clamp_sym(self, lim: f32) -> Self {
        Sf32(clamp_sym(self.0, lim))
    }
    /// The value hidden from the optimiser ([`opaque`]).
    #[inline(always)]
    pub fn opaque(self) -> Self {
        Sf32(opaque(self.0))
    }
    /// ±0, by an integer test on the hidden bit pattern ([`bits`]).
    #[inline(always)]
    pub fn is_zero(self) -> bool {
        bits(self.0) << 1 == 0
    }
}

impl From<f32> for Sf32 {
    #[inline(always)]
    fn from(v: f32) -> Self {
        Sf32(v)
    }
}

impl From<Sf32> for f32 {
    #[inline(always)]
    fn from(v: Sf32) -> Self {
        v.0
    }
}

// The sum (and the difference below) is one function, called, not inlined: its fast path is
// several times the code of the product's, and inlined at every use it filled most of the full
// image's flash. A call costs a few instructions more than the inlined form and stays cheaper
// than the soft-float library's `__aeabi_fadd`. The product stays inlined: outlining it as well
// puts full mode's tracking frame over its instruction goal. `cargo xtask flash --mode full`
// prints the image's size, `cargo xtask mcu-bench --mode full` the cost per frame.
impl Add for Sf32 {
    type Output = Sf32;
    #[inline(never)]
    fn add(self, b: Sf32) -> Sf32 {
        Sf32(fadd(self.0, b.0))
    }
}

// Called, not inlined: see `Add`.
impl Sub for Sf32 {
    type Output = Sf32;
    #[inline(never)]
    fn sub(self, b: Sf32) -> Sf32 {
        Sf32(fsub(self.0, b.0))
    }
}

impl Mul for Sf32 {
    type Output = Sf32;
    #[inline(always)]
    fn mul(self, b: Sf32) -> Sf32 {
        Sf32(fmul(self.0, b.0))
    }
}

impl Div for Sf32 {
    type Output = Sf32;
    #[inline(always)]
    fn div(self, b: Sf32) -> Sf32 {
        Sf32(self.0 / b.0)
    }
}

impl Neg for Sf32 {
    type Output = Sf32;
    #[inline(always)]
    fn neg(self) -> Sf32 {
        Sf32(-self.0)
    }
}

impl AddAssign for Sf32 {
    #[inline(always)]
    fn add_assign(&mut self, b: Sf32) {
        *self = *self + b;
    }
}

impl SubAssign for Sf32 {
    #[inline(always)]
    fn sub_assign(&mut self, b: Sf32) {
        *self = *self - b;
    }
}

impl MulAssign for Sf32 {
    #[inline(always)]
    fn mul_assign(&mut self, b: Sf32) {
        *self = *self * b;
    }
}

impl PartialOrd for Sf32 {
    fn partial_cmp(&self, other: &Sf32) -> Option<Ordering> {
        self.0.partial_cmp(&other.0)
    }
    #[inline(always)]
    fn lt(&self, other: &Sf32) -> bool {
        gt(other.0, self.0)
    }
    #[inline(always)]
    fn le(&self, other: &Sf32) -> bool {
        ge(other.0, self.0)
    }
    #[inline(always)]
    fn gt(&self, other: &Sf32) -> bool {
        gt(self.0, other.0)
    }
    #[inline(always)]
    fn ge(&self, other: &Sf32) -> bool {
        ge(self.0, other.0)
    }
}

/// `[f32; N]` as `[Sf32; N]`.
#[inline(always)]
pub fn sfv<const K: usize>(v: [f32; K]) -> [Sf32; K] {
    v.map(Sf32)
}

/// `[Sf32; N]` as `[f32; N]`.
#[inline(always)]
pub fn f32v<const K: usize>(v: [Sf32; K]) -> [f32; K] {
    v.map(Sf32::get)
}

/// An f32 vector viewed as [`Sf32`]s, in place.
#[inline(always)]
pub fn sf_vec_mut<const K: usize>(v: &mut [f32; K]) -> &mut [Sf32; K] {
    // SAFETY: `Sf32` is `repr(transparent)` over `f32`: the arrays have the same layout and
    // validity, and the borrow is carried over.
    unsafe { &mut *(v as *mut [f32; K]).cast::<[Sf32; K]>() }
}

/// An f32 matrix viewed as [`Sf32`]s, in place.
#[inline(always)]
pub fn sf_mat_mut<const R: usize, const C: usize>(m: &mut [[f32; C]; R]) -> &mut [[Sf32; C]; R] {
    // SAFETY: as in `sf_vec_mut`.
    unsafe { &mut *(m as *mut [[f32; C]; R]).cast::<[[Sf32; C]; R]>() }
}

/// An f32 matrix viewed as [`Sf32`]s.
#[inline(always)]
pub fn sf_mat<const R: usize, const C: usize>(m: &[[f32; C]; R]) -> &[[Sf32; C]; R] {
    // SAFETY: as in `sf_vec_mut`.
    unsafe { &*(m as *const [[f32; C]; R]).cast::<[[Sf32; C]; R]>() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_compares_match_float_compares() {
        let mut vals = std::vec![
            0.0f32,
            -0.0,
            1.0,
            -1.0,
            1e-12,
            -1e-12,
            0.9,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
            1e-40,
            -1e-40,
            f32::MIN_POSITIVE,
        ];
        let mut x = 0x9e37_79b9u32;
        for _ in 0..2000 {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            vals.push(f32::from_bits(x));
        }
        for &a in &vals {
            for &b in &vals[..64] {
                assert_eq!(gt(a, b), a > b, "{a:e} > {b:e}");
                assert_eq!(gt(b, a), b > a, "{b:e} > {a:e}");
                assert_eq!(ge(a, b), a >= b, "{a:e} >= {b:e}");
                assert_eq!(ge(b, a), b >= a, "{b:e} >= {a:e}");
            }
            assert_eq!(finite(a), a.is_finite(), "{a:e}");
            for lo in [0.0f32, 1e-30, 1e-20, 1e-12] {
                assert_eq!(gt_finite(a, lo), a > lo && a.is_finite(), "{a:e} vs {lo:e}");
            }
        }
    }

    #[test]
    fn twice_and_half_are_exact() {
        let mut vals = std::vec![
            0.0f32,
            -0.0,
            1.0,
            -1.0,
            0.5,
            3.0e38,
            -3.0e38,
            f32::MAX,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            1e-40,
            -1e-40,
            f32::INFINITY,
            f32::NEG_INFINITY,
            1.7014118e38,
            2.3509887e-38,
            1.1754944e-38,
        ];
        let mut x = 0x1234_5678u32;
        for _ in 0..100_000 {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            vals.push(f32::from_bits(x));
        }
        for v in vals {
            let (t, h) = (twice(v), half(v));
            if v.is_nan() {
                assert!(t.is_nan() && h.is_nan());
            } else {
                assert_eq!(t.to_bits(), (v * 2.0).to_bits(), "2 * {v:e}");
                assert_eq!(h.to_bits(), (v * 0.5).to_bits(), "{v:e} / 2");
            }
        }
    }

    #[test]
    fn fmul_is_the_ieee_product() {
        // xorshift: deterministic pseudo-random bit patterns over every exponent.
        let mut rng = crate::testing::XorShift(0x9e37_79b9_7f4a_7c15u64);
        let mut next = || rng.next_u64();
        let check = |a: f32, b: f32| {
            let (got, want) = (fmul(a, b), a * b);
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "{a:e} * {b:e}: {got:e} vs {want:e}"
            );
        };
        for _ in 0..2_000_000 {
            let r = next();
            check(f32::from_bits(r as u32), f32::from_bits((r >> 32) as u32));
        }
        // Exponents whose sum lands at the underflow or overflow limit, and significands with
        // few bits (exact products and ties).
        for _ in 0..1_000_000 {
            let r = next();
            let ea = (r as u32 >> 8) % 254 + 1;
            let target = if r & 1 == 0 { 126 } else { 380 } + (r >> 40) as u32 % 5;
            let Some(eb) = target.checked_sub(ea).filter(|e| (1..=254).contains(e)) else {
                continue;
            };
            let ma = (r >> 9) as u32 & 0x7f_ffff;
            let mb = (r >> 33) as u32 & if r & 2 == 0 { 0x7f_ffff } else { 0x7f_0000 };
            let sa = (r as u32) & 0x8000_0000;
            check(
                f32::from_bits(sa | (ea << 23) | ma),
                f32::from_bits((eb << 23) | mb),
            );
        }
        for (a, b) in [
            (1.5f32, 1.5f32),
            (f32::MAX, 1.0),
            (f32::MAX, 1.000_000_1),
            (f32::MIN_POSITIVE, 0.5),
            (f32::MIN_POSITIVE, 1.0),
            (f32::MIN_POSITIVE, 1.999_999_9),
            (1.0 + f32::EPSILON, 1.0 + f32::EPSILON),
            (0.0, 3.0),
            (-0.0, 3.0),
            (f32::INFINITY, 0.5),
            (f32::NAN, 1.0),
            (1e-40, 1e10),
            (0.0, 1e-40),
            (-0.0, -0.0),
            (0.0, f32::INFINITY),
            (0.0, f32::NAN),
            (f32::MAX, -0.0),
        ] {
            check(b, a);
            check(a, b);
            check(-a, b);
        }
    }

    #[test]
    fn fadd_is_the_ieee_sum() {
        let mut rng = crate::testing::XorShift(0x2545_f491_4f6c_dd1du64);
        let mut next = || rng.next_u64();
        let check = |a: f32, b: f32| {
            for (got, want) in [(fadd(a, b), a + b), (fsub(a, b), a - b)] {
                assert!(
                    got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                    "{a:e} +- {b:e}: {got:e} vs {want:e}"
                );
            }
        };
        for _ in 0..1_000_000 {
            let r = next();
            check(f32::from_bits(r as u32), f32::from_bits((r >> 32) as u32));
        }
        // Exponent differences 0..=30 (alignment, sticky, cancellation), near-equal magnitudes,
        // few-bit significands (ties), both signs, up to the overflow and underflow limits.
        for _ in 0..2_000_000 {
            let r = next();
            let ea = (r as u32 >> 8) % 254 + 1;
            let Some(eb) = ea.checked_sub((r >> 40) as u32 % 31).filter(|e| *e >= 1) else {
                continue;
            };
            let ma = (r >> 9) as u32 & 0x7f_ffff;
            let mb = match (r >> 60) & 3 {
                0 => ma ^ ((r >> 33) as u32 & 0xf),
                1 => (r >> 33) as u32 & 0x7f_0000,
                _ => (r >> 33) as u32 & 0x7f_ffff,
            };
            let (sa, sb) = ((r as u32) & 0x8000_0000, ((r >> 1) as u32) & 0x8000_0000);
            let a = f32::from_bits(sa | (ea << 23) | ma);
            let b = f32::from_bits(sb | (eb << 23) | mb);
            check(a, b);
            check(b, a);
        }
        for (a, b) in [
            (1.0f32, -1.0f32),
            (f32::MAX, f32::MAX),
            (f32::MAX, -f32::MAX),
            (f32::MIN_POSITIVE, -f32::MIN_POSITIVE * 1.5),
            (f32::MIN_POSITIVE * 2.0, -f32::MIN_POSITIVE * 1.000_000_1),
            (1.0, f32::EPSILON / 2.0),
            (1.0 + f32::EPSILON, f32::EPSILON / 2.0),
            (0.0, 3.0),
            (-0.0, 0.0),
            (f32::INFINITY, -1.0),
            (f32::NAN, 1.0),
            (1e-40, 1e-38),
            (0.0, 1e-40),
            (-0.0, -0.0),
            (0.0, f32::INFINITY),
            (-0.0, f32::NAN),
            (f32::MIN_POSITIVE, -0.0),
        ] {
            check(b, a);
            check(a, b);
            check(-a, b);
        }
    }

    #[test]
    fn sf32_operators_are_the_ieee_operations() {
        let mut rng = crate::testing::XorShift(0x0dd_ba11_5eed_u64);
        for _ in 0..200_000 {
            let r = rng.next_u64();
            let (a, b) = (f32::from_bits(r as u32), f32::from_bits((r >> 32) as u32));
            let (x, y) = (sf(a), sf(b));
            let same = |got: Sf32, want: f32| {
                got.0.to_bits() == want.to_bits() || (got.0.is_nan() && want.is_nan())
            };
            assert!(same(x + y, a + b) && same(x - y, a - b) && same(x * y, a * b));
            assert!(same(x / y, a / b) && same(-x, -a));
            assert_eq!(
                (x < y, x <= y, x > y, x >= y),
                (a < b, a <= b, a > b, a >= b)
            );
            assert_eq!(x.partial_cmp(&y), a.partial_cmp(&b));
        }
    }

    #[test]
    fn skipping_forms_match_the_plain_expressions() {
        let vals = [0.0f32, -0.0, 1.5, -2.25, 3.0e-3];
        for &a in &vals {
            for &b in &vals {
                for &x in &vals {
                    for &y in &vals {
                        let want = a * x + b * y;
                        let got = lin2(a, x, b, y);
                        let got_sf = lin2(sf(a), sf(x), sf(b), sf(y)).0;
                        // Equal values; the sign of a zero result may differ.
                        assert!(got == want && got_sf.to_bits() == got.to_bits());
                        assert_eq!(add_nz(a, x).to_bits(), add_nz(sf(a), sf(x)).0.to_bits());
                        if x != 0.0 {
                            assert_eq!(add_nz(a, x), a + x);
                        }
                    }
                }
            }
        }
    }

    /// `max0` against libm's `fmaxf(v, 0)`, on every special value and a million random bit
    /// patterns.
    #[test]
    fn max0_is_fmaxf_with_zero() {
        let mut rng = crate::testing::XorShift(0x9e37_79b9_7f4a_7c15u64);
        let specials = [
            0.0f32,
            -0.0,
            1e-45,
            -1e-45,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
        ];
        for k in 0..1_000_000 {
            let st = rng.next_u64();
            let v = specials
                .get(k)
                .copied()
                .unwrap_or(f32::from_bits(st as u32));
            let want = if v.is_nan() || v < 0.0 { 0.0 } else { v };
            assert_eq!(max0(v).to_bits(), want.to_bits(), "{v:e}");
        }
    }

    #[test]
    fn clamp_sym_is_clamp() {
        let mut rng = crate::testing::XorShift(0x9e37_79b9_7f4a_7c15u64);
        let specials = [
            0.0f32,
            -0.0,
            0.2,
            -0.2,
            2.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ];
        for k in 0..1_000_000 {
            let st = rng.next_u64();
            let v = if k < specials.len() {
                specials[k]
            } else {
                f32::from_bits(st as u32)
            };
            for lim in [0.2f32, 1.0, 2.0, 3.0] {
                let (got, want) = (clamp_sym(v, lim), v.clamp(-lim, lim));
                assert!(
                    got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                    "{v:e} {lim}: {got:e} vs {want:e}"
                );
            }
        }
    }
}
