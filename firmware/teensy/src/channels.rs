//! The demodulated channels this image samples, fixed when it is built (build.rs reads the
//! embedded configuration): the nine of `pins::ANALOG_THREE_LEDS` when its beacon has three
//! LEDs, the six of `pins::ANALOG` otherwise. One table feeds the ADC scan, the free-running
//! slots, the slot lock and the status frame's dark levels, so they cannot disagree.

use inlock_fw_logic::pins::{ANALOG, ANALOG_CHANNELS};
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

/// Where each of the two-LED board's channels (`pins::ANALOG` order) sits in [`PINS`]: the
/// self-test reports those six whatever the image samples. Matched by ADC input, unique per
/// table (`pins` tests).
const TWO_LED_INDEX: [usize; ANALOG_CHANNELS] = {
    let mut index = [0; ANALOG_CHANNELS];
    let mut a = 0;
    while a < ANALOG_CHANNELS {
        let mut found = false;
        let mut i = 0;
        while i < CHANNELS {
            if PINS[i].adc0_channel == ANALOG[a].adc0_channel {
                index[a] = i;
                found = true;
            }
            i += 1;
        }
        assert!(found, "every two-LED channel is in the sampled table");
        a += 1;
    }
    index
};

/// The two-LED board's six channels of one sample, in `pins::ANALOG` order.
pub fn two_led_channels(raw: &[u16; CHANNELS]) -> [u16; ANALOG_CHANNELS] {
    TWO_LED_INDEX.map(|i| raw[i])
}
