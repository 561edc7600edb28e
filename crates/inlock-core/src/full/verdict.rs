//! Whether a fitted physical model describes its calibration run: the fit's residuals against the
//! noise measured directly, and their structure versus angle. Host path (f64, no allocation).
//!
//! The noise is measured without the model: from pairs of consecutive samples of one channel
//! both taken while the reference stood still (static dwells, `ModelSample::still`), or, when
//! the run has too few of those, from consecutive samples of one channel while moving (the pose changes little between two
//! frames, so a model error, a smooth function of the pose, cancels in the difference and the
//! noise does not). Half the squared difference estimates `var(ln V) = rel² + abs² / V²`.
//!
//! A model that fits leaves residuals at that noise, without structure: their means in bins of
//! the LED's off-axis angle (per LED) and of the photodiodes' incidence angle stay within a few
//! standard errors. A pattern that is not the fitted one shows as a residual well above the
//! noise, or as bin means many standard errors off zero. Significant structure is judged by its
//! harm: the pose bias it causes ([`super::pose_bias`]) against full mode's accuracy goals.

use serde::{Deserialize, Serialize};

use crate::types::MAX_LEDS;

/// A model whose residual RMS exceeds the measured noise by more than this factor is
/// inadequate: its model error then is as large as the noise itself (`sqrt(1.5² - 1) = 1.1`),
/// which the estimator would take for independent noise while it is a bias of the pose.
pub const RESIDUAL_TO_NOISE_MAX: f32 = 1.5;
/// A bin mean this many standard errors from zero is structure (never by chance among the
/// few dozen bins: a normal tail of 6e-7 each)...
pub const STRUCTURE_Z_MAX: f32 = 5.0;
/// ...and it makes the model inadequate when the pose bias it causes ([`PoseBias`]) exceeds
/// what full mode is asked to deliver: 2 cm, the height goal, horizontally or in height...
pub const POSE_BIAS_MAX_M: f32 = 0.02;
/// ...or 0.02 rad, the heading goal. A model error that alone costs the goals leaves full mode
/// nothing to earn them with; a smaller one leaves it room, however many standard errors it is.
pub const HEADING_BIAS_MAX_RAD: f32 = 0.02;
/// Fewest sample pairs for a noise measurement from static dwells; with fewer the pairs while
/// moving are used.
pub const MIN_STATIC_PAIRS: u32 = 500;
/// Fewest samples for a bin to count.
pub const MIN_BIN_SAMPLES: u32 = 30;
/// Width of the angle bins, degrees.
pub const BIN_WIDTH_DEG: f64 = 5.0;
/// Bins per angle (0 to 60°, the shape corrections' range; wider angles go to the last bin).
pub const BINS: usize = 12;
/// Where the noise level the verdict compares with was measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseSource {
    /// Consecutive samples while the reference stood still.
    StaticDwells,
    /// Consecutive samples while moving (too few static ones).
    FrameDifferences,
    /// Too few consecutive samples to measure a noise.
    Unmeasured,
}

/// Why a model is judged as it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VerdictReason {
    /// Residuals at the noise, no structure versus angle.
    Fits,
    /// Residual RMS above [`RESIDUAL_TO_NOISE_MAX`] times the measured noise.
    ResidualsAboveNoise,
    /// A bin's mean residual beyond [`STRUCTURE_Z_MAX`] standard errors, and a pose bias from
    /// the residuals beyond [`POSE_BIAS_MAX_M`] or [`HEADING_BIAS_MAX_RAD`].
    StructureVersusAngle,
    /// No noise could be measured (no consecutive samples of a channel).
    NoiseUnmeasured,
}

/// The angle bin whose mean residual is furthest from zero in standard errors.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AngleBin {
    /// LED index (0 = LED1) for an off-axis-angle bin, `MAX_LEDS` for the photodiodes'
    /// incidence angle.
    pub led: u8,
    /// Lower edge of the bin, degrees.
    pub from_deg: f32,
    /// Samples in it.
    pub samples: u32,
    /// Mean residual of `ln V`.
    pub mean_ln: f32,
    /// That mean over its standard error.
    pub z: f32,
    /// RMS noise of one sample in the bin, `ln V`.
    pub noise_ln: f32,
}

