//! InLock firmware for the Teensy 3.2 (MK20DX256, Cortex-M4 at 72 MHz, no FPU).
//!
//! Start-up: flash configuration field and watchdog disable ([`startup`]), 72 MHz clock
//! ([`clock`]), watchdog re-armed ([`watchdog`]), interrupt priorities ([`priorities`]), PIT
//! clock and sample tick ([`pit`]), the link: native USB CDC-ACM (`usb`, the default) or UART0
//! (`uart`, feature `uart-link`), ADC0 ([`adc`]), I2C0 + BNO055 ([`i2c`], [`imu`]). Then the
//! application of `inlock_fw_logic::app` runs: the PIT0 interrupt samples the channels
//! ([`channels`]: six, nine for the three-LED beacon) into
//! free-running LED slots and folds them into the beacon slot lock (settled slots once locked);
//! the main loop runs the lock's frame-end step and turns slots and IMU samples into estimates
//! and wire frames.
#![no_std]
#![no_main]

mod adc;
mod channels;
mod clock;
mod i2c;
mod image;
mod imu;
mod isr_cell;
mod led;
mod panic;
mod pit;
mod priorities;
mod stack;
mod startup;
// In the USB image only the panic report's polled write is used (and skipped: UART0 is not
// clocked there); the ring driver stays compiled so both links build from one tree.
#[cfg_attr(not(feature = "uart-link"), allow(dead_code))]
mod uart;
#[cfg(not(feature = "uart-link"))]
mod usb;
mod watchdog;

use channels::{CHANNELS, PINS};
use core::cell::{Cell, RefCell};
use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::interrupt::{CriticalSection, Mutex};
use cortex_m_rt::entry;
use inlock_core::{Calibration, Config, ImuSample};
use inlock_fw_logic::app::{App, SAMPLE_RATE_HZ, SLOT_QUEUE, SlotSampler};
use inlock_fw_logic::envelope::SlotResult;
use inlock_fw_logic::handoff::{Handoff, Receiver, Sender};
use inlock_fw_logic::heartbeat::LedState;
use inlock_fw_logic::hw::{Board, CoreFilter, ImuError};
use inlock_fw_logic::link::fnv1a32;
use inlock_fw_logic::lock_sampler::{LockSampler, LockStatus, run_lock_step, take_correction};
use inlock_fw_logic::selftest::ChannelStats;
use inlock_fw_logic::settled::SettledSlot;
use inlock_fw_logic::slot_lock::{Correction, LockFrame, LockLoop};
use inlock_wire::SelftestReport;
use isr_cell::IsrCell;
use mk20d7_pac as pac;

/// The sampler and its ADC, owned by the PIT0 interrupt once started.
struct Sampling {
    adc: adc::Adc,
    sampler: SlotSampler<CHANNELS>,
    lock: &'static mut LockSampler<CHANNELS>,
    lock_frames: Sender<LockFrame>,
    lock_corrections: Receiver<Correction>,
    samples: u64,
}

static SAMPLING: IsrCell<Sampling> = IsrCell::new();
/// Finished slots waiting for the main loop (`app::SLOT_QUEUE`: 60 ms in the paper image,
/// 240 ms in the full image, longer than its acquisition step).
static SLOTS: Mutex<RefCell<heapless::Deque<SlotResult<CHANNELS>, SLOT_QUEUE>>> =
    Mutex::new(RefCell::new(heapless::Deque::new()));
static SLOTS_DROPPED: AtomicU32 = AtomicU32::new(0);
/// Slots whose settled window ended (slot lock), waiting for the main loop; same depth.
static SETTLED: Mutex<RefCell<heapless::Deque<SettledSlot<CHANNELS>, SLOT_QUEUE>>> =
    Mutex::new(RefCell::new(heapless::Deque::new()));
