//! One simulated run in memory: the robot drives, the sensors sample, the reference records.
//!
//! Everything random comes from ChaCha8 streams seeded by the run's seed, one stream per
//! subsystem (so changing, say, the IMU noise leaves the optical noise sequence unchanged), and
//! every timestamp is a function of the scenario alone: the same scenario and seed give the same
//! events, bit for bit.
//!
//! Time-multiplexed frames are one slot per LED, the frame's event at its last LED's slot end;
//! with the firmware beacon's dark slot (`Scenario::dark_slot`) one slot with every LED off
//! follows before the next frame.
//!
//! With `receiver.sample_level` other than `off` the optical frames come from the twin at the
//! ADC's sample level instead (`crate::samples`): the optics at the robot's pose give each
//! LED's amplitude at every photodiode (evaluated every [`AMPLITUDE_EVERY`] samples), the
//! chain's gain drift and occlusions scale it, a ripple factor per beacon slot stands for the
//! proportional noise, the front end adds its correlated noise and the run's offsets, and the
//! firmware's slot logic makes the frames ([`simulate_sample_level`]).

use inlock_core::{ImuSample, Input, MAX_LEDS, OpticalFrame, PD_COUNT};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::optics::Optics;
use crate::optics::ambient::Ambient;
use crate::robot::{Motion, TruePose};
use crate::samples::SampleLevel;
use crate::samples::receivers::{Receivers, TimedFrame};
use crate::samples::sample_twin::SampleTwin;
use crate::scenario::Scenario;
use crate::sensors::{Imu, OpticalChain, mocap_sample};
use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};

/// A pose sample (true or reference), body → world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Time, µs on the device clock.
    pub t_us: u64,
    /// Position of the body origin (PD A), world frame, m.
    pub position_m: [f64; 3],
    /// Orientation body → world, `[w, x, y, z]`.
    pub q_wxyz: [f64; 4],
}

impl Truth {
    fn from_pose(t_us: u64, p: &TruePose) -> Truth {
        Truth {
            t_us,
            position_m: p.position_m,
            q_wxyz: p.q,
        }
    }

    /// As inlock-core's f32 pose.
    pub fn to_core_pose(&self) -> inlock_core::model::Pose {
        inlock_core::model::Pose {
            position_m: self.position_m.map(|v| v as f32),
            q_wxyz: self.q_wxyz.map(|v| v as f32),
        }
    }

    /// Heading (yaw), rad.
    pub fn yaw_rad(&self) -> f64 {
        crate::math::yaw(self.q_wxyz)
    }
}

/// One device-side event, in emission order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// A BNO055 sample.
    Imu(ImuSample),
    /// An optical frame and the end time of each LED slot, µs.
    Optical(OpticalFrame, [u64; 3]),
    /// A motion-capture reference sample (host side, its own channel).
    Reference(Truth),
}

/// The result of [`simulate`].
#[derive(Debug, Clone)]
pub struct SimOutput {
    /// Device events and reference samples, in time order (IMU before optics at equal times).
    pub events: Vec<Event>,
    /// The exact pose at every reference time (no mocap noise), for tests and diagnostics.
    pub truth: Vec<Truth>,
    /// Occlusion events: (start s, end s, photodiode).
    pub occlusions: Vec<(f64, f64, usize)>,
    /// Amplitudes that reached the ADC's full scale.
    pub saturated_amplitudes: u64,
    /// Static dwells of the trajectory: intervals with the robot exactly at rest, µs
    /// (`crate::dwell::static_windows` finds them again from the reference alone).
    pub dwells_us: Vec<(u64, u64)>,
    /// The receiver's raw ADC samples, one block per slot (a sample-level run with
    /// `receiver.record_samples`; empty otherwise).
    pub adc_samples: Vec<inlock_host::recording::AdcSamples>,
}

