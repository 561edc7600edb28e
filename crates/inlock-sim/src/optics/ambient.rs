//! Ambient light at the receiver's front end.
//!
//! The photodiode sees a DC irradiance `E` besides the beacon: its photocurrent
//! `I = responsivity · area · E` is rejected by the band-pass front end, but its shot noise
//! (`sqrt(2 q I)` A/√Hz, white) is not: after the demodulator's low-pass (noise bandwidth
//! `π/2 · f_lp` for a first-order filter) it adds `G sqrt(2 q I B)` V on each quadrature, with
//! `G` the front end's photocurrent-to-amplitude gain (V/A). Light that is modulated — lamp
//! drivers switching at tens of kHz, mains flicker at 100/120 Hz — is a tone at `f` of
//! photocurrent amplitude `depth · I`: the band-pass (second order, centre at the LED's carrier
//! `fc`, quality `Q`) passes `|H| = 1 / sqrt(1 + Q² (f/fc - fc/f)²)` of it, the demodulator
//! shifts it to `|f - fc|` where its low-pass passes `1 / sqrt(1 + (|f - fc| / f_lp)²)`. The
//! demodulator measures the magnitude of the sum of the beacon's phasor and these tones, so an
//! interferer beats at `|f - fc|`.
//!
//! The receiver does not read that magnitude at one instant: its slot reading is the mean of
//! [`WINDOW`] consecutive ADC samples at [`SAMPLE_RATE_HZ`] (the firmware's envelope window,
//! `inlock_fw_logic::envelope`). A beat of frequency `f` averaged over those samples is its value
//! at the window's middle times the Dirichlet kernel `D(f) = sin(π f K / fs) / (K sin(π f / fs))`
//! ([`window_gain`]): the ADC's sampling aliases it, and the average suppresses it unless the alias
//! falls near DC. The shot noise, correlated over the demodulator's time constant (several
//! milliseconds against the 2 ms window), is taken as one sample's.

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::scenario::{AmbientCfg, FrontEndCfg};
use inlock_fw_logic::app::SAMPLE_RATE_HZ;
use inlock_fw_logic::envelope::WINDOW;

/// Elementary charge, C.
const Q_E: f64 = 1.602_176_634e-19;

/// One interfering tone as it reaches one LED's demodulated channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tone {
    /// Amplitude at the demodulator output, V.
    pub amplitude_v: f64,
    /// Beat frequency `f - fc`, Hz.
    pub beat_hz: f64,
    /// What the receiver's window average leaves of it ([`window_gain`], signed).
    pub window_gain: f64,
    /// Phase at t = 0 per photodiode, rad (drawn per run).
    pub phase_rad: [f64; 3],
}

impl Tone {
    /// Its amplitude in the receiver's window-averaged reading, V (signed).
    pub fn read_v(&self) -> f64 {
        self.amplitude_v * self.window_gain
    }
}

/// The ambient light's effect on every channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Ambient {
    /// Shot-noise standard deviation per quadrature, V.
    pub shot_noise_v: f64,
    /// Per LED: the tones reaching its channel.
    pub tones: Vec<Vec<Tone>>,
}

/// Band-pass magnitude at `f` for centre `fc` and quality `q`.
pub fn bandpass_gain(f: f64, fc: f64, q: f64) -> f64 {
    if f.is_nan() || f <= 0.0 {
        return 0.0;
    }
    let x = q * (f / fc - fc / f);
    1.0 / (1.0 + x * x).sqrt()
}

/// The mean of `samples` consecutive samples at `rate_hz` of a tone at `f` Hz, centred on an
/// instant, over the tone's value at that instant: `sin(π f K / fs) / (K sin(π f / fs))`; at the
/// multiples of `fs` (aliased to DC) its limit `±1`.
pub fn dirichlet_gain(f: f64, samples: usize, rate_hz: f64) -> f64 {
    let k = samples.max(1) as f64;
    let x = std::f64::consts::PI * f / rate_hz;
    let den = k * x.sin();
    if den.abs() < 1e-12 * k {
        // x = mπ: every sample sees the same phase up to (-1)^m per step.
        let m = (x / std::f64::consts::PI).round() as i64;
        return if (m * (samples.max(1) as i64 - 1)) % 2 == 0 {
            1.0
        } else {
            -1.0
        };
    }
    (k * x).sin() / den
}

/// What the receiver's envelope window leaves of a beat at `beat_hz` (see the module doc).
pub fn window_gain(beat_hz: f64) -> f64 {
    dirichlet_gain(beat_hz, WINDOW, f64::from(SAMPLE_RATE_HZ))
}