/// Each finished lock frame, from PIT0 to the main loop's frame-end step (lock-free: a few kB
/// are copied once by PIT0, never inside a critical section).
static LOCK_FRAME: Handoff<LockFrame> = Handoff::new(LockFrame::new());
/// The frame-end step's correction, from the main loop back to PIT0.
static LOCK_CORRECTION: Handoff<Correction> = Handoff::new(Correction::None);
/// The lock's state as PIT0 last published it.
static LOCK_STATUS: Mutex<Cell<LockStatus>> = Mutex::new(Cell::new(LockStatus::new()));
/// Raw-sample statistics while a self-test collects them (armed by the main loop, filled by PIT0).
static ADC_STATS: Mutex<RefCell<Option<ChannelStats<CHANNELS>>>> = Mutex::new(RefCell::new(None));
/// The ADC's conversion timeouts, published by PIT0 after every sample.
static ADC_TIMEOUTS: AtomicU32 = AtomicU32::new(0);

/// postcard bytes of the start-up configuration and calibration (see build.rs).
static EMBEDDED_CONFIG: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/config.postcard"));
/// See [`EMBEDDED_CONFIG`].
static EMBEDDED_CALIBRATION: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/calibration.postcard"));

/// Sample period, µs (exact at the 36 MHz bus: 9000 ticks).
const SAMPLE_PERIOD_US: u64 = 1_000_000 / SAMPLE_RATE_HZ as u64;

// The PAC's vector table calls this symbol (mk20d7-pac has no `#[interrupt]` macro).
#[unsafe(no_mangle)]
#[allow(non_snake_case)]
extern "C" fn PIT0() {
    pit::ack_sample_tick();
    // No global critical section here: PIT0 is the most urgent interrupt (priorities.rs), so
    // nothing preempts it, and the USB and UART handlers never wait for it to finish either.
    // SAFETY: this handler owns SAMPLING (set before PIT0 was unmasked).
    let Some(s) = (unsafe { SAMPLING.get_mut() }) else {
        return;
    };
    let raw = s.adc.sample();
    s.samples += 1;
    ADC_TIMEOUTS.store(s.adc.timeouts, Ordering::Relaxed);
    // SAFETY: the only other users of SLOTS and ADC_STATS are the main loop, inside critical
    // sections, which PIT0 cannot interrupt; and no handler that could preempt PIT0 exists (it
    // has the highest priority). That is the exclusion a critical section would give.
    let cs = unsafe { CriticalSection::new() };
    if let Some(st) = ADC_STATS.borrow(&cs).borrow_mut().as_mut() {
        st.push(&raw);
    }
    // Time of this sample on the main clock: both count the same bus clock from start.
    let now_us = s.samples * SAMPLE_PERIOD_US;
    if let Some(slot) = s.sampler.on_sample(raw, now_us) {
        let mut q = SLOTS.borrow(&cs).borrow_mut();
        if q.is_full() {
            q.pop_front();
            SLOTS_DROPPED.fetch_add(1, Ordering::Relaxed);
        }
        let _ = q.push_back(slot);
    }
    // The slot lock: the main loop's last correction, then this sample's fold. A frame the
    // main loop has not taken yet (a long estimator step) is simply not evaluated.
    take_correction(s.lock, &mut s.lock_corrections);
    let out = s.lock.on_sample(&raw, now_us);
    if let Some(settled) = out.settled {
        let mut q = SETTLED.borrow(&cs).borrow_mut();
        if q.is_full() {
            q.pop_front();
            SLOTS_DROPPED.fetch_add(1, Ordering::Relaxed);
        }
        let _ = q.push_back(settled);
    }
    if out.frame_due {
        s.lock.export(&mut s.lock_frames);
    }
    LOCK_STATUS.borrow(&cs).set(s.lock.status());
}

/// The link the firmware talks on, as the self-test reports it (0 = UART0, 1 = native USB).
const LINK: u8 = if cfg!(feature = "uart-link") { 0 } else { 1 };
/// Longest a self-test waits for its ADC samples, µs (twice what they take at 4 kHz).
const SELFTEST_WAIT_US: u64 =
    2 * inlock_fw_logic::selftest::SAMPLES as u64 * 1_000_000 / SAMPLE_RATE_HZ as u64;

struct Teensy {
    clock: pit::Monotonic,
    imu: imu::Imu,
    clocks: clock::Clocks,
    /// RCM_SRS0 / RCM_SRS1 at start: why the chip last reset.
    reset_srs: [u8; 2],
    lock_frames: Receiver<LockFrame>,
    lock_corrections: Sender<Correction>,
}

