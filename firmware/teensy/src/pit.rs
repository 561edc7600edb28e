//! Periodic Interrupt Timer: channel 0 paces the ADC at [`SAMPLE_RATE_HZ`], channel 1 runs free as
//! the microsecond clock (down-counting at the bus clock, extended to 64 bits by
//! `inlock_fw_logic::time::TickExtender`). K20 reference manual, chapter "Periodic Interrupt
//! Timer (PIT)".

use inlock_fw_logic::app::SAMPLE_RATE_HZ;
use inlock_fw_logic::time::TickExtender;
use mk20d7_pac as pac;

const SCGC6_PIT: u32 = 1 << 23;
const TCTRL_TEN: u32 = 1 << 0;
const TCTRL_TIE: u32 = 1 << 1;

/// Enables the PIT and starts the free-running clock (channel 1). The sample tick (channel 0) is
/// loaded but only starts with [`start_sampling`].
pub fn init(pit: &pac::Pit, sim: &pac::Sim, bus_hz: u32) {
    sim.scgc6()
        .modify(|r, w| unsafe { w.bits(r.bits() | SCGC6_PIT) });
    pit.mcr().write(|w| unsafe { w.bits(0) }); // MDIS = 0: timers on; FRZ = 0
    pit.ldval(1).write(|w| unsafe { w.bits(u32::MAX) });
    pit.tctrl(1).write(|w| unsafe { w.bits(TCTRL_TEN) });
    pit.ldval(0)
        .write(|w| unsafe { w.bits(bus_hz / SAMPLE_RATE_HZ - 1) });
}

/// Starts the sample tick with its interrupt.
pub fn start_sampling(pit: &pac::Pit) {
    pit.tflg(0).write(|w| unsafe { w.bits(1) });
    pit.tctrl(0)
        .write(|w| unsafe { w.bits(TCTRL_TEN | TCTRL_TIE) });
}

/// Acknowledges the sample tick (TIF is write-1-to-clear).
pub fn ack_sample_tick() {
    // SAFETY: TFLG0 is only written here, from the PIT0 interrupt, and in `start_sampling` before
    // that interrupt is enabled.
    let pit = unsafe { &*pac::Pit::ptr() };
    pit.tflg(0).write(|w| unsafe { w.bits(1) });
}

/// Raw value of the free-running counter (counts down at the bus clock).
pub fn counter() -> u32 {
    // SAFETY: reading CVAL1 has no side effect.
    unsafe { &*pac::Pit::ptr() }.cval(1).read().bits()
}

/// The main loop's microsecond clock.
#[derive(Debug)]
pub struct Monotonic {
    ext: TickExtender,
}

impl Monotonic {
    /// Starts counting from now.
    pub fn new(bus_hz: u32) -> Self {
        Monotonic {
            ext: TickExtender::new(counter(), bus_hz / 1_000_000),
        }
    }

    /// Microseconds since [`Monotonic::new`]; must be called at least every 119 s (it is, every
    /// loop iteration).
    pub fn now_us(&mut self) -> u64 {
        self.ext.update(counter())
    }
}

/// Busy-wait delay on the free-running counter, refreshing the watchdog (used while the BNO055
/// boots, 650 ms).
#[derive(Debug)]
pub struct Delay {
    ticks_per_us: u32,
}

impl Delay {
    /// A delay for a PIT at `bus_hz`.
    pub fn new(bus_hz: u32) -> Self {
        Delay {
            ticks_per_us: (bus_hz / 1_000_000).max(1),
        }
    }
}

impl embedded_hal::delay::DelayNs for Delay {
    fn delay_ns(&mut self, ns: u32) {
        // Whole microseconds, rounded up, in chunks well inside the counter's period.
        let mut us = ns.div_ceil(1000);
        while us > 0 {
            let chunk = us.min(10_000);
            let ticks = chunk * self.ticks_per_us;
            let start = counter();
            while start.wrapping_sub(counter()) < ticks {}
            crate::watchdog::feed();
            us -= chunk;
        }
    }
}
