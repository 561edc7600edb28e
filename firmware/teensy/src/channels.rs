//! The demodulated channels this image samples, fixed when it is built (build.rs reads the
//! embedded configuration): the nine of `pins::ANALOG_THREE_LEDS` when its beacon has three
//! LEDs, the six of `pins::ANALOG` otherwise. One table feeds the ADC scan, the free-running
//! slots, the slot lock, the status frame's dark levels and the self-test's ADC figures, so they
//! cannot disagree.

#[cfg(not(inlock_nine_channels))]
pub use inlock_fw_logic::pins::{ANALOG as PINS, ANALOG_CHANNELS as CHANNELS};
#[cfg(inlock_nine_channels)]
pub use inlock_fw_logic::pins::{ANALOG_THREE_LEDS as PINS, THREE_LED_CHANNELS as CHANNELS};

/// LEDs the channels demodulate (2 or 3).
pub const LEDS: usize = {
    let mut leds = 0;
    let mut i = 0;
    while i < CHANNELS {
        if PINS[i].led + 1 > leds {
            leds = PINS[i].led + 1;
        }
        i += 1;
    }
    leds
};
