//! Clock divisors computed from the clock actually running (72 MHz normally, ~21 MHz if the
//! crystal never started), so the link and the I2C bus stay within spec either way.

/// UART baud divisor of the K20: `baud = clock / (16 × (SBR + BRFA/32))` (reference manual, UART
/// "Baud rate generation"; UART0 and UART1 run from the core clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UartDivisor {
    /// 13-bit SBR, split over BDH[4:0] and BDL.
    pub sbr: u16,
    /// 5-bit fine adjust, C4[BRFA], in 1/32 steps.
    pub brfa: u8,
    /// Baud rate these values give, Bd.
    pub actual_baud: u32,
}

/// Divisor closest to `baud` for a module clocked at `clock_hz`; `None` if out of range.
pub fn uart_divisor(clock_hz: u32, baud: u32) -> Option<UartDivisor> {
    if baud == 0 {
        return None;
    }
    // Divisor in 1/32 units: clock × 32 / (16 × baud) = clock × 2 / baud, rounded.
    let div32 = (u64::from(clock_hz) * 2 + u64::from(baud) / 2) / u64::from(baud);
    let sbr = div32 / 32;
    if sbr == 0 || sbr > 0x1FFF {
        return None;
    }
    let brfa = (div32 % 32) as u8;
    let actual_baud = (u64::from(clock_hz) * 2 / div32) as u32;
    Some(UartDivisor {
        sbr: sbr as u16,
        brfa,
        actual_baud,
    })
}

/// SCL divider for each `I2Cx_F[ICR]` value (K20 reference manual, I2C "Divider and hold values").
pub const I2C_SCL_DIVIDER: [u16; 64] = [
    20, 22, 24, 26, 28, 30, 34, 40, 28, 32, 36, 40, 44, 48, 56, 68, //
    48, 56, 64, 72, 80, 88, 104, 128, 80, 96, 112, 128, 144, 160, 192, 240, //
    160, 192, 224, 256, 288, 320, 384, 480, 320, 384, 448, 512, 576, 640, 768, 960, //
    640, 768, 896, 1024, 1152, 1280, 1536, 1920, 1280, 1536, 1792, 2048, 2304, 2560, 3072, 3840,
];

/// The `ICR` giving the fastest SCL not above `max_scl_hz` (MULT = 1), and that SCL in Hz.
pub fn i2c_icr(bus_hz: u32, max_scl_hz: u32) -> (u8, u32) {
    let mut best: Option<(u8, u32)> = None;
    for (icr, &div) in I2C_SCL_DIVIDER.iter().enumerate() {
        let scl = bus_hz / u32::from(div);
        if scl <= max_scl_hz && best.is_none_or(|(_, b)| scl > b) {
            best = Some((icr as u8, scl));
        }
    }
    // Slowest setting if even that is too fast (cannot happen for bus clocks below 150 MHz).
    best.unwrap_or((63, bus_hz / 3840))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uart0_at_72_mhz_hits_460800_within_half_a_percent() {
        let d = uart_divisor(72_000_000, inlock_wire::BAUD_RATE).unwrap();
        // 72e6 / (16 × 460800) = 9.765625 → SBR 9, BRFA round(0.765625 × 32) = 24.5 → 25 (rounded up).
        assert_eq!(d.sbr, 9);
        assert!(d.brfa == 24 || d.brfa == 25);
        let err = (f64::from(d.actual_baud) / 460_800.0 - 1.0).abs();
        // UART receivers tolerate about ±2 %; 0.5 % leaves the host adapter's error room.
        assert!(err < 0.005, "error {err}");
    }

    #[test]
    fn uart_at_the_fll_fallback_clock_is_still_usable() {
        // FEI default ≈ 20.97 MHz: SBR 2, BRFA 27 gives 460 800 within 0.1 %.
        let d = uart_divisor(20_971_520, 460_800).unwrap();
        let err = (f64::from(d.actual_baud) / 460_800.0 - 1.0).abs();
        assert!(err < 0.005, "error {err}");
        assert_eq!(uart_divisor(1_000, 460_800), None);
        assert_eq!(uart_divisor(72_000_000, 0), None);
    }

    #[test]
    fn i2c_never_exceeds_400_khz() {
        let (icr, scl) = i2c_icr(36_000_000, 400_000);
        // 36 MHz / 96 = 375 kHz (ICR 0x19); the next faster divider, 80, would give 450 kHz.
        assert_eq!((icr, scl), (0x19, 375_000));
        for bus in [20_971_520u32, 24_000_000, 36_000_000, 48_000_000] {
            let (icr, scl) = i2c_icr(bus, 400_000);
            assert!(scl <= 400_000);
            assert_eq!(bus / u32::from(I2C_SCL_DIVIDER[icr as usize]), scl);
        }
    }
}
