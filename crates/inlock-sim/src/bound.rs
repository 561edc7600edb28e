//! `inlock-sim bound`: the posterior Cramér–Rao bound (PCRB) on the pose along a run's true
//! trajectory, the physical limit that full mode's errors are measured against.
//!
//! The bound is that of a declared model, stated here and printed by the command:
//!
//! - **State**: full mode's EKF (`inlock_core::full::ekf`) — PD A's position `x, y, z` (m),
//!   heading (rad), the beacon's common log gain `c`, forward speed `v` (m/s), each photodiode's
//!   additive demodulator offset `o_A, o_B, o_C` (V) — plus the gyroscope's errors the world has:
//!   its yaw-rate bias `b` (rad/s) and scale error `s`.
//! - **Process**: full mode's prediction (`inlock_core::full::estimator`): the position moves with
//!   the speed along the heading (plus the lateral velocity `yaw rate × mount offset` of a
//!   differential drive), driven by full mode's own random walks (`full.position_noise_m`,
//!   `full.height_noise_m`, `full.accel_noise_m_s2` on the speed, `full.offset_walk_v` on the
//!   offsets). The heading integrates the gyroscope: its random walk is the twin's (white noise
//!   density × √bandwidth per sample, plus the output's LSB as uniform rounding; or full mode's
//!   `yaw_noise_rad`, [`HeadingWalk::Declared`]), and it carries the bias, a random walk at the
//!   twin's `imu.gyro_bias_walk_rad_s_sqrt_s`, and the scale error times the true yaw rate. The
//!   common gain is the twin's Ornstein–Uhlenbeck drift (`optics.gain_drift_std`,
//!   `optics.gain_drift_tau_s`). The transition's Jacobian is taken along the true trajectory
//!   (heading, world velocity and yaw rate from the ground truth at each step's midpoint).
//! - **Priors**: the twin's per-run spreads for the offsets (`optics.ambient_offset_std_v`), the
//!   gyroscope's bias (`imu.gyro_bias_std_rad_s`) and scale (`imu.gyro_scale_std`) and the gain
//!   (its stationary spread); full mode's initial speed spread; a diffuse pose (1 m, 1 rad),
//!   forgotten long before the warm-up ends.
//! - **Measurements**: every LED at its own sample time (the middle of its slot under time
//!   multiplexing), every photodiode: amplitude `e^c A(pose) + o` with the twin's noise, variance
//!   `(proportional · e^c A)² + additive² + ambient² + LSB²/12` (ambient: the shot noise of the
//!   room's light on one quadrature of the demodulator plus each in-band interfering tone's mean
//!   power, [`ambient_noise_v`]), occluded channels attenuated as the twin
//!   does (runs simulated here only: a recording does not say when), and the ADC's clipping at
//!   0 and full scale as censoring (Tobit information). `A` is the twin's own amplitude function
//!   ([`crate::optics::Optics::amplitudes`]), differentiated by central differences in f64, so
//!   the bound follows whatever optics the twin has. The Gaussian information includes the part
//!   carried by the amplitude-dependent variance.
//! - **Known** (not states: knowing them can only lower the bound): roll and pitch (the floor's
//!   tilt, taken from the ground truth), the beacon and receiver geometry and the amplitude model
//!   itself.
//!
//! Nuisances are evaluated at their means (`c = 0`, offsets at `optics.ambient_offset_v`).

pub mod pcrb;

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use inlock_core::MAX_LEDS;
use inlock_core::config::Config;
use inlock_core::full::FullConfig;
use nalgebra::SVector;
use serde::Serialize;

use crate::eval::DEFAULT_WARMUP_S;
use crate::math;
use crate::optics::Optics;
use crate::record::Loaded;
use crate::robot::TruePose;
use crate::run::{Event, SimOutput, Truth, interpolate, simulate};
use crate::scenario::Scenario;
use pcrb::{Blocks, Mat, advance};

/// Dimension of the declared state.
pub const NS: usize = 11;
/// State index of x (m).
pub const X: usize = 0;
/// y (m).
pub const Y: usize = 1;
/// z (m).
pub const Z: usize = 2;
/// Heading (rad).
pub const PSI: usize = 3;
/// Common log gain.
pub const C: usize = 4;
/// Forward speed (m/s).
pub const V: usize = 5;
/// Photodiode A's offset (V); B and C follow.
pub const O: usize = 6;
/// Yaw-rate bias (rad/s).
pub const B: usize = 9;
/// Gyroscope scale error (fraction).
pub const S: usize = 10;

/// Random walk of the gyroscope's scale error, 1/√s. The twin's is constant per run; a walk this
/// small (under 1e-4 over a minute, against a per-run spread of the order of 1e-2) keeps the
/// process noise invertible without changing the bound.
const GYRO_SCALE_WALK: f64 = 1e-5;

/// Central-difference steps of the amplitude Jacobian: position (m) and heading (rad). The
/// truncation error is `h²/6` of the third derivative, a relative `(h/L)²/6` for the amplitude's
/// length scale `L` (≥ 0.1 m: photodiode spacing, LED lobe at 2 m); the step is large enough
/// that an amplitude function rounded to f32 (eq. 1 through `inlock_core::model`) still gives
/// its derivative to about `2^-24 L / h`. Both stay below 1e-4 relative.
const FD_STEP_M: f64 = 1e-3;
const FD_STEP_RAD: f64 = 1e-3;