impl Teensy {
    /// The ADC's raw statistics over `selftest::SAMPLES` fresh samples (`None` if the sample
    /// interrupt did not deliver them in time), and its timeout count. PIT0 owns the sampler;
    /// it adds every sample to [`ADC_STATS`] while a collection is armed there.
    fn adc_stats(&mut self) -> (Option<ChannelStats<CHANNELS>>, u32) {
        cortex_m::interrupt::free(|cs| {
            ADC_STATS.borrow(cs).replace(Some(ChannelStats::new()));
        });
        let start = self.now_us();
        let stats = loop {
            watchdog::feed();
            let done = cortex_m::interrupt::free(|cs| {
                // Tested in place and copied out once: the section stays short.
                let mut armed = ADC_STATS.borrow(cs).borrow_mut();
                if armed.as_ref().is_some_and(ChannelStats::done) {
                    armed.take()
                } else {
                    None
                }
            });
            if done.is_some() {
                break done;
            }
            if self.now_us() - start > SELFTEST_WAIT_US {
                cortex_m::interrupt::free(|cs| ADC_STATS.borrow(cs).replace(None));
                break None;
            }
        };
        (stats, ADC_TIMEOUTS.load(Ordering::Relaxed))
    }
}

impl Board<CHANNELS> for Teensy {
    fn now_us(&mut self) -> u64 {
        let t = self.clock.now_us();
        panic::NOW_MS.store((t / 1000) as u32, Ordering::Relaxed);
        t
    }
    fn take_slot(&mut self) -> Option<SlotResult<CHANNELS>> {
        // A narrow critical section that PIT0's jitter bound counts (`cargo xtask flash` prints
        // the bound and the longest section).
        cortex_m::interrupt::free(|cs| SLOTS.borrow(cs).borrow_mut().pop_front())
    }
    fn take_settled(&mut self) -> Option<SettledSlot<CHANNELS>> {
        cortex_m::interrupt::free(|cs| SETTLED.borrow(cs).borrow_mut().pop_front())
    }
    fn lock_step(&mut self, ctl: &mut LockLoop) {
        run_lock_step(ctl, &mut self.lock_frames, &mut self.lock_corrections);
    }
    fn lock_status(&mut self) -> LockStatus {
        cortex_m::interrupt::free(|cs| LOCK_STATUS.borrow(cs).get())
    }
    fn read_imu(&mut self, t_us: u64) -> Result<ImuSample, ImuError> {
        self.imu.read(t_us)
    }
    fn slots_dropped(&mut self) -> u32 {
        SLOTS_DROPPED.load(Ordering::Relaxed)
    }
    fn feed_watchdog(&mut self) {
        watchdog::feed();
    }
    fn selftest(&mut self, t_us: u64) -> Option<SelftestReport> {
        let (stats, adc_timeouts) = self.adc_stats();
        let stats = stats.unwrap_or_default();
        let drv = self.imu.driver();
        let counters = drv.counters();
        let mut report = SelftestReport {
            t_us,
            reset_srs: self.reset_srs,
            core_hz: self.clocks.core_hz,
            clock_flags: clock::check_flags(),
            imu_chip_id: drv.chip_id(),
            imu_address: drv.address().unwrap_or(0),
            imu_reconfigurations: counters.reconfigurations,
            imu_bus_clears: counters.bus_clears,
            adc_timeouts,
            link: LINK,
            stack_peak_bytes: stack::peak_bytes() as u32,
            stack_capacity_bytes: stack::capacity() as u32,
            firmware_version: [0; 3], // the application fills it
            image_hash: image::hash(),
            ..SelftestReport::default() // the ADC figures, filled next
        };
        // Every channel the image scans, six or nine.
        stats.fill_report(&PINS, &mut report);
        Some(report)
    }
}

