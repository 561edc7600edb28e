//! The application with the slot lock: a simulated beacon (its own clock, phase and envelope
//! dynamics) sampled at 4 kHz; the lock's fold runs in the "interrupt" (the board's sampling),
//! its frame-end step in `poll`, joined by the same handoffs as on the Teensy.

use super::support::{Sink, level_imu, statuses_in, still_estimate};
use super::*;
use crate::beacon::SlotSequence;
use crate::handoff::{Handoff, Receiver, Sender};
use crate::lock_sampler::{LockSampler, run_lock_step, take_correction};
use crate::pins::{ANALOG, ANALOG_THREE_LEDS, AnalogPin};
use crate::settled::SettledSlot;
use crate::slot_lock::{Correction, LockFrame};
use crate::test_noise::Noise;
use inlock_core::{Estimate, ImuSample, OpticalFrame};
use std::collections::VecDeque;

/// Per-sample noise of each channel, V (a few ADC counts).
const NOISE_V: f64 = 0.003;
/// Each channel's level while its LED is off, V (the demodulator's offset).
const DARK_V: f64 = 0.02;
/// Envelope time constants per LED, µs (5, 17 and 11 kHz band-pass envelopes with the
/// low-pass's delay; docs/hardware/receiver.md).
const TAU_US: [f64; 3] = [850.0, 400.0, 500.0];

/// The beacon with its dark slot, seen through the envelope detectors of the `N` channels of
/// a pin table.
struct Beacon<const N: usize = 6> {
    seq: SlotSequence,
    pins: &'static [AnalogPin; N],
    /// Beacon time at receiver time 0, µs.
    phase_us: f64,
    clock_error: f64,
    /// Steady level per channel, V, in the pins' order.
    on_v: [f64; N],
    env: [f64; N],
    noise: Noise,
    present: bool,
}

impl Beacon {
    /// The two-LED beacon on the six channels of `ANALOG`.
    fn new(phase_us: f64, clock_error: f64) -> Beacon {
        Beacon::with_pins(2, &ANALOG, phase_us, clock_error)
    }
}

impl<const N: usize> Beacon<N> {
    fn with_pins(
        leds: u8,
        pins: &'static [AnalogPin; N],
        phase_us: f64,
        clock_error: f64,
    ) -> Beacon<N> {
        Beacon {
            seq: crate::lock_sampler::sequence(leds),
            pins,
            phase_us,
            clock_error,
            on_v: core::array::from_fn(|ch| 0.6 + 0.25 * ch as f64),
            env: [DARK_V; N],
            noise: Noise(0x2545_F491_4F6C_DD1D),
            present: true,
        }
    }

    fn beacon_us(&self, t_us: f64) -> f64 {
        t_us * (1.0 + self.clock_error) + self.phase_us
    }

    /// The raw counts of the sample taken at receiver time `t_us` (the previous one at
    /// `t_us − 250`): exact first-order responses with the LED switching inside the interval.
    fn sample(&mut self, t_us: u64) -> [u16; N] {
        let slot_us = f64::from(crate::beacon::SLOT_US);
        let t1 = self.beacon_us(t_us as f64);
        let t0 = self.beacon_us(t_us as f64 - 250.0);
        let boundary = (t1 / slot_us).floor() * slot_us;
        let pieces = if boundary > t0 {
            [(t0, boundary - t0), (boundary, t1 - boundary)]
        } else {
            [(t0, t1 - t0), (t1, 0.0)]
        };
        let mut raw = [0u16; N];
        for (ch, pin) in self.pins.iter().enumerate() {
            for (start, len) in pieces {
                let slot = ((start + 1e-9) / slot_us)
                    .floor()
                    .rem_euclid(self.seq.len() as f64);
                let lit = self.present && self.seq.is_on(slot as usize, pin.led);
                let target = if lit { self.on_v[ch] } else { DARK_V };
                let a = (-len / TAU_US[pin.led]).exp();
                self.env[ch] = target + (self.env[ch] - target) * a;
            }
            let v = self.env[ch] + self.noise.gauss(NOISE_V);
            raw[ch] = (v / 3.3 * 4095.0).round().clamp(0.0, 4095.0) as u16;
        }
        raw
    }
}