/// Where the heading's random walk comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadingWalk {
    /// The twin's gyroscope (white noise and output rounding): the physical limit.
    Gyroscope,
    /// Full mode's own `yaw_noise_rad` (what its filter assumes, larger: it also covers the
    /// bias its integral loop has not yet removed): separates the filter's tuning from the rest.
    Declared,
}

/// The declared model: process noises, priors and the twin's measurement noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DeclaredModel {
    /// Horizontal position random walk, m/√s (full mode's `position_noise_m`).
    pub position_noise_m: f64,
    /// Height random walk, m/√s (full mode's `height_noise_m`).
    pub height_noise_m: f64,
    /// White acceleration driving the speed, m/s²/√Hz (full mode's `accel_noise_m_s2`).
    pub accel_noise_m_s2: f64,
    /// Offset random walk, V/√s (full mode's `offset_walk_v`).
    pub offset_walk_v: f64,
    /// Heading random walk, rad/√s: from the gyroscope's white noise and output rounding, or
    /// full mode's `yaw_noise_rad` (see `heading_source`).
    pub heading_walk_rad: f64,
    /// Where `heading_walk_rad` comes from.
    pub heading_source: HeadingWalk,
    /// Gyroscope bias random walk, rad/s/√s (the twin's).
    pub gyro_bias_walk_rad_s: f64,
    /// Stationary spread of the common relative gain (the twin's).
    pub gain_drift_std: f64,
    /// Its correlation time, s (the twin's).
    pub gain_drift_tau_s: f64,
    /// PD A relative to the wheel axle (forward, left), m (the twin's).
    pub mount_offset_m: [f64; 2],
    /// Prior spread of the offsets, V (the twin's per-run spread).
    pub prior_offset_v: f64,
    /// Prior spread of the gyroscope bias, rad/s (the twin's per-run spread).
    pub prior_gyro_bias_rad_s: f64,
    /// Prior spread of the gyroscope's scale error (the twin's per-run spread).
    pub prior_gyro_scale: f64,
    /// Prior spread of the speed, m/s (full mode's `init_velocity_sigma_m_s`).
    pub prior_speed_m_s: f64,
    /// Mean demodulator offset, V.
    pub offset_mean_v: f64,
    /// Additive amplitude noise, V.
    pub additive_noise_v: f64,
    /// Ambient light's noise per LED's channel, V ([`ambient_noise_v`]).
    pub ambient_noise_v: [f64; MAX_LEDS],
    /// Proportional amplitude noise (fraction).
    pub proportional_noise: f64,
    /// ADC step, V (0: no quantisation).
    pub adc_lsb_v: f64,
    /// ADC full scale, V.
    pub adc_full_scale_v: f64,
    /// Amplitude factor of an occluded photodiode.
    pub occlusion_attenuation: f64,
}

/// Smallest standard deviations used for terms the scenario switches off (`--noise off`): the
/// recursion needs a positive definite process noise, and a state this close to known changes
/// the others' bounds by less than the rounding of the rest.
const TINY_STD: f64 = 1e-9;

impl DeclaredModel {
    /// The declared model for scenario `sc` and full mode's configuration `full`.
    pub fn new(sc: &Scenario, full: &FullConfig) -> DeclaredModel {
        Self::with_heading(sc, full, HeadingWalk::Gyroscope)
    }

    /// [`DeclaredModel::new`] with the heading's random walk taken from `heading`.
    pub fn with_heading(sc: &Scenario, full: &FullConfig, heading: HeadingWalk) -> DeclaredModel {
        let imu = &sc.imu;
        let o = &sc.optics;
        let gyro_sample_std = imu.gyro_noise_density_rad_s_sqrt_hz * imu.gyro_bandwidth_hz.sqrt();
        // The BNO055's gyro output step, as the twin rounds it (sensors::Imu::sample).
        let gyro_lsb = (1.0_f64 / 16.0).to_radians();
        // Integrating `rate_hz` samples per second of variance s² each over 1/rate_hz s.
        let heading_var_per_s = (gyro_sample_std.powi(2) + gyro_lsb.powi(2) / 12.0) / imu.rate_hz;
        DeclaredModel {
            position_noise_m: f64::from(full.position_noise_m),
            height_noise_m: f64::from(full.height_noise_m),
            accel_noise_m_s2: f64::from(full.accel_noise_m_s2),
            offset_walk_v: f64::from(full.offset_walk_v),
            heading_walk_rad: match heading {
                HeadingWalk::Gyroscope => heading_var_per_s.sqrt(),
                HeadingWalk::Declared => f64::from(full.yaw_noise_rad),
            },
            heading_source: heading,
            gyro_bias_walk_rad_s: imu.gyro_bias_walk_rad_s_sqrt_s,
            gain_drift_std: o.gain_drift_std,
            gain_drift_tau_s: o.gain_drift_tau_s,
            mount_offset_m: sc.receiver.mount_offset_m,
            prior_offset_v: o.ambient_offset_std_v,
            prior_gyro_bias_rad_s: imu.gyro_bias_std_rad_s,
            prior_gyro_scale: imu.gyro_scale_std,
            prior_speed_m_s: f64::from(full.init_velocity_sigma_m_s),
            offset_mean_v: o.ambient_offset_v,
            additive_noise_v: o.additive_noise_v,
            ambient_noise_v: ambient_noise_v(sc),
            proportional_noise: o.proportional_noise,
            adc_lsb_v: if o.adc_bits > 0 {
                o.adc_full_scale_v / ((1u64 << o.adc_bits) - 1) as f64
            } else {
                0.0
            },
            adc_full_scale_v: o.adc_full_scale_v,
            occlusion_attenuation: o.occlusion.attenuation,
        }
    }

