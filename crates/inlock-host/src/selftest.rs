//! `inlock selftest`: ask the device for its self-test report (`HostMsg::Selftest`, answered by
//! `DeviceMsg::SelftestReport`, or `SelftestReportV3` by firmware of protocol versions 1 to 3)
//! and print it for a person bringing up a board: why the chip last reset, whether the clock
//! runs from the PLL, which IMU answered where, the dark level and noise of each ADC channel the
//! image samples (six, or nine on the three-LED receiver), the link, the stack's high-water mark,
//! and the firmware's version and image hash. Generic over the port so tests drive it with a
//! simulated device.

use std::fmt::Write as _;
use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use inlock_wire::{
    DeviceMsg, Frame, HOST_MAX_FRAME_LEN, HostMsg, SELFTEST_ADC_CHANNELS, SelftestReport,
};

use crate::reader::{Event, FrameReader};

/// Channel names in the report's order, `Optical`'s (photodiode letter, LED number); a
/// two-LED image leaves the LED3 ones (A3, B3, C3) out.
pub const CHANNELS: [&str; SELFTEST_ADC_CHANNELS] =
    ["A1", "A2", "A3", "B1", "B2", "B3", "C1", "C2", "C3"];
/// LED counts a receiver image samples the channels of (six channels or nine).
const ADC_LED_COUNTS: std::ops::RangeInclusive<u8> = 2..=3;
/// The BNO055's CHIP_ID.
pub const BNO055_CHIP_ID: u8 = 0xA0;
/// ADC full scale (12 bit) and reference (the Teensy's 3.3 V), for the millivolt column.
const ADC_COUNTS: f64 = 4096.0;
/// See [`ADC_COUNTS`].
const ADC_VREF_MV: f64 = 3300.0;
/// A channel whose mean is this close to full scale is saturated (counts).
const NEAR_FULL_SCALE: f64 = 4090.0;

/// RCM_SRS0 bits (K20 reference manual, Reset Control Module, "System Reset Status Register 0").
const SRS0: [(u8, &str); 7] = [
    (1 << 7, "power-on"),
    (1 << 6, "reset pin"),
    (1 << 5, "watchdog"),
    (1 << 3, "PLL loss of lock"),
    (1 << 2, "loss of clock"),
    (1 << 1, "low voltage"),
    (1 << 0, "wake-up from low-leakage stop"),
];
/// RCM_SRS1 bits ("System Reset Status Register 1").
const SRS1: [(u8, &str); 6] = [
    (1 << 5, "stop-mode acknowledge error"),
    (1 << 4, "EzPort"),
    (1 << 3, "debugger (MDM-AP)"),
    (1 << 2, "software (SYSRESETREQ)"),
    (1 << 1, "core lockup"),
    (1 << 0, "JTAG"),
];

/// Why no report could be had.
#[derive(Debug, thiserror::Error)]
pub enum SelftestError {
    /// The link failed.
    #[error("link: {0}")]
    Io(#[from] io::Error),
    /// The link closed before an answer.
    #[error("the link closed before the device answered")]
    Closed,
    /// The device has no self-test (its log said so).
    #[error("the device has no self-test: {0}")]
    Unsupported(String),
    /// Nothing within the timeout.
    #[error(
        "no selftest report within {0:?} (is the device running InLock firmware with a \
         self-test, at this baud rate?)"
    )]
    Timeout(Duration),
}

/// The host frame (delimiter included) asking for a report.
pub fn request() -> Vec<u8> {
    let mut out = [0u8; HOST_MAX_FRAME_LEN];
    let frame = Frame {
        seq: 0,
        msg: HostMsg::Selftest,
    };
    inlock_wire::encode(&frame, &mut out)
        .expect("a Selftest frame fits any host buffer")
        .to_vec()
}