/// Keeps every optical frame, and the slot end times the application handed with it.
#[derive(Default)]
struct Frames(Vec<OpticalFrame>, Vec<[u64; inlock_core::MAX_LEDS]>);
impl Filter for Frames {
    fn push_optical_stamped(
        &mut self,
        f: &OpticalFrame,
        ends: [u64; inlock_core::MAX_LEDS],
    ) -> Estimate {
        self.1.push(ends);
        self.push_optical(f)
    }
    fn push_imu(&mut self, _: &ImuSample) -> Health {
        Health::default()
    }
    fn push_optical(&mut self, f: &OpticalFrame) -> Estimate {
        self.0.push(*f);
        still_estimate(f.t_us, [0.0; 3], Health::INITIALISED)
    }
    fn set_config(&mut self, _: &[u8]) -> Result<(), crate::hw::ConfigRejected> {
        Err(crate::hw::ConfigRejected::Malformed)
    }
}

/// The board: `advance` plays the sample interrupt (free slots, the lock's fold, frames handed
/// out, corrections taken), `poll` the main loop (through `Board`).
struct BeaconBoard<const N: usize = 6> {
    t_us: u64,
    beacon: Beacon<N>,
    free: SlotSampler<N>,
    lock: LockSampler<N>,
    slots: VecDeque<SlotResult<N>>,
    settled: VecDeque<SettledSlot<N>>,
    frames_tx: Sender<LockFrame>,
    frames_rx: Receiver<LockFrame>,
    corr_tx: Sender<Correction>,
    corr_rx: Receiver<Correction>,
    /// Frame-end steps run by `poll`, and frames the sampler could not hand out.
    steps: u32,
    frames_skipped: u32,
}

impl<const N: usize> BeaconBoard<N> {
    fn new(beacon: Beacon<N>) -> BeaconBoard<N> {
        let frames: &'static Handoff<LockFrame> =
            Box::leak(Box::new(Handoff::new(LockFrame::new())));
        let corr: &'static Handoff<Correction> =
            Box::leak(Box::new(Handoff::new(Correction::None)));
        let (frames_tx, frames_rx) = frames.split().unwrap();
        let (corr_tx, corr_rx) = corr.split().unwrap();
        let lock = LockSampler::with_pins(beacon.seq.leds() as u8, beacon.pins);
        BeaconBoard {
            t_us: 0,
            beacon,
            free: SlotSampler::new(),
            lock,
            slots: VecDeque::new(),
            settled: VecDeque::new(),
            frames_tx,
            frames_rx,
            corr_tx,
            corr_rx,
            steps: 0,
            frames_skipped: 0,
        }
    }

    fn advance(&mut self, us: u64) {
        for _ in 0..us / 250 {
            self.t_us += 250;
            let raw = self.beacon.sample(self.t_us);
            take_correction(&mut self.lock, &mut self.corr_rx);
            if let Some(s) = self.free.on_sample(raw, self.t_us) {
                self.slots.push_back(s);
            }
            let out = self.lock.on_sample(&raw, self.t_us);
            self.settled.extend(out.settled);
            if out.frame_due && !self.lock.export(&mut self.frames_tx) {
                self.frames_skipped += 1;
            }
        }
    }
}

impl<const N: usize> Board<N> for BeaconBoard<N> {
    fn now_us(&mut self) -> u64 {
        self.t_us
    }
    fn take_slot(&mut self) -> Option<SlotResult<N>> {
        self.slots.pop_front()
    }
    fn take_settled(&mut self) -> Option<SettledSlot<N>> {
        self.settled.pop_front()
    }
    fn lock_step(&mut self, ctl: &mut LockLoop) {
        if run_lock_step(ctl, &mut self.frames_rx, &mut self.corr_tx) {
            self.steps += 1;
        }
    }
    fn lock_status(&mut self) -> LockStatus {
        self.lock.status()
    }
    fn read_imu(&mut self, t_us: u64) -> Result<ImuSample, ImuError> {
        Ok(level_imu(t_us))
    }
}

