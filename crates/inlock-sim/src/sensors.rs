//! Sensor models: the demodulator and ADC chain after the optics (`crate::optics`), the BNO055,
//! and the motion-capture reference.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::math::{self, V3};
use crate::robot::TruePose;
use crate::scenario::{ImuCfg, MocapCfg, OpticsCfg, Scenario};

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// The nominal beacon and receiver in inlock-core's types: what the estimators' calibrations
/// start from (the twin's own optics are `crate::optics`).
#[derive(Debug, Clone)]
pub struct Geometry {
    /// inlock-core's beacon (LED positions include the simulated separation).
    pub beacon: inlock_core::model::Beacon,
    /// inlock-core's receiver.
    pub receiver: inlock_core::model::Receiver,
    /// LED count.
    pub led_count: usize,
}

impl Geometry {
    /// From a scenario.
    pub fn new(sc: &Scenario) -> Geometry {
        let pos = sc.led_positions_m();
        let mut leds = inlock_core::model::LedList::new();
        for (i, l) in sc.beacon.leds.iter().enumerate() {
            // The scenario validated 2..=MAX_LEDS LEDs, so the push cannot overflow.
            let _ = leds.push(inlock_core::model::Led {
                position_m: [pos[i][0] as f32, pos[i][1] as f32, pos[i][2] as f32],
                tilt_rad: l.tilt_rad as f32,
                azimuth_rad: l.azimuth_rad as f32,
                gain_v_m2: l.gamma_v_m2 as f32,
                width_rad: l.sigma_rad as f32,
                frequency_hz: l.frequency_hz as f32,
            });
        }
        let p = sc.receiver.pd_positions_m;
        Geometry {
            beacon: inlock_core::model::Beacon { leds },
            receiver: inlock_core::model::Receiver {
                pd_positions_m: [
                    [p[0][0] as f32, p[0][1] as f32, p[0][2] as f32],
                    [p[1][0] as f32, p[1][1] as f32, p[1][2] as f32],
                    [p[2][0] as f32, p[2][1] as f32, p[2][2] as f32],
                ],
            },
            led_count: sc.beacon.leds.len(),
        }
    }
}

/// The demodulator + ADC chain with its per-run state (offsets, occlusion schedule).
#[derive(Debug, Clone)]
pub struct OpticalChain {
    cfg: OpticsCfg,
    offsets_v: [f64; 3],
    /// Occlusion events: (start s, end s, photodiode).
    occlusions: Vec<(f64, f64, usize)>,
    /// Current common-mode relative gain error (Ornstein–Uhlenbeck state).
    drift: f64,
    /// Ambient light at the demodulator, when simulated.
    ambient: Option<crate::optics::ambient::Ambient>,
}

impl OpticalChain {
    /// Draws the per-run offsets and the occlusion schedule.
    pub fn new(cfg: &OpticsCfg, duration_s: f64, rng: &mut ChaCha8Rng) -> OpticalChain {
        let mut offsets_v = [cfg.ambient_offset_v; 3];
        for o in &mut offsets_v {
            *o += cfg.ambient_offset_std_v * gauss(rng);
        }
        let mut occlusions = Vec::new();
        if cfg.occlusion.rate_per_s > 0.0 {
            let mut t = 0.0;
            loop {
                let u: f64 = rng.random::<f64>().max(1e-300);
                t += -u.ln() / cfg.occlusion.rate_per_s;
                if t >= duration_s {
                    break;
                }
                let pd = rng.random_range(0..3);
                occlusions.push((t, t + cfg.occlusion.duration_s, pd));
            }
        }
        OpticalChain {
            cfg: cfg.clone(),
            offsets_v,
            occlusions,
            drift: cfg.gain_drift_std * gauss(rng),
            ambient: None,
        }
    }

    /// The same chain with ambient light at its demodulator.
    pub fn with_ambient(mut self, ambient: crate::optics::ambient::Ambient) -> OpticalChain {
        self.ambient = Some(ambient);
        self
    }

    /// Advances the common-mode gain drift by `dt_s` (exact Ornstein–Uhlenbeck step).
    pub fn advance(&mut self, dt_s: f64, rng: &mut ChaCha8Rng) {
        let sd = self.cfg.gain_drift_std;
        if sd > 0.0 {
            let a = (-dt_s / self.cfg.gain_drift_tau_s).exp();
            self.drift = a * self.drift + sd * (1.0 - a * a).sqrt() * gauss(rng);
        }
    }

    /// True when photodiode `pd` is shadowed at `t_s`.
    pub fn occluded(&self, pd: usize, t_s: f64) -> bool {
        self.occlusions
            .iter()
            .any(|&(a, b, p)| p == pd && t_s >= a && t_s < b)
    }

    /// The chain's gain on photodiode `pd` at `t_s` (common-mode drift, occlusion): the
    /// sample-level twin (`crate::samples`) applies it and adds its own noise and offsets.
    pub fn gain(&self, pd: usize, t_s: f64) -> f64 {
        let g = 1.0 + self.drift;
        if self.occluded(pd, t_s) {
            g * self.cfg.occlusion.attenuation
        } else {
            g
        }
    }

    /// This run's demodulator offset of photodiode `pd`, V.
    pub fn offset_v(&self, pd: usize) -> f64 {
        self.offsets_v[pd]
    }

    /// The occlusion schedule: (start s, end s, photodiode index).
    pub fn occlusions(&self) -> &[(f64, f64, usize)] {
        &self.occlusions
    }