/// Sends the request on `port` and reads device frames (a streaming device sends others
/// meanwhile) until the report arrives or `timeout` passes. A protocol version 1 to 3 device's
/// six-channel report comes back in the current form (`DeviceMsg::selftest_report`).
pub fn ask<P: Read + Write>(
    port: &mut P,
    timeout: Duration,
) -> Result<SelftestReport, SelftestError> {
    port.write_all(&request())?;
    port.flush()?;
    let started = Instant::now();
    let mut reader = FrameReader::new(port);
    while started.elapsed() < timeout {
        match reader.next_event()? {
            Event::Frame { frame, .. } => {
                if let Some(r) = frame.msg.selftest_report() {
                    return Ok(r);
                }
                if let DeviceMsg::Log(l) = frame.msg
                    && l.text.contains("no selftest")
                {
                    return Err(SelftestError::Unsupported(l.text.to_string()));
                }
            }
            Event::Eof => return Err(SelftestError::Closed),
            Event::Rejected { .. } | Event::Idle => {}
        }
    }
    Err(SelftestError::Timeout(timeout))
}

/// The reset causes RCM_SRS0/1 name (several bits can be set at once).
pub fn reset_causes(srs: [u8; 2]) -> Vec<&'static str> {
    let mut v: Vec<&str> = SRS0
        .iter()
        .filter(|(bit, _)| srs[0] & bit != 0)
        .map(|(_, n)| *n)
        .collect();
    v.extend(
        SRS1.iter()
            .filter(|(bit, _)| srs[1] & bit != 0)
            .map(|(_, n)| *n),
    );
    v
}

fn verdict(ok: bool) -> &'static str {
    if ok { "ok  " } else { "FAIL" }
}