impl SimOutput {
    /// The estimator inputs in arrival order.
    pub fn inputs(&self) -> Vec<Input> {
        self.events
            .iter()
            .filter_map(|e| match e {
                Event::Imu(s) => Some(Input::Imu(*s)),
                Event::Optical(f, _) => Some(Input::Optical(*f)),
                Event::Reference(_) => None,
            })
            .collect()
    }

    /// The reference samples (what a motion-capture system reports).
    pub fn reference(&self) -> Vec<Truth> {
        self.events
            .iter()
            .filter_map(|e| match e {
                Event::Reference(t) => Some(*t),
                _ => None,
            })
            .collect()
    }
}

/// Stream numbers of the per-subsystem random generators.
mod stream {
    pub const PATH: u64 = 1;
    pub const FLOOR: u64 = 2;
    pub const OPTICS_SETUP: u64 = 3;
    pub const OPTICS_NOISE: u64 = 4;
    pub const IMU_SETUP: u64 = 5;
    pub const IMU_NOISE: u64 = 6;
    pub const MOCAP: u64 = 7;
    pub const AMBIENT_SETUP: u64 = 8;
    pub const AMBIENT_NOISE: u64 = 9;
    pub const SAMPLE_NOISE: u64 = 10;
    pub const SAMPLE_RIPPLE: u64 = 11;
}

/// ADC samples per evaluation of the optics at the sample level (1 ms: the robot moves 0.2 mm
/// meanwhile, far below what one frame resolves).
pub const AMPLITUDE_EVERY: u64 = 4;

fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// Runs `scenario` with `seed` for `scenario.duration_s`; the optical frames are those of the
/// receiver `receiver.sample_level` names (one amplitude per slot when `off`).
pub fn simulate(sc: &Scenario, seed: u64) -> SimOutput {
    let pick = |r: SampleLevelRun, level| match level {
        SampleLevel::Locked => r.locked,
        SampleLevel::Synchronised => r.synchronised,
        SampleLevel::FreeRunning | SampleLevel::Off => r.free_running,
    };
    match sc.receiver.sample_level {
        SampleLevel::Off => simulate_events(sc, seed, false).0,
        level => pick(simulate_sample_level(sc, seed), level),
    }
}

/// One sample-level run seen by the three receivers of `samples::receivers` (same samples,
/// same IMU and reference events).
#[derive(Debug, Clone)]
pub struct SampleLevelRun {
    /// The device's frames (free-running until the lock holds).
    pub locked: SimOutput,
    /// The frames at the true beacon phase.
    pub synchronised: SimOutput,
    /// The old receiver's frames.
    pub free_running: SimOutput,
    /// Receiver time at which the lock was first declared, s.
    pub locked_after_s: Option<f64>,
    /// Times the lock was lost after it was first declared.
    pub lock_losses: u32,
    /// The clock error the lock learned by the end of the run (positive: the beacon runs fast).
    pub learned_clock_error: f32,
}

