//! The self-test's ADC figures: each channel's mean (the dark level when the beacon is off) and
//! noise (standard deviation) over a burst of raw samples, reported in 1/16 count
//! (`inlock_wire::SelftestReport`). The sample interrupt feeds [`ChannelStats`] every channel the
//! image scans (six or nine) while a self-test is collecting; [`ChannelStats::fill_report`] puts
//! each at its report index. Everything else in the report is read by the board.

use crate::pins::{ADC_COUNTS, AnalogPin};
use inlock_wire::{SELFTEST_ADC_CHANNELS, SelftestReport};

/// Samples per channel a self-test collects: 32 ms at 4 kHz, so that the main loop's wait for
/// them (plus the image hash) stays inside the paper image's 4-slot (60 ms) queue.
pub const SAMPLES: u32 = 128;

/// Largest raw count the ADC delivers (12-bit conversions).
const RAW_MAX: u64 = ADC_COUNTS as u64 - 1;
// The sums of squares fit a u32: the main loop copies the sums out of the sample interrupt's
// hands inside a critical section, which the sample tick's jitter bound counts, so they are
// kept as small as the samples allow.
const _: () = assert!(SAMPLES as u64 * RAW_MAX * RAW_MAX <= u32::MAX as u64);

/// Running sums of raw counts per channel, for `N` channels in the image's sampling order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelStats<const N: usize> {
    sum: [u32; N],
    sum_sq: [u32; N],
    n: u32,
}

impl<const N: usize> Default for ChannelStats<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> ChannelStats<N> {
    /// No samples yet.
    pub const fn new() -> Self {
        ChannelStats {
            sum: [0; N],
            sum_sq: [0; N],
            n: 0,
        }
    }

    /// Adds one sample of every channel (until [`SAMPLES`] are in).
    pub fn push(&mut self, raw: &[u16; N]) {
        if self.done() {
            return;
        }
        for (ch, &v) in raw.iter().enumerate() {
            // Saturating: a count above 12 bits (none comes) could not wrap the sums.
            let v = u32::from(v);
            self.sum[ch] = self.sum[ch].saturating_add(v);
            self.sum_sq[ch] = self.sum_sq[ch].saturating_add(v.saturating_mul(v));
        }
        self.n += 1;
    }

    /// True once [`SAMPLES`] samples are in.
    pub fn done(&self) -> bool {
        self.n >= SAMPLES
    }

    /// Samples taken.
    pub fn samples(&self) -> u32 {
        self.n
    }

    /// Mean per channel in 1/16 count, rounded to nearest (0 without samples).
    pub fn mean_x16(&self) -> [u16; N] {
        let mut out = [0; N];
        if self.n == 0 {
            return out;
        }
        let n = u64::from(self.n);
        for (o, &s) in out.iter_mut().zip(&self.sum) {
            *o = ((u64::from(s) * 16 + n / 2) / n).min(u64::from(u16::MAX)) as u16;
        }
        out
    }

    /// Population standard deviation per channel in 1/16 count, from the exact integer
    /// variance `(n Σv² − (Σv)²) / n²` (no rounding before the square root).
    pub fn noise_x16(&self) -> [u16; N] {
        let mut out = [0; N];
        if self.n == 0 {
            return out;
        }
        let n = u64::from(self.n);
        for ((o, &sum), &sum_sq) in out.iter_mut().zip(&self.sum).zip(&self.sum_sq) {
            let s = u64::from(sum);
            // n Σv² ≥ (Σv)² (Cauchy–Schwarz; saturated sums aside, hence the saturating
            // subtraction); both below 2^40 for SAMPLES of 12 bits.
            let num = (n * u64::from(sum_sq)).saturating_sub(s * s);
            // σ·16 = sqrt(256 · num) / n.
            *o = (isqrt(256 * num) / n).min(u64::from(u16::MAX)) as u16;
        }
        out
    }

