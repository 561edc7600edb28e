//! ADC0 reading the demodulated channels of [`crate::channels::PINS`] (six, or nine for the
//! three-LED beacon), 12-bit, single-ended, 0–3.3 V. K20 reference manual, chapter "Analog-to-Digital Converter (ADC)".
//! Analog pins need no PORT set-up: their pin-mux reset state (MUX = 0) is the analog function.

use crate::channels::{CHANNELS, PINS};
use inlock_fw_logic::adc_timing::{self, CFG2_MUXSEL_B};
use mk20d7_pac as pac;

const SCGC6_ADC0: u32 = 1 << 27;
const SC1_COCO: u32 = 1 << 7;
const SC3_CAL: u32 = 1 << 7;
const SC3_CALF: u32 = 1 << 6;
const SC3_AVGE: u32 = 1 << 2;
/// CFG1 / CFG2 for conversions: `adc_timing::RUN` (18 MHz ADCK with ADHSC = 1, long sample
/// time; its module doc cites the datasheet limits and the conversion-time formula, its tests
/// print the schedule's margin).
const CFG1_RUN: u32 = adc_timing::RUN.cfg1();
/// See [`CFG1_RUN`].
const CFG2_RUN: u32 = adc_timing::RUN.cfg2();
/// CFG1 for calibration: ADIV = 3 (÷8), ADICLK = 1 (bus ÷ 2): 2.25 MHz, under the 4 MHz the
/// calibration wants.
const CFG1_CAL: u32 = (3 << 5) | (1 << 2) | 1;

/// Conversion-complete polls before a channel is given up (a conversion takes
/// `adc_timing::RUN.conversion_ns()`, under 3 µs; a poll is several core cycles at 72 MHz).
const POLLS: u32 = 2_000;

/// The analog front end's channels.
#[derive(Debug)]
pub struct Adc {
    adc: pac::Adc0,
    /// Conversions that timed out (reported as 0 counts).
    pub timeouts: u32,
    /// The self-calibration succeeded.
    pub calibrated: bool,
}

impl Adc {
    /// Clocks, calibrates and configures ADC0.
    pub fn new(adc: pac::Adc0, sim: &pac::Sim) -> Self {
        sim.scgc6()
            .modify(|r, w| unsafe { w.bits(r.bits() | SCGC6_ADC0) });
        adc.cfg1().write(|w| unsafe { w.bits(CFG1_CAL) });
        adc.cfg2().write(|w| unsafe { w.bits(CFG2_MUXSEL_B) });
        adc.sc2().write(|w| unsafe { w.bits(0) }); // software trigger, VREFH/VREFL
        // Self-calibration with 32-sample averaging (AVGS = 3), then the plus/minus gains from
        // the calibration results (reference manual, "Calibration function").
        adc.sc3()
            .write(|w| unsafe { w.bits(SC3_CAL | SC3_AVGE | 3) });
        let mut done = false;
        for _ in 0..2_000_000 {
            if adc.sc3().read().bits() & SC3_CAL == 0 {
                done = true;
                break;
            }
        }
        let calibrated = done && adc.sc3().read().bits() & SC3_CALF == 0;
        if calibrated {
            let plus = adc.clp0().read().bits()
                + adc.clp1().read().bits()
                + adc.clp2().read().bits()
                + adc.clp3().read().bits()
                + adc.clp4().read().bits()
                + adc.clps().read().bits();
            adc.pg().write(|w| unsafe { w.bits((plus / 2) | 0x8000) });
            let minus = adc.clm0().read().bits()
                + adc.clm1().read().bits()
                + adc.clm2().read().bits()
                + adc.clm3().read().bits()
                + adc.clm4().read().bits()
                + adc.clms().read().bits();
            adc.mg().write(|w| unsafe { w.bits((minus / 2) | 0x8000) });
        }
        adc.sc3().write(|w| unsafe { w.bits(0) }); // single conversions, no hardware averaging
        adc.cfg1().write(|w| unsafe { w.bits(CFG1_RUN) });
        adc.cfg2().write(|w| unsafe { w.bits(CFG2_RUN) });
        Adc {
            adc,
            timeouts: 0,
            calibrated,
        }
    }

    /// Converts the channels in [`PINS`] order, raw counts 0..=4095 (back to back: nine
    /// conversions fit the 250 µs sample period with the margin `adc_timing`'s test prints).
    pub fn sample(&mut self) -> [u16; CHANNELS] {
        let mut out = [0u16; CHANNELS];
        for (slot, pin) in out.iter_mut().zip(PINS.iter()) {
            // Writing SC1A starts a conversion of the selected input (AIEN = 0, DIFF = 0).
            self.adc
                .sc1(0)
                .write(|w| unsafe { w.bits(u32::from(pin.adc0_channel)) });
            let mut ok = false;
            for _ in 0..POLLS {
                if self.adc.sc1(0).read().bits() & SC1_COCO != 0 {
                    ok = true;
                    break;
                }
            }
            if ok {
                *slot = (self.adc.r(0).read().bits() & 0x0FFF) as u16;
            } else {
                self.timeouts = self.timeouts.wrapping_add(1);
            }
        }
        out
    }
}
