//! The optical slot schedule, shared by the firmware, its build script and the host (which
//! configures full mode for it): the LEDs are time-multiplexed, each lit for one [`SLOT_US`]
//! slot in turn. The device stamps every LED's slot end in its optical messages
//! (`slot_end_us`), and full mode takes each LED's time from those
//! (`inlock_core::Estimator::push_optical_stamped`); the fixed offsets below are the fallback
//! for frames without slot ends, for the paper's frame of [`SLOTS_PER_FRAME`] slots stamped at
//! the end of its last (the beacon firmware adds a dark slot, which moves the frame's stamp but
//! not the stamped slot ends).

/// Length of one LED slot, µs.
pub const SLOT_US: u64 = 15_000;

/// Slots per optical frame (one per LED; the firmware drives two).
pub const SLOTS_PER_FRAME: u8 = 2;

/// The LED measurement times relative to the frame time under this schedule, s: each LED is
/// measured at the middle of its slot, -22.5 ms and -7.5 ms. What
/// `inlock_core::full::FullConfig::led_time_offset_s` must be for the device.
#[cfg(feature = "core")]
pub fn led_time_offsets_s() -> [f32; inlock_core::MAX_LEDS] {
    let mut slot_end_us = [0u64; inlock_core::MAX_LEDS];
    for (i, end) in slot_end_us
        .iter_mut()
        .enumerate()
        .take(usize::from(SLOTS_PER_FRAME))
    {
        *end = (i as u64 + 1) * SLOT_US;
    }
    let frame_end_us = u64::from(SLOTS_PER_FRAME) * SLOT_US;
    inlock_core::full::config::led_time_offsets(frame_end_us, slot_end_us, SLOTS_PER_FRAME)
}

#[cfg(all(test, feature = "core"))]
mod tests {
    use super::*;

    #[test]
    fn each_led_is_measured_at_the_middle_of_its_slot() {
        let o = led_time_offsets_s();
        // f32 seconds resolve ~2 ns near 22.5 ms; 0.1 µs allows the roundings and is still
        // 75,000 times finer than the half slot that would mean a slot edge, not its middle.
        assert!((o[0] + 0.0225).abs() < 1e-7, "{o:?}");
        assert!((o[1] + 0.0075).abs() < 1e-7, "{o:?}");
        assert_eq!(o[2..], [0.0; inlock_core::MAX_LEDS - 2]);
    }
}
