//! The application: what happens each loop iteration, independent of the registers.
//!
//! - The ADC interrupt feeds a [`SlotSampler`] at [`SAMPLE_RATE_HZ`]; every [`SLOT_US`] it closes an
//!   LED slot (envelope per channel) and hands it to the main loop. It also folds every sample
//!   into the beacon slot lock ([`crate::lock_sampler`]) and, once locked, hands over each slot's
//!   settled mean.
//! - The main loop ([`App::poll`]) runs the lock's frame-end step ([`Board::lock_step`]); while
//!   the lock holds, optical frames are the settled means ([`LockedAssembler`], one per beacon
//!   frame, each LED stamped with its window's middle, the dark levels kept for the status
//!   frame); otherwise it assembles the free-running slots (one frame per beacon frame: 45 ms
//!   with two LEDs, 60 ms with three),
//!   reads the IMU every [`IMU_PERIOD_US`], steps the estimator on both, and streams
//!   Hello / Imu / Optical / Estimate / Status / Log frames. Nothing waits: a missing IMU or a
//!   failing bus only sets health flags and counters.
//! - The loop measures itself: the worst and mean estimator step and the overruns go out in each
//!   status frame ([`STATUS_PERIOD_US`]).
//! - The channels are those of one pin table, fixed when the image is built: the six of
//!   `pins::ANALOG` ([`App::new`]) or, for the three-LED beacon, the nine of
//!   `pins::ANALOG_THREE_LEDS` ([`App::with_pins`]).

use crate::envelope::{AssembledFrame, FrameAssembler, SlotEnvelope, SlotResult};
use crate::health::DeviceHealth;
use crate::hw::{Board, ByteSink, Filter, ImuError};
use crate::link::{CommandReader, Link};
use crate::lock_sampler::{self, LockStatus};
use crate::locked_frames::LockedAssembler;
use crate::pins::{ANALOG, ANALOG_CHANNELS, AnalogPin};
use crate::slot_lock::{LockLoop, LockState, SETTLE_US, TAIL_US};
use crate::time::{Periodic, StepStats};
use core::fmt::Write;
use inlock_core::{Health, MAX_LEDS, PD_COUNT};
use inlock_wire::{
    DeviceMsg, EstimateMsg, Hello, HostMsg, Imu, LOCK_LOCKED, LOCK_SEARCHING, LOCK_TRACKING,
    LOG_TEXT_MAX, Log, LogLevel, Optical, PROTOCOL_VERSION, Status, set_config_rejected,
};

/// One LED slot, µs (docs/model.md §2: each LED emits alternately for 15 ms): the schedule the host
/// configures full mode for, `inlock_wire::schedule`.
pub const SLOT_US: u64 = inlock_wire::schedule::SLOT_US;
/// ADC sampling rate of each channel, Hz (60 samples per slot).
pub const SAMPLE_RATE_HZ: u32 = 4_000;
/// IMU period, µs (BNO055 raw data at 100 Hz).
pub const IMU_PERIOD_US: u64 = 10_000;
/// Status frame period, µs.
pub const STATUS_PERIOD_US: u64 = 1_000_000;
/// Firmware version sent in `Hello`.
pub const FIRMWARE_VERSION: [u16; 3] = [0, 1, 0];

/// True in builds whose estimator step can take longer than a slot: feature `full`, whose
/// multi-start (re-)acquisition frame takes several slots (its instructions: `cargo xtask
/// mcu-bench --mode full`). The main loop then feeds the watchdog before every optical step,
/// returns after a step that took longer than a slot so that IMU reads, status frames and host
/// commands go on (the queued frames follow in the next poll), and stamps a late IMU read with
/// the newest passed deadline. The paper-only build (steps < 1 ms) compiles none of it.
pub const LONG_STEPS: bool = cfg!(feature = "full");