/// Decodes the configuration and calibration embedded by build.rs (data/config/paper.toml and
/// data/calibration/paper-sim.toml; with feature `full` paper.toml switched to full mode and
/// data/calibration/full-sim.toml; checked when the firmware was built; the host can replace
/// the configuration with SetConfig) and builds the estimator in [`FILTER`]. Returns it with
/// the beacon's LED count (as far as the sampled channels demodulate them).
///
/// The estimator goes to a static, not to `main`'s stack: full mode's estimator with its tables
/// is too large for it. `cortex_m::singleton!` still builds it on the stack and copies it, so
/// this is not inlined: the decoded copies and that temporary live in this call's frame, gone
/// before the main loop starts, instead of in `main`'s frame under every call the loop makes
/// (`cargo xtask flash` prints the stack bound and its deepest path).
#[inline(never)]
fn start_estimator() -> (&'static mut CoreFilter, u8) {
    let (Ok(cfg), Ok(cal)) = (
        postcard::from_bytes::<Config>(EMBEDDED_CONFIG),
        postcard::from_bytes::<Calibration>(EMBEDDED_CALIBRATION),
    ) else {
        panic!("embedded configuration or calibration does not decode");
    };
    let led_count = cfg.beacon.led_count().min(channels::LEDS) as u8;
    let Some(filter) = cortex_m::singleton!(: CoreFilter = CoreFilter::new(&cfg, cal)) else {
        panic!("estimator created twice");
    };
    (filter, led_count)
}

/// The slot lock's sampler in a static (its folded frames take a few kB); not inlined for the
/// reason given at [`start_estimator`].
#[inline(never)]
fn start_lock_sampler(led_count: u8) -> &'static mut LockSampler<CHANNELS> {
    let Some(lock) = cortex_m::singleton!(
        : LockSampler<CHANNELS> = LockSampler::with_pins(led_count, &PINS)
    ) else {
        panic!("lock sampler created twice");
    };
    lock
}

