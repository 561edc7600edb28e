//! A tiny test-only simulator on the crate's own forward model (eq. 1): a level robot driving a
//! circle below the beacon, IMU at 100 Hz, optical frames at 33 Hz. Independent of inlock-sim so
//! the crate's tests need nothing else.
#![allow(dead_code)]

use inlock_core::model::{Beacon, Pose, Receiver, amplitudes};
use inlock_core::{ImuSample, Input, MAX_LEDS, OpticalFrame};

/// xorshift64* with Box–Muller: deterministic noise without a dependency.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    pub fn gauss(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// Ground truth at one optical frame.
#[derive(Debug, Clone, Copy)]
pub struct Truth {
    pub t_us: u64,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

pub struct Run {
    pub inputs: Vec<Input>,
    pub truth: Vec<Truth>,
}

pub struct CircleSpec {
    pub centre: (f64, f64),
    pub radius_m: f64,
    pub speed_m_s: f64,
    pub height_m: f64,
    pub duration_s: f64,
    /// Relative amplitude noise (std, fraction of the amplitude).
    pub amp_noise: f64,
    /// Gyro noise std, rad/s.
    pub gyro_noise: f64,
}

impl Default for CircleSpec {
    fn default() -> Self {
        CircleSpec {
            centre: (0.0, 0.9),
            radius_m: 0.5,
            speed_m_s: 0.2,
            height_m: 2.0,
            duration_s: 30.0,
            amp_noise: 0.0,
            gyro_noise: 0.0,
        }
    }
}

/// Level circle: heading tangent to the circle (counter-clockwise).
pub fn circle(beacon: &Beacon, receiver: &Receiver, spec: &CircleSpec, seed: u64) -> Run {
    let mut rng = Rng::new(seed);
    let omega = spec.speed_m_s / spec.radius_m;
    let pose_at = |t: f64| {
        let a = omega * t;
        let x = spec.centre.0 + spec.radius_m * a.cos();
        let y = spec.centre.1 + spec.radius_m * a.sin();
        let yaw = a + std::f64::consts::FRAC_PI_2;
        (x, y, yaw)
    };
    let mut inputs = Vec::new();
    let mut truth = Vec::new();
    let imu_period_us = 10_000u64;
    let opt_period_us = 30_000u64;
    let end_us = (spec.duration_s * 1e6) as u64;
    let (mut t_imu, mut t_opt) = (0u64, 15_000u64);
    while t_imu <= end_us || t_opt <= end_us {
        if t_imu <= t_opt {
            let g = omega + spec.gyro_noise * rng.gauss();
            // Centripetal acceleration toward the centre, in the body frame: +y (left).
            let ac = spec.speed_m_s * omega;
            inputs.push(Input::Imu(ImuSample {
                t_us: t_imu,
                gyro_rad_s: [0.0, 0.0, g as f32],
                accel_m_s2: [0.0, ac as f32, 9.81],
            }));
            t_imu += imu_period_us;
        } else {
            let t = t_opt as f64 * 1e-6;
            let (x, y, yaw) = pose_at(t);
            let pose = Pose::level(x as f32, y as f32, -spec.height_m as f32, yaw as f32);
            let mut amp = amplitudes(beacon, receiver, &pose);
            for row in amp.iter_mut() {
                for v in row.iter_mut().take(beacon.led_count()) {
                    *v *= (1.0 + spec.amp_noise * rng.gauss()) as f32;
                }
            }
            inputs.push(Input::Optical(OpticalFrame {
                t_us: t_opt,
                amplitude_v: amp,
                led_count: beacon.led_count() as u8,
            }));
            truth.push(Truth {
                t_us: t_opt,
                x,
                y,
                yaw,
            });
            t_opt += opt_period_us;
        }
    }
    let _ = MAX_LEDS;
    Run { inputs, truth }
}

pub fn wrap(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

pub fn yaw_of(q: [f32; 4]) -> f64 {
    let [w, x, y, z] = q.map(|v| v as f64);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}