    /// One measured amplitude of LED `led` at photodiode `pd` from the optical one: gain drift,
    /// occlusion, proportional noise, ambient light at the demodulator (`ambient_rng`),
    /// additive noise, offset, ADC quantisation and clipping.
    pub fn measure(
        &self,
        ideal_v: f64,
        pd: usize,
        led: usize,
        t_s: f64,
        rng: &mut ChaCha8Rng,
        ambient_rng: &mut ChaCha8Rng,
    ) -> f64 {
        let mut v = ideal_v;
        v *= 1.0 + self.drift;
        if self.occluded(pd, t_s) {
            v *= self.cfg.occlusion.attenuation;
        }
        if self.cfg.proportional_noise > 0.0 {
            v *= 1.0 + self.cfg.proportional_noise * gauss(rng);
        }
        if let Some(a) = &self.ambient {
            v = a.demodulate(v, pd, led, t_s, ambient_rng);
        }
        if self.cfg.additive_noise_v > 0.0 {
            v += self.cfg.additive_noise_v * gauss(rng);
        }
        v += self.offsets_v[pd];
        let fs = self.cfg.adc_full_scale_v;
        if self.cfg.adc_bits > 0 {
            let levels = ((1u64 << self.cfg.adc_bits) - 1) as f64;
            v = (v / fs * levels).round().clamp(0.0, levels) / levels * fs;
        }
        v.clamp(0.0, fs)
    }
}

/// The BNO055 accelerometer and gyroscope in raw mode, with per-run errors.
#[derive(Debug, Clone)]
pub struct Imu {
    cfg: ImuCfg,
    gyro_bias: V3,
    accel_bias: V3,
    gyro_scale: V3,
    accel_scale: V3,
}

impl Imu {
    /// Draws the per-run biases and scale errors.
    pub fn new(cfg: &ImuCfg, rng: &mut ChaCha8Rng) -> Imu {
        let mut d = |s: f64| [s * gauss(rng), s * gauss(rng), s * gauss(rng)];
        let gyro_bias = d(cfg.gyro_bias_std_rad_s);
        let accel_bias = d(cfg.accel_bias_std_m_s2);
        let gyro_scale = d(cfg.gyro_scale_std);
        let accel_scale = d(cfg.accel_scale_std);
        Imu {
            cfg: cfg.clone(),
            gyro_bias,
            accel_bias,
            gyro_scale,
            accel_scale,
        }
    }

    /// One sample from the true body rate and specific force; `dt_s` since the previous sample
    /// drives the bias random walk; `speed_m_s` scales the chassis vibration.
    pub fn sample(
        &mut self,
        gyro_true: V3,
        accel_true: V3,
        speed_m_s: f64,
        dt_s: f64,
        rng: &mut ChaCha8Rng,
    ) -> ([f64; 3], [f64; 3]) {
        let c = &self.cfg;
        let gsd = c.gyro_noise_density_rad_s_sqrt_hz * c.gyro_bandwidth_hz.sqrt();
        let asd = c.accel_noise_density_m_s2_sqrt_hz * c.accel_bandwidth_hz.sqrt();
        let vib = c.vibration_m_s2_per_m_s * speed_m_s.abs();
        let mut g = [0.0; 3];
        let mut a = [0.0; 3];
        for k in 0..3 {
            self.gyro_bias[k] += c.gyro_bias_walk_rad_s_sqrt_s * dt_s.sqrt() * gauss(rng);
            self.accel_bias[k] += c.accel_bias_walk_m_s2_sqrt_s * dt_s.sqrt() * gauss(rng);
            let gn = if gsd > 0.0 { gsd * gauss(rng) } else { 0.0 };
            let an = if asd + vib > 0.0 {
                (asd * asd + vib * vib).sqrt() * gauss(rng)
            } else {
                0.0
            };
            g[k] = ((1.0 + self.gyro_scale[k]) * gyro_true[k] + self.gyro_bias[k] + gn)
                .clamp(-c.gyro_range_rad_s, c.gyro_range_rad_s);
            a[k] = ((1.0 + self.accel_scale[k]) * accel_true[k] + self.accel_bias[k] + an)
                .clamp(-c.accel_range_m_s2, c.accel_range_m_s2);
        }
        // BNO055 output resolution (datasheet tables 3-17 and 3-22): 1 m/s² = 100 LSB,
        // 1 °/s = 16 LSB.
        let glsb = (1.0_f64 / 16.0).to_radians();
        for k in 0..3 {
            g[k] = (g[k] / glsb).round() * glsb;
            a[k] = (a[k] * 100.0).round() / 100.0;
        }
        (g, a)
    }
}

/// The motion-capture reference: the true pose plus small independent noise.
pub fn mocap_sample(cfg: &MocapCfg, pose: &TruePose, rng: &mut ChaCha8Rng) -> TruePose {
    if cfg.position_noise_m == 0.0 && cfg.orientation_noise_rad == 0.0 {
        return *pose;
    }
    let p = pose.position_m;
    let n = cfg.position_noise_m;
    let position_m = [
        p[0] + n * gauss(rng),
        p[1] + n * gauss(rng),
        p[2] + n * gauss(rng),
    ];
    let o = cfg.orientation_noise_rad;
    let dq = math::qexp([o * gauss(rng), o * gauss(rng), o * gauss(rng)]);
    TruePose {
        position_m,
        q: math::qnorm(math::qmul(pose.q, dq)),
    }
}