    /// Writes the ADC part of `report`: the channels `pins` names (the table the samples were
    /// pushed in, `pins::ANALOG` or `pins::ANALOG_THREE_LEDS`) each at its report index
    /// `pd * 3 + led`, the others 0, the LED count they demodulate and the samples taken.
    pub fn fill_report(&self, pins: &[AnalogPin; N], report: &mut SelftestReport) {
        let (mean, noise) = (self.mean_x16(), self.noise_x16());
        report.adc_mean_x16 = [0; SELFTEST_ADC_CHANNELS];
        report.adc_noise_x16 = [0; SELFTEST_ADC_CHANNELS];
        let mut leds = 0;
        for ((pin, m), n) in pins.iter().zip(mean).zip(noise) {
            // Out of range only for a table the `tests` below reject: skipped, never a panic.
            if let Some(i) = report_index(pin) {
                report.adc_mean_x16[i] = m;
                report.adc_noise_x16[i] = n;
                leds = leds.max(pin.led + 1);
            }
        }
        report.adc_led_count = leds as u8;
        report.adc_samples = self.n.min(u32::from(u16::MAX)) as u16;
    }
}

/// Where `pin`'s figures go in a `SelftestReport` (`Optical`'s channel order), if anywhere.
fn report_index(pin: &AnalogPin) -> Option<usize> {
    (pin.pd < 3 && pin.led < 3).then_some(pin.pd * 3 + pin.led)
}