/// The report as printed: one line per item, each starting "ok" or "FAIL" where there is a
/// pass/fail criterion, and a last line counting the failures.
pub fn format_report(r: &SelftestReport) -> String {
    let mut s = String::new();
    let mut fails = 0;
    let mut line = |s: &mut String, ok: Option<bool>, text: String| {
        let tag = match ok {
            Some(ok) => {
                fails += usize::from(!ok);
                verdict(ok)
            }
            None => "    ",
        };
        let _ = writeln!(s, "{tag}  {text}");
    };
    let [a, b, c] = r.firmware_version;
    line(
        &mut s,
        None,
        format!("firmware {a}.{b}.{c}, image hash {:08x}", r.image_hash),
    );
    let causes = reset_causes(r.reset_srs);
    // A watchdog, lockup or clock-loss reset is a crash; power-on, the pin, software (the
    // loader) and the debugger are normal ways to start.
    let crashed =
        r.reset_srs[0] & (1 << 5 | 1 << 3 | 1 << 2 | 1 << 1) != 0 || r.reset_srs[1] & (1 << 1) != 0;
    line(
        &mut s,
        Some(!crashed),
        format!(
            "last reset: {} (RCM_SRS0 {:#04x}, SRS1 {:#04x})",
            if causes.is_empty() {
                "none recorded".to_string()
            } else {
                causes.join(", ")
            },
            r.reset_srs[0],
            r.reset_srs[1]
        ),
    );
    let clock_ok = r.clock_flags & 0b111 == 0b111;
    line(
        &mut s,
        Some(clock_ok),
        format!(
            "clock: core {:.3} MHz; crystal {}, PLL {}, PLL clocks the core {}",
            f64::from(r.core_hz) / 1e6,
            yes(r.clock_flags & 1 != 0),
            if r.clock_flags & 2 != 0 {
                "locked"
            } else {
                "not locked"
            },
            yes(r.clock_flags & 4 != 0)
        ),
    );
    let imu_ok = r.imu_chip_id == BNO055_CHIP_ID && r.imu_address != 0;
    line(
        &mut s,
        Some(imu_ok),
        if r.imu_address == 0 {
            "imu: no BNO055 answered at 0x28 or 0x29".to_string()
        } else {
            format!(
                "imu: chip id {:#04x}{} at {:#04x}; {} self-resets reconfigured, {} bus clears",
                r.imu_chip_id,
                if r.imu_chip_id == BNO055_CHIP_ID {
                    " (BNO055)"
                } else {
                    " (not a BNO055)"
                },
                r.imu_address,
                r.imu_reconfigurations,
                r.imu_bus_clears
            )
        },
    );
    let sampled = (0..SELFTEST_ADC_CHANNELS).filter(|&i| r.adc_channel_sampled(i));
    let leds_ok = ADC_LED_COUNTS.contains(&r.adc_led_count);
    line(
        &mut s,
        Some(r.adc_samples > 0 && r.adc_timeouts == 0 && leds_ok),
        format!(
            "adc: {} channels{}, {} samples per channel, {} conversion timeouts since start",
            sampled.clone().count(),
            if leds_ok {
                String::new()
            } else {
                format!(
                    " (the report's LED count {} is not {} or {})",
                    r.adc_led_count,
                    ADC_LED_COUNTS.start(),
                    ADC_LED_COUNTS.end()
                )
            },
            r.adc_samples,
            r.adc_timeouts
        ),
    );
    for i in sampled {
        let name = CHANNELS[i];
        let mean = f64::from(r.adc_mean_x16[i]) / 16.0;
        let noise = f64::from(r.adc_noise_x16[i]) / 16.0;
        line(
            &mut s,
            Some(r.adc_samples > 0 && mean < NEAR_FULL_SCALE),
            format!(
                "  {name}: level {mean:7.1} counts ({:6.1} mV), noise {noise:5.2} counts rms",
                mean * ADC_VREF_MV / ADC_COUNTS
            ),
        );
    }
    line(
        &mut s,
        None,
        format!(
            "link: {}",
            match r.link {
                0 => "UART0 (pins 0/1)".to_string(),
                1 => "native USB (CDC-ACM)".to_string(),
                n => format!("unknown ({n})"),
            }
        ),
    );
    line(
        &mut s,
        Some(r.stack_peak_bytes < r.stack_capacity_bytes),
        format!(
            "stack: peak {} B of {} B",
            r.stack_peak_bytes, r.stack_capacity_bytes
        ),
    );
    let _ = writeln!(
        s,
        "{}",
        if fails == 0 {
            "selftest passed".to_string()
        } else {
            format!("selftest: {fails} item(s) FAILED")
        }
    );
    s
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

/// True when [`format_report`] finds no failure.
pub fn passed(r: &SelftestReport) -> bool {
    format_report(r).ends_with("selftest passed\n")
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use inlock_wire::{FrameAccumulator, SelftestReportV3Msg};
    use std::os::unix::net::UnixStream;

    /// A healthy two-LED board's report: power-on reset, PLL, BNO055 at 0x28, six quiet
    /// channels (LED3's entries empty).
    pub fn healthy() -> SelftestReport {
        SelftestReport {
            t_us: 5_000_000,
            reset_srs: [0x80, 0x00],
            core_hz: 72_000_000,
            clock_flags: 0b111,
            imu_chip_id: 0xA0,
            imu_address: 0x28,
            imu_reconfigurations: 0,
            imu_bus_clears: 0,
            adc_led_count: 2,
            adc_mean_x16: [
                16 * 12,
                16 * 13,
                0,
                16 * 11,
                16 * 12,
                0,
                16 * 14,
                16 * 12,
                0,
            ],
            adc_noise_x16: [20, 18, 0, 22, 19, 0, 25, 21, 0],
            adc_samples: 128,
            adc_timeouts: 0,
            link: 0,
            stack_peak_bytes: 3_100,
            stack_capacity_bytes: 32_768,
            firmware_version: [0, 1, 0],
            image_hash: 0x1234_ABCD,
        }
    }

    /// The same board built for the three-LED beacon: nine channels.
    pub fn healthy_nine() -> SelftestReport {
        SelftestReport {
            adc_led_count: 3,
            adc_mean_x16: [
                16 * 12,
                16 * 13,
                16 * 15,
                16 * 11,
                16 * 12,
                16 * 16,
                16 * 14,
                16 * 12,
                16 * 17,
            ],
            // Odd or multiples of 4: no ties when printed to 1/100 count.
            adc_noise_x16: [20, 17, 29, 23, 19, 27, 25, 21, 28],
            ..healthy()
        }
    }

    #[test]
    fn a_healthy_report_passes_and_names_everything() {
        let text = format_report(&healthy());
        assert!(passed(&healthy()), "{text}");
        for want in [
            "firmware 0.1.0, image hash 1234abcd",
            "last reset: power-on",
            "core 72.000 MHz",
            "PLL locked",
            "chip id 0xa0 (BNO055) at 0x28",
            "adc: 6 channels, 128 samples per channel",
            "A1: level    12.0 counts (   9.7 mV), noise  1.25 counts rms",
            "C2: level    12.0",
            "link: UART0",
            "stack: peak 3100 B of 32768 B",
        ] {
            assert!(text.contains(want), "missing {want:?} in\n{text}");
        }
        for absent in ["A3:", "B3:", "C3:"] {
            assert!(
                !text.contains(absent),
                "{absent} in a six-channel report\n{text}"
            );
        }
        assert_eq!(text.lines().count(), 14);
    }

    #[test]
    fn a_nine_channel_report_names_and_judges_all_nine() {
        let text = format_report(&healthy_nine());
        assert!(passed(&healthy_nine()), "{text}");
        let lines: Vec<&str> = text.lines().collect();
        // The channel lines follow the adc line, in the report's (Optical's) order.
        let adc = lines
            .iter()
            .position(|l| l.contains("adc: 9 channels, 128 samples per channel"))
            .unwrap_or_else(|| panic!("{text}"));
        for (k, (name, level, noise)) in [
            ("A1", "12.0", "1.25"),
            ("A2", "13.0", "1.06"),
            ("A3", "15.0", "1.81"),
            ("B1", "11.0", "1.44"),
            ("B2", "12.0", "1.19"),
            ("B3", "16.0", "1.69"),
            ("C1", "14.0", "1.56"),
            ("C2", "12.0", "1.31"),
            ("C3", "17.0", "1.75"),
        ]
        .into_iter()
        .enumerate()
        {
            let l = lines[adc + 1 + k];
            assert!(
                l.starts_with("ok") && l.contains(&format!("{name}: level {level:>7}")),
                "{l}"
            );
            assert!(l.contains(&format!("noise {noise:>5} counts rms")), "{l}");
        }
        assert_eq!(lines.len(), 17);
    }

    #[test]
    fn each_failure_is_flagged() {
        type Base = fn() -> SelftestReport;
        type Breaks = fn(&mut SelftestReport);
        let cases: [(Base, Breaks, &str); 9] = [
            (healthy, |r| r.reset_srs = [0x20, 0], "watchdog"),
            (healthy, |r| r.clock_flags = 0b001, "PLL not locked"),
            (
                healthy,
                |r| (r.imu_chip_id, r.imu_address) = (0, 0),
                "no BNO055 answered",
            ),
            (healthy, |r| r.imu_chip_id = 0x55, "not a BNO055"),
            (
                healthy,
                |r| r.adc_mean_x16[4] = 4095 * 16,
                "B2: level  4095.0",
            ),
            (
                healthy_nine,
                |r| r.adc_mean_x16[8] = 4095 * 16,
                "C3: level  4095.0",
            ),
            (
                healthy_nine,
                |r| r.adc_led_count = 4,
                "the report's LED count 4 is not 2 or 3",
            ),
            (
                healthy,
                |r| r.adc_led_count = 1,
                "adc: 3 channels (the report's LED count 1",
            ),
            (
                healthy,
                |r| r.stack_peak_bytes = 40_000,
                "stack: peak 40000 B",
            ),
        ];
        for (base, break_it, want) in cases {
            let mut r = base();
            break_it(&mut r);
            let text = format_report(&r);
            let bad = text
                .lines()
                .find(|l| l.contains(want))
                .unwrap_or_else(|| panic!("{text}"));
            assert!(bad.starts_with("FAIL"), "{bad}");
            assert!(text.ends_with("selftest: 1 item(s) FAILED\n"), "{text}");
        }
    }

    #[test]
    fn reset_causes_decode_both_registers() {
        assert_eq!(reset_causes([0x80, 0]), vec!["power-on"]);
        assert_eq!(
            reset_causes([0x60, 0x04]),
            vec!["reset pin", "watchdog", "software (SYSRESETREQ)"]
        );
        assert!(reset_causes([0, 0]).is_empty());
        assert_eq!(reset_causes([0xFF, 0xFF]).len(), 13);
    }

    /// A device that streams a frame, then answers the Selftest request with `answer`.
    fn device(mut sock: UnixStream, answer: DeviceMsg) -> std::thread::JoinHandle<bool> {
        std::thread::spawn(move || {
            let mut out = vec![0u8; inlock_wire::DEVICE_MAX_FRAME_LEN];
            let mut send = |sock: &mut UnixStream, msg: DeviceMsg| {
                let f = inlock_wire::encode(&Frame { seq: 3, msg }, &mut out).unwrap();
                sock.write_all(f).unwrap();
            };
            send(&mut sock, DeviceMsg::Pong(1));
            let mut acc = FrameAccumulator::<{ HOST_MAX_FRAME_LEN }>::new();
            let mut buf = [0u8; 64];
            loop {
                let n = match sock.read(&mut buf) {
                    Ok(0) | Err(_) => return false,
                    Ok(n) => n,
                };
                let mut rest = &buf[..n];
                while !rest.is_empty() {
                    let (used, chunk) = acc.feed(rest);
                    rest = &rest[used..];
                    if let Some(inlock_wire::frame::Chunk::Frame(raw)) = chunk
                        && let Ok(Frame {
                            msg: HostMsg::Selftest,
                            ..
                        }) = inlock_wire::decode::<HostMsg>(raw)
                    {
                        send(&mut sock, answer);
                        return true;
                    }
                }
            }
        })
    }

    fn ask_device(answer: DeviceMsg) -> SelftestReport {
        let (mut host, dev) = UnixStream::pair().unwrap();
        host.set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let dev = device(dev, answer);
        let got = ask(&mut host, Duration::from_secs(5)).unwrap();
        assert!(dev.join().unwrap(), "the device saw the request");
        got
    }

    #[test]
    fn the_report_travels_and_decodes_field_for_field() {
        for report in [healthy(), healthy_nine()] {
            assert_eq!(ask_device(DeviceMsg::SelftestReport(report)), report);
        }
    }

    #[test]
    fn a_version_3_devices_six_channel_report_is_read() {
        let h = healthy();
        let old = SelftestReportV3Msg {
            t_us: h.t_us,
            reset_srs: h.reset_srs,
            core_hz: h.core_hz,
            clock_flags: h.clock_flags,
            imu_chip_id: h.imu_chip_id,
            imu_address: h.imu_address,
            imu_reconfigurations: h.imu_reconfigurations,
            imu_bus_clears: h.imu_bus_clears,
            // [A1, A2, B1, B2, C1, C2]: `healthy`'s six figures without LED3's gaps.
            adc_mean_x16: [16 * 12, 16 * 13, 16 * 11, 16 * 12, 16 * 14, 16 * 12],
            adc_noise_x16: [20, 18, 22, 19, 25, 21],
            adc_samples: h.adc_samples,
            adc_timeouts: h.adc_timeouts,
            link: h.link,
            stack_peak_bytes: h.stack_peak_bytes,
            stack_capacity_bytes: h.stack_capacity_bytes,
            firmware_version: h.firmware_version,
            image_hash: h.image_hash,
        };
        assert_eq!(ask_device(DeviceMsg::SelftestReportV3(old)), h);
    }

    #[test]
    fn a_silent_device_times_out() {
        let (mut host, _dev) = UnixStream::pair().unwrap();
        host.set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let err = ask(&mut host, Duration::from_millis(100)).unwrap_err();
        assert!(matches!(err, SelftestError::Timeout(_)), "{err}");
    }
}