/// First-order low-pass magnitude at `f` for corner `fc`.
pub fn lowpass_gain(f: f64, fc: f64) -> f64 {
    let x = f / fc;
    1.0 / (1.0 + x * x).sqrt()
}

impl Ambient {
    /// The ambient terms for LEDs with carriers `carriers_hz`; phases drawn from `rng`.
    pub fn new(
        cfg: &AmbientCfg,
        fe: &FrontEndCfg,
        carriers_hz: &[f64],
        rng: &mut ChaCha8Rng,
    ) -> Ambient {
        let i_dc = fe.responsivity_a_w * fe.photodiode_area_mm2 * 1e-6 * cfg.irradiance_w_m2;
        let noise_bw = std::f64::consts::FRAC_PI_2 * fe.demod_bandwidth_hz;
        let shot_noise_v = fe.volts_per_amp * (2.0 * Q_E * i_dc * noise_bw).sqrt();
        let mut sources: Vec<(f64, f64)> = cfg
            .interference_hz
            .iter()
            .copied()
            .zip(cfg.interference_depth.iter().copied())
            .collect();
        if cfg.mains_depth > 0.0 {
            sources.push((cfg.mains_hz, cfg.mains_depth));
        }
        let tones = carriers_hz
            .iter()
            .map(|&fc| {
                sources
                    .iter()
                    .map(|&(f, depth)| {
                        let beat = f - fc;
                        let amp = fe.volts_per_amp
                            * depth
                            * i_dc
                            * bandpass_gain(f, fc, fe.bandpass_q)
                            * lowpass_gain(beat.abs(), fe.demod_bandwidth_hz);
                        let mut ph = [0.0; 3];
                        for p in &mut ph {
                            let u: f64 = rand::Rng::random(rng);
                            *p = std::f64::consts::TAU * u;
                        }
                        Tone {
                            amplitude_v: amp,
                            beat_hz: beat,
                            window_gain: window_gain(beat),
                            phase_rad: ph,
                        }
                    })
                    .collect()
            })
            .collect();
        Ambient {
            shot_noise_v,
            tones,
        }
    }

    /// The amplitude the receiver reads for LED `led` at photodiode `pd` in a window centred at
    /// `t_s`, from the beacon's amplitude `v`: the magnitude of the beacon's phasor plus the
    /// tones (window-averaged) plus shot noise on both quadratures.
    pub fn demodulate(&self, v: f64, pd: usize, led: usize, t_s: f64, rng: &mut ChaCha8Rng) -> f64 {
        let (mut re, mut im) = (v, 0.0);
        if let Some(tones) = self.tones.get(led) {
            for t in tones {
                let psi = std::f64::consts::TAU * t.beat_hz * t_s + t.phase_rad[pd];
                re += t.read_v() * psi.cos();
                im += t.read_v() * psi.sin();
            }
        }
        if self.shot_noise_v > 0.0 {
            let n1: f64 = StandardNormal.sample(rng);
            let n2: f64 = StandardNormal.sample(rng);
            re += self.shot_noise_v * n1;
            im += self.shot_noise_v * n2;
        }
        (re * re + im * im).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filters_pass_their_centre_and_reject_far_tones() {
        assert!((bandpass_gain(5000.0, 5000.0, 5.0) - 1.0).abs() < 1e-12);
        // 100 Hz mains flicker against a 5 kHz carrier: Q (f/fc - fc/f) ~ 250.
        assert!(bandpass_gain(100.0, 5000.0, 5.0) < 0.005);
        assert!((lowpass_gain(30.0, 30.0) - 0.5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn the_window_gain_is_the_mean_of_the_samples() {
        // Direct mean of K samples of cos(2π f t) centred on t = 0 against the kernel, at beats
        // between, on and near the aliases of the sample rate.
        for f in [
            0.0, 100.0, 900.0, 4_900.0, 8_000.0, 12_000.0, 23_000.0, 35_000.0,
        ] {
            for k in [1usize, 2, 8, 36] {
                let fs = 4_000.0;
                let mean: f64 = (0..k)
                    .map(|n| {
                        let t = (n as f64 - (k as f64 - 1.0) / 2.0) / fs;
                        (std::f64::consts::TAU * f * t).cos()
                    })
                    .sum::<f64>()
                    / k as f64;
                let d = dirichlet_gain(f, k, fs);
                assert!((d - mean).abs() < 1e-9, "f {f} K {k}: {d} vs {mean}");
            }
        }
        // The firmware's 8-sample window nulls a beat whose alias makes whole periods in it.
        assert!(window_gain(23_000.0).abs() < 1e-9);
    }
}