/// Runs `ms` of 1 ms polls after `every_ms` of sampling each; returns the time (µs) the
/// application first reported the lock, if it did.
fn run<const N: usize>(
    app: &mut App<Frames, Sink, N>,
    board: &mut BeaconBoard<N>,
    ms: u64,
    every_ms: u64,
) -> Option<u64> {
    let mut locked_at = None;
    for _ in 0..ms / every_ms {
        board.advance(every_ms * 1000);
        app.poll(board);
        if app.lock().state == LockState::Locked && locked_at.is_none() {
            locked_at = Some(board.t_us);
        }
        // The host link is not read here: keep the sink small.
        app.link().sink_mut().0.clear();
    }
    locked_at
}

#[test]
fn locks_over_the_frame_and_the_clock_range_and_averages_the_settled_slots() {
    let frame_us = 45_000.0;
    let steady_n = f64::from((SLOT_US as u32 - SETTLE_US - TAIL_US) / 250);
    for p in [0.0, 0.27, 0.51, 0.83] {
        for e in [-150e-6, 0.0, 150e-6] {
            let mut board = BeaconBoard::new(Beacon::new(p * frame_us, e));
            let mut app = App::new(Frames::default(), Sink::default(), 0, 1, 2);
            let at = run(&mut app, &mut board, 3_000, 1);
            let at = at.unwrap_or_else(|| panic!("phase {p}, {e:e}: no lock"));
            assert!(at <= 1_000_000, "phase {p}, {e:e}: locked after {at} µs");
            assert_eq!(app.lock().state, LockState::Locked, "phase {p}, {e:e}");
            assert_eq!(board.frames_skipped, 0, "poll took every frame in time");
            let err_ppm = f64::from(app.lock().clock_error) * 1e6;
            // The locked frames: one per 45 ms beacon frame (its clock's), each LED stamped
            // with its settled window's middle, amplitudes at the steady level within the
            // settling residue (0.5 %, as the lock's own test) and 4σ of a window's mean.
            let frames = &app.filter.0;
            let locked: Vec<_> = frames.iter().filter(|f| f.t_us > at + 100_000).collect();
            assert!(locked.len() >= 40, "{} locked frames", locked.len());
            for w in locked.windows(2) {
                let dt = (w[1].t_us - w[0].t_us) as f64;
                // A window's first and last samples fall on the sample grid (its middle moves by
                // up to one sample between frames) and the lock's phase wanders by less than
                // half a sample (the lock's own test): 1.5 samples.
                assert!(
                    (dt - frame_us / (1.0 + e)).abs() <= 375.0,
                    "frame interval {dt} µs"
                );
            }
            let mut worst = 0.0f64;
            for f in &locked {
                for (ch, pin) in ANALOG.iter().enumerate() {
                    let got = f64::from(f.amplitude_v[pin.pd][pin.led]);
                    let want = board.beacon.on_v[ch];
                    let tol = 0.005 * want + 4.0 * NOISE_V / steady_n.sqrt() + 0.5 * 3.3 / 4095.0;
                    worst = worst.max((got - want).abs() / tol);
                }
            }
            println!(
                "phase {p:.2} frame, clock {:+4.0} ppm: locked after {:.3} s, learned {err_ppm:+6.1} \
                 ppm, {} frame-end steps in poll, worst amplitude error {worst:.2} of its tolerance",
                e * 1e6,
                at as f64 * 1e-6,
                board.steps
            );
            assert!(
                worst <= 1.0,
                "phase {p}, {e:e}: amplitude error {worst} of tolerance"
            );
            // Dark levels from the dark slot: the demodulator offset (its settled window is
            // settled too).
            let dark = app.dark_v().expect("dark levels once locked");
            for d in dark {
                let d = f64::from(d);
                assert!((d - DARK_V).abs() < 0.002, "dark {d} V, offset {DARK_V} V");
            }
        }
    }
}