    /// Diagonal of the process noise over `dt` s.
    fn process_noise(&self, dt: f64) -> [f64; NS] {
        let v = |s: f64| s.max(TINY_STD).powi(2) * dt;
        let a = (-dt / self.gain_drift_tau_s.max(1e-3)).exp();
        let mut q = [0.0; NS];
        q[X] = v(self.position_noise_m);
        q[Y] = q[X];
        q[Z] = v(self.height_noise_m);
        q[PSI] = v(self.heading_walk_rad);
        q[C] =
            (self.gain_drift_std.max(TINY_STD).powi(2) * (1.0 - a * a)).max(TINY_STD.powi(2) * dt);
        q[V] = v(self.accel_noise_m_s2);
        for k in 0..3 {
            q[O + k] = v(self.offset_walk_v);
        }
        q[B] = v(self.gyro_bias_walk_rad_s);
        q[S] = v(GYRO_SCALE_WALK);
        q
    }

    /// Diagonal of the prior covariance.
    fn prior(&self) -> [f64; NS] {
        let v = |s: f64| s.max(TINY_STD).powi(2);
        let mut p = [0.0; NS];
        p[X] = 1.0;
        p[Y] = 1.0;
        p[Z] = 1.0;
        p[PSI] = 1.0;
        p[C] = v(self.gain_drift_std);
        p[V] = v(self.prior_speed_m_s);
        for k in 0..3 {
            p[O + k] = v(self.prior_offset_v);
        }
        p[B] = v(self.prior_gyro_bias_rad_s);
        p[S] = v(self.prior_gyro_scale);
        p
    }

    /// The model in a few lines (printed by `inlock-sim bound`).
    pub fn describe(&self) -> String {
        format!(
            "declared model: state x y z heading, common log gain, speed, 3 photodiode offsets, yaw-rate bias, gyroscope scale\n\
             process: position walk {:.3e} m/√s, height walk {:.3e} m/√s, speed driven by {:.3e} m/s²/√Hz, \
             offsets walk {:.3e} V/√s (full mode's); heading walk {:.3e} rad/√s ({}), \
             its bias walks {:.3e} rad/s/√s, gain drift {:.3} over {:.1} s (the twin's)\n\
             priors: offsets {:.3e} V, gyroscope bias {:.3e} rad/s and scale {:.3e}, speed {:.2} m/s; pose diffuse\n\
             measurements: every LED and photodiode, noise {:.3e} V + {:.3e} × amplitude, ambient light {} V, ADC step {:.3e} V \
             (censored at 0 and {:.2} V); roll, pitch and the amplitude model known\n",
            self.position_noise_m,
            self.height_noise_m,
            self.accel_noise_m_s2,
            self.offset_walk_v,
            self.heading_walk_rad,
            match self.heading_source {
                HeadingWalk::Gyroscope => "the twin's gyroscope",
                HeadingWalk::Declared => "full mode's yaw_noise_rad",
            },
            self.gyro_bias_walk_rad_s,
            self.gain_drift_std,
            self.gain_drift_tau_s,
            self.prior_offset_v,
            self.prior_gyro_bias_rad_s,
            self.prior_gyro_scale,
            self.prior_speed_m_s,
            self.additive_noise_v,
            self.proportional_noise,
            self.ambient_noise_v
                .iter()
                .map(|v| format!("{v:.3e}"))
                .collect::<Vec<_>>()
                .join(" / "),
            self.adc_lsb_v,
            self.adc_full_scale_v,
        )
    }
}

/// Ambient light's noise on each LED's demodulated amplitude, V (0 without ambient light or front
/// end): the twin adds the shot noise and the interfering tones to the beacon's phasor before
/// taking its magnitude ([`crate::optics::ambient`]); to first order in their size the magnitude
/// moves by their in-phase part, the shot noise of one quadrature plus `a cos ψ` of a tone of
/// amplitude `a` (after the receiver's window average), whose mean power is `a² / 2` (the beat's
/// phase runs through every value over a run; a beat the frame rate aliases to DC is a constant
/// offset instead, which this treats as noise).
pub fn ambient_noise_v(sc: &Scenario) -> [f64; MAX_LEDS] {
    let mut out = [0.0; MAX_LEDS];
    let (Some(a), Some(fe)) = (&sc.ambient, &sc.receiver.front_end) else {
        return out;
    };
    let carriers: Vec<f64> = sc.beacon.leds.iter().map(|l| l.frequency_hz).collect();
    // The tones' phases are not used here: any generator will do.
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let ambient = crate::optics::ambient::Ambient::new(a, fe, &carriers, &mut rng);
    for (o, tones) in out.iter_mut().zip(&ambient.tones) {
        let tone_power: f64 = tones.iter().map(|t| 0.5 * t.read_v().powi(2)).sum();
        *o = (ambient.shot_noise_v * ambient.shot_noise_v + tone_power).sqrt();
    }
    out
}

/// An optical frame's timing: its timestamp and each LED's sample time, µs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameTimes {
    /// Frame timestamp (the estimate's time), µs.
    pub t_us: u64,
    /// Sample time of each LED, µs.
    pub sample_us: [u64; MAX_LEDS],
    /// LEDs in the frame.
    pub led_count: usize,
}

