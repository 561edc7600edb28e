//! The paper's calibration (sec. IV): pair each optical frame with the reference pose, compute
//! the reference ratios `r_j` and `tan²(theta_1j)`, and fit `f_j(l)` and `g_j(V1)` per photodiode
//! by least squares (`inlock_core::calibration::fit`).

use inlock_core::calibration::{self, Calibration, CalibrationGeometry, CalibrationSample};
use inlock_core::model::Receiver;
use inlock_core::{OpticalFrame, PD_COUNT};

use crate::run::{Truth, interpolate};

/// Settings of a calibration fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Amplitudes at or above this are saturated and left out, V.
    pub saturation_v: f32,
    /// Amplitudes at or below this are occluded and left out, V.
    pub min_amplitude_v: f32,
    /// Largest reference gap to interpolate across, µs.
    pub max_reference_gap_us: u64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            saturation_v: 3.29,
            min_amplitude_v: 0.02,
            max_reference_gap_us: 50_000,
        }
    }
}

/// Why a calibration could not be fitted.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// No optical frame had a reference pose around it.
    #[error(
        "no optical frame overlaps the reference channel ({frames} frames, {references} reference samples)"
    )]
    NoOverlap {
        /// Optical frames seen.
        frames: usize,
        /// Reference samples seen.
        references: usize,
    },
    /// The least-squares fit failed.
    #[error("fit failed: {0:?}")]
    Fit(calibration::FitError),
}

/// One optical frame with the time its LED samples are centred on, µs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedFrame {
    /// The frame.
    pub frame: OpticalFrame,
    /// Reference time for the pairing: the mean of the LED slot centres (multiplexed) or the
    /// frame time (frequency division).
    pub centre_us: u64,
}

impl TimedFrame {
    /// From a frame and its slot end times (as on the wire); the slot length is taken from the
    /// spacing of the slot ends.
    pub fn new(frame: OpticalFrame, slot_end_us: [u64; 3]) -> TimedFrame {
        let n = usize::from(frame.led_count).clamp(1, 3);
        let ends = &slot_end_us[..n];
        let slot = if n >= 2 && ends[n - 1] > ends[0] {
            (ends[n - 1] - ends[0]) / (n as u64 - 1)
        } else {
            0
        };
        let centre = ends.iter().map(|e| e.saturating_sub(slot / 2)).sum::<u64>() / n as u64;
        TimedFrame {
            frame,
            centre_us: if slot == 0 { frame.t_us } else { centre },
        }
    }
}

/// Builds the calibration samples (saturated or dark amplitudes become NaN, which the fit skips
/// per photodiode).
pub fn samples(
    frames: &[TimedFrame],
    reference: &[Truth],
    receiver: &Receiver,
    opt: &FitOptions,
) -> Vec<CalibrationSample> {
    let mut out = Vec::new();
    for f in frames {
        let Some(r) = interpolate(reference, f.centre_us, opt.max_reference_gap_us) else {
            continue;
        };
        let mut amp = f.frame.amplitude_v;
        for row in amp.iter_mut() {
            let bad = row[..2]
                .iter()
                .any(|&v| !(v > opt.min_amplitude_v && v < opt.saturation_v));
            if bad {
                row[0] = f32::NAN;
                row[1] = f32::NAN;
            }
        }
        let mut s = CalibrationSample::from_amplitudes(&amp, receiver, &r.to_core_pose());
        for j in 0..PD_COUNT {
            if !amp[j][0].is_finite() {
                s.l[j] = f32::NAN;
                s.v1[j] = f32::NAN;
            }
        }
        out.push(s);
    }
    out
}

/// Fits the paper's curves; fills the geometry (mean reference height, covered radius) and the
/// provenance.
pub fn fit_paper(
    frames: &[TimedFrame],
    reference: &[Truth],
    receiver: &Receiver,
    opt: &FitOptions,
    provenance: &str,
) -> Result<Calibration, CalibrateError> {
    let s = samples(frames, reference, receiver, opt);
    if s.is_empty() {
        return Err(CalibrateError::NoOverlap {
            frames: frames.len(),
            references: reference.len(),
        });
    }
    let mut cal = calibration::fit(&s).map_err(CalibrateError::Fit)?;
    let (mut hsum, mut n, mut rmax) = (0.0f64, 0usize, 0.0f64);
    for f in frames {
        if let Some(r) = interpolate(reference, f.centre_us, opt.max_reference_gap_us) {
            hsum += -r.position_m[2];
            n += 1;
            for p in inlock_core::model::pd_world_positions(receiver, &r.to_core_pose()) {
                rmax = rmax.max(f64::from(p[0]).hypot(f64::from(p[1])));
            }
        }
    }
    cal.geometry = Some(CalibrationGeometry {
        pd_positions_m: receiver.pd_positions_m,
        height_m: (hsum / n.max(1) as f64) as f32,
        area_radius_m: rmax as f32,
    });
    let mut p = calibration::Provenance::new();
    for ch in provenance.chars() {
        if p.push(ch).is_err() {
            break;
        }
    }
    cal.provenance = p;
    Ok(cal)
}