/// The pose bias a model's residual structure causes ([`super::pose_bias`]), RMS over the
/// calibration run's windows of about a second.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseBias {
    /// Horizontal position, m.
    pub horizontal_m: f32,
    /// Height, m.
    pub height_m: f32,
    /// Heading, rad.
    pub heading_rad: f32,
    /// The noise part of one window's horizontal shift, m (what was subtracted).
    pub noise_horizontal_m: f32,
    /// The noise part of one window's height shift, m.
    #[serde(default)]
    pub noise_height_m: f32,
    /// The noise part of one window's heading shift, rad.
    #[serde(default)]
    pub noise_heading_rad: f32,
    /// Windows measured.
    pub windows: u32,
}

/// The verdict on a model calibration, written into the calibration file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelVerdict {
    /// The model describes its calibration run (full mode may use it).
    pub adequate: bool,
    /// Why.
    pub reason: VerdictReason,
    /// Where the noise was measured.
    pub noise_source: NoiseSource,
    /// Sample pairs the noise was measured on.
    pub noise_pairs: u32,
    /// Measured proportional noise: standard deviation of `ln V` at large `V`.
    pub measured_noise_rel: f32,
    /// Measured additive noise, V.
    pub measured_noise_abs_v: f32,
    /// RMS of the fit's residuals in units of the measured noise.
    pub residual_to_noise: f32,
    /// The most significant angle bin.
    pub worst_bin: AngleBin,
    /// Bins with enough samples.
    pub bins: u32,
    /// Spline intervals of the LED patterns' correction the fit chose (0: the Gaussian).
    pub pattern_intervals: u8,
    /// Spline intervals of the photodiode response's correction (0: the cosine).
    pub response_intervals: u8,
    /// The pose bias the residuals' structure causes.
    #[serde(default)]
    pub pose_bias: PoseBias,
}

impl core::fmt::Display for ModelVerdict {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let source = match self.noise_source {
            NoiseSource::StaticDwells => "static dwells",
            NoiseSource::FrameDifferences => "frame-to-frame differences",
            NoiseSource::Unmeasured => "nowhere",
        };
        write!(
            f,
            "{}: residuals {:.2}x the noise measured in {} ({} pairs: {:.4} + {:.4} V / V in ln V; limit {:.2}x); ",
            if self.adequate {
                "adequate"
            } else {
                "INADEQUATE"
            },
            self.residual_to_noise,
            source,
            self.noise_pairs,
            self.measured_noise_rel,
            self.measured_noise_abs_v,
            RESIDUAL_TO_NOISE_MAX,
        )?;
        let b = &self.worst_bin;
        if usize::from(b.led) < MAX_LEDS {
            write!(f, "LED{} off-axis", b.led + 1)?;
        } else {
            f.write_str("photodiode incidence")?;
        }
        write!(
            f,
            " {:.0}-{:.0} deg the most structured of {} angle bins: mean residual {:+.4} = {:.1} standard errors ({:.2} of one sample's noise; limit {})",
            b.from_deg,
            b.from_deg + BIN_WIDTH_DEG as f32,
            self.bins,
            b.mean_ln,
            b.z,
            if b.noise_ln > 0.0 {
                b.mean_ln.abs() / b.noise_ln
            } else {
                0.0
            },
            STRUCTURE_Z_MAX,
        )?;
        let p = &self.pose_bias;
        write!(
            f,
            "; pose bias it causes: {:.1} mm horizontal, {:.1} mm height, {:.1} mrad heading (limits {:.0} mm, {:.0} mrad; {} windows of {} frames, noise per window {:.1} mm, {:.1} mm, {:.1} mrad)",
            p.horizontal_m * 1e3,
            p.height_m * 1e3,
            p.heading_rad * 1e3,
            POSE_BIAS_MAX_M * 1e3,
            HEADING_BIAS_MAX_RAD * 1e3,
            p.windows,
            super::pose_bias::WINDOW_FRAMES,
            p.noise_horizontal_m * 1e3,
            p.noise_height_m * 1e3,
            p.noise_heading_rad * 1e3,
        )?;
        write!(
            f,
            "; shape splines: {} intervals per LED pattern, {} for the photodiode response",
            self.pattern_intervals, self.response_intervals
        )
    }
}

/// Weighted least squares of `y = rel² + abs² x` (`x = 1 / V²`), the noise law of the fit.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct NoiseLaw {
    s1: f64,
    sx: f64,
    sxx: f64,
    sy: f64,
    sxy: f64,
    /// Observations added.
    pub n: u32,
}