#[test]
fn locked_frames_hand_the_estimator_each_leds_measurement_time() {
    // What full mode takes as each LED's time (`stamped_led_times`) is its settled window's
    // middle: LED1's a slot before LED2's, which is the frame's timestamp.
    for e in [-150e-6, 150e-6] {
        let mut board = BeaconBoard::new(Beacon::new(0.27 * 45_000.0, e));
        let mut app = App::new(Frames::default(), Sink::default(), 0, 1, 2);
        let at = run(&mut app, &mut board, 2_000, 1).expect("locks");
        let Frames(frames, ends) = &app.filter;
        assert_eq!(
            frames.len(),
            ends.len(),
            "every frame went through the stamped call"
        );
        let mut checked = 0;
        for (f, end) in frames
            .iter()
            .zip(ends)
            .filter(|(f, _)| f.t_us > at + 100_000)
        {
            let t = inlock_core::full::config::stamped_led_times(f.t_us, *end, f.led_count)
                .expect("a locked frame says its LED times");
            // One slot of the beacon's clock apart, within the sample grid (one 250 µs sample).
            let slot_s = SLOT_US as f64 * 1e-6 / (1.0 + e);
            assert!(
                (f64::from(t[0]) + slot_s).abs() <= 250e-6,
                "LED1 at {} s",
                t[0]
            );
            assert!(f64::from(t[1]).abs() <= 250e-6, "LED2 at {} s", t[1]);
            checked += 1;
        }
        assert!(checked >= 20, "{checked} locked frames");
    }
}

#[test]
fn the_free_running_frames_carry_on_until_locked_and_after_the_beacon_is_lost() {
    let mut board = BeaconBoard::new(Beacon::new(13_000.0, 100e-6));
    let mut app = App::new(Frames::default(), Sink::default(), 0, 1, 2);
    // Before the lock: free-running frames, 45 ms apart (the beacon frame's three slots).
    run(&mut app, &mut board, 60, 1);
    assert_ne!(app.lock().state, LockState::Locked);
    let early = app.filter.0.len();
    assert!(early >= 1, "no free-running frame");
    let at = run(&mut app, &mut board, 2_000, 1).expect("locks");

    // The beacon goes dark for 1 s: the lock is lost, free-running frames resume.
    board.beacon.present = false;
    let dark_from = board.t_us;
    let mut lost = false;
    for _ in 0..1_000 {
        board.advance(1_000);
        app.poll(&mut board);
        lost |= app.lock().state == LockState::Searching;
    }
    assert!(lost, "the lock was never dropped");
    let free_after: Vec<_> = app
        .filter
        .0
        .iter()
        .filter(|f| f.t_us > dark_from + 500_000)
        .collect();
    assert!(
        free_after.len() >= 10,
        "frames stop without the lock: {}",
        free_after.len()
    );
    for w in free_after.windows(2) {
        assert_eq!(
            w[1].t_us - w[0].t_us,
            3 * SLOT_US,
            "free-running frames are 45 ms apart, one per beacon frame"
        );
    }

    // It comes back restarted (another phase): the same application locks again, no reset.
    board.beacon.present = true;
    board.beacon.phase_us += 21_700.0;
    let back = board.t_us;
    let again = run(&mut app, &mut board, 2_000, 1).expect("relocks");
    println!(
        "locked at {at} µs; lost and found again {} µs after it returned",
        again - back
    );
    assert!(
        again - back <= 1_000_000,
        "relock after {} µs",
        again - back
    );
}

