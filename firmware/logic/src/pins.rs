//! The Teensy 3.2 pin map, in one place: which demodulated signal goes to which pin, and which
//! ADC input that pin is. The README's wiring table is this table.
//!
//! Teensy 3.2 analog pins and their MK20DX256 ADC0 inputs (K20 Sub-Family Reference Manual,
//! K20P64M72SF1RM, chapter "Analog-to-Digital Converter (ADC)", "ADC0 Channel Assignment" table;
//! the pin-to-port mapping from PJRC's Teensy 3.2 pinout card). The `b` inputs (SE4b..SE7b) need
//! `ADC0_CFG2[MUXSEL] = 1`; MUXSEL selects between the a and b pads of channels 4..7 only, so one
//! setting serves every table here. Pins 18/19 (A4/A5) are avoided: they carry I2C0 for the
//! BNO055.
//!
//! Two tables: [`ANALOG`], the six channels of the two-LED board (5 and 17 kHz demodulators per
//! photodiode), and [`ANALOG_THREE_LEDS`], the nine of the three-LED beacon's board (a third,
//! 11 kHz demodulator per photodiode on A8, A9 and the dedicated analog pad A10).

/// One analog channel of the demodulation board.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AnalogPin {
    /// Photodiode, 0 = A, 1 = B, 2 = C.
    pub pd: usize,
    /// LED (demodulator frequency), 0 = LED1 (5 kHz), 1 = LED2 (17 kHz), 2 = LED3 (11 kHz).
    pub led: usize,
    /// Teensy pin number as printed on the board.
    pub teensy_pin: u8,
    /// Arduino name of the pin.
    pub name: &'static str,
    /// Port pin of the MK20DX256.
    pub port_pin: &'static str,
    /// `ADC0_SC1A[ADCH]` value selecting this input.
    pub adc0_channel: u8,
}

/// Number of demodulated channels sampled (three photodiodes × two LEDs).
pub const ANALOG_CHANNELS: usize = 6;

/// The six demodulated channels, in sampling order; index `pd * 2 + led`.
pub const ANALOG: [AnalogPin; ANALOG_CHANNELS] = [
    AnalogPin {
        pd: 0,
        led: 0,
        teensy_pin: 14,
        name: "A0",
        port_pin: "PTD1",
        adc0_channel: 5,
    },
    AnalogPin {
        pd: 0,
        led: 1,
        teensy_pin: 15,
        name: "A1",
        port_pin: "PTC0",
        adc0_channel: 14,
    },
    AnalogPin {
        pd: 1,
        led: 0,
        teensy_pin: 16,
        name: "A2",
        port_pin: "PTB0",
        adc0_channel: 8,
    },
    AnalogPin {
        pd: 1,
        led: 1,
        teensy_pin: 17,
        name: "A3",
        port_pin: "PTB1",
        adc0_channel: 9,
    },
    AnalogPin {
        pd: 2,
        led: 0,
        teensy_pin: 20,
        name: "A6",
        port_pin: "PTD5",
        adc0_channel: 6,
    },
    AnalogPin {
        pd: 2,
        led: 1,
        teensy_pin: 21,
        name: "A7",
        port_pin: "PTD6",
        adc0_channel: 7,
    },
];

/// Number of demodulated channels of the three-LED board (three photodiodes × three LEDs).
pub const THREE_LED_CHANNELS: usize = 9;

/// The nine demodulated channels of the three-LED board, in sampling order; index `pd * 3 + led`.
/// The first two LEDs of each photodiode keep their two-LED pins; LED3 (11 kHz) takes A8 (pin 22,
/// PTC1, ADC0_SE15), A9 (pin 23, PTC2, ADC0_SE4b) and A10 (the dedicated pad ADC0_DP0, channel 0
/// single-ended; Teensyduino numbers it 34). Pins 22/23 are then no PWM outputs: the receiver
/// needs none.
pub const ANALOG_THREE_LEDS: [AnalogPin; THREE_LED_CHANNELS] = [
    ANALOG[0],
    ANALOG[1],
    AnalogPin {
        pd: 0,
        led: 2,
        teensy_pin: 22,
        name: "A8",
        port_pin: "PTC1",
        adc0_channel: 15,
    },
    ANALOG[2],
    ANALOG[3],
    AnalogPin {
        pd: 1,
        led: 2,
        teensy_pin: 23,
        name: "A9",
        port_pin: "PTC2",
        adc0_channel: 4,
    },
    ANALOG[4],
    ANALOG[5],
    AnalogPin {
        pd: 2,
        led: 2,
        teensy_pin: 34,
        name: "A10",
        port_pin: "ADC0_DP0",
        adc0_channel: 0,
    },
];

