//! The application's tests: the main loop against counting filters and simulated boards
//! (`main_loop`, `long_steps`), and with the real estimator (`with_core`, `set_config`); with
//! the slot lock in `locked`. What they share (sink, sampler drive, IMU, estimate, decoding)
//! is in `support`.

use super::*;

mod support;

mod main_loop {
    use super::support::{
        Sink, device_msgs as decode_all, drive_sampler, level_imu, still_estimate,
    };
    use super::*;
    use inlock_core::{Estimate, ImuSample, OpticalFrame};
    use inlock_wire::{Frame, HostMsg};
    use std::collections::VecDeque;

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
        fn set_config(&mut self, _: &[u8]) -> Result<(), crate::hw::ConfigRejected> {
            Err(crate::hw::ConfigRejected::Malformed)
        }
        fn push_optical(&mut self, f: &OpticalFrame) -> Estimate {
            self.clock.set(self.clock.get() + self.step_cost_us);
            self.optical.push(*f);
            let position = [self.optical.len() as f32, 0.0, self.imu as f32];
            still_estimate(f.t_us, position, Health::INITIALISED)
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
        /// Advances time by `us`, sampling at 4 kHz in front of the two-LED beacon (its LED
        /// lit at ≈ 1 V, see `drive_sampler`).
        fn advance(&mut self, us: u64) {
            // ≈ 1.0, 1.08, 1.16 V on photodiodes 0, 1, 2 while their LED is lit.
            let on = core::array::from_fn(|ch| 1241 + 100 * crate::pins::ANALOG[ch].pd as u16);
            drive_sampler(&mut self.sampler, &mut self.t_us, us, on, 50, |s| {
                self.slots.push_back(s)
            });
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
            Ok(level_imu(t_us))
        }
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
        // 1 s: 100 IMU periods, 1000/45 = 22 full optical frames (one per beacon frame: LED1,
        // LED2, dark), one status.
        assert_eq!(count(|m| matches!(m, DeviceMsg::Imu(_))), 100);
        assert_eq!(count(|m| matches!(m, DeviceMsg::Optical(_))), 22);
        assert_eq!(count(|m| matches!(m, DeviceMsg::Estimate(_))), 22);
        assert_eq!(count(|m| matches!(m, DeviceMsg::Status(_))), 1);
        assert_eq!(app.filter.imu, 100);
        // Each frame: LED1 from the first slot, LED2 from the second, per photodiode (the dark
        // slot lowers neither).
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
        assert_eq!(f.t_us % 45_000, 0);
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
        assert_eq!(app.filter.optical.len(), 22, "optics go on without the IMU");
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
            6,
            "the estimator keeps running while stopped (300 ms of 45 ms frames)"
        );
        send(&mut app, HostMsg::Start);
        run(&mut app, &mut board, 100);
        let msgs = decode_all(&app.link().sink_mut().0);
        assert!(msgs.iter().any(|m| matches!(m, DeviceMsg::Hello(_))));
        assert!(msgs.iter().any(|m| matches!(m, DeviceMsg::Imu(_))));
    }

    /// A board with a self-test: SimBoard plus a fixed report, its ADC figures those of the
    /// nine-channel image (`pins::ANALOG_THREE_LEDS`), every channel at its own full-scale-ish
    /// level (the largest figures, the longest frame).
    struct SelftestBoard(SimBoard);
    impl Board for SelftestBoard {
        fn now_us(&mut self) -> u64 {
            self.0.now_us()
        }
        fn take_slot(&mut self) -> Option<SlotResult> {
            self.0.take_slot()
        }
        fn read_imu(&mut self, t_us: u64) -> Result<ImuSample, ImuError> {
            self.0.read_imu(t_us)
        }
        fn selftest(&mut self, t_us: u64) -> Option<inlock_wire::SelftestReport> {
            let mut stats = crate::selftest::ChannelStats::new();
            while !stats.done() {
                stats.push(&core::array::from_fn(|i| 4000 + i as u16));
            }
            let mut report = inlock_wire::SelftestReport {
                t_us,
                imu_address: 0x28,
                ..Default::default()
            };
            stats.fill_report(&crate::pins::ANALOG_THREE_LEDS, &mut report);
            Some(report)
        }
    }

    #[test]
    fn selftest_is_answered_once_with_the_firmware_version() {
        let mut buf = [0u8; 64];
        let request = inlock_wire::encode(
            &Frame {
                seq: 0,
                msg: HostMsg::Selftest,
            },
            &mut buf,
        )
        .unwrap()
        .to_vec();
        let mut board = SelftestBoard(SimBoard::new());
        let mut app = App::new(CountingFilter::default(), Sink::default(), 0, 0, 2);
        app.link().sink_mut().0.clear();
        app.on_rx(&request, 0);
        for _ in 0..50 {
            board.0.advance(1_000);
            app.poll(&mut board);
        }
        let reports: Vec<_> = decode_all(&app.link().sink_mut().0)
            .into_iter()
            .filter_map(|m| match m {
                DeviceMsg::SelftestReport(r) => Some(r),
                _ => None,
            })
            .collect();
        assert_eq!(reports.len(), 1, "one request, one report");
        assert_eq!(reports[0].firmware_version, FIRMWARE_VERSION);
        assert_eq!(reports[0].imu_address, 0x28);
        // All nine channels arrive, each with its own level.
        assert_eq!(reports[0].adc_led_count, 3);
        let mut levels = reports[0].adc_mean_x16;
        levels.sort_unstable();
        let want: [u16; 9] = core::array::from_fn(|i| (4000 + i as u16) * 16);
        assert_eq!(levels, want);

        // A board without a self-test says so in a log line the host recognises.
        let mut board = SimBoard::new();
        let mut app = App::new(CountingFilter::default(), Sink::default(), 0, 0, 2);
        app.on_rx(&request, 0);
        run(&mut app, &mut board, 5);
        let msgs = decode_all(&app.link().sink_mut().0);
        assert!(
            msgs.iter()
                .any(|m| matches!(m, DeviceMsg::Log(l) if l.text.contains("no selftest")))
        );
        assert!(
            !msgs
                .iter()
                .any(|m| matches!(m, DeviceMsg::SelftestReport(_)))
        );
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

/// The main loop with steps longer than a slot (feature `full`'s multi-start acquisition), on a
/// board that keeps time the way the Teensy does: one clock, the sampler interrupt running during
/// the estimator's step, its queue holding [`SLOT_QUEUE`] slots (16 in this build) and dropping
/// the oldest (counted), as in firmware/teensy/src/main.rs.
#[cfg(feature = "full")]
mod long_steps {
    use super::*;
    use crate::envelope::SlotResult;
    use inlock_core::{Estimate, ImuSample, OpticalFrame};
    use std::cell::RefCell;
    use std::collections::VecDeque;
    use std::rc::Rc;

    use super::support::{Sink, drive_sampler, level_imu, statuses_in, still_estimate};

    /// Queue depth of main.rs's SLOTS.
    const QUEUE: usize = SLOT_QUEUE;
    /// Sample period, µs.
    const PERIOD_US: u64 = 1_000_000 / SAMPLE_RATE_HZ as u64;
    /// A multi-start acquisition frame, µs: twelve slots, longer than the demo's at 72 MHz
    /// (`cargo xtask mcu-bench --mode full` measures it), so that slots queue up behind it.
    const ACQUISITION_US: u64 = 179_000;
    /// A full-mode tracking frame, µs (a multiple of the sample period, above the tracking cost
    /// `cargo xtask mcu-bench --mode full` measures at 72 MHz).
    const TRACKING_US: u64 = 2_250;

    #[derive(Default)]
    struct Rt {
        t_us: u64,
        sampler: SlotSampler,
        slots: VecDeque<SlotResult>,
        produced: u32,
        taken: u32,
        dropped: u32,
        feeds: Vec<u64>,
        /// (stamp, time of the read) of each IMU read.
        imu_reads: Vec<(u64, u64)>,
    }
    impl Rt {
        /// Runs the sampler interrupt for `us`.
        fn advance(&mut self, us: u64) {
            drive_sampler(&mut self.sampler, &mut self.t_us, us, [1241; 6], 50, |s| {
                self.produced += 1;
                if self.slots.len() == QUEUE {
                    self.slots.pop_front();
                    self.dropped += 1;
                }
                self.slots.push_back(s);
            });
        }
    }
    type Shared = Rc<RefCell<Rt>>;

    struct RtBoard(Shared);
    impl Board for RtBoard {
        fn now_us(&mut self) -> u64 {
            self.0.borrow().t_us
        }
        fn take_slot(&mut self) -> Option<SlotResult> {
            let mut rt = self.0.borrow_mut();
            let s = rt.slots.pop_front();
            if s.is_some() {
                rt.taken += 1;
            }
            s
        }
        fn read_imu(&mut self, t_us: u64) -> Result<ImuSample, ImuError> {
            let mut rt = self.0.borrow_mut();
            let now = rt.t_us;
            rt.imu_reads.push((t_us, now));
            Ok(level_imu(t_us))
        }
        fn slots_dropped(&mut self) -> u32 {
            self.0.borrow().dropped
        }
        fn feed_watchdog(&mut self) {
            let mut rt = self.0.borrow_mut();
            let now = rt.t_us;
            rt.feeds.push(now);
        }
    }

    /// Optical step `n` costs `cost(n)` µs of board time (the sampler runs meanwhile).
    struct TimedFilter {
        rt: Shared,
        cost: fn(u32) -> u64,
        optical: u32,
        /// Frame times, in the order estimated.
        times: Vec<u64>,
    }
    impl Filter for TimedFilter {
        fn push_imu(&mut self, _: &ImuSample) -> Health {
            Health::default()
        }
        fn push_optical(&mut self, f: &OpticalFrame) -> Estimate {
            let c = (self.cost)(self.optical);
            self.optical += 1;
            self.times.push(f.t_us);
            let mut rt = self.rt.borrow_mut();
            // A loop that never returns from poll() would run here forever: fail instead.
            assert!(rt.t_us < 10_000_000, "poll() did not return for 10 s");
            rt.advance(c);
            still_estimate(f.t_us, [0.0; 3], Health::default())
        }
        fn set_config(&mut self, _: &[u8]) -> Result<(), crate::hw::ConfigRejected> {
            Err(crate::hw::ConfigRejected::Malformed)
        }
    }

    /// Runs the main loop (one poll per sample period of idle time) until `until_us`.
    fn run(cost: fn(u32) -> u64, until_us: u64) -> (App<TimedFilter, Sink>, Shared) {
        let rt: Shared = Rc::default();
        let filter = TimedFilter {
            rt: rt.clone(),
            cost,
            optical: 0,
            times: Vec::new(),
        };
        let mut app = App::new(filter, Sink::default(), 0, 0, 2);
        let mut board = RtBoard(rt.clone());
        while rt.borrow().t_us < until_us {
            rt.borrow_mut().advance(PERIOD_US);
            app.poll(&mut board);
        }
        (app, rt)
    }

    fn statuses(app: &mut App<TimedFilter, Sink>) -> Vec<inlock_wire::Status> {
        statuses_in(&app.link().sink_mut().0)
    }

    #[test]
    fn acquisition_that_keeps_failing_starves_neither_imu_status_nor_watchdog() {
        // Every frame is a multi-start acquisition (the beacon seen, never accepted).
        let (mut app, rt) = run(|_| ACQUISITION_US, 3_000_000);
        let rt = rt.borrow();
        let steps = app.filter.optical;
        assert!(steps >= 15, "{steps} acquisition steps in 3 s");
        // The watchdog is fed before every step: no gap longer than one step plus one poll
        // (without the per-step feed two queued frames ran back to back: 358 ms > 250 ms).
        let worst_gap = rt.feeds.windows(2).map(|w| w[1] - w[0]).max().unwrap();
        assert!(
            worst_gap <= ACQUISITION_US + PERIOD_US,
            "watchdog fed {worst_gap} µs apart"
        );
        // The loop returns after each late step: the IMU is read between steps, stamped with
        // the newest passed deadline (not up to 179 ms in the past).
        assert!(
            rt.imu_reads.len() as u32 >= steps - 1,
            "{} IMU reads for {steps} steps",
            rt.imu_reads.len()
        );
        for &(stamp, now) in &rt.imu_reads {
            assert!(
                stamp <= now && now - stamp < IMU_PERIOD_US,
                "IMU read at {now} stamped {stamp}"
            );
        }
        // Status frames keep coming (once per second), and every lost slot is in them.
        let st = statuses(&mut app);
        assert!(st.len() >= 2, "{} status frames in 3 s", st.len());
        let last = st.last().unwrap();
        assert!(rt.dropped > 0);
        assert!(
            last.overruns >= rt.dropped,
            "{} overruns reported, {} slots dropped",
            last.overruns,
            rt.dropped
        );
        assert!(Health(last.health).contains(Health::DEVICE_OVERRUN));
        assert_eq!(last.step_max_us, ACQUISITION_US as u32);
        // No slot disappears unaccounted: each is in a frame, counted as dropped, or queued.
        assert_eq!(
            rt.produced,
            rt.taken + rt.dropped + rt.slots.len() as u32,
            "slots lost without a count"
        );
        // Three slots per frame (LED1, LED2, dark).
        assert!(rt.taken / 3 >= steps && rt.taken / 3 <= steps + 1);
    }

    #[test]
    fn one_acquisition_then_tracking_catches_up_and_stops_overrunning() {
        let (mut app, rt) = run(
            |n| if n == 0 { ACQUISITION_US } else { TRACKING_US },
            3_000_000,
        );
        let rt = rt.borrow();
        // The twelve slots that arrived during the 179 ms step waited in the 16-deep queue: none
        // was dropped, and every frame was estimated, in order, 45 ms apart.
        assert_eq!(rt.dropped, 0);
        let t = &app.filter.times;
        assert_eq!(t.len(), 66, "3 s of 45 ms frames");
        assert!(
            t.windows(2).all(|w| w[1] - w[0] == 3 * SLOT_US),
            "a frame is missing or out of order: {t:?}"
        );
        let st = statuses(&mut app);
        assert_eq!(st.len(), 3);
        // The frames estimated late (queued behind the long step) count as overruns.
        assert!(st[0].overruns > 0);
        assert_eq!(st[0].step_max_us, ACQUISITION_US as u32);
        assert_eq!(
            st[2].overruns, st[1].overruns,
            "no overrun once the backlog is drained"
        );
        assert!(!Health(st[2].health).contains(Health::DEVICE_OVERRUN));
        assert_eq!(rt.produced, 200);
        assert_eq!(rt.taken, 200);
    }
}

mod with_core {
    //! The application with the real estimator: frames in, decodable estimates out.
    use super::*;
    use crate::hw::{CoreFilter, config_hash};
    use inlock_core::{Calibration, Config};

    use super::support::Sink;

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

mod set_config {
    //! `SetConfig` in each build: what is accepted, what is refused and with which log text.
    use super::*;
    use crate::hw::{CoreFilter, config_hash};
    use inlock_core::{Calibration, Config, Mode};
    #[cfg(feature = "full")]
    use {
        crate::envelope::SlotResult,
        inlock_core::{ImuSample, MAX_LEDS, PD_COUNT},
        std::collections::VecDeque,
    };

    use super::support::Sink;

    fn paper_setup() -> (Config, Calibration) {
        let cfg = Config::paper_default();
        let cal = Calibration::from_model_grid(&cfg.beacon, &cfg.receiver, cfg.height_m, 1.0)
            .expect("model calibration");
        (cfg, cal)
    }

    /// The host frame carrying `bytes` as a SetConfig (with their correct hash).
    fn frame_of(bytes: &[u8]) -> Vec<u8> {
        let mut payload = heapless::Vec::<u8, { inlock_wire::SET_CONFIG_MAX }>::new();
        payload.extend_from_slice(bytes).unwrap();
        let msg = inlock_wire::SetConfig {
            config_hash: crate::link::fnv1a32(&payload),
            bytes: payload,
        };
        let mut buf = [0u8; inlock_wire::HOST_MAX_FRAME_LEN];
        inlock_wire::encode(
            &inlock_wire::Frame {
                seq: 0,
                msg: HostMsg::SetConfig(msg),
            },
            &mut buf,
        )
        .unwrap()
        .to_vec()
    }

    fn postcard_of(cfg: &Config) -> Vec<u8> {
        let mut buf = [0u8; inlock_wire::SET_CONFIG_MAX];
        postcard::to_slice(cfg, &mut buf).unwrap().to_vec()
    }

    fn messages<F: Filter>(app: &mut App<F, Sink>) -> Vec<DeviceMsg> {
        super::support::device_msgs(&std::mem::take(&mut app.link().sink_mut().0))
    }

    /// Sends `bytes` as a SetConfig; returns the Hello's config hash if one followed, and the
    /// log texts.
    fn send<F: Filter>(app: &mut App<F, Sink>, bytes: &[u8]) -> (Option<u32>, Vec<String>) {
        messages(app);
        app.on_rx(&frame_of(bytes), 0);
        let mut hello = None;
        let mut logs = Vec::new();
        for m in messages(app) {
            match m {
                DeviceMsg::Hello(h) => hello = Some(h.config_hash),
                DeviceMsg::Log(l) => logs.push(l.text.to_string()),
                _ => {}
            }
        }
        (hello, logs)
    }

    #[test]
    fn malformed_and_invalid_configurations_are_refused_with_the_reason() {
        let (cfg, cal) = paper_setup();
        let mut app = App::new(CoreFilter::new(&cfg, cal), Sink::default(), 0, 1, 2);
        let (hello, logs) = send(&mut app, &[0xFF; 7]);
        assert_eq!(hello, None);
        assert_eq!(logs, ["SetConfig rejected: not a postcard Config"]);
        let mut bad = cfg.clone();
        bad.height_m = -1.0;
        let (hello, logs) = send(&mut app, &postcard_of(&bad));
        assert_eq!(hello, None);
        assert_eq!(
            logs,
            ["SetConfig rejected: a value is out of range (Config::validate)"]
        );
        // A good one still goes through afterwards.
        let (hello, logs) = send(&mut app, &postcard_of(&cfg));
        assert_eq!(hello, Some(config_hash(&cfg)));
        if LONG_STEPS {
            assert_eq!(logs, ["SetConfig accepted: paper mode"]);
        } else {
            assert!(logs.is_empty(), "{logs:?}");
        }
    }

    #[test]
    fn a_full_mode_set_config_fits_the_uart_receive_ring() {
        // The UART receive ring: the interrupt fills it while the main loop is in a step (a
        // full-mode acquisition takes several slots), so a whole SetConfig must fit.
        use crate::link::RX_RING;
        let mut full = Config::paper_default();
        full.mode = Mode::Full;
        let n = frame_of(&postcard_of(&full)).len();
        assert!(n <= RX_RING, "SetConfig frame {n} B > RX ring {RX_RING} B");
    }

    #[cfg(not(feature = "full"))]
    #[test]
    fn the_paper_build_refuses_full_mode_and_keeps_running_paper_mode() {
        let (cfg, cal) = paper_setup();
        let mut app = App::new(CoreFilter::new(&cfg, cal), Sink::default(), 0, 1, 2);
        let mut full = cfg.clone();
        full.mode = Mode::Full;
        let (hello, logs) = send(&mut app, &postcard_of(&full));
        assert_eq!(
            hello, None,
            "no new Hello: the configuration did not change"
        );
        assert_eq!(
            logs,
            [
                "SetConfig rejected: mode full is not linked in this firmware (cargo xtask flash --mode full)"
            ]
        );
        assert_eq!(app.filter.mode(), Mode::Paper);
    }

    /// The firmware's LED measurement times (two 15 ms slots, frame stamped at the second's end).
    #[cfg(feature = "full")]
    fn full_config(cfg: &Config) -> Config {
        let mut full = cfg.clone();
        full.mode = Mode::Full;
        full.full.led_time_offset_s = inlock_wire::schedule::led_time_offsets_s();
        full
    }

    #[cfg(feature = "full")]
    fn with_model(cfg: &Config, mut cal: Calibration) -> Calibration {
        use inlock_core::full::{ModelCalibration, ModelParams};
        cal.model = Some(ModelCalibration::nominal(ModelParams::from_geometry(
            &cfg.beacon,
            &cfg.receiver,
        )));
        cal
    }

    #[cfg(feature = "full")]
    #[test]
    fn full_mode_without_a_model_table_is_refused() {
        let (cfg, cal) = paper_setup();
        assert!(cal.model.is_none());
        let mut app = App::new(CoreFilter::new(&cfg, cal), Sink::default(), 0, 1, 2);
        let (hello, logs) = send(&mut app, &postcard_of(&full_config(&cfg)));
        assert_eq!(hello, None);
        assert_eq!(
            logs,
            [
                "SetConfig rejected: mode full needs a model table in the calibration; the embedded one has none"
            ]
        );
        assert_eq!(app.filter.mode(), Mode::Paper);
    }

    /// A still receiver seeing the beacon's model amplitudes `v`: the sampler gets each LED's
    /// channels lit in its slot (0 V in the other), the IMU reads level and still.
    #[cfg(feature = "full")]
    struct ModelBoard {
        t_us: u64,
        raw_on: [u16; 6],
        sampler: SlotSampler,
        slots: VecDeque<SlotResult>,
    }
    #[cfg(feature = "full")]
    impl ModelBoard {
        fn new(v: [[f32; MAX_LEDS]; PD_COUNT]) -> Self {
            let mut raw_on = [0u16; 6];
            for (ch, pin) in crate::pins::ANALOG.iter().enumerate() {
                raw_on[ch] = (v[pin.pd][pin.led] / 3.3 * 4095.0).round() as u16;
            }
            ModelBoard {
                t_us: 0,
                raw_on,
                sampler: SlotSampler::new(),
                slots: VecDeque::new(),
            }
        }
        fn advance(&mut self, us: u64) {
            let on = self.raw_on;
            super::support::drive_sampler(&mut self.sampler, &mut self.t_us, us, on, 0, |s| {
                self.slots.push_back(s)
            });
        }
    }
    #[cfg(feature = "full")]
    impl Board for ModelBoard {
        fn now_us(&mut self) -> u64 {
            self.t_us
        }
        fn take_slot(&mut self) -> Option<SlotResult> {
            self.slots.pop_front()
        }
        fn read_imu(&mut self, t_us: u64) -> Result<ImuSample, ImuError> {
            Ok(super::support::level_imu(t_us))
        }
    }

    #[cfg(feature = "full")]
    #[test]
    fn set_config_switches_to_full_mode_which_runs_bit_for_bit_and_back_to_paper() {
        use inlock_core::model::{Pose, amplitudes};
        let (cfg, cal) = paper_setup();
        let cal = with_model(&cfg, cal);
        let full = full_config(&cfg);
        let mut app = App::new(CoreFilter::new(&cfg, cal.clone()), Sink::default(), 0, 1, 2);
        assert_eq!(app.filter.mode(), Mode::Paper);
        let (hello, logs) = send(&mut app, &postcard_of(&full));
        assert_eq!(hello, Some(config_hash(&full)), "{logs:?}");
        assert_eq!(logs, ["SetConfig accepted: full mode"]);
        assert_eq!(app.filter.mode(), Mode::Full);

        // 3 s in front of the beacon.
        let (x, y) = (0.25f32, 0.35f32);
        let v = amplitudes(
            &cfg.beacon,
            &cfg.receiver,
            &Pose::level(x, y, -cfg.height_m, 0.4),
        );
        assert!(
            v.iter()
                .all(|row| row[..2].iter().all(|&a| a > 0.05 && a < 3.2)),
            "amplitudes within the ADC's range: {v:?}"
        );
        let mut board = ModelBoard::new(v);
        for _ in 0..3_000 {
            board.advance(1_000);
            app.poll(&mut board);
        }

        // The same inputs, as streamed, through inlock_core's own full-mode estimator: the
        // device's estimates are the same bit for bit (the device only adds its DEVICE_* bits).
        let device_bits = Health::DEVICE_ADC_SATURATED
            | Health::DEVICE_IMU_MISSING
            | Health::DEVICE_I2C_ERROR
            | Health::DEVICE_OVERRUN;
        let mut reference = inlock_core::Estimator::try_new(&full, &cal).unwrap();
        assert_eq!(reference.mode(), Mode::Full);
        let mut expected = None;
        let (mut compared, mut initialised) = (0, 0);
        let mut last = None;
        for m in messages(&mut app) {
            match m {
                DeviceMsg::Imu(s) => {
                    reference.push_imu(&s.into());
                }
                // With each LED's slot end as streamed: the device's call, and what the host's
                // replay makes of the stream.
                DeviceMsg::Optical(o) => {
                    expected = Some(reference.push_optical_stamped(&o.into(), o.slot_end_us))
                }
                DeviceMsg::Estimate(e) => {
                    let want = expected
                        .take()
                        .expect("an estimate follows its optical frame");
                    let got = inlock_core::Estimate::from(e);
                    assert_eq!(got.t_us, want.t_us);
                    let bits = |e: &inlock_core::Estimate| {
                        e.position_m
                            .iter()
                            .chain(&e.velocity_body_m_s)
                            .chain(&e.q_wxyz)
                            .chain(&e.position_cov_m2)
                            .chain([&e.yaw_var_rad2])
                            .map(|v| v.to_bits())
                            .collect::<Vec<_>>()
                    };
                    assert_eq!(bits(&got), bits(&want), "estimate at {} µs", got.t_us);
                    assert_eq!(got.health.0 & !device_bits.0, want.health.0);
                    compared += 1;
                    if got.health.contains(Health::INITIALISED) {
                        initialised += 1;
                    }
                    last = Some(got);
                }
                _ => {}
            }
        }
        assert_eq!(compared, 66, "3 s of 45 ms frames");
        // Full mode found the receiver (multi-start on the first frames) and tracks it: within
        // 1 cm of the truth (noise-free model amplitudes, only quantised to 12 bits: 2 mm seen).
        // At most five frames before the multi-start acquisition accepts (as at 30 ms frames).
        assert!(initialised >= 61, "{initialised} of {compared} initialised");
        let p = last.unwrap().position_m;
        assert!(
            (p[0] - x).abs() < 0.01 && (p[1] - y).abs() < 0.01,
            "full mode at {p:?}, receiver at ({x}, {y})"
        );

        let (hello, logs) = send(&mut app, &postcard_of(&cfg));
        assert_eq!(hello, Some(config_hash(&cfg)));
        assert_eq!(logs, ["SetConfig accepted: paper mode"]);
        assert_eq!(app.filter.mode(), Mode::Paper);
    }
}

mod locked;
