//! ADC0's clock and sample-time settings, their register values and the conversion time they
//! give, so that the schedule's budget is computed from the settings the firmware writes.
//!
//! Sources:
//! - K20 reference manual (K20P64M72SF1RM), chapter "Analog-to-Digital Converter (ADC)":
//!   register descriptions of ADCx_CFG1 (ADLPC, ADIV, ADLSMP, MODE, ADICLK) and ADCx_CFG2
//!   (MUXSEL, ADACKEN, ADHSC, ADLSTS), and section "Sample time and total conversion time":
//!   `ConversionTime = SFCAdder + AverageNum × (BCT + LSTAdder + HSCAdder)` with its tables of
//!   the single/first-conversion adder, base conversion time, long-sample adder and high-speed
//!   adder.
//! - K20 datasheet (K20P64M72SF1), section "16-bit ADC operating conditions": fADCK of at most
//!   18 MHz in the 12-bit mode (13-bit and below), and the footnote that the maximum conversion
//!   clock needs ADHSC = 1 (and ADLPC = 0); the source-impedance limit (RAS) is specified with
//!   the long sample time, so the firmware samples long.

/// One ADC0 set-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AdcTiming {
    /// Bus clock feeding ADICLK = 0, Hz.
    pub bus_hz: u32,
    /// CFG1[ADICLK]: 0 = bus clock, 1 = bus clock / 2 (2 = ALTCLK, 3 = ADACK are not modelled).
    pub adiclk: u8,
    /// CFG1[ADIV]: the input clock divided by 2^ADIV.
    pub adiv: u8,
    /// CFG1[ADLSMP]: long sample time.
    pub adlsmp: bool,
    /// CFG2[ADLSTS]: with ADLSMP, 0 = +20, 1 = +12, 2 = +6, 3 = +2 ADCK cycles of sampling.
    pub adlsts: u8,
    /// CFG2[ADHSC]: high-speed conversion sequence (+2 ADCK cycles per conversion).
    pub adhsc: bool,
}

/// CFG1[MODE] = 1: 12-bit single-ended conversions (the only mode the firmware uses).
const CFG1_MODE_12BIT: u32 = 1 << 2;
/// CFG2[MUXSEL] = 1: the `b` inputs (SE4b–SE7b, used by A0, A6, A7; see `pins`).
pub const CFG2_MUXSEL_B: u32 = 1 << 4;
/// Datasheet maximum of fADCK in the 12-bit mode, Hz.
pub const FADCK_MAX_HZ: u32 = 18_000_000;
/// Base conversion time (BCT) of a 12-bit single-ended conversion, ADCK cycles.
const BCT_12BIT_SE: u32 = 20;
/// Single or first conversion adder with a bus-derived clock (ADICLK = 0x), ADCK cycles, for
/// ADLSMP = 1 and = 0; plus [`SFC_BUS_CYCLES`] bus cycles either way.
const SFC_ADCK_LONG: u32 = 3;
/// See [`SFC_ADCK_LONG`].
const SFC_ADCK_SHORT: u32 = 5;
/// Bus cycles of the single or first conversion adder.
const SFC_BUS_CYCLES: u32 = 5;
/// High-speed conversion adder with ADHSC = 1, ADCK cycles.
const HSC_ADCK: u32 = 2;

/// The set-up the firmware converts with: bus / 2 = 18 MHz at the 36 MHz bus (the datasheet
/// maximum, so ADHSC = 1), the longest sample time (ADLSMP = 1, ADLSTS = 0: 24 ADCK cycles of
/// sampling, 1.3 µs), single conversions without hardware averaging.
pub const RUN: AdcTiming = AdcTiming {
    bus_hz: 36_000_000,
    adiclk: 0,
    adiv: 1,
    adlsmp: true,
    adlsts: 0,
    adhsc: true,
};

/// Why a set-up is out of the datasheet's conditions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimingError {
    /// fADCK above [`FADCK_MAX_HZ`].
    ClockTooFast,
    /// fADCK at the maximum without ADHSC = 1.
    MaxClockNeedsAdhsc,
    /// Short sample time: only specified for a low source impedance.
    ShortSample,
    /// A field value the model does not cover.
    Unmodelled,
}

impl AdcTiming {
    /// The conversion clock, Hz.
    pub const fn fadck_hz(&self) -> u32 {
        let input = if self.adiclk == 1 {
            self.bus_hz / 2
        } else {
            self.bus_hz
        };
        input >> self.adiv
    }

    /// CFG1 value (ADLPC = 0, MODE = 12-bit).
    pub const fn cfg1(&self) -> u32 {
        ((self.adiv as u32 & 0b11) << 5)
            | ((self.adlsmp as u32) << 4)
            | CFG1_MODE_12BIT
            | (self.adiclk as u32 & 0b11)
    }

    /// CFG2 value (MUXSEL = b inputs, ADACKEN = 0).
    pub const fn cfg2(&self) -> u32 {
        CFG2_MUXSEL_B | ((self.adhsc as u32) << 2) | (self.adlsts as u32 & 0b11)
    }

    /// Sample-time adder (LSTAdder), ADCK cycles.
    pub const fn lst_adder(&self) -> u32 {
        if !self.adlsmp {
            return 0;
        }
        match self.adlsts {
            0 => 20,
            1 => 12,
            2 => 6,
            _ => 2,
        }
    }

