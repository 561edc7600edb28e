//! The application: what happens each loop iteration, independent of the registers.
//!
//! - The ADC interrupt feeds a [`SlotSampler`] at [`SAMPLE_RATE_HZ`]; every [`SLOT_US`] it closes an
//!   LED slot (envelope per channel) and hands it to the main loop.
//! - The main loop ([`App::poll`]) assembles slots into optical frames (every 30 ms with two LEDs),
//!   reads the IMU every [`IMU_PERIOD_US`], steps the estimator on both, and streams
//!   Hello / Imu / Optical / Estimate / Status / Log frames. Nothing waits: a missing IMU or a
//!   failing bus only sets health flags and counters.
//! - The loop measures itself: the worst and mean estimator step and the overruns go out in each
//!   status frame ([`STATUS_PERIOD_US`]).

use crate::envelope::{FrameAssembler, SlotEnvelope, SlotResult};
use crate::health::DeviceHealth;
use crate::hw::{Board, ByteSink, Filter, ImuError};
use crate::link::{CommandReader, Link};
use crate::pins::ANALOG_CHANNELS;
use crate::time::{Periodic, StepStats};
use core::fmt::Write;
use inlock_core::Health;
use inlock_wire::{
    DeviceMsg, EstimateMsg, Hello, HostMsg, Imu, LOG_TEXT_MAX, Log, LogLevel, Optical,
    PROTOCOL_VERSION, Status,
};

/// One LED slot, µs (MODEL.md §2: each LED emits alternately for 15 ms).
pub const SLOT_US: u64 = 15_000;
/// ADC sampling rate of each channel, Hz (60 samples per slot).
pub const SAMPLE_RATE_HZ: u32 = 4_000;
/// IMU period, µs (BNO055 raw data at 100 Hz).
pub const IMU_PERIOD_US: u64 = 10_000;
/// Status frame period, µs.
pub const STATUS_PERIOD_US: u64 = 1_000_000;
/// Firmware version sent in `Hello`.
pub const FIRMWARE_VERSION: [u16; 3] = [0, 1, 0];

/// Samples per slot at [`SAMPLE_RATE_HZ`].
pub const SAMPLES_PER_SLOT: u32 = (SLOT_US * SAMPLE_RATE_HZ as u64 / 1_000_000) as u32;

/// The interrupt side: counts samples into slots.
#[derive(Debug, Clone, Default)]
pub struct SlotSampler {
    env: SlotEnvelope,
    n: u32,
}

impl SlotSampler {
    /// An empty sampler.
    pub const fn new() -> Self {
        SlotSampler {
            env: SlotEnvelope::new(),
            n: 0,
        }
    }