/// BNO055 on I2C0: SDA on Teensy pin 18 (PTB3, ALT2), SCL on pin 19 (PTB2, ALT2); 3.3 V, external
/// pull-ups (most BNO055 breakouts carry 10 kΩ), address 0x28 (ADR pin low).
pub const I2C0_SDA_PIN: u8 = 18;
/// See [`I2C0_SDA_PIN`].
pub const I2C0_SCL_PIN: u8 = 19;
/// The BNO055's address the firmware tries first (0x28, ADR low; `Address::AdrHigh` for a board
/// with ADR high); if it stays silent through the chip's power-on time the other address is
/// tried once, and the start-up log and `inlock selftest` say which one answered.
pub const BNO055_ADDRESS: crate::bno055::Address = crate::bno055::Address::AdrLow;
/// The on-board LED (PTC5), the heartbeat (`heartbeat`).
pub const LED_PIN: u8 = 13;
/// Host link on UART0: RX on Teensy pin 0 (PTB16, ALT3), TX on pin 1 (PTB17, ALT3), 3.3 V levels.
pub const UART0_RX_PIN: u8 = 0;
/// See [`UART0_RX_PIN`].
pub const UART0_TX_PIN: u8 = 1;

/// ADC reference (VREFH = 3.3 V supply of the Teensy), V.
pub const ADC_VREF_V: f32 = 3.3;
/// ADC resolution used (12-bit single-ended), counts at full scale + 1.
pub const ADC_COUNTS: u32 = 4096;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_photodiode_and_led_has_exactly_one_pin() {
        for pd in 0..3 {
            for led in 0..2 {
                let n = ANALOG.iter().filter(|p| p.pd == pd && p.led == led).count();
                assert_eq!(n, 1, "pd {pd} led {led}");
                assert_eq!(ANALOG[pd * 2 + led].pd, pd);
                assert_eq!(ANALOG[pd * 2 + led].led, led);
            }
        }
    }

    #[test]
    fn the_three_led_table_has_one_pin_per_photodiode_and_led() {
        for pd in 0..3 {
            for led in 0..3 {
                let p = ANALOG_THREE_LEDS[pd * 3 + led];
                assert_eq!((p.pd, p.led), (pd, led));
                let n = ANALOG_THREE_LEDS
                    .iter()
                    .filter(|q| q.pd == pd && q.led == led)
                    .count();
                assert_eq!(n, 1, "pd {pd} led {led}");
            }
        }
        // The two-LED channels keep their pins.
        for p in &ANALOG {
            assert!(ANALOG_THREE_LEDS.contains(p), "{}", p.name);
        }
    }

    #[test]
    fn analog_pins_do_not_collide_with_i2c_or_uart() {
        let taken = [
            I2C0_SDA_PIN,
            I2C0_SCL_PIN,
            UART0_RX_PIN,
            UART0_TX_PIN,
            LED_PIN,
        ];
        for table in [&ANALOG[..], &ANALOG_THREE_LEDS[..]] {
            for (i, p) in table.iter().enumerate() {
                assert!(
                    !taken.contains(&p.teensy_pin),
                    "{} is used by I2C/UART/LED",
                    p.name
                );
                assert!(table[i + 1..].iter().all(|q| q.teensy_pin != p.teensy_pin));
                assert!(
                    table[i + 1..]
                        .iter()
                        .all(|q| q.adc0_channel != p.adc0_channel)
                );
                // ADC0 single-ended inputs are 0..=23 (ADCH is 5 bits, 31 = disabled).
                assert!(p.adc0_channel <= 23);
            }
        }
    }
}
