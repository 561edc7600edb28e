//! Fixed-size dense linear algebra shared by the fits and solvers: one Cholesky solve of a
//! symmetric positive-definite system, for any size `N` and for `f32` (estimator, quadratic
//! calibration) or `f64` (model calibration). No allocation, no panics, `libm` square roots.
//!
//! The arithmetic order is the textbook one (row-wise `L`, forward then back substitution), so a
//! caller replacing a hand-written loop of that form gets the same bits.

use core::ops::{Div, Mul, Sub};

/// The float types [`solve_spd`] runs on.
pub trait Real:
    Copy + PartialOrd + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self>
{
    /// 0.
    const ZERO: Self;
    /// Square root (`libm`).
    fn sqrt(self) -> Self;
    /// Neither infinite nor NaN.
    fn is_finite(self) -> bool;
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    #[inline]
    fn sqrt(self) -> Self {
        libm::sqrtf(self)
    }
    #[inline]
    fn is_finite(self) -> bool {
        f32::is_finite(self)
    }
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    #[inline]
    fn sqrt(self) -> Self {
        libm::sqrt(self)
    }
    #[inline]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
}

/// Solves `a x = b` for a symmetric positive-definite `a` by Cholesky (`a = L Lᵀ`; only the lower
/// triangle of `a` is read).
///
/// Returns `None` when a squared pivot of `L` is not greater than `min_pivot` (pass `0.0` to only
/// require positive definiteness, or a tolerance relative to the diagonal to also refuse
/// near-singular systems), when an input is NaN, or when the solution is not finite.
pub fn solve_spd<T: Real, const N: usize>(
    a: &[[T; N]; N],
    b: &[T; N],
    min_pivot: T,
) -> Option<[T; N]> {
    let mut l = [[T::ZERO; N]; N];
    for i in 0..N {
        for j in 0..=i {
            let mut s = a[i][j];
            for k in 0..j {
                s = s - l[i][k] * l[j][k];
            }
            if i == j {
                // `!(s > min)` is also true for NaN.
                if !(s > min_pivot) {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut y = [T::ZERO; N];
    for i in 0..N {
        let mut s = b[i];
        for k in 0..i {
            s = s - l[i][k] * y[k];
        }
        y[i] = s / l[i][i];
    }
    let mut x = [T::ZERO; N];
    for i in (0..N).rev() {
        let mut s = y[i];
        for k in (i + 1)..N {
            s = s - l[k][i] * x[k];
        }
        x[i] = s / l[i][i];
    }
    if x.iter().all(|v| v.is_finite()) {
        Some(x)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::testing::XorShift as Rng;

    /// `a = m mᵀ + n·I` (SPD, condition number modest) and `b = a x` for a known `x`.
    fn system<const N: usize>(rng: &mut Rng) -> ([[f64; N]; N], [f64; N], [f64; N]) {
        let mut m = [[0.0; N]; N];
        for r in m.iter_mut() {
            for v in r.iter_mut() {
                *v = rng.sym_f64();
            }
        }
        let mut a = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..N {
                a[i][j] = (0..N).map(|k| m[i][k] * m[j][k]).sum::<f64>();
            }
            a[i][i] += N as f64;
        }
        let x: [f64; N] = core::array::from_fn(|_| rng.sym_f64());
        let b = core::array::from_fn(|i| (0..N).map(|k| a[i][k] * x[k]).sum());
        (a, b, x)
    }

    fn check_f64<const N: usize>(seed: u64) {
        let mut rng = Rng(seed);
        for _ in 0..50 {
            let (a, b, x) = system::<N>(&mut rng);
            let got = solve_spd(&a, &b, 0.0).expect("SPD");
            // Condition number of m mᵀ + N I is below ~2 here; f64 round-off is ~1e-16 per op.
            for (g, e) in got.iter().zip(x) {
                assert!((g - e).abs() < 1e-12, "N={N}: {got:?} vs {x:?}");
            }
        }
    }

    #[test]
    fn recovers_known_solutions_f64() {
        check_f64::<1>(1);
        check_f64::<3>(2);
        check_f64::<4>(3);
        check_f64::<27>(4);
    }

    #[test]
    fn recovers_known_solutions_f32_and_agrees_with_nalgebra() {
        let mut rng = Rng(5);
        for _ in 0..50 {
            let (a, b, x) = system::<4>(&mut rng);
            let a32 = a.map(|r| r.map(|v| v as f32));
            let b32 = b.map(|v| v as f32);
            let got = solve_spd(&a32, &b32, 0.0).expect("SPD");
            let na = nalgebra::Matrix4::from_fn(|i, j| a32[i][j]);
            let nb = nalgebra::Vector4::from_fn(|i, _| b32[i]);
            let nx = na.cholesky().expect("SPD").solve(&nb);
            for i in 0..4 {
                // f32 round-off (~6e-8 relative) times the small condition number and N terms.
                assert!((got[i] as f64 - x[i]).abs() < 1e-5, "{got:?} vs {x:?}");
                assert!((got[i] - nx[i]).abs() < 1e-5, "{got:?} vs nalgebra {nx:?}");
            }
        }
    }

    #[test]
    fn refuses_singular_indefinite_nan_and_below_tolerance() {
        // Rank 1.
        let a = [[1.0f32, 2.0, 3.0], [2.0, 4.0, 6.0], [3.0, 6.0, 9.0]];
        assert_eq!(solve_spd(&a, &[1.0, 2.0, 3.0], 0.0), None);
        // Indefinite.
        let a = [[1.0f64, 0.0], [0.0, -1.0]];
        assert_eq!(solve_spd(&a, &[1.0, 1.0], 0.0), None);
        // NaN in the matrix and in the right-hand side.
        let a = [[f32::NAN, 0.0], [0.0, 1.0]];
        assert_eq!(solve_spd(&a, &[1.0, 1.0], 0.0), None);
        let a = [[1.0f32, 0.0], [0.0, 1.0]];
        assert_eq!(solve_spd(&a, &[f32::NAN, 1.0], 0.0), None);
        // Positive definite but the second pivot (1e-8) is below a 1e-6 tolerance.
        let a = [[1.0f64, 0.0], [0.0, 1e-8]];
        assert!(solve_spd(&a, &[1.0, 1.0], 0.0).is_some());
        assert_eq!(solve_spd(&a, &[1.0, 1.0], 1e-6), None);
        // Overflowing solution.
        let a = [[1e-30f32, 0.0], [0.0, 1.0]];
        assert_eq!(solve_spd(&a, &[1e30, 1.0], 0.0), None);
    }
}