#[test]
fn a_slow_main_loop_still_locks() {
    // Polls every 20 ms: the frame-end step runs up to 20 ms after its frame ended, and the
    // correction is applied then (a phase offset, valid whenever applied).
    for (p, e) in [(0.1, 150e-6), (0.6, -150e-6)] {
        let mut board = BeaconBoard::new(Beacon::new(p * 45_000.0, e));
        let mut app = App::new(Frames::default(), Sink::default(), 0, 1, 2);
        let at = run(&mut app, &mut board, 3_000, 20).expect("locks");
        assert!(at <= 1_000_000, "locked after {at} µs");
        run(&mut app, &mut board, 5_000, 20);
        // The learned clock ratio, averaged over 10 s (the integral's ripple averaged out).
        let (mut sum, mut n) = (0.0f64, 0.0f64);
        for _ in 0..500 {
            board.advance(20_000);
            app.poll(&mut board);
            assert_eq!(app.lock().state, LockState::Locked, "holds the lock");
            sum += f64::from(app.lock().clock_error);
            n += 1.0;
            app.link().sink_mut().0.clear();
        }
        let learned = sum / n;
        println!(
            "poll every 20 ms, {:+.0} ppm: learned {:+.1} ppm (10 s mean), {} frames not handed out",
            e * 1e6,
            learned * 1e6,
            board.frames_skipped
        );
        // As the lock's own test (its frame-end step run in place): within 15 ppm.
        assert!((learned - e).abs() < 15e-6, "learned {learned:e} for {e:e}");
    }
}

#[test]
fn the_status_frame_reports_the_lock_and_the_dark_levels() {
    let mut board = BeaconBoard::new(Beacon::new(30_000.0, -120e-6));
    let mut app = App::new(Frames::default(), Sink::default(), 0, 1, 2);
    // The first second without the beacon: searching, no dark levels.
    board.beacon.present = false;
    for _ in 0..1_100 {
        board.advance(1_000);
        app.poll(&mut board);
    }
    let first = statuses(&mut app);
    board.beacon.present = true;
    assert_eq!(first.len(), 1, "a status frame each second");
    assert_eq!(first[0].lock_state, inlock_wire::LOCK_SEARCHING);
    assert!(!Health(first[0].health).contains(Health::DEVICE_SLOT_LOCKED));
    assert!(!first[0].dark_valid);
    run(&mut app, &mut board, 3_000, 1).expect("locks");
    // The next status frame, and the lock as the application saw it in that poll.
    let (s, lock) = loop {
        board.advance(1_000);
        app.poll(&mut board);
        if let Some(s) = statuses(&mut app).pop() {
            break (s, app.lock());
        }
    };
    assert_eq!(s.lock_state, inlock_wire::LOCK_LOCKED);
    assert!(
        Health(s.health).contains(Health::DEVICE_SLOT_LOCKED),
        "the health flags say locked too: {:#x}",
        s.health
    );
    assert_eq!(s.clock_error_ppm, lock.clock_error * 1e6);
    assert_eq!(s.lock_phase_us, lock.phase_us);
    assert!(
        (0.0..45_000.0).contains(&s.lock_phase_us),
        "{}",
        s.lock_phase_us
    );
    assert!(s.dark_valid);
    for pd in 0..3 {
        for led in 0..3 {
            let d = s.dark_v[pd * 3 + led];
            if led < 2 {
                // As the locked-frames test: the offset within 2 mV (noise and settling).
                assert!(
                    (f64::from(d) - DARK_V).abs() < 0.002,
                    "pd {pd} led {led}: {d} V"
                );
            } else {
                assert_eq!(d, 0.0, "LED3 is not sampled");
            }
        }
    }
}

/// The status frames queued in the sink (emptied).
fn statuses<const N: usize>(app: &mut App<Frames, Sink, N>) -> Vec<inlock_wire::Status> {
    statuses_in(&std::mem::take(&mut app.link().sink_mut().0))
}

#[test]
fn a_main_loop_stalled_for_several_frames_skips_them_and_keeps_the_lock() {
    // Polls every 180 ms (full mode's acquisition step): the sampler finishes four frames per
    // poll and hands out only the first (the others are not evaluated); the loop's corrections
    // still arrive, each for the drift of four frames.
    let mut board = BeaconBoard::new(Beacon::new(0.4 * 45_000.0, 150e-6));
    let mut app = App::new(Frames::default(), Sink::default(), 0, 1, 2);
    let at = run(&mut app, &mut board, 6_120, 180).expect("locks");
    run(&mut app, &mut board, 10_080, 180);
    println!(
        "poll every 180 ms: locked after {:.2} s, {} frames evaluated, {} not handed out, \
         learned {:+.1} ppm",
        at as f64 * 1e-6,
        board.steps,
        board.frames_skipped,
        f64::from(app.lock().clock_error) * 1e6
    );
    assert!(
        board.frames_skipped > board.steps,
        "the stall skipped frames"
    );
    assert_eq!(app.lock().state, LockState::Locked, "and the lock held");
}