/// Runs `sc` with `seed` at the sample level (whatever `receiver.sample_level` says).
pub fn simulate_sample_level(sc: &Scenario, seed: u64) -> SampleLevelRun {
    let (base, pieces) = simulate_events(sc, seed, true);
    let Pieces {
        motion,
        optics,
        mut chain,
    } = pieces.expect("sample-level pieces");
    let seq = sc.beacon.sequence(sc.optics.multiplexing);
    let clock = sc.beacon.clock();
    let dark = core::array::from_fn(|p| [chain.offset_v(p); 3]);
    let mut twin = SampleTwin::new(
        seq,
        clock,
        sc.optics.additive_noise_v,
        dark,
        rng(seed, stream::SAMPLE_NOISE).next_u64(),
    )
    .expect("a validated scenario");
    let mut rx = Receivers::new(seq, clock);
    let mut ripple_rng = rng(seed, stream::SAMPLE_RIPPLE);
    let mut drift_rng = rng(seed, stream::OPTICS_NOISE);
    let period_s = f64::from(inlock_fw_logic::slot_lock::SAMPLE_US) * 1e-6;
    let slot_s = f64::from(inlock_fw_logic::beacon::SLOT_US) * 1e-6;
    let n = (sc.duration_s / period_s).floor() as u64;
    let n_led = optics.leds.len();
    let (mut base_v, mut ripple) = ([[0.0f64; 3]; PD_COUNT], [[1.0f64; 3]; PD_COUNT]);
    let mut ripple_slot = u64::MAX;
    let (mut locked, mut synchronised, mut free_running) = (Vec::new(), Vec::new(), Vec::new());
    let mut adc = AdcBlocks::new(sc.receiver.record_samples);
    for k in 0..n {
        if k % AMPLITUDE_EVERY == 0 {
            // The optics at the middle of the next AMPLITUDE_EVERY sample intervals.
            let t_mid = (k as f64 + AMPLITUDE_EVERY as f64 / 2.0) * period_s;
            chain.advance(AMPLITUDE_EVERY as f64 * period_s, &mut drift_rng);
            let pose = motion.pose(t_mid);
            for l in 0..n_led {
                let ideal = optics.led_amplitudes(l, &pose);
                for p in 0..PD_COUNT {
                    base_v[p][l] = ideal[p] * chain.gain(p, t_mid);
                }
            }
        }
        let slot = (clock.beacon_time_s((k as f64 + 0.5) * period_s) / slot_s).floor() as u64;
        if slot != ripple_slot && sc.optics.proportional_noise > 0.0 {
            ripple_slot = slot;
            for row in ripple.iter_mut() {
                for r in row.iter_mut() {
                    let z: f64 = StandardNormal.sample(&mut ripple_rng);
                    *r = 1.0 + sc.optics.proportional_noise * z;
                }
            }
        }
        let amps = core::array::from_fn(|p| core::array::from_fn(|l| base_v[p][l] * ripple[p][l]));
        let s = twin.next_sample(&amps);
        adc.push(&s);
        let f = rx.push(&s);
        locked.extend(f.locked);
        synchronised.extend(f.synchronised);
        free_running.extend(f.free_running);
    }
    let full_scale = sc.optics.adc_full_scale_v as f32;
    let adc_samples = adc.finish();
    let with = |frames: Vec<TimedFrame>| {
        let mut out = base.clone();
        out.adc_samples = adc_samples.clone();
        out.saturated_amplitudes = frames
            .iter()
            .flat_map(|(f, _)| f.amplitude_v.iter().flatten())
            .filter(|v| **v >= full_scale)
            .count() as u64;
        out.events
            .extend(frames.into_iter().map(|(f, ends)| Event::Optical(f, ends)));
        // Time order; at equal times IMU, then optics, then reference (as `simulate_events`).
        out.events.sort_by_key(|e| match e {
            Event::Imu(s) => (s.t_us, 0),
            Event::Optical(f, _) => (f.t_us, 1),
            Event::Reference(r) => (r.t_us, 2),
        });
        out
    };
    SampleLevelRun {
        locked: with(locked),
        synchronised: with(synchronised),
        free_running: with(free_running),
        locked_after_s: rx.locked_after_s(),
        lock_losses: rx.losses(),
        learned_clock_error: rx.device().lock().clock_error(),
    }
}

/// The raw samples of a sample-level run as the recording's blocks: one per slot's worth of
/// samples, each sample's nine channels in photodiode-major order (`pd * 3 + led`).
struct AdcBlocks {
    on: bool,
    blocks: Vec<inlock_host::recording::AdcSamples>,
}

impl AdcBlocks {
    fn new(on: bool) -> AdcBlocks {
        AdcBlocks {
            on,
            blocks: Vec::new(),
        }
    }

