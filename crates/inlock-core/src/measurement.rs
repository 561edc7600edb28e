//! Derived measurements (MODEL.md §4): from one optical frame, per photodiode,
//! `l_j = ln(V2j / V1j)`, `r_j = f_j(l_j)` (eq. 11) and `g_j = g_j(V1j)` (eq. 27), with every bad
//! amplitude flagged instead of propagated.

use crate::calibration::Calibration;
use crate::config::Gates;
use crate::types::{Health, OpticalFrame, PD_COUNT};

/// The six measurements of eq. 49 and which of them are usable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurements {
    /// Ratio measurements `r_A, r_B, r_C` (valid where `ratio_ok`).
    pub r: [f32; PD_COUNT],
    /// Range measurements `tan²(theta_1j)` for A, B, C (valid where `tan2_ok`).
    pub g: [f32; PD_COUNT],
    /// `r_j` usable (both amplitudes good).
    pub ratio_ok: [bool; PD_COUNT],
    /// `g_j` usable (LED1 amplitude good).
    pub tan2_ok: [bool; PD_COUNT],
    /// Why anything was rejected.
    pub health: Health,
}

impl Measurements {
    /// True when all three ratios are usable (needed by the heading solvers).
    pub fn all_ratios(&self) -> bool {
        self.ratio_ok.iter().all(|&b| b)
    }
}

/// Evaluates `c0 + c1 x + c2 x²` (Horner).
#[inline]
pub fn poly2(c: &[f32; 3], x: f32) -> f32 {
    c[0] + x * (c[1] + x * c[2])
}

/// Checks one amplitude against the gates; returns the flag that rejects it, if any.
#[inline]
fn amplitude_flag(v: f32, gates: &Gates) -> Option<Health> {
    if !v.is_finite() {
        Some(Health::REJECT_NON_FINITE)
    } else if !(v > gates.min_amplitude_v) {
        Some(Health::REJECT_NON_POSITIVE)
    } else if v >= gates.adc_full_scale_v - gates.saturation_margin_v {
        Some(Health::REJECT_SATURATED)
    } else {
        None
    }
}

/// Computes the measurements of one frame (LED1 and LED2; a third LED is ignored here).
pub fn measure(frame: &OpticalFrame, cal: &Calibration, gates: &Gates) -> Measurements {
    let mut m = Measurements {
        r: [0.0; PD_COUNT],
        g: [0.0; PD_COUNT],
        ratio_ok: [false; PD_COUNT],
        tan2_ok: [false; PD_COUNT],
        health: Health::default(),
    };
    if frame.led_count < 2 {
        m.health.insert(Health::REJECT_DEGENERATE);
        return m;
    }
    for j in 0..PD_COUNT {
        let v1 = frame.amplitude_v[j][0];
        let v2 = frame.amplitude_v[j][1];
        let f1 = amplitude_flag(v1, gates);
        let f2 = amplitude_flag(v2, gates);
        if let Some(f) = f1 {
            m.health.insert(f);
        } else {
            let g = poly2(&cal.b[j], v1);
            if g.is_finite() {
                m.g[j] = g;
                m.tan2_ok[j] = true;
            } else {
                m.health.insert(Health::REJECT_NON_FINITE);
            }
        }
        if let Some(f) = f2 {
            m.health.insert(f);
        }
        if f1.is_none() && f2.is_none() {
            let r = poly2(&cal.k[j], libm::logf(v2 / v1));
            if r.is_finite() {
                m.r[j] = r;
                m.ratio_ok[j] = true;
            } else {
                m.health.insert(Health::REJECT_NON_FINITE);
            }
        }
    }
    m
}