#[test]
fn the_three_led_beacon_on_nine_channels_gives_every_led_free_running_and_locked() {
    let frame_us = 60_000.0;
    let beacon = Beacon::with_pins(3, &ANALOG_THREE_LEDS, 0.37 * frame_us, 120e-6);
    let mut board = BeaconBoard::new(beacon);
    let mut app = App::with_pins(
        Frames::default(),
        Sink::default(),
        0,
        1,
        3,
        &ANALOG_THREE_LEDS,
    );
    let hello = super::support::device_msgs(&app.link().sink_mut().0);
    assert!(
        matches!(hello[0], DeviceMsg::Hello(Hello { led_count: 3, .. })),
        "{:?}",
        hello[0]
    );
    // Before the lock: one free-running frame per 60 ms beacon frame, each with all three LEDs
    // at their level. The largest 2 ms mean reads high by the noise: a few σ of a window's mean
    // (8 samples) on top of the settling residue and half a count.
    let at = run(&mut app, &mut board, 2_000, 1).expect("locks");
    assert!(at <= 1_000_000, "locked after {at} µs");
    let free: Vec<_> = app.filter.0.iter().filter(|f| f.t_us <= at).collect();
    assert!(free.len() >= 3, "{} free-running frames", free.len());
    for f in &free[1..] {
        assert_eq!(f.led_count, 3);
        for (ch, pin) in ANALOG_THREE_LEDS.iter().enumerate() {
            let got = f64::from(f.amplitude_v[pin.pd][pin.led]);
            let want = board.beacon.on_v[ch];
            let tol = 0.005 * want + 4.0 * NOISE_V / 8f64.sqrt() + 0.5 * 3.3 / 4095.0;
            assert!(
                (got - want).abs() <= tol,
                "free-running frame at {}: pd {} LED{} reads {got} V, not {want} V",
                f.t_us,
                pin.pd,
                pin.led + 1
            );
        }
    }
    for w in free.windows(2) {
        assert_eq!(
            w[1].t_us - w[0].t_us,
            4 * SLOT_US,
            "one frame per beacon frame"
        );
    }
    // Locked: settled means of all nine channels, and the status frame's nine dark levels.
    run(&mut app, &mut board, 1_500, 1);
    let steady_n = f64::from((SLOT_US as u32 - SETTLE_US - TAIL_US) / 250);
    let locked: Vec<_> = app
        .filter
        .0
        .iter()
        .filter(|f| f.t_us > at + 100_000)
        .collect();
    assert!(locked.len() >= 15, "{} locked frames", locked.len());
    for f in &locked {
        assert_eq!(f.led_count, 3);
        for (ch, pin) in ANALOG_THREE_LEDS.iter().enumerate() {
            let got = f64::from(f.amplitude_v[pin.pd][pin.led]);
            let want = board.beacon.on_v[ch];
            let tol = 0.005 * want + 4.0 * NOISE_V / steady_n.sqrt() + 0.5 * 3.3 / 4095.0;
            assert!(
                (got - want).abs() <= tol,
                "locked: ch {ch} {got} V, not {want} V"
            );
        }
    }
    let s = loop {
        board.advance(1_000);
        app.poll(&mut board);
        if let Some(s) = statuses(&mut app).pop() {
            break s;
        }
    };
    assert_eq!(s.lock_state, inlock_wire::LOCK_LOCKED);
    assert!(s.dark_valid);
    for (i, d) in s.dark_v.iter().enumerate() {
        // Every channel has a dark level, LED3's included (as the two-LED test: within 2 mV).
        assert!(
            (f64::from(*d) - DARK_V).abs() < 0.002,
            "dark_v[{i}] = {d} V"
        );
    }
}