impl FrameTimes {
    /// From a frame's timestamp and slot end times (as on the wire): each LED at its slot's middle
    /// under time multiplexing, at the frame time under frequency division.
    pub fn new(t_us: u64, slot_end_us: [u64; 3], led_count: u8) -> FrameTimes {
        let n = usize::from(led_count).clamp(1, MAX_LEDS);
        let slot = if n >= 2 && slot_end_us[n - 1] > slot_end_us[0] {
            (slot_end_us[n - 1] - slot_end_us[0]) / (n as u64 - 1)
        } else {
            0
        };
        let mut sample_us = [t_us; MAX_LEDS];
        if slot > 0 {
            for i in 0..n {
                sample_us[i] = slot_end_us[i].saturating_sub(slot / 2);
            }
        }
        FrameTimes {
            t_us,
            sample_us,
            led_count: n,
        }
    }
}

/// What the bound runs along: the frames' timing, the true trajectory, the occlusions.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// Optical frames in time order.
    pub frames: Vec<FrameTimes>,
    /// The true pose series.
    pub truth: Vec<Truth>,
    /// Occlusion events (start s, end s, photodiode); empty for recordings.
    pub occlusions: Vec<(f64, f64, usize)>,
}

impl Track {
    /// A simulated run: its exact poses and occlusion schedule.
    pub fn of_run(out: &SimOutput) -> Track {
        let frames = out
            .events
            .iter()
            .filter_map(|e| match e {
                Event::Optical(f, ends) => Some(FrameTimes::new(f.t_us, *ends, f.led_count)),
                _ => None,
            })
            .collect();
        Track {
            frames,
            truth: out.truth.clone(),
            occlusions: out.occlusions.clone(),
        }
    }

    /// A recording: its ground-truth channel (occlusions unknown).
    pub fn of_recording(rec: &Loaded) -> Track {
        let frames = rec
            .frames
            .iter()
            .zip(rec.slot_ends_us.iter())
            .map(|(f, ends)| FrameTimes::new(f.frame.t_us, *ends, f.frame.led_count))
            .collect();
        Track {
            frames,
            truth: rec.reference.clone(),
            occlusions: Vec::new(),
        }
    }

    fn occluded(&self, pd: usize, t_s: f64) -> bool {
        self.occlusions
            .iter()
            .any(|&(a, b, p)| p == pd && t_s >= a && t_s < b)
    }

    /// The pose at `t_us` (interpolated; `None` outside the series or across a gap).
    fn pose(&self, t_us: u64) -> Option<TruePose> {
        interpolate(&self.truth, t_us, 50_000).map(|t| TruePose {
            position_m: t.position_m,
            q: t.q_wxyz,
        })
    }

    /// Heading, world velocity of PD A and yaw rate at `t_us` (central differences over ±20 ms,
    /// clamped to the series: a reference's noise, 0.3 mm and 1 mrad for a motion-capture system,
    /// becomes 1.5 cm/s and 0.035 rad/s there, against 3.5 and 0.14 over ±5 ms).
    fn kinematics(&self, t_us: u64) -> Option<(f64, [f64; 3], f64)> {
        let first = self.truth.first()?.t_us;
        let last = self.truth.last()?.t_us;
        let t = t_us.clamp(first, last);
        let (a, b) = (t.saturating_sub(20_000).max(first), (t + 20_000).min(last));
        let (pa, pb, p) = (self.pose(a)?, self.pose(b)?, self.pose(t)?);
        let span = (b - a) as f64 * 1e-6;
        let (vel, rate) = if span > 0.0 {
            (
                math::scale(math::sub(pb.position_m, pa.position_m), 1.0 / span),
                math::wrap(math::yaw(pb.q) - math::yaw(pa.q)) / span,
            )
        } else {
            ([0.0; 3], 0.0)
        };
        Some((math::yaw(p.q), vel, rate))
    }
}

/// The bound's variances at one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameBound {
    /// Frame time, µs.
    pub t_us: u64,
    /// Bound on the error variance of x, y, z (m²) and heading (rad²).
    pub var: [f64; 4],
}

/// The bound along a track.
#[derive(Debug, Clone, PartialEq)]
pub struct Bound {
    /// One entry per frame with ground truth.
    pub frames: Vec<FrameBound>,
    /// Channel measurements that entered the bound.
    pub channels: usize,
}

/// Sums of the bound's variances over scored frames (pooled like the RMSEs of several runs).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct VarSums {
    /// Σ (var x + var y), m².
    pub horizontal: f64,
    /// Σ var x, m².
    pub x: f64,
    /// Σ var y, m².
    pub y: f64,
    /// Σ var z, m².
    pub height: f64,
    /// Σ var heading, rad².
    pub heading: f64,
    /// Frames summed.
    pub frames: usize,
}

impl VarSums {
    /// Adds another run's sums.
    pub fn add(&mut self, o: &VarSums) {
        self.horizontal += o.horizontal;
        self.x += o.x;
        self.y += o.y;
        self.height += o.height;
        self.heading += o.heading;
        self.frames += o.frames;
    }

    /// The bound as RMSE per axis.
    pub fn rmse(&self) -> RmseBound {
        let n = self.frames.max(1) as f64;
        RmseBound {
            x_m: (self.x / n).sqrt(),
            y_m: (self.y / n).sqrt(),
            horizontal_m: (self.horizontal / n).sqrt(),
            height_m: (self.height / n).sqrt(),
            heading_rad: (self.heading / n).sqrt(),
            frames: self.frames,
        }
    }
}