impl NoiseLaw {
    /// One observation `y` of the variance at `x = 1 / V²`, weight `wt`.
    pub fn add(&mut self, x: f64, y: f64, wt: f64) {
        self.s1 += wt;
        self.sx += wt * x;
        self.sxx += wt * x * x;
        self.sy += wt * y;
        self.sxy += wt * x * y;
        self.n += 1;
    }

    /// Adds another law's observations.
    pub fn merge(&mut self, other: &NoiseLaw) {
        self.s1 += other.s1;
        self.sx += other.sx;
        self.sxx += other.sxx;
        self.sy += other.sy;
        self.sxy += other.sxy;
        self.n += other.n;
    }

    /// `(rel², abs²)`, both non-negative.
    pub fn solve(&self) -> (f64, f64) {
        let det = self.s1 * self.sxx - self.sx * self.sx;
        let (mut a, mut b) = if det.abs() > 1e-30 {
            (
                (self.sy * self.sxx - self.sx * self.sxy) / det,
                (self.s1 * self.sxy - self.sx * self.sy) / det,
            )
        } else {
            (self.sy / self.s1.max(1e-300), 0.0)
        };
        if b < 0.0 {
            b = 0.0;
            a = self.sy / self.s1.max(1e-300);
        }
        if a < 0.0 {
            a = 0.0;
            b = if self.sxx > 0.0 {
                self.sxy / self.sxx
            } else {
                0.0
            };
        }
        (a.max(0.0), b.max(0.0))
    }
}

/// Residual sums per angle bin: per LED (off-axis angle), then the photodiode incidence angle.
#[derive(Debug, Clone, Copy)]
pub(super) struct Bins {
    sum_r: [[f64; BINS]; MAX_LEDS + 1],
    sum_var: [[f64; BINS]; MAX_LEDS + 1],
    n: [[u32; BINS]; MAX_LEDS + 1],
    /// Σ r² / σ², for the residual-to-noise ratio.
    pub chi2: f64,
    /// Residuals added.
    pub count: u32,
}

fn bin_of(angle_rad: f64) -> usize {
    let deg = angle_rad.to_degrees();
    if deg.is_finite() && deg > 0.0 {
        ((deg / BIN_WIDTH_DEG) as usize).min(BINS - 1)
    } else {
        0
    }
}

impl Bins {
    pub fn new() -> Self {
        Bins {
            sum_r: [[0.0; BINS]; MAX_LEDS + 1],
            sum_var: [[0.0; BINS]; MAX_LEDS + 1],
            n: [[0; BINS]; MAX_LEDS + 1],
            chi2: 0.0,
            count: 0,
        }
    }

    /// One residual `r` of LED `led` with noise variance `var`, at off-axis angle `theta` and
    /// incidence `phi`, rad.
    pub fn add(&mut self, led: usize, theta: f64, phi: f64, r: f64, var: f64) {
        for (row, angle) in [(led.min(MAX_LEDS - 1), theta), (MAX_LEDS, phi)] {
            let b = bin_of(angle);
            self.sum_r[row][b] += r;
            self.sum_var[row][b] += var;
            self.n[row][b] += 1;
        }
        self.chi2 += r * r / var;
        self.count += 1;
    }

    /// The bin furthest from zero in standard errors, and the number of bins counted.
    pub fn worst(&self) -> (AngleBin, u32) {
        let mut worst = AngleBin::default();
        let mut counted = 0;
        for row in 0..=MAX_LEDS {
            for b in 0..BINS {
                let n = self.n[row][b];
                if n < MIN_BIN_SAMPLES {
                    continue;
                }
                counted += 1;
                let mean = self.sum_r[row][b] / f64::from(n);
                // Standard error of the mean of independent residuals with these variances.
                let se = libm::sqrt(self.sum_var[row][b]) / f64::from(n);
                let z = if se > 0.0 { mean / se } else { 0.0 };
                if z.abs() > f64::from(worst.z.abs()) || worst.samples == 0 {
                    worst = AngleBin {
                        led: row as u8,
                        from_deg: (b as f64 * BIN_WIDTH_DEG) as f32,
                        samples: n,
                        mean_ln: mean as f32,
                        z: z as f32,
                        noise_ln: libm::sqrt(self.sum_var[row][b] / f64::from(n)) as f32,
                    };
                }
            }
        }
        (worst, counted)
    }
}