    /// One sample of the six channels taken at `now_us`; returns the slot it completes.
    pub fn on_sample(&mut self, raw: [u16; ANALOG_CHANNELS], now_us: u64) -> Option<SlotResult> {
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

/// The main-loop state.
#[derive(Debug)]
pub struct App<F, S> {
    filter: F,
    link: Link<S>,
    rx: CommandReader,
    assembler: FrameAssembler,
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
}

impl<F: Filter, S: ByteSink> App<F, S> {
    /// Starts the application at `now_us`: sends Hello and a start-up log line. Streaming is on
    /// from the start (a plain serial reader sees data); `Stop` / `Start` switch it.
    pub fn new(filter: F, sink: S, now_us: u64, config_hash: u32, led_count: u8) -> Self {
        let mut app = App {
            filter,
            link: Link::new(sink),
            rx: CommandReader::new(),
            assembler: FrameAssembler::new(led_count),
            health: DeviceHealth::new(),
            imu_period: Periodic::new(now_us, IMU_PERIOD_US),
            status_period: Periodic::new(now_us, STATUS_PERIOD_US),
            steps: StepStats::default(),
            streaming: true,
            config_hash,
            led_count: led_count.clamp(1, 2),
            slots_dropped_seen: 0,
            imu_overruns_seen: 0,
            imu_was_missing: false,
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

    /// Received bytes from the host.
    pub fn on_rx(&mut self, bytes: &[u8], now_us: u64) {
        let mut cmds = heapless::Vec::<HostMsg, 4>::new();
        let mut overflow = false;
        self.rx.feed(bytes, |m| {
            if cmds.push(m).is_err() {
                overflow = true;
            }
        });
        for cmd in cmds {
            self.handle(cmd, now_us);
        }
        if overflow {
            self.log(
                now_us,
                LogLevel::Warn,
                format_args!("more than 4 commands in one read; extra dropped"),
            );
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
                } else if self.filter.set_config(&cfg.bytes) {
                    self.config_hash = hash;
                    self.send_hello();
                } else {
                    self.log(
                        now_us,
                        LogLevel::Warn,
                        format_args!("SetConfig rejected ({} bytes)", cfg.bytes.len()),
                    );
                }
            }
        }
    }

    /// One main-loop iteration: slots → frames → estimator, IMU when due, status when due.
    pub fn poll(&mut self, board: &mut impl Board) {
        board.feed_watchdog();
        let now = board.now_us();

        while let Some(slot) = board.take_slot() {
            if let Some(f) = self.assembler.push(&slot) {
                self.health.optical_frame(f.saturated);
                if self.streaming {
                    self.link.send(DeviceMsg::Optical(Optical::from_frame(
                        &f.frame,
                        f.slot_end_us,
                    )));
                }
                let (mut est, t1) = timed(board, &mut self.steps, || {
                    self.filter.push_optical(&f.frame)
                });
                // A frame processed more than a slot after it closed held up the next one.
                if t1.saturating_sub(slot.end_us) > SLOT_US {
                    self.health.overran(1);
                }
                est.health.insert(self.health.flags());
                if self.streaming {
                    self.link.send(DeviceMsg::Estimate(EstimateMsg::from(est)));
                }
            }
        }

        if let Some(due_us) = self.imu_period.poll(now) {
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
    }

    fn send_status(&mut self, now_us: u64) {
        let steps = self.steps.take();
        let health: Health = self.health.report();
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
        };
        self.link.send(DeviceMsg::Status(status));
    }
}

/// Runs one estimator step, records its duration (µs, saturated to `u32`) in `steps`, and returns
/// its result with the time it ended.
fn timed<R>(board: &mut impl Board, steps: &mut StepStats, step: impl FnOnce() -> R) -> (R, u64) {
    let t0 = board.now_us();
    let r = step();
    let t1 = board.now_us();
    steps.record(t1.saturating_sub(t0).min(u64::from(u32::MAX)) as u32);
    (r, t1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use inlock_core::{Estimate, ImuSample, OpticalFrame};
    use inlock_wire::{Frame, HostMsg};
    use std::collections::VecDeque;

    /// A sink that keeps every byte (shared with the `with_core` tests).
    #[derive(Debug, Default)]
    pub(super) struct Sink(pub(super) Vec<u8>);
    impl ByteSink for Sink {
        fn push_all(&mut self, b: &[u8]) -> bool {
            self.0.extend_from_slice(b);
            true
        }
    }

    type SharedClock = std::rc::Rc<std::cell::Cell<u64>>;

    /// Counts steps; the estimate's x is the number of optical frames, z the IMU samples. Each
    /// optical step advances the shared clock by `step_cost_us`, as a slow estimator would.
    #[derive(Debug, Default)]
    struct CountingFilter {
        imu: u32,
        optical: Vec<OpticalFrame>,
        step_cost_us: u64,
        clock: SharedClock,
    }
    impl Filter for CountingFilter {
        fn push_imu(&mut self, _: &ImuSample) -> Health {
            self.imu += 1;
            Health::default()
        }
        fn push_optical(&mut self, f: &OpticalFrame) -> Estimate {
            self.clock.set(self.clock.get() + self.step_cost_us);
            self.optical.push(*f);
            Estimate {
                t_us: f.t_us,
                position_m: [self.optical.len() as f32, 0.0, self.imu as f32],
                velocity_body_m_s: [0.0; 2],
                q_wxyz: [1.0, 0.0, 0.0, 0.0],
                position_cov_m2: [0.0; 9],
                yaw_var_rad2: 0.0,
                health: Health::INITIALISED,
            }
        }
    }

    /// A simulated board: time advances 1 ms per poll (plus the filter's cost inside a step),
    /// slots arrive every 15 ms from a real sampler, the IMU fails when told.
    struct SimBoard {
        t_us: u64,
        clock: SharedClock,
        slots: VecDeque<SlotResult>,
        sampler: SlotSampler,
        imu_fails: bool,
        imu_bus_error: bool,
    }
    impl SimBoard {
        fn new() -> Self {
            SimBoard {
                t_us: 0,
                clock: SharedClock::default(),
                slots: VecDeque::new(),
                sampler: SlotSampler::new(),
                imu_fails: false,
                imu_bus_error: true,
            }
        }
        /// Advances time by `us`, sampling at 4 kHz with LED `t/15ms % 2` lit at 1 V.
        fn advance(&mut self, us: u64) {
            let period = 1_000_000 / u64::from(SAMPLE_RATE_HZ);
            for _ in 0..us / period {
                self.t_us += period;
                let led = ((self.t_us - 1) / SLOT_US % 2) as usize;
                let mut raw = [50u16; 6];
                for (ch, pin) in crate::pins::ANALOG.iter().enumerate() {
                    if pin.led == led {
                        raw[ch] = 1241 + 100 * pin.pd as u16; // ≈ 1.0, 1.08, 1.16 V
                    }
                }
                if let Some(s) = self.sampler.on_sample(raw, self.t_us) {
                    self.slots.push_back(s);
                }
            }
        }
    }
    impl Board for SimBoard {
        fn now_us(&mut self) -> u64 {
            // Sampling time plus whatever the filter's steps cost.
            self.t_us + self.clock.get()
        }
        fn take_slot(&mut self) -> Option<SlotResult> {
            self.slots.pop_front()
        }
        fn read_imu(&mut self, t_us: u64) -> Result<ImuSample, ImuError> {
            if self.imu_fails {
                return Err(if self.imu_bus_error {
                    ImuError::Bus
                } else {
                    ImuError::Missing
                });
            }
            Ok(ImuSample {
                t_us,
                gyro_rad_s: [0.0; 3],
                accel_m_s2: [0.0, 0.0, 9.81],
            })
        }
    }

    fn decode_all(bytes: &[u8]) -> Vec<DeviceMsg> {
        bytes
            .split_inclusive(|&b| b == 0)
            .filter(|f| f.len() > 1)
            .map(|f| {
                inlock_wire::decode::<DeviceMsg>(f)
                    .expect("every frame decodes")
                    .msg
            })
            .collect()
    }

    fn run(app: &mut App<CountingFilter, Sink>, board: &mut SimBoard, ms: u64) {
        for _ in 0..ms {
            board.advance(1_000);
            app.poll(board);
        }
    }

    #[test]
    fn one_second_gives_the_expected_frame_counts() {
        let mut board = SimBoard::new();
        let mut app = App::new(
            CountingFilter::default(),
            Sink::default(),
            0,
            0xDEAD_BEEF,
            2,
        );
        run(&mut app, &mut board, 1_000);
        let msgs = decode_all(&app.link().sink_mut().0);
        let count = |f: fn(&DeviceMsg) -> bool| msgs.iter().filter(|m| f(m)).count();
        assert!(matches!(
            msgs[0],
            DeviceMsg::Hello(Hello {
                config_hash: 0xDEAD_BEEF,
                led_count: 2,
                ..
            })
        ));
        assert!(matches!(msgs[1], DeviceMsg::Log(_)));
        // 1 s: 100 IMU periods, 1000/30 = 33 full optical frames, one status.
        assert_eq!(count(|m| matches!(m, DeviceMsg::Imu(_))), 100);
        assert_eq!(count(|m| matches!(m, DeviceMsg::Optical(_))), 33);
        assert_eq!(count(|m| matches!(m, DeviceMsg::Estimate(_))), 33);
        assert_eq!(count(|m| matches!(m, DeviceMsg::Status(_))), 1);
        assert_eq!(app.filter.imu, 100);
        // Each frame: LED1 from the first slot, LED2 from the second, per photodiode.
        let f = app.filter.optical[5];
        for pd in 0..3 {
            let want = (1241.0 + 100.0 * pd as f32) * 3.3 / 4095.0;
            for led in 0..2 {
                assert!(
                    (f.amplitude_v[pd][led] - want).abs() < 1e-3,
                    "pd {pd} led {led}"
                );
            }
        }
        assert_eq!(f.t_us % 30_000, 0);
        let DeviceMsg::Status(s) = msgs
            .iter()
            .find(|m| matches!(m, DeviceMsg::Status(_)))
            .unwrap()
        else {
            unreachable!()
        };
        assert_eq!(s.overruns, 0);
        assert_eq!(s.health & Health::DEVICE_IMU_MISSING.0, 0);
    }

    #[test]
    fn missing_imu_sets_flags_and_never_stalls_the_optics() {
        let mut board = SimBoard::new();
        board.imu_fails = true;
        let mut app = App::new(CountingFilter::default(), Sink::default(), 0, 0, 2);
        run(&mut app, &mut board, 1_000);
        assert_eq!(app.filter.imu, 0);
        assert_eq!(app.filter.optical.len(), 33, "optics go on without the IMU");
        assert_eq!(app.health().i2c_errors, 100);
        let msgs = decode_all(&app.link().sink_mut().0);
        let est = msgs
            .iter()
            .filter_map(|m| {
                if let DeviceMsg::Estimate(e) = m {
                    Some(e)
                } else {
                    None
                }
            })
            .next_back()
            .unwrap();
        assert!(Health(est.health).contains(Health::DEVICE_IMU_MISSING | Health::DEVICE_I2C_ERROR));
        assert!(
            Health(est.health).contains(Health::INITIALISED),
            "the filter's own bits are kept"
        );
        // It comes back.
        board.imu_fails = false;
        run(&mut app, &mut board, 100);
        assert_eq!(app.filter.imu, 10);
        assert!(!app.health().imu_missing());
        let logs: Vec<_> = decode_all(&app.link().sink_mut().0)
            .into_iter()
            .filter_map(|m| {
                if let DeviceMsg::Log(l) = m {
                    Some(l.text)
                } else {
                    None
                }
            })
            .collect();
        assert!(
            logs.iter().any(|t| t.starts_with("IMU answering")),
            "{logs:?}"
        );
    }

    #[test]
    fn slow_estimator_step_is_measured_and_reported_as_overrun() {
        let board_clock = SharedClock::default();
        let mut board = SimBoard {
            clock: board_clock.clone(),
            ..SimBoard::new()
        };
        // Longer than a slot: the sampler (an interrupt on the board) keeps producing slots while
        // the step runs, so slots queue up and every frame is processed late.
        let filter = CountingFilter {
            step_cost_us: 16_000,
            clock: board_clock,
            ..CountingFilter::default()
        };
        let mut app = App::new(filter, Sink::default(), 0, 0, 2);
        run(&mut app, &mut board, 1_000);
        let msgs = decode_all(&app.link().sink_mut().0);
        let DeviceMsg::Status(s) = msgs
            .iter()
            .rev()
            .find(|m| matches!(m, DeviceMsg::Status(_)))
            .unwrap()
        else {
            unreachable!()
        };
        assert_eq!(s.step_max_us, 16_000);
        assert!(s.overruns > 0);
        assert!(Health(s.health).contains(Health::DEVICE_OVERRUN));
    }

    #[test]
    fn host_commands_ping_stop_start() {
        let mut board = SimBoard::new();
        let mut app = App::new(CountingFilter::default(), Sink::default(), 0, 0, 2);
        let mut buf = [0u8; 64];
        let mut send = |app: &mut App<CountingFilter, Sink>, m: HostMsg| {
            let bytes = inlock_wire::encode(&Frame { seq: 0, msg: m }, &mut buf)
                .unwrap()
                .to_vec();
            app.on_rx(&bytes, 0);
        };
        send(&mut app, HostMsg::Ping(99));
        send(&mut app, HostMsg::Stop);
        app.link().sink_mut().0.clear();
        run(&mut app, &mut board, 300);
        let msgs = decode_all(&app.link().sink_mut().0);
        assert!(msgs.iter().all(|m| !matches!(
            m,
            DeviceMsg::Imu(_) | DeviceMsg::Optical(_) | DeviceMsg::Estimate(_)
        )));
        assert_eq!(
            app.filter.optical.len(),
            10,
            "the estimator keeps running while stopped"
        );
        send(&mut app, HostMsg::Start);
        run(&mut app, &mut board, 100);
        let msgs = decode_all(&app.link().sink_mut().0);
        assert!(msgs.iter().any(|m| matches!(m, DeviceMsg::Hello(_))));
        assert!(msgs.iter().any(|m| matches!(m, DeviceMsg::Imu(_))));
    }

    #[test]
    fn telemetry_fits_the_uart_with_more_than_twice_margin() {
        let mut board = SimBoard::new();
        let mut app = App::new(CountingFilter::default(), Sink::default(), 0, 0, 2);
        run(&mut app, &mut board, 10_000);
        let bytes = app.link().sink_mut().0.len() as f64;
        // 8N1: 10 bits per byte on the line.
        let line_bits_per_s = bytes * 10.0 / 10.0;
        let margin = f64::from(inlock_wire::BAUD_RATE) / line_bits_per_s;
        assert!(
            margin >= 2.0,
            "{line_bits_per_s} bit/s against {} Bd: margin {margin:.1}",
            inlock_wire::BAUD_RATE
        );
    }
}

#[cfg(test)]
mod with_core {
    //! The application with the real estimator: frames in, decodable estimates out.
    use super::*;
    use crate::hw::{CoreFilter, config_hash};
    use inlock_core::{Calibration, Config};

    use super::tests::Sink;

    #[test]
    fn set_config_round_trips_and_changes_the_hello_hash() {
        let cfg = Config::paper_default();
        let cal = Calibration::from_model_grid(&cfg.beacon, &cfg.receiver, cfg.height_m, 1.0)
            .expect("model calibration");
        let hash = config_hash(&cfg);
        assert_ne!(hash, 0, "the paper configuration encodes");
        let mut big = [0u8; 1024];
        let len = postcard::to_slice(&cfg, &mut big).unwrap().len();
        assert!(
            len <= inlock_wire::SET_CONFIG_MAX,
            "Config is {len} postcard bytes, SetConfig carries {}",
            inlock_wire::SET_CONFIG_MAX
        );
        let mut app = App::new(CoreFilter::new(&cfg, cal), Sink::default(), 0, hash, 2);
        let mut other = cfg.clone();
        other.height_m += 0.5;
        let mut bytes = heapless::Vec::<u8, { inlock_wire::SET_CONFIG_MAX }>::new();
        bytes.resize(inlock_wire::SET_CONFIG_MAX, 0).unwrap();
        let n = postcard::to_slice(&other, &mut bytes).unwrap().len();
        bytes.truncate(n);
        let msg = inlock_wire::SetConfig {
            config_hash: crate::link::fnv1a32(&bytes),
            bytes,
        };
        let mut buf = [0u8; inlock_wire::HOST_MAX_FRAME_LEN];
        let raw = inlock_wire::encode(
            &inlock_wire::Frame {
                seq: 0,
                msg: HostMsg::SetConfig(msg),
            },
            &mut buf,
        )
        .unwrap()
        .to_vec();
        app.link().sink_mut().0.clear();
        app.on_rx(&raw, 0);
        let out = &app.link().sink_mut().0;
        let hello = out
            .split_inclusive(|&b| b == 0)
            .filter(|f| f.len() > 1)
            .find_map(|f| match inlock_wire::decode::<DeviceMsg>(f).unwrap().msg {
                DeviceMsg::Hello(h) => Some(h),
                _ => None,
            })
            .expect("a new Hello follows an accepted SetConfig");
        assert_eq!(hello.config_hash, config_hash(&other));
        assert_ne!(hello.config_hash, hash);
    }
}