/// The bound on the RMSE per axis.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RmseBound {
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Horizontal position (√(x² + y²) error), m.
    pub horizontal_m: f64,
    /// Height, m.
    pub height_m: f64,
    /// Heading, rad.
    pub heading_rad: f64,
    /// Frames scored.
    pub frames: usize,
}

impl Bound {
    /// Sums over the frames `warmup_s` or more after the first frame.
    pub fn sums(&self, warmup_s: f64) -> VarSums {
        let mut s = VarSums::default();
        let Some(t0) = self.frames.first().map(|f| f.t_us) else {
            return s;
        };
        for f in &self.frames {
            if ((f.t_us - t0) as f64) * 1e-6 < warmup_s {
                continue;
            }
            s.x += f.var[0];
            s.y += f.var[1];
            s.horizontal += f.var[0] + f.var[1];
            s.height += f.var[2];
            s.heading += f.var[3];
            s.frames += 1;
        }
        s
    }
}

/// The amplitude function the bound differentiates: `[pd][led]` in V at a pose.
pub type AmplitudeFn<'a> = dyn Fn(&TruePose) -> [[f64; MAX_LEDS]; 3] + 'a;

/// Standard normal density and upper tail.
fn phi(z: f64) -> f64 {
    (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt()
}
fn upper_tail(z: f64) -> f64 {
    0.5 * libm::erfc(z / std::f64::consts::SQRT_2)
}

/// Fisher information about the mean of a Gaussian reading censored `z` standard deviations
/// beyond its mean (a Tobit model), relative to the uncensored reading's:
/// `Φ(z) - z φ(z) + φ(z)² / (1 - Φ(z))`.
pub fn censored_information(z: f64) -> f64 {
    if z > 8.0 {
        return 1.0;
    }
    let tail = upper_tail(z);
    let p = phi(z);
    ((1.0 - tail) - z * p + if tail > 0.0 { p * p / tail } else { 0.0 }).clamp(0.0, 1.0)
}

/// The measurement information of LED `led`'s channels at `pose`; `occluded[j]` attenuates
/// photodiode `j`. Returns the information and the channels that carry any.
fn measurement_information(
    m: &DeclaredModel,
    amplitudes: &AmplitudeFn<'_>,
    pose: &TruePose,
    led: usize,
    occluded: [bool; 3],
) -> (Mat<NS>, usize) {
    let a0 = amplitudes(pose);
    let mut da = [[0.0; 3]; 4]; // [pose dimension][pd]
    for p in 0..4 {
        let shifted = |s: f64| -> TruePose {
            if p < 3 {
                let mut q = *pose;
                q.position_m[p] += s;
                q
            } else {
                // Heading: a turn about the body's z axis (the tilt stays).
                TruePose {
                    position_m: pose.position_m,
                    q: math::qnorm(math::qmul(pose.q, math::qaxis([0.0, 0.0, 1.0], s))),
                }
            }
        };
        let h = if p < 3 { FD_STEP_M } else { FD_STEP_RAD };
        let (ap, am) = (amplitudes(&shifted(h)), amplitudes(&shifted(-h)));
        for j in 0..3 {
            da[p][j] = (ap[j][led] - am[j][led]) / (2.0 * h);
        }
    }
    let mut info = Mat::<NS>::zeros();
    let mut used = 0;
    let quant = m.adc_lsb_v * m.adc_lsb_v / 12.0;
    let pn2 = m.proportional_noise * m.proportional_noise;
    for j in 0..3 {
        let k = if occluded[j] {
            m.occlusion_attenuation
        } else {
            1.0
        };
        let a = k * a0[j][led];
        let mean = a + m.offset_mean_v;
        let r = pn2 * a * a
            + m.additive_noise_v * m.additive_noise_v
            + m.ambient_noise_v[led] * m.ambient_noise_v[led]
            + quant;
        if !(r > 0.0 && mean.is_finite()) {
            continue;
        }
        let sd = r.sqrt();
        let kappa = censored_information((m.adc_full_scale_v - mean) / sd)
            * censored_information(mean / sd);
        if kappa <= 0.0 {
            continue;
        }
        used += 1;
        let mut g_mean = SVector::<f64, NS>::zeros();
        let mut g_var = SVector::<f64, NS>::zeros();
        for p in 0..4 {
            g_mean[p] = k * da[p][j];
            g_var[p] = 2.0 * pn2 * a * k * da[p][j];
        }
        g_mean[C] = a;
        g_var[C] = 2.0 * pn2 * a * a;
        g_mean[O + j] = 1.0;
        info +=
            (g_mean * g_mean.transpose() / r + g_var * g_var.transpose() * (0.5 / (r * r))) * kappa;
    }
    (info, used)
}

fn diag(d: &[f64; NS]) -> Mat<NS> {
    Mat::<NS>::from_diagonal(&SVector::<f64, NS>::from_column_slice(d))
}

/// One step of the information: `(J_k, F, Q, M_{k+1}) -> J_{k+1}`.
type InformationStep = fn(&Mat<NS>, &Mat<NS>, &Mat<NS>, &Mat<NS>) -> Result<Mat<NS>>;

/// Tichavský's recursion ([`pcrb::advance`]).
fn tichavsky_step(j: &Mat<NS>, f: &Mat<NS>, q: &Mat<NS>, info: &Mat<NS>) -> Result<Mat<NS>> {
    let b = Blocks::additive_gaussian(f, q, info).context("process noise not positive definite")?;
    advance(j, &b).context("the information lost positive definiteness")
}

/// The bound along `track` for the declared model `m` and the twin's amplitude function.
pub fn compute(track: &Track, m: &DeclaredModel, amplitudes: &AmplitudeFn<'_>) -> Result<Bound> {
    compute_with(track, m, amplitudes, tichavsky_step)
}

fn compute_with(
    track: &Track,
    m: &DeclaredModel,
    amplitudes: &AmplitudeFn<'_>,
    step: InformationStep,
) -> Result<Bound> {
    // Events: every LED sample (a measurement), then the frame time (a report), in time order.
    let mut events: Vec<(u64, Option<usize>)> = Vec::new();
    for f in &track.frames {
        for i in 0..f.led_count {
            events.push((f.sample_us[i], Some(i)));
        }
        events.push((f.t_us, None));
    }
    events.sort_by_key(|e| (e.0, e.1.is_none()));
    let mut j: Option<Mat<NS>> = None;
    let mut t_prev = 0u64;
    let mut out = Bound {
        frames: Vec::new(),
        channels: 0,
    };
    let mut k = 0;
    while k < events.len() {
        let t = events[k].0;
        let mut info = Mat::<NS>::zeros();
        let mut report = false;
        let pose = track.pose(t);
        while k < events.len() && events[k].0 == t {
            match (events[k].1, &pose) {
                (Some(led), Some(p)) => {
                    let ts = t as f64 * 1e-6;
                    let occ = [0, 1, 2].map(|pd| track.occluded(pd, ts));
                    let (mi, used) = measurement_information(m, amplitudes, p, led, occ);
                    info += mi;
                    out.channels += used;
                }
                (None, _) => report = true,
                _ => {}
            }
            k += 1;
        }
        let next = match j {
            None => diag(&m.prior().map(|v| 1.0 / v)) + info,
            Some(jp) if t > t_prev => {
                let dt = (t - t_prev) as f64 * 1e-6;
                let (psi, vel, rate) = track
                    .kinematics(t_prev + (t - t_prev) / 2)
                    .context("the ground truth is empty")?;
                let mut f = Mat::<NS>::identity();
                f[(X, PSI)] = -dt * vel[1];
                f[(Y, PSI)] = dt * vel[0];
                f[(X, V)] = dt * psi.cos();
                f[(Y, V)] = dt * psi.sin();
                f[(PSI, B)] = -dt;
                f[(PSI, S)] = dt * rate;
                f[(C, C)] = (-dt / m.gain_drift_tau_s.max(1e-3)).exp();
                let q = diag(&m.process_noise(dt));
                step(&jp, &f, &q, &info).with_context(|| format!("at t = {t} µs"))?
            }
            Some(jp) => jp + info,
        };
        j = Some(next);
        t_prev = t;
        if report && pose.is_some() {
            let cov = next
                .cholesky()
                .with_context(|| format!("the information is not positive definite at {t} µs"))?
                .inverse();
            out.frames.push(FrameBound {
                t_us: t,
                var: [cov[(X, X)], cov[(Y, Y)], cov[(Z, Z)], cov[(PSI, PSI)]],
            });
        }
    }
    Ok(out)
}

/// The bound of a simulated run of `sc` (its exact trajectory, the twin's optics).
pub fn of_run(sc: &Scenario, out: &SimOutput, full: &FullConfig) -> Result<Bound> {
    of_run_with(sc, out, full, HeadingWalk::Gyroscope)
}

/// [`of_run`] with the heading's random walk from `heading`.
pub fn of_run_with(
    sc: &Scenario,
    out: &SimOutput,
    full: &FullConfig,
    heading: HeadingWalk,
) -> Result<Bound> {
    let geom = Optics::new(sc);
    compute(
        &Track::of_run(out),
        &DeclaredModel::with_heading(sc, full, heading),
        &|p: &TruePose| geom.amplitudes(p),
    )
}

/// Command-line arguments of `inlock-sim bound`.
#[derive(Debug, Clone, clap::Args)]
pub struct BoundArgs {
    /// Recording (MCAP) whose ground-truth channel gives the trajectory; its scenario metadata
    /// gives the twin's noise model unless `--scenario` is given.
    pub recording: Option<PathBuf>,
    /// Scenario: simulated (seed `--seed`) when no recording is given, else the noise model.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Seed of the simulated run (default: the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Simulated duration, s (default: the scenario's).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Scenario overrides (`KEY=VALUE`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Estimator configuration whose `[full]` table declares the process noise (default: the
    /// recording's, or the built-in one).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override one full-mode key (`KEY=VALUE`), as `inlock-sim compare --full`.
    #[arg(long = "full", value_name = "KEY=VALUE")]
    pub full: Vec<String>,
    /// Seconds after the first frame that are not scored (as `inlock-sim eval`).
    #[arg(long, default_value_t = DEFAULT_WARMUP_S)]
    pub warmup_s: f64,
    /// The heading's random walk: the twin's gyroscope, or full mode's `yaw_noise_rad`.
    #[arg(long, value_enum, default_value_t = HeadingWalk::Gyroscope)]
    pub heading_walk: HeadingWalk,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs `inlock-sim bound`.
pub fn run_cli(a: &BoundArgs) -> Result<()> {
    let cfg_over = a
        .config
        .as_deref()
        .map(|p| Config::load(p).with_context(|| format!("loading configuration {}", p.display())))
        .transpose()?;
    let (sc, track, source, recorded_cfg) = match (&a.recording, &a.scenario) {
        (Some(path), over) => {
            let rec = crate::record::load(path)?;
            if rec.reference.is_empty() {
                bail!(
                    "{}: no ground-truth channel to run the bound along",
                    path.display()
                );
            }
            let sc = match over {
                Some(s) => Scenario::load(s, &a.set)?,
                None => {
                    let Some(text) = rec.meta.scenario_toml.as_deref() else {
                        bail!(
                            "{}: no scenario metadata: give the noise model with --scenario",
                            path.display()
                        );
                    };
                    Scenario::from_toml_str(
                        text,
                        &format!("{} (scenario metadata)", path.display()),
                        std::path::Path::new("."),
                        &a.set,
                    )?
                }
            };
            let cfg = Config::from_toml_str(
                &rec.meta.config_toml,
                &format!("{} (config metadata)", path.display()),
            )
            .ok();
            (
                sc,
                Track::of_recording(&rec),
                path.display().to_string(),
                cfg,
            )
        }
        (None, Some(s)) => {
            let mut sc = Scenario::load(s, &a.set)?;
            if let Some(d) = a.duration {
                if !(d.is_finite() && d > 0.0) {
                    bail!("--duration: expected a positive number of seconds, found {d}");
                }
                sc.duration_s = d;
            }
            let seed = a.seed.unwrap_or(sc.seed);
            let out = simulate(&sc, seed);
            let source = format!("{} seed {seed}", s.display());
            (sc, Track::of_run(&out), source, None)
        }
        (None, None) => bail!("give a recording (REC.mcap) or --scenario"),
    };
    let base = cfg_over
        .or(recorded_cfg)
        .unwrap_or_else(Config::paper_default);
    let full = crate::compare::apply_full_overrides(base.full, &a.full)?;
    let model = DeclaredModel::with_heading(&sc, &full, a.heading_walk);
    let geom = Optics::new(&sc);
    let bound = compute(&track, &model, &|p: &TruePose| geom.amplitudes(p))?;
    let r = bound.sums(a.warmup_s).rmse();
    if r.frames == 0 {
        bail!("{source}: no frame after the {} s warm-up", a.warmup_s);
    }
    if a.json {
        println!(
            "{}",
            serde_json::json!({"source": source, "bound": r, "warmup_s": a.warmup_s,
                "channels": bound.channels, "model": model})
        );
    } else {
        print!(
            "posterior Cramér–Rao bound (Tichavský et al. 1998) along the true trajectory of {source}\n{}\
             {:<11} {:>10}\n{:<11} {:>10.4} cm\n{:<11} {:>10.4} cm\n{:<11} {:>10.4} cm\n{:<11} {:>10.4} cm\n{:<11} {:>10.5} rad\n\
             {} frames scored (first {} s skipped), {} channel measurements\n",
            model.describe(),
            "axis",
            "RMSE bound",
            "x",
            r.x_m * 100.0,
            "y",
            r.y_m * 100.0,
            "horizontal",
            r.horizontal_m * 100.0,
            "height",
            r.height_m * 100.0,
            "heading",
            r.heading_rad,
            r.frames,
            a.warmup_s,
            bound.channels
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> DeclaredModel {
        let sc = Scenario::load(
            &crate::compare::workspace_path("data/scenarios/default.toml"),
            &[],
        )
        .expect("default scenario");
        DeclaredModel::new(&sc, &FullConfig::default())
    }

    /// The channel information of an amplitude linear in x and quadratic in the heading, by
    /// hand: `∂μ/∂x = g`, `R = (p A)² + a² + LSB²/12`, information `g²/R` from the mean plus
    /// `½ (2 p² A g)² / R²` from the amplitude-dependent variance, `A/R` against the common
    /// gain, `g/R` against the photodiode's own offset and nothing against the others'.
    /// Central differences are exact on a quadratic, so only rounding separates the two: a
    /// relative 1e-9 (the step is 1e-3 and the amplitudes are of order 1: `2^-52 / 1e-3`).
    #[test]
    fn bound_channel_information_matches_the_hand_computed_fisher_information() {
        let m = model();
        let g = 0.8; // V/m
        let amp = move |p: &TruePose| {
            let psi = math::yaw(p.q);
            let mut a = [[0.0; MAX_LEDS]; 3];
            for (j, row) in a.iter_mut().enumerate() {
                row[0] = 1.0 + 0.1 * j as f64 + g * p.position_m[0] + 0.3 * psi * psi;
            }
            a
        };
        let pose = TruePose {
            position_m: [0.2, 0.8, -2.0],
            q: [1.0, 0.0, 0.0, 0.0],
        };
        let (info, used) = measurement_information(&m, &amp, &pose, 0, [false; 3]);
        assert_eq!(used, 3);
        let (p2, a2) = (m.proportional_noise.powi(2), m.additive_noise_v.powi(2));
        let q = m.adc_lsb_v.powi(2) / 12.0;
        let mut xx = 0.0;
        let mut xc = 0.0;
        for j in 0..3 {
            let a = 1.0 + 0.1 * j as f64 + g * 0.2;
            let r = p2 * a * a + a2 + q;
            let gv = 2.0 * p2 * a * g;
            xx += g * g / r + 0.5 * gv * gv / (r * r);
            xc += g * a / r + 0.5 * gv * (2.0 * p2 * a * a) / (r * r);
            let xo = info[(X, O + j)];
            assert!(
                (xo - g / r).abs() < 1e-9 * (g / r),
                "x-offset {j}: {xo} vs {}",
                g / r
            );
            assert_eq!(info[(O + j, O + (j + 1) % 3)], 0.0);
        }
        assert!(
            (info[(X, X)] - xx).abs() < 1e-9 * xx,
            "{} vs {xx}",
            info[(X, X)]
        );
        assert!(
            (info[(X, C)] - xc).abs() < 1e-9 * xc,
            "{} vs {xc}",
            info[(X, C)]
        );
        // The heading's derivative is zero at heading 0 (a quadratic's vertex), y's and z's too.
        for k in [Y, Z, PSI] {
            assert!(
                info[(k, k)].abs() < 1e-9 * xx,
                "state {k}: {}",
                info[(k, k)]
            );
        }
    }

    /// The information form of Tichavský's recursion inverts `Q` (whose entries span eleven
    /// orders of magnitude here: offset walks of 1e-5 V/√s against a speed driven at 0.5 m/s²)
    /// and `J + D11`; its covariance form (`P⁻ = F P Fᵀ + Q`, `J = P⁻⁻¹ + M`, the same algebra
    /// by the matrix inversion lemma) inverts neither `Q` nor `D11`. Along 6 s of the default
    /// run both give the same bounds to a relative 1e-6 (f64 rounding, 1e-16, amplified by the
    /// conditioning of `Q` and `J + D11`), so the information form's inversions lose nothing
    /// that matters.
    #[test]
    fn bound_tichavsky_form_matches_the_covariance_form_along_a_run() {
        let sc = Scenario::load(
            &crate::compare::workspace_path("data/scenarios/default.toml"),
            &["duration_s=6".to_string()],
        )
        .expect("default scenario");
        let out = crate::run::simulate(&sc, 5);
        let track = Track::of_run(&out);
        let m = DeclaredModel::new(&sc, &FullConfig::default());
        let geom = Optics::new(&sc);
        let amps = |p: &TruePose| geom.amplitudes(p);
        fn covariance_step(
            j: &Mat<NS>,
            f: &Mat<NS>,
            q: &Mat<NS>,
            info: &Mat<NS>,
        ) -> Result<Mat<NS>> {
            let p = j.cholesky().context("J")?.inverse();
            let prior = f * p * f.transpose() + q;
            Ok(prior.cholesky().context("prior")?.inverse() + info)
        }
        let a = compute(&track, &m, &amps).expect("information form");
        let b = compute_with(&track, &m, &amps, covariance_step).expect("covariance form");
        assert_eq!(a.frames.len(), b.frames.len());
        assert!(a.frames.len() > 150);
        for (fa, fb) in a.frames.iter().zip(&b.frames) {
            for k in 0..4 {
                let rel = (fa.var[k] - fb.var[k]).abs() / fb.var[k];
                assert!(
                    rel < 1e-6,
                    "t {} µs axis {k}: {} vs {}",
                    fa.t_us,
                    fa.var[k],
                    fb.var[k]
                );
            }
        }
    }

    /// Censoring: a reading far inside the range keeps all its information, one far beyond a
    /// clipping level none; at the level itself the Tobit information is
    /// `1/2 + φ(0)² / (1/2) = 1/2 + 1/π`.
    #[test]
    fn bound_censored_information_limits() {
        assert_eq!(censored_information(10.0), 1.0);
        assert!(censored_information(-10.0) < 1e-6);
        let at = censored_information(0.0);
        let expected = 0.5 + 1.0 / std::f64::consts::PI;
        assert!((at - expected).abs() < 1e-12, "{at} vs {expected}");
    }

    #[test]
    fn bound_ambient_noise_is_the_shot_noise_plus_the_tones_read_power() {
        let load = |set: &[&str]| {
            let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
            Scenario::load(
                &crate::compare::workspace_path("data/scenarios/realistic.toml"),
                &set,
            )
            .expect("realistic scenario")
        };
        // No ambient table (eq. 1 world): nothing.
        assert_eq!(model().ambient_noise_v, [0.0; MAX_LEDS]);
        // Shot noise alone, then with the tones: the tones add their mean read power.
        let quiet = load(&["ambient.interference_depth=[0.0]", "ambient.mains_depth=0"]);
        let shot = ambient_noise_v(&quiet);
        let sc = load(&[]);
        let full = ambient_noise_v(&sc);
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(7);
        let carriers: Vec<f64> = sc.beacon.leds.iter().map(|l| l.frequency_hz).collect();
        let a = crate::optics::ambient::Ambient::new(
            sc.ambient.as_ref().expect("ambient"),
            sc.receiver.front_end.as_ref().expect("front end"),
            &carriers,
            &mut rng,
        );
        for (i, tones) in a.tones.iter().enumerate() {
            assert!((shot[i] - a.shot_noise_v).abs() <= 1e-15, "{shot:?}");
            let power: f64 = tones.iter().map(|t| 0.5 * t.read_v().powi(2)).sum();
            let want = (a.shot_noise_v.powi(2) + power).sqrt();
            assert!(
                (full[i] - want).abs() <= 1e-12 * want,
                "LED {i}: {} vs {want}",
                full[i]
            );
        }
        // LED1's mains beat (4.9 kHz) keeps 0.12 of itself through the window: it shows.
        assert!(full[0] > 1.01 * shot[0], "{full:?} vs {shot:?}");
    }
}