/// Finished slots the sampler interrupt can queue for the main loop (firmware/teensy main.rs).
/// Paper image: 4 (60 ms; its steps take under a millisecond, so the main loop takes each slot
/// long before the next one). Full image: 16 (240 ms), so that an acquisition step (its cost in
/// `cargo xtask mcu-bench --mode full`) loses no slot: those that arrive meanwhile wait and are
/// estimated in order after it.
pub const SLOT_QUEUE: usize = if LONG_STEPS { 16 } else { 4 };

/// Half of a slot's settled window, µs: from its middle (a locked frame's LED time) to its end.
const SETTLED_HALF_US: u32 = (SLOT_US as u32 - SETTLE_US - TAIL_US) / 2;

/// Samples per slot at [`SAMPLE_RATE_HZ`].
pub const SAMPLES_PER_SLOT: u32 = (SLOT_US * SAMPLE_RATE_HZ as u64 / 1_000_000) as u32;

/// The interrupt side: counts samples of `N` channels into slots.
#[derive(Debug, Clone)]
pub struct SlotSampler<const N: usize = ANALOG_CHANNELS> {
    env: SlotEnvelope<N>,
    n: u32,
}

impl<const N: usize> Default for SlotSampler<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> SlotSampler<N> {
    /// An empty sampler.
    pub const fn new() -> Self {
        SlotSampler {
            env: SlotEnvelope::new(),
            n: 0,
        }
    }

    /// One sample of the channels taken at `now_us`; returns the slot it completes.
    pub fn on_sample(&mut self, raw: [u16; N], now_us: u64) -> Option<SlotResult<N>> {
        self.env.push(raw);
        self.n += 1;
        if self.n >= SAMPLES_PER_SLOT {
            self.n = 0;
            Some(self.env.finish(now_us))
        } else {
            None
        }
    }
}

/// The main-loop state, for the `N` channels of a pin table.
#[derive(Debug)]
pub struct App<F, S, const N: usize = ANALOG_CHANNELS> {
    filter: F,
    link: Link<S>,
    rx: CommandReader,
    assembler: FrameAssembler<N>,
    lock_ctl: LockLoop,
    lock: LockStatus,
    locked_assembler: LockedAssembler<N>,
    health: DeviceHealth,
    imu_period: Periodic,
    status_period: Periodic,
    steps: StepStats,
    streaming: bool,
    config_hash: u32,
    led_count: u8,
    slots_dropped_seen: u32,
    imu_overruns_seen: u32,
    imu_was_missing: bool,
    tracking: bool,
    selftest_pending: bool,
}

impl<F: Filter, S: ByteSink> App<F, S> {
    /// Starts the application of the two-LED board's six channels (`pins::ANALOG`) for the
    /// beacon of `led_count` LEDs; see [`App::with_pins`].
    pub fn new(filter: F, sink: S, now_us: u64, config_hash: u32, led_count: u8) -> Self {
        App::with_pins(filter, sink, now_us, config_hash, led_count, &ANALOG)
    }
}

impl<F: Filter, S: ByteSink, const N: usize> App<F, S, N> {
    /// Starts the application at `now_us` for the beacon of `led_count` LEDs, sampling the
    /// channels `pins` (the board's raw samples in that order; its frames carry the LEDs the
    /// pins demodulate): sends Hello and a start-up log line. Streaming is on from the start (a
    /// plain serial reader sees data); `Stop` / `Start` switch it.
    pub fn with_pins(
        filter: F,
        sink: S,
        now_us: u64,
        config_hash: u32,
        led_count: u8,
        pins: &'static [AnalogPin; N],
    ) -> Self {
        let seq = lock_sampler::sequence(led_count);
        let assembler = FrameAssembler::with_pins(seq, pins);
        let led_count = assembler.leds();
        let mut app = App {
            filter,
            link: Link::new(sink),
            rx: CommandReader::new(),
            assembler,
            lock_ctl: LockLoop::new(seq, lock_sampler::MIN_CONTRAST_V),
            lock: LockStatus::default(),
            locked_assembler: LockedAssembler::with_pins(seq, pins),
            health: DeviceHealth::new(),
            imu_period: Periodic::new(now_us, IMU_PERIOD_US),
            status_period: Periodic::new(now_us, STATUS_PERIOD_US),
            steps: StepStats::default(),
            streaming: true,
            config_hash,
            led_count,
            slots_dropped_seen: 0,
            imu_overruns_seen: 0,
            imu_was_missing: false,
            tracking: false,
            selftest_pending: false,
        };
        app.send_hello();
        let [a, b, c] = FIRMWARE_VERSION;
        app.log(
            now_us,
            LogLevel::Info,
            format_args!("InLock firmware {a}.{b}.{c} started"),
        );
        app
    }