    fn push(&mut self, s: &crate::samples::sample_twin::Sample) {
        if !self.on {
            return;
        }
        let period = inlock_fw_logic::slot_lock::SAMPLE_US;
        let per_block = (inlock_fw_logic::beacon::SLOT_US / period) as usize;
        let t_us = (s.t_s * 1e6).round() as u64;
        let channels = inlock_host::recording::ADC_MAX_CHANNELS;
        // A new block per slot's worth of samples, and wherever the samples would not continue
        // the block's period exactly.
        if self
            .blocks
            .last()
            .is_none_or(|b| b.counts.len() >= per_block * channels || b.t_us(b.samples()) != t_us)
        {
            self.blocks.push(inlock_host::recording::AdcSamples {
                t0_us: t_us,
                period_us: period,
                channels: channels as u8,
                counts: Vec::with_capacity(per_block * channels),
            });
        }
        let b = self.blocks.last_mut().expect("a block");
        b.counts.extend(s.raw.iter().flatten());
    }

    fn finish(self) -> Vec<inlock_host::recording::AdcSamples> {
        self.blocks
    }
}

/// What the sample level needs of a run besides its events.
struct Pieces {
    motion: Motion,
    optics: Optics,
    chain: OpticalChain,
}

/// The run's events; with `sample_level` no optical ones (the caller makes them) and the
/// pieces to make them from.
fn simulate_events(sc: &Scenario, seed: u64, sample_level: bool) -> (SimOutput, Option<Pieces>) {
    let motion = Motion::new(
        sc,
        &mut rng(seed, stream::PATH),
        &mut rng(seed, stream::FLOOR),
    );
    let optics = Optics::new(sc);
    let mut chain = OpticalChain::new(
        &sc.optics,
        sc.duration_s,
        &mut rng(seed, stream::OPTICS_SETUP),
    );
    if let (Some(a), Some(fe)) = (&sc.ambient, &sc.receiver.front_end) {
        let carriers: Vec<f64> = optics.leds.iter().map(|l| l.frequency_hz).collect();
        chain = chain.with_ambient(Ambient::new(
            a,
            fe,
            &carriers,
            &mut rng(seed, stream::AMBIENT_SETUP),
        ));
    }
    let mut optics_rng = rng(seed, stream::OPTICS_NOISE);
    let mut ambient_rng = rng(seed, stream::AMBIENT_NOISE);
    let mut imu = Imu::new(&sc.imu, &mut rng(seed, stream::IMU_SETUP));
    let mut imu_rng = rng(seed, stream::IMU_NOISE);
    let mut mocap_rng = rng(seed, stream::MOCAP);

    let end_us = (sc.duration_s * 1e6).round() as u64;
    let imu_period = (1e6 / sc.imu.rate_hz).round().max(1.0) as u64;
    let opt_period = sc.optical_period_us();
    let ref_period = (1e6 / sc.mocap.rate_hz).round().max(1.0) as u64;
    let slot_us = (sc.optics.slot_ms * 1000.0).round() as u64;
    let n_led = optics.leds.len();

    let mut events = Vec::new();
    let mut truth = Vec::new();
    let mut saturated = 0u64;
    // The frame's optical event is due at its last LED's slot end: a dark slot (which ends
    // each frame, `Scenario::dark_slot`) lies between that event and the next frame's start.
    let dark_us = if sc.dark_slot() { slot_us } else { 0 };
    // At the sample level the optical events come from elsewhere: never due here.
    let first_opt = if sample_level {
        u64::MAX
    } else {
        opt_period - dark_us
    };
    let (mut t_imu, mut t_opt, mut t_ref) = (0u64, first_opt, 0u64);
    let mut last_opt_us = 0u64;
    let mut last_imu_us: Option<u64> = None;
    loop {
        // Next event: smallest time; ties IMU, then optics, then reference.
        let t = t_imu.min(t_opt).min(t_ref);
        if t > end_us {
            break;
        }
        let ts = t as f64 * 1e-6;
        if t_imu == t {
            let dt = last_imu_us.map_or(0.0, |p| (t - p) as f64 * 1e-6);
            last_imu_us = Some(t);
            let st = motion.state(ts);
            let (g, a) = imu.sample(
                motion.gyro_body(ts),
                motion.specific_force_body(ts),
                st.v,
                dt,
                &mut imu_rng,
            );
            events.push(Event::Imu(ImuSample {
                t_us: t,
                gyro_rad_s: g.map(|v| v as f32),
                accel_m_s2: a.map(|v| v as f32),
            }));
            t_imu += imu_period;
        } else if t_opt == t {
            let mut amp = [[0.0f32; MAX_LEDS]; PD_COUNT];
            let mut slot_end = [0u64; 3];
            let full_scale = sc.optics.adc_full_scale_v;
            chain.advance((t - last_opt_us) as f64 * 1e-6, &mut optics_rng);
            last_opt_us = t;
            for i in 0..n_led {
                // Multiplexed: LED i owns slot i of the frame; sampled at the slot's middle.
                let (end, sample_us) = if sc.optics.multiplexing {
                    let end = t - (n_led - 1 - i) as u64 * slot_us;
                    (end, end as f64 - slot_us as f64 / 2.0)
                } else {
                    (t, t as f64)
                };
                slot_end[i] = end;
                let st = sample_us * 1e-6;
                let ideal = optics.led_amplitudes(i, &motion.pose(st));
                for (j, row) in amp.iter_mut().enumerate() {
                    let v = chain.measure(ideal[j], j, i, st, &mut optics_rng, &mut ambient_rng);
                    if v >= full_scale {
                        saturated += 1;
                    }
                    row[i] = v as f32;
                }
            }
            events.push(Event::Optical(
                OpticalFrame {
                    t_us: t,
                    amplitude_v: amp,
                    led_count: n_led as u8,
                },
                slot_end,
            ));
            t_opt += opt_period;
        } else {
            let pose = motion.pose(ts);
            truth.push(Truth::from_pose(t, &pose));
            let m = mocap_sample(&sc.mocap, &pose, &mut mocap_rng);
            events.push(Event::Reference(Truth::from_pose(t, &m)));
            t_ref += ref_period;
        }
    }
    let out = SimOutput {
        adc_samples: Vec::new(),
        events,
        truth,
        occlusions: chain.occlusions().to_vec(),
        saturated_amplitudes: saturated,
        dwells_us: motion
            .dwells()
            .iter()
            .map(|&(a, b)| ((a * 1e6).round() as u64, (b * 1e6).round() as u64))
            .filter(|&(a, _)| a <= end_us)
            .map(|(a, b)| (a, b.min(end_us)))
            .collect(),
    };
    let pieces = sample_level.then_some(Pieces {
        motion,
        optics,
        chain,
    });
    (out, pieces)
}