/// Floor of the square root (integer Newton iteration; no float on the M4 without FPU).
fn isqrt(v: u64) -> u64 {
    if v < 2 {
        return v;
    }
    let mut x = v;
    let mut y = x.div_ceil(2);
    while y < x {
        x = y;
        y = (x + v / x) / 2;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pins::{ANALOG, ANALOG_CHANNELS, ANALOG_THREE_LEDS, THREE_LED_CHANNELS};

    #[test]
    fn constant_channels_have_their_level_and_no_noise() {
        let mut s = ChannelStats::new();
        for _ in 0..SAMPLES + 10 {
            s.push(&[0, 1, 100, 2048, 4095, 7]);
        }
        assert!(s.done());
        assert_eq!(s.samples(), SAMPLES, "stops at SAMPLES");
        assert_eq!(s.mean_x16(), [0, 16, 1600, 32768, 65520, 112]);
        assert_eq!(s.noise_x16(), [0; ANALOG_CHANNELS]);
    }

    #[test]
    fn a_square_wave_has_half_its_swing_as_noise() {
        // Alternating 1000 / 1010: mean 1005, σ exactly 5 counts (population).
        let mut s = ChannelStats::new();
        for i in 0..SAMPLES {
            let v = if i % 2 == 0 { 1000 } else { 1010 };
            s.push(&[v; ANALOG_CHANNELS]);
        }
        assert_eq!(s.mean_x16(), [1005 * 16; ANALOG_CHANNELS]);
        assert_eq!(s.noise_x16(), [5 * 16; ANALOG_CHANNELS]);
    }

    #[test]
    fn noise_matches_a_float_reference_on_dithered_data() {
        let mut s = ChannelStats::new();
        let mut x: u32 = 12345;
        let mut vals = vec![];
        for _ in 0..SAMPLES {
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
            let v = 2000 + ((x >> 16) % 9) as u16; // 2000..=2008
            vals.push(f64::from(v));
            s.push(&[v; ANALOG_CHANNELS]);
        }
        let n = vals.len() as f64;
        let mean = vals.iter().sum::<f64>() / n;
        let sd = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        // Integer floor of σ·16: within one 1/16 count of the float value, never above it.
        let got = f64::from(s.noise_x16()[0]);
        assert!(
            got <= sd * 16.0 + 1e-9 && got > sd * 16.0 - 1.0,
            "{got} vs {}",
            sd * 16.0
        );
        assert!((f64::from(s.mean_x16()[0]) - mean * 16.0).abs() <= 0.5);
    }

    /// Channel `i` of `pins` as a level and a ±`i + 1` square wave around it, so that every
    /// channel's mean and noise differ from every other's.
    fn distinct_channels<const N: usize>(pins: &[AnalogPin; N]) -> ChannelStats<N> {
        let mut s = ChannelStats::new();
        for k in 0..SAMPLES {
            let raw: [u16; N] = core::array::from_fn(|i| {
                let level = 100 * (pins[i].pd as u16 * 3 + pins[i].led as u16 + 1);
                if k % 2 == 0 {
                    level - (i as u16 + 1)
                } else {
                    level + (i as u16 + 1)
                }
            });
            s.push(&raw);
        }
        s
    }

    /// The report index each channel's figures must land at, from the channel names
    /// (`Optical`'s order A1 A2 A3 B1 B2 B3 C1 C2 C3), independent of `report_index`.
    fn named_index(pin: &AnalogPin) -> usize {
        const ORDER: [&str; SELFTEST_ADC_CHANNELS] =
            ["A1", "A2", "A3", "B1", "B2", "B3", "C1", "C2", "C3"];
        let name = [["A1", "A2", "A3"], ["B1", "B2", "B3"], ["C1", "C2", "C3"]][pin.pd][pin.led];
        ORDER.iter().position(|&n| n == name).unwrap()
    }

    #[test]
    fn the_nine_channel_image_reports_all_nine_in_place() {
        let s = distinct_channels(&ANALOG_THREE_LEDS);
        let mut r = SelftestReport::default();
        s.fill_report(&ANALOG_THREE_LEDS, &mut r);
        assert_eq!(r.adc_led_count, 3);
        assert_eq!(u32::from(r.adc_samples), SAMPLES);
        let mut seen = [false; SELFTEST_ADC_CHANNELS];
        for (i, pin) in ANALOG_THREE_LEDS.iter().enumerate() {
            let at = named_index(pin);
            assert!(!seen[at], "two channels at report index {at}");
            seen[at] = true;
            let level = 100 * (pin.pd * 3 + pin.led + 1) as u16;
            assert_eq!(r.adc_mean_x16[at], level * 16, "channel {i}");
            // A square wave of ±(i + 1) counts: σ = i + 1 exactly.
            assert_eq!(r.adc_noise_x16[at], (i as u16 + 1) * 16, "channel {i}");
            assert!(r.adc_channel_sampled(at));
        }
        assert_eq!(seen, [true; THREE_LED_CHANNELS]);
    }

    #[test]
    fn the_six_channel_image_leaves_led3_empty() {
        let s = distinct_channels(&ANALOG);
        // Whatever the report held before, the ADC part is the six channels' only.
        let mut r = SelftestReport {
            adc_mean_x16: [7; SELFTEST_ADC_CHANNELS],
            adc_noise_x16: [7; SELFTEST_ADC_CHANNELS],
            ..SelftestReport::default()
        };
        s.fill_report(&ANALOG, &mut r);
        assert_eq!(r.adc_led_count, 2);
        for (i, pin) in ANALOG.iter().enumerate() {
            let at = named_index(pin);
            assert_eq!(
                r.adc_mean_x16[at],
                100 * (pin.pd * 3 + pin.led + 1) as u16 * 16
            );
            assert_eq!(r.adc_noise_x16[at], (i as u16 + 1) * 16);
        }
        for led3 in [2, 5, 8] {
            assert_eq!((r.adc_mean_x16[led3], r.adc_noise_x16[led3]), (0, 0));
            assert!(!r.adc_channel_sampled(led3));
        }
    }

    #[test]
    fn isqrt_is_the_floor() {
        for v in [
            0u64,
            1,
            2,
            3,
            4,
            15,
            16,
            17,
            1 << 40,
            (1 << 52) - 1,
            u64::MAX / 2,
        ] {
            let r = isqrt(v);
            assert!(r * r <= v && (r + 1) * (r + 1) > v, "{v}");
        }
    }
}
