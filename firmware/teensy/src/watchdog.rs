//! The watchdog re-armed after start-up: a hung loop resets the chip after [`TIMEOUT_MS`].
//! Registers: K20 reference manual, chapter "Watchdog Timer (WDOG)".

use mk20d7_pac as pac;

/// Time without a refresh before the chip resets, ms (LPO clock, 1 kHz). The longest legitimate
/// gap is one estimator step plus an IMU read: a few ms in paper mode; start-up waits refresh it
/// explicitly.
#[cfg(not(feature = "full"))]
pub const TIMEOUT_MS: u32 = 250;
/// Full mode (feature `full`): the longest step is the multi-start (re-)acquisition, its
/// iterations bounded (8 starts x 25 Levenberg-Marquardt iterations) and its cost printed by
/// `cargo xtask mcu-bench --mode full`; with a poor model it has come near 250 ms, which would
/// reset the chip. The loop feeds the watchdog before every optical step
/// (`inlock_fw_logic::app::LONG_STEPS`), so one step has the whole timeout: 1 s.
#[cfg(feature = "full")]
pub const TIMEOUT_MS: u32 = 1_000;

const UNLOCK_1: u16 = 0xC520;
const UNLOCK_2: u16 = 0xD928;
const REFRESH_1: u16 = 0xA602;
const REFRESH_2: u16 = 0xB480;

/// STCTRLH: WDOGEN | ALLOWUPDATE | STOPEN | WAITEN, clock = LPO (CLKSRC = 0), bit 8 reserved 1.
const STCTRLH_ARMED: u16 = 0x0001 | 0x0010 | 0x0040 | 0x0080 | 0x0100;

/// Enables the watchdog with [`TIMEOUT_MS`].
pub fn arm(wdog: &pac::Wdog) {
    cortex_m::interrupt::free(|_| {
        // The two unlock writes must be within 20 bus clocks of each other: no interrupt between.
        wdog.unlock().write(|w| unsafe { w.bits(UNLOCK_1) });
        wdog.unlock().write(|w| unsafe { w.bits(UNLOCK_2) });
        cortex_m::asm::nop();
        cortex_m::asm::nop();
        wdog.tovalh()
            .write(|w| unsafe { w.bits((TIMEOUT_MS >> 16) as u16) });
        wdog.tovall()
            .write(|w| unsafe { w.bits(TIMEOUT_MS as u16) });
        wdog.presc().write(|w| unsafe { w.bits(0) }); // PRESC = 0: divide by 1
        wdog.stctrlh().write(|w| unsafe { w.bits(STCTRLH_ARMED) });
    });
}

/// Refreshes the watchdog (the refresh pair must also be back to back).
pub fn feed() {
    // SAFETY: WDOG_REFRESH is write-only and only ever written here and in `arm`.
    let wdog = unsafe { &*pac::Wdog::ptr() };
    cortex_m::interrupt::free(|_| {
        wdog.refresh().write(|w| unsafe { w.bits(REFRESH_1) });
        wdog.refresh().write(|w| unsafe { w.bits(REFRESH_2) });
    });
}