    /// The health counters (tests and the panic report read them).
    pub fn health(&self) -> &DeviceHealth {
        &self.health
    }

    /// True while the last estimate used an optical fix (initialised, not coasting): the
    /// heartbeat's "tracking".
    pub fn tracking(&self) -> bool {
        self.tracking
    }

    /// True while data frames are streamed.
    pub fn streaming(&self) -> bool {
        self.streaming
    }

    /// The link (for its counters).
    pub fn link(&mut self) -> &mut Link<S> {
        &mut self.link
    }

    /// Queues a log line (cut to [`LOG_TEXT_MAX`] bytes).
    pub fn log(&mut self, t_us: u64, level: LogLevel, args: core::fmt::Arguments<'_>) {
        let mut text = heapless::String::<LOG_TEXT_MAX>::new();
        let _ = text.write_fmt(args); // a full buffer just cuts the text
        self.link.send(DeviceMsg::Log(Log { t_us, level, text }));
    }

    fn send_hello(&mut self) {
        self.link.send(DeviceMsg::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
            firmware_version: FIRMWARE_VERSION,
            config_hash: self.config_hash,
            led_count: self.led_count,
            optical_scheme: 0,
        }));
    }

    /// Received bytes from the host: each command is handled as soon as it decodes, however
    /// many one read holds. Not inlined: a `SetConfig` builds a new estimator, whose temporaries
    /// then live in this call's frame, not in the main loop's under every other call it makes.
    #[inline(never)]
    pub fn on_rx(&mut self, mut bytes: &[u8], now_us: u64) {
        while let Some(cmd) = self.rx.next_command(&mut bytes) {
            self.handle(cmd, now_us);
        }
    }

    fn handle(&mut self, cmd: HostMsg, now_us: u64) {
        match cmd {
            HostMsg::Ping(token) => {
                self.link.send(DeviceMsg::Pong(token));
            }
            HostMsg::Start => {
                self.streaming = true;
                self.send_hello();
            }
            HostMsg::Stop => self.streaming = false,
            // Answered from `poll`, which has the board.
            HostMsg::Selftest => self.selftest_pending = true,
            HostMsg::SetConfig(cfg) => {
                let hash = crate::link::fnv1a32(&cfg.bytes);
                if hash != cfg.config_hash {
                    self.log(
                        now_us,
                        LogLevel::Warn,
                        format_args!(
                            "SetConfig hash mismatch: got {:08x}, computed {hash:08x}",
                            cfg.config_hash
                        ),
                    );
                } else {
                    match self.filter.set_config(&cfg.bytes) {
                        Ok(()) => {
                            self.config_hash = hash;
                            self.send_hello();
                            if LONG_STEPS && let Some(mode) = self.filter.mode_name() {
                                // The full image can switch modes: say which one runs now.
                                self.log(
                                    now_us,
                                    LogLevel::Info,
                                    format_args!("SetConfig accepted: {mode} mode"),
                                );
                            }
                        }
                        Err(why) => {
                            self.log(
                                now_us,
                                LogLevel::Warn,
                                format_args!(concat!(set_config_rejected!(), ": {}"), why),
                            );
                        }
                    }
                }
            }
        }
    }

    /// One main-loop iteration: slots → frames → estimator, IMU when due, status when due.
    /// Not inlined, so that its temporaries are not in the caller's frame during start-up.
    #[inline(never)]
    pub fn poll(&mut self, board: &mut impl Board<N>) {
        board.feed_watchdog();
        let now = board.now_us();

        // The slot lock's frame-end step (its correlation costs far more than a sample period,
        // so it runs here, not in the sample interrupt; `cargo xtask mcu-bench --lock`).
        board.lock_step(&mut self.lock_ctl);
        self.follow_lock(board.lock_status(), now);
        let locked = self.lock.state == LockState::Locked;

        // The free-running frames: the estimator's input until the lock holds; once locked
        // they still report saturation.
        while let Some(slot) = board.take_slot() {
            if let Some(f) = self.assembler.push(&slot) {
                if locked {
                    self.health.optical_frame(f.saturated);
                    continue;
                }
                if self.optical_step(board, &f, slot.end_us) {
                    break;
                }
            }
        }
        // The locked frames: settled means, each LED stamped with its window's middle.
        while let Some(settled) = board.take_settled() {
            if let Some(f) = self.locked_assembler.push(&settled) {
                let closed_us = settled.mid_us + u64::from(SETTLED_HALF_US);
                if locked && self.optical_step(board, &f, closed_us) {
                    break;
                }
            }
        }

        // After a long step the IMU read happens late: read the clock again, and stamp the
        // sample with the newest deadline that has passed (the BNO055 registers hold its newest
        // sample), not the first one missed.
        let (now, imu_due) = if LONG_STEPS {
            let now = board.now_us();
            (now, self.imu_period.poll_latest(now))
        } else {
            (now, self.imu_period.poll(now))
        };
        if let Some(due_us) = imu_due {
            match board.read_imu(due_us) {
                Ok(sample) => {
                    self.health.imu_ok();
                    timed(board, &mut self.steps, || self.filter.push_imu(&sample));
                    if self.streaming {
                        self.link.send(DeviceMsg::Imu(Imu::from(sample)));
                    }
                }
                Err(e) => self.health.imu_failed(e == ImuError::Bus),
            }
            let missing = self.health.imu_missing();
            if missing != self.imu_was_missing {
                self.imu_was_missing = missing;
                let text = if missing {
                    "IMU not answering; retrying every 10 ms"
                } else {
                    "IMU answering"
                };
                let level = if missing {
                    LogLevel::Warn
                } else {
                    LogLevel::Info
                };
                self.log(now, level, format_args!("{text}"));
            }
        }

        let dropped = board.slots_dropped();
        self.health
            .overran(dropped.wrapping_sub(self.slots_dropped_seen));
        self.slots_dropped_seen = dropped;
        let imu_over = self.imu_period.overruns();
        self.health
            .overran(imu_over.wrapping_sub(self.imu_overruns_seen));
        self.imu_overruns_seen = imu_over;

        if self.status_period.poll(now).is_some() {
            self.send_status(now);
        }

        if self.selftest_pending {
            self.selftest_pending = false;
            match board.selftest(now) {
                Some(mut report) => {
                    report.firmware_version = FIRMWARE_VERSION;
                    self.link.send(DeviceMsg::SelftestReport(report));
                }
                None => self.log(
                    now,
                    LogLevel::Warn,
                    format_args!("no selftest on this board"),
                ),
            }
        }
    }

    /// The lock as the sampler reports it: logs its changes and restarts the locked frames
    /// when it is lost.
    fn follow_lock(&mut self, lock: LockStatus, now_us: u64) {
        let was = self.lock.state == LockState::Locked;
        let is = lock.state == LockState::Locked;
        self.lock = lock;
        self.health.slot_lock(is);
        if is && !was {
            self.log(
                now_us,
                LogLevel::Info,
                // Whole numbers: float formatting would cost the paper image ~20 kB of flash.
                format_args!(
                    "beacon locked: phase {} us, clock {} ppm",
                    lock.phase_us as i32,
                    (lock.clock_error * 1e6) as i32
                ),
            );
        } else if was && !is {
            self.locked_assembler.restart();
            self.log(
                now_us,
                LogLevel::Warn,
                format_args!("beacon lock lost; free-running until it is found again"),
            );
        }
    }

    /// One optical frame through the estimator (the frame's last slot closed at `closed_us`);
    /// true if the step took longer than a slot in a build with long steps (the caller then
    /// leaves the rest of the queue for the next poll).
    fn optical_step(
        &mut self,
        board: &mut impl Board<N>,
        f: &AssembledFrame,
        closed_us: u64,
    ) -> bool {
        self.health.optical_frame(f.saturated);
        if self.streaming {
            self.link.send(DeviceMsg::Optical(Optical::from_frame(
                &f.frame,
                f.slot_end_us,
            )));
        }
        if LONG_STEPS {
            // Each step gets the watchdog's whole timeout, however many are queued.
            board.feed_watchdog();
        }
        let (mut est, t0, t1) = timed(board, &mut self.steps, || {
            self.filter.push_optical_stamped(&f.frame, f.slot_end_us)
        });
        // A frame processed more than a slot after it closed held up the next one.
        let late = t1.saturating_sub(closed_us) > SLOT_US;
        if late {
            self.health.overran(1);
        }
        self.tracking =
            est.health.contains(Health::INITIALISED) && !est.health.contains(Health::COASTING);
        est.health.insert(self.health.flags());
        if self.streaming {
            self.link.send(DeviceMsg::Estimate(EstimateMsg::from(est)));
        }
        // Slots kept arriving during the step: without this the loop could stay here (an
        // acquisition that keeps failing takes a dozen slots per frame) and never read the
        // IMU, report status or take host commands. The backlog waits for the next poll
        // (where tracking steps clear it at once).
        LONG_STEPS && t1.saturating_sub(t0) > SLOT_US
    }

    /// The lock as last reported by the sampler.
    pub fn lock(&self) -> LockStatus {
        self.lock
    }

    /// Each channel's dark level from the locked frames, V, in the pin table's order.
    pub fn dark_v(&self) -> Option<[f32; N]> {
        self.locked_assembler.dark_v()
    }

    fn send_status(&mut self, now_us: u64) {
        let steps = self.steps.take();
        let health: Health = self.health.report();
        // The dark levels in `Optical`'s amplitude order (photodiode-major, three LEDs): all
        // nine with the three-LED pins, the six of the two-LED board otherwise (LED3's zero).
        let dark = self.locked_assembler.dark_v();
        let mut dark_v = [0.0f32; PD_COUNT * MAX_LEDS];
        if let Some(d) = dark {
            for (pin, v) in self.locked_assembler.pins().iter().zip(d) {
                dark_v[pin.pd * MAX_LEDS + pin.led] = v;
            }
        }
        let status = Status {
            t_us: now_us,
            // This frame counts itself.
            frames_sent: self.link.frames_sent.wrapping_add(1),
            tx_dropped: self.link.tx_dropped,
            rx_errors: self.rx.rx_errors,
            overruns: self.health.overruns,
            step_max_us: steps.max_us(),
            step_mean_us: steps.mean_us(),
            i2c_errors: self.health.i2c_errors,
            adc_saturations: self.health.adc_saturations,
            health: health.0,
            lock_state: match self.lock.state {
                LockState::Searching => LOCK_SEARCHING,
                LockState::Tracking => LOCK_TRACKING,
                LockState::Locked => LOCK_LOCKED,
            },
            lock_phase_us: self.lock.phase_us,
            clock_error_ppm: self.lock.clock_error * 1e6,
            dark_valid: dark.is_some(),
            dark_v,
        };
        self.link.send(DeviceMsg::Status(status));
    }
}

/// Runs one estimator step, records its duration (µs, saturated to `u32`) in `steps`, and returns
/// its result with the times it started and ended.
fn timed<R, const N: usize>(
    board: &mut impl Board<N>,
    steps: &mut StepStats,
    step: impl FnOnce() -> R,
) -> (R, u64, u64) {
    let t0 = board.now_us();
    let r = step();
    let t1 = board.now_us();
    steps.record(t1.saturating_sub(t0).min(u64::from(u32::MAX)) as u32);
    (r, t0, t1)
}

#[cfg(test)]
mod tests;