    /// One single conversion (AverageNum = 1), in ADCK cycles and bus cycles.
    pub const fn conversion_cycles(&self) -> (u32, u32) {
        let sfc = if self.adlsmp {
            SFC_ADCK_LONG
        } else {
            SFC_ADCK_SHORT
        };
        let hsc = if self.adhsc { HSC_ADCK } else { 0 };
        (sfc + BCT_12BIT_SE + self.lst_adder() + hsc, SFC_BUS_CYCLES)
    }

    /// One single conversion, ns (rounded up).
    pub const fn conversion_ns(&self) -> u32 {
        let (adck, bus) = self.conversion_cycles();
        let ps = adck as u64 * 1_000_000_000_000 / self.fadck_hz() as u64
            + bus as u64 * 1_000_000_000_000 / self.bus_hz as u64;
        ps.div_ceil(1000) as u32
    }

    /// Checks the set-up against the datasheet's operating conditions.
    pub const fn validate(&self) -> Result<(), TimingError> {
        if self.adiclk > 1 || self.adiv > 3 || self.adlsts > 3 {
            return Err(TimingError::Unmodelled);
        }
        let f = self.fadck_hz();
        if f > FADCK_MAX_HZ {
            return Err(TimingError::ClockTooFast);
        }
        if f == FADCK_MAX_HZ && !self.adhsc {
            return Err(TimingError::MaxClockNeedsAdhsc);
        }
        if !self.adlsmp {
            return Err(TimingError::ShortSample);
        }
        Ok(())
    }
}

// The image refuses to build with a set-up outside the datasheet's conditions.
const _: () = assert!(RUN.validate().is_ok());

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::SAMPLE_RATE_HZ;
    use crate::pins::{ANALOG_CHANNELS, THREE_LED_CHANNELS};

    /// The set-up before ADHSC and the long sample time: 18 MHz, ADHSC = 0, short sample.
    const FORMER: AdcTiming = AdcTiming {
        bus_hz: 36_000_000,
        adiclk: 0,
        adiv: 1,
        adlsmp: false,
        adlsts: 0,
        adhsc: false,
    };

    #[test]
    fn register_values_match_the_fields() {
        // ADIV = 1 (bits 6..5), ADLSMP (bit 4), MODE = 1 (bits 3..2), ADICLK = 0.
        assert_eq!(RUN.cfg1(), 0b0011_0100);
        // MUXSEL (bit 4), ADHSC (bit 2), ADLSTS = 0.
        assert_eq!(RUN.cfg2(), 0b0001_0100);
        // The former CFG1 (ADIV = 1, MODE = 1, short sample) is what FORMER encodes.
        assert_eq!(FORMER.cfg1(), (1 << 5) | (1 << 2));
        assert_eq!(RUN.fadck_hz(), 18_000_000);
    }

    #[test]
    fn the_former_setup_is_outside_the_datasheet_the_new_one_inside() {
        assert_eq!(FORMER.validate(), Err(TimingError::MaxClockNeedsAdhsc));
        let adhsc_only = AdcTiming {
            adhsc: true,
            ..FORMER
        };
        assert_eq!(adhsc_only.validate(), Err(TimingError::ShortSample));
        assert_eq!(RUN.validate(), Ok(()));
        let too_fast = AdcTiming { adiv: 0, ..RUN };
        assert_eq!(too_fast.validate(), Err(TimingError::ClockTooFast));
    }

    #[test]
    fn conversion_time_follows_the_manual_formula() {
        // SFC 3 + BCT 20 + LST 20 + HSC 2 = 45 ADCK cycles at 18 MHz (2500 ns) + 5 bus cycles
        // at 36 MHz (138.9 ns).
        assert_eq!(RUN.conversion_cycles(), (45, 5));
        assert_eq!(RUN.conversion_ns(), 2639);
        // Former: SFC 5 + BCT 20 = 25 ADCK (1388.9 ns) + 138.9 ns.
        assert_eq!(FORMER.conversion_cycles(), (25, 5));
        assert_eq!(FORMER.conversion_ns(), 1528);
    }

    #[test]
    fn six_and_nine_channels_at_4_khz_fit_the_sample_period() {
        // The PIT0 interrupt converts the channels back to back once per sample period: six for
        // the two-LED board, nine for the three-LED beacon's (`pins::ANALOG_THREE_LEDS`). The
        // rest of the period is the main loop's (and the interrupt's own work, which
        // `cargo xtask mcu-bench --lock` measures: this is the ADC's share only).
        let period_ns = 1_000_000_000 / SAMPLE_RATE_HZ;
        for channels in [ANALOG_CHANNELS, THREE_LED_CHANNELS] {
            let busy_ns = channels as u32 * RUN.conversion_ns();
            let margin = period_ns - busy_ns;
            println!(
                "ADC: {} ns per conversion, {} ch x {} Hz: {} ns of every {} ns period \
                 ({:.1} %), margin {} ns",
                RUN.conversion_ns(),
                channels,
                SAMPLE_RATE_HZ,
                busy_ns,
                period_ns,
                100.0 * busy_ns as f64 / period_ns as f64,
                margin
            );
            // Fits with the main loop keeping at least 80 % of the CPU between ticks (the
            // interrupt busy-waits on COCO for the whole conversion time).
            assert!(
                busy_ns * 5 <= period_ns,
                "{channels} ch: {busy_ns} ns of {period_ns} ns"
            );
        }
    }
}