/// The verdict from the measured noise law, its source and pair count, and the residual bins.
pub(super) fn judge(
    noise: (f64, f64),
    source: NoiseSource,
    pairs: u32,
    bins: &Bins,
    orders: (usize, usize),
    pose_bias: PoseBias,
) -> ModelVerdict {
    let ratio = if bins.count > 0 {
        libm::sqrt(bins.chi2 / f64::from(bins.count)) as f32
    } else {
        0.0
    };
    let (worst, counted) = bins.worst();
    // `!(x <= max)` also holds for NaN.
    let harmful = !(pose_bias.horizontal_m <= POSE_BIAS_MAX_M
        && pose_bias.height_m <= POSE_BIAS_MAX_M
        && pose_bias.heading_rad <= HEADING_BIAS_MAX_RAD);
    let structured = worst.z.abs() > STRUCTURE_Z_MAX && harmful;
    let reason = if source == NoiseSource::Unmeasured {
        VerdictReason::NoiseUnmeasured
    } else if !(ratio <= RESIDUAL_TO_NOISE_MAX) {
        VerdictReason::ResidualsAboveNoise
    } else if structured {
        VerdictReason::StructureVersusAngle
    } else {
        VerdictReason::Fits
    };
    ModelVerdict {
        adequate: reason == VerdictReason::Fits,
        reason,
        noise_source: source,
        noise_pairs: pairs,
        measured_noise_rel: libm::sqrt(noise.0) as f32,
        measured_noise_abs_v: libm::sqrt(noise.1) as f32,
        residual_to_noise: ratio,
        worst_bin: worst,
        bins: counted,
        pattern_intervals: orders.0 as u8,
        response_intervals: orders.1 as u8,
        pose_bias,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bins holding one LED's residuals: `mean` over 1000 samples of noise `sigma` at 20°.
    fn bins(mean: f64, sigma: f64) -> Bins {
        let mut b = Bins::new();
        for k in 0..1000 {
            // Alternating ±sigma around the mean: the bin's spread is the noise.
            let r = mean + if k % 2 == 0 { sigma } else { -sigma };
            b.add(0, 20f64.to_radians(), 10f64.to_radians(), r, sigma * sigma);
        }
        b
    }

    fn verdict(b: &Bins, bias: PoseBias) -> ModelVerdict {
        judge(
            (1e-6, 0.0),
            NoiseSource::StaticDwells,
            1000,
            b,
            (2, 0),
            bias,
        )
    }

    #[test]
    fn significant_structure_is_judged_by_the_pose_bias_it_causes() {
        // Structure of 0.7 of a sample's noise, 22 standard errors: significant.
        let b = bins(0.7e-3, 1e-3);
        let small = PoseBias {
            horizontal_m: 0.005,
            height_m: 0.01,
            heading_rad: 0.005,
            ..PoseBias::default()
        };
        let v = verdict(&b, small);
        assert!(v.worst_bin.z > STRUCTURE_Z_MAX, "{v}");
        assert!(v.adequate, "{v}");
        for harm in [
            PoseBias {
                horizontal_m: POSE_BIAS_MAX_M * 1.01,
                ..small
            },
            PoseBias {
                height_m: POSE_BIAS_MAX_M * 1.01,
                ..small
            },
            PoseBias {
                heading_rad: HEADING_BIAS_MAX_RAD * 1.01,
                ..small
            },
            PoseBias {
                height_m: f32::NAN,
                ..small
            },
        ] {
            let v = verdict(&b, harm);
            assert_eq!(v.reason, VerdictReason::StructureVersusAngle, "{v}");
            assert!(!v.adequate);
        }
    }

    #[test]
    fn a_pose_bias_without_significant_structure_is_noise() {
        // A bin mean of 0.1 standard errors: whatever the bias estimate says, no structure.
        let b = bins(3e-6, 1e-3);
        let v = verdict(
            &b,
            PoseBias {
                height_m: 1.0,
                ..PoseBias::default()
            },
        );
        assert!(v.worst_bin.z.abs() < STRUCTURE_Z_MAX, "{v}");
        assert_eq!(v.reason, VerdictReason::Fits, "{v}");
    }
}