/// Interpolates a time-sorted pose series at `t_us` (linear in position, normalised linear in
/// the quaternion); `None` outside the series or across a gap longer than `max_gap_us`.
pub fn interpolate(series: &[Truth], t_us: u64, max_gap_us: u64) -> Option<Truth> {
    let i = series.partition_point(|s| s.t_us < t_us);
    if i < series.len() && series[i].t_us == t_us {
        return Some(series[i]);
    }
    if i == 0 || i >= series.len() {
        return None;
    }
    let (a, b) = (&series[i - 1], &series[i]);
    if b.t_us - a.t_us > max_gap_us {
        return None;
    }
    let u = (t_us - a.t_us) as f64 / (b.t_us - a.t_us) as f64;
    let mut qb = b.q_wxyz;
    if crate::math::dot(
        [a.q_wxyz[1], a.q_wxyz[2], a.q_wxyz[3]],
        [qb[1], qb[2], qb[3]],
    ) + a.q_wxyz[0] * qb[0]
        < 0.0
    {
        qb = qb.map(|v| -v);
    }
    let l = |p: f64, q: f64| p + u * (q - p);
    Some(Truth {
        t_us,
        position_m: [
            l(a.position_m[0], b.position_m[0]),
            l(a.position_m[1], b.position_m[1]),
            l(a.position_m[2], b.position_m[2]),
        ],
        q_wxyz: crate::math::qnorm([
            l(a.q_wxyz[0], qb[0]),
            l(a.q_wxyz[1], qb[1]),
            l(a.q_wxyz[2], qb[2]),
            l(a.q_wxyz[3], qb[3]),
        ]),
    })
}