#[entry]
fn main() -> ! {
    stack::paint();
    let Some(p) = pac::Peripherals::take() else {
        // Only reachable if `main` ran twice; reset rather than run without peripherals.
        cortex_m::peripheral::SCB::sys_reset();
    };
    // Why the chip reset (reference manual, Reset Control Module: SRS0/SRS1 hold the cause of
    // the last reset until the next one).
    let reset_srs = [p.rcm.srs0().read().bits(), p.rcm.srs1().read().bits()];
    // Read before anything can panic again (the note survives only one reset).
    let previous_run = panic::take_previous();
    let clocks = clock::init(&p.mcg, &p.osc, &p.sim);
    watchdog::arm(&p.wdog);
    if let Some(mut core) = cortex_m::Peripherals::take() {
        priorities::set(&mut core.NVIC);
    }
    pit::init(&p.pit, &p.sim, clocks.bus_hz);

    #[cfg(feature = "uart-link")]
    let Some(link) = uart::init(
        p.uart0,
        &p.sim,
        &p.portb,
        clocks.core_hz,
        inlock_wire::BAUD_RATE,
    ) else {
        // No usable baud divisor: nothing can be reported; let the watchdog retry the start.
        loop {
            cortex_m::asm::nop();
        }
    };
    #[cfg(not(feature = "uart-link"))]
    let Some(link) = usb::init(p.usb0, &p.ftfl) else {
        // Only if `main` ran twice: let the watchdog restart.
        loop {
            cortex_m::asm::nop();
        }
    };
    let adc = adc::Adc::new(p.adc0, &p.sim);
    let i2c = i2c::I2c::new(p.i2c0, &p.sim, &p.portb, clocks.bus_hz, 400_000);
    let mut led = led::Led::new(&p.sim, &p.portc);
    let imu = imu::Imu::new(
        i2c,
        pit::Delay::new(clocks.bus_hz),
        inlock_fw_logic::pins::BNO055_ADDRESS,
    );
    watchdog::feed();

    let (filter, led_count) = start_estimator();
    #[cfg(feature = "full")]
    let mode = filter.mode();
    watchdog::feed();

    let imu_start = imu.start;
    let adc_calibrated = adc.calibrated;
    // The heartbeat's fault: a clock or ADC the firmware cannot work around.
    let fault = !clocks.pll || !adc_calibrated;
    let lock = start_lock_sampler(led_count);
    let (Some((frames_tx, frames_rx)), Some((corr_tx, corr_rx))) =
        (LOCK_FRAME.split(), LOCK_CORRECTION.split())
    else {
        panic!("lock handoffs split twice");
    };
    if SAMPLING
        .init(Sampling {
            adc,
            sampler: SlotSampler::new(),
            lock,
            lock_frames: frames_tx,
            lock_corrections: corr_rx,
            samples: 0,
        })
        .is_err()
    {
        panic!("sampler handed to PIT0 twice");
    }
    // The sample tick and the main clock start together, so that slot times (sample count ×
    // 250 µs) and IMU times (PIT1) share one time base.
    let mut board = Teensy {
        clock: pit::Monotonic::new(clocks.bus_hz),
        imu,
        clocks,
        reset_srs,
        lock_frames: frames_rx,
        lock_corrections: corr_tx,
    };
    pit::start_sampling(&p.pit);
    // SAFETY: the handler only uses SAMPLING and the statics above, all initialised.
    unsafe { cortex_m::peripheral::NVIC::unmask(pac::Interrupt::PIT0) };

    let now = board.now_us();
    // The hash of the bytes as embedded (= postcard of `cfg`): no serialiser in flash.
    let mut app = App::with_pins(
        filter,
        link,
        now,
        fnv1a32(EMBEDDED_CONFIG),
        led_count,
        &PINS,
    );
    app.log(
        now,
        inlock_wire::LogLevel::Info,
        format_args!(
            "core {} MHz (pll {}), adc cal {}, reset srs {:02x} {:02x}",
            clocks.core_hz / 1_000_000,
            clocks.pll,
            adc_calibrated,
            reset_srs[0],
            reset_srs[1]
        ),
    );
    match imu_start.answered {
        Some(addr) => app.log(
            now,
            inlock_wire::LogLevel::Info,
            format_args!(
                "imu BNO055 at {addr:#04x}{} after {} ms, configured {}, bus {}",
                if imu_start.tried_other {
                    " (not the configured address)"
                } else {
                    ""
                },
                imu_start.waited_ms,
                imu_start.configured,
                imu_start.bus
            ),
        ),
        None => app.log(
            now,
            inlock_wire::LogLevel::Warn,
            format_args!(
                "imu missing: no BNO055 at 0x28 or 0x29 after {} ms, bus {}",
                imu_start.waited_ms, imu_start.bus
            ),
        ),
    }

    if let Some(previous) = previous_run {
        app.log(
            now,
            inlock_wire::LogLevel::Error,
            format_args!("previous run ended: {previous}"),
        );
    }

    #[cfg(feature = "full")]
    app.log(
        now,
        inlock_wire::LogLevel::Info,
        format_args!(
            "estimator: {} mode (linked: paper, full), watchdog {} ms",
            inlock_fw_logic::hw::mode_name(mode),
            watchdog::TIMEOUT_MS
        ),
    );

    #[cfg(feature = "full")]
    let (mut stack_seen, mut stack_check_us) = (0usize, now);
    let mut rx = [0u8; 64];
    #[cfg(not(feature = "uart-link"))]
    let mut reboot_seen_us = None;
    loop {
        #[cfg(not(feature = "uart-link"))]
        if usb::reboot_due(board.now_us(), &mut reboot_seen_us) {
            usb::enter_bootloader();
        }
        let n = app.link().sink_mut().read(&mut rx);
        if n > 0 {
            let now = board.now_us();
            app.on_rx(&rx[..n], now);
        }
        app.poll(&mut board);
        let now = board.now_us();
        let state = LedState::from_flags(fault, app.health().imu_missing(), app.tracking());
        led.show(state, now / 1000);
        #[cfg(feature = "full")]
        {
            // Once a second (a scan of the painted RAM, ~0.5 ms): log a new stack high-water mark.
            let now = board.now_us();
            if now >= stack_check_us {
                stack_check_us = now + 1_000_000;
                let peak = stack::peak_bytes();
                if peak > stack_seen {
                    stack_seen = peak;
                    app.log(
                        now,
                        inlock_wire::LogLevel::Info,
                        format_args!("stack peak {peak} B of {} B", stack::capacity()),
                    );
                }
            }
        }
    }
}
