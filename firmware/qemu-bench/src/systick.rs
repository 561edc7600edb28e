//! SysTick as the cycle counter of the QEMU benchmarks.
//!
//! Under `-icount shift=0` QEMU advances virtual time 1 ns per instruction and runs the 25 MHz
//! SysTick of `mps2-an386` off that time, so a tick is 40 instructions and the counts are
//! deterministic.

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;

/// SysTick's reload value: its whole 24-bit range, counting down (ARMv7-M Architecture Reference
/// Manual, B3.3 "The system timer, SysTick").
const RELOAD: u32 = 0x00FF_FFFF;

/// Starts SysTick free-running on the processor clock.
pub fn start(syst: &mut SYST) {
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(RELOAD);
    syst.clear_current();
    syst.enable_counter();
}

/// The counter now.
pub fn now() -> u32 {
    SYST::get_current()
}

/// Ticks elapsed from `start` to `end` (a down counter that wraps at 24 bits).
pub fn elapsed(start: u32, end: u32) -> u32 {
    start.wrapping_sub(end) & RELOAD
}
