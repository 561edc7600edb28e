//! Message types, named by direction. No nalgebra types: arrays with the order documented.

use heapless::String;
use serde::{Deserialize, Serialize};

/// Protocol version carried in [`Hello`]; bump on any incompatible change.
///
/// Version 2 sends estimates as [`DeviceMsg::Estimate`] with the heading's cross covariances and
/// the tilt variance; version 1's [`DeviceMsg::EstimateV1`] keeps its variant index so that
/// version 1 recordings still decode. Version 3 sends [`DeviceMsg::Status`] with the beacon slot
/// lock and the channels' dark levels; versions 1 and 2's [`DeviceMsg::StatusV2`] keeps its
/// variant index. A version 3 device also sets the `DEVICE_SLOT_LOCKED` health bit (bit 20) in
/// its statuses and estimates while locked: a bit of the same `u32`, compatible both ways
/// (readers that do not know it ignore it; recordings of older firmware never set it, and
/// their statuses' `lock_state` still tells), so no new version. Version 4 sends
/// [`DeviceMsg::SelftestReport`] with room for nine ADC channels and the count of LEDs whose
/// channels the image samples; versions 1 to 3's six-channel [`DeviceMsg::SelftestReportV3`]
/// keeps its variant index.
pub const PROTOCOL_VERSION: u16 = 4;
/// Oldest protocol version whose frames this build still decodes (recordings).
pub const OLDEST_READABLE_PROTOCOL_VERSION: u16 = 1;
/// UART baud rate of the device link (UART0 on Teensy pins 0/1). About 6× the telemetry rate.
pub const BAUD_RATE: u32 = 460_800;
/// USB vendor and product IDs of a Teensy running serial firmware (PJRC).
pub const TEENSY_USB_VID: u16 = 0x16C0;
/// See [`TEENSY_USB_VID`].
pub const TEENSY_USB_PID: u16 = 0x0483;
/// Longest log text, bytes.
pub const LOG_TEXT_MAX: usize = 96;
/// [`SET_CONFIG_REJECTED`] as a literal, for `concat!` into a format string: the firmware writes
/// `format_args!(concat!(set_config_rejected!(), ": {}"), why)`, one literal piece as before
/// (a `{SET_CONFIG_REJECTED}` argument would cost the paper image 44 bytes of formatting code).
#[macro_export]
macro_rules! set_config_rejected {
    () => {
        "SetConfig rejected"
    };
}

/// How the [`Log`] text starts with which the device refuses a [`SetConfig`] (followed by ": "
/// and the reason); the host recognises the refusal by it.
pub const SET_CONFIG_REJECTED: &str = set_config_rejected!();
/// Longest configuration carried by [`SetConfig`], bytes (the postcard form of
/// `inlock_core::Config` with its full-mode section, with room to grow;
/// `cargo test -p inlock-host --test contract` checks that it fits).
pub const SET_CONFIG_MAX: usize = 512;

/// A frame as it is serialised: a sequence number (per direction, wrapping) and one message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frame<M> {
    /// Increments by one per frame sent; the receiver counts gaps as drops.
    pub seq: u32,
    /// The message.
    pub msg: M,
}

/// Device → host messages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum DeviceMsg {
    /// Sent at start and on request: versions and the configuration in use.
    Hello(Hello),
    /// One IMU sample.
    Imu(Imu),
    /// One optical frame.
    Optical(Optical),
    /// The estimator's output after an optical frame, protocol version 1 (read, never sent).
    #[cfg_attr(feature = "device", serde(skip_serializing))]
    EstimateV1(EstimateV1Msg),
    /// Counters and timing of the device, protocol versions 1 and 2 (read, never sent).
    #[cfg_attr(feature = "device", serde(skip_serializing))]
    StatusV2(StatusV2Msg),
    /// Human-readable text (startup, errors, panics).
    Log(Log),
    /// Answer to [`HostMsg::Ping`] with the same token.
    Pong(u32),
    /// Answer to [`HostMsg::Selftest`], protocol versions 1 to 3: six ADC channels (read, never
    /// sent).
    #[cfg_attr(feature = "device", serde(skip_serializing))]
    SelftestReportV3(SelftestReportV3Msg),
    /// The estimator's output after an optical frame.
    Estimate(EstimateMsg),
    /// Counters and timing of the device, the beacon slot lock, the dark levels.
    Status(Status),
    /// Answer to [`HostMsg::Selftest`]: every ADC channel the image samples (six or nine).
    SelftestReport(SelftestReport),
}

/// Host → device messages.
// No Box in no_std: the configuration travels inline (on the host side only).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum HostMsg {
    /// Liveness check; answered by [`DeviceMsg::Pong`].
    Ping(u32),
    /// Replace the estimator configuration (postcard bytes of the configuration, with its hash).
    SetConfig(SetConfig),
    /// Start streaming.
    Start,
    /// Stop streaming.
    Stop,
    /// Ask for a [`DeviceMsg::SelftestReport`] (it takes the device about 0.1 s to measure).
    Selftest,
}

/// Versions and configuration identity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u16,
    /// Firmware version, `[major, minor, patch]`.
    pub firmware_version: [u16; 3],
    /// FNV-1a 32-bit hash of the estimator configuration in use.
    pub config_hash: u32,
    /// LEDs on the beacon the device expects (2 or 3).
    pub led_count: u8,
    /// 0 = time-multiplexed LED slots, 1 = frequency division.
    pub optical_scheme: u8,
}

/// One IMU sample, body frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Imu {
    /// Sample time, µs since device start.
    pub t_us: u64,
    /// Angular rate `[x, y, z]`, rad/s.
    pub gyro_rad_s: [f32; 3],
    /// Specific force `[x, y, z]`, m/s².
    pub accel_m_s2: [f32; 3],
}

/// One optical frame: amplitudes in volts, order `[A1, A2, A3, B1, B2, B3, C1, C2, C3]`
/// (photodiode letter, LED number); LED3 entries are 0 on a two-LED beacon.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Optical {
    /// Frame time (end of the last slot), µs since device start.
    pub t_us: u64,
    /// End of each LED's slot, µs since device start (all equal under frequency division).
    pub slot_end_us: [u64; 3],
    /// LEDs in use (2 or 3).
    pub led_count: u8,
    /// Amplitudes, V.
    pub amplitude_v: [f32; 9],
}

/// The estimator's output as protocol version 1 sent it (no cross covariances, no tilt).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EstimateV1Msg {
    /// Time of the optical frame it follows, µs.
    pub t_us: u64,
    /// Position `[x, y, z]` in the world frame, m.
    pub position_m: [f32; 3],
    /// Velocity in the robot frame `[forward, left]`, m/s.
    pub velocity_body_m_s: [f32; 2],
    /// Orientation body → world `[w, x, y, z]`.
    pub q_wxyz: [f32; 4],
    /// Position covariance, row-major 3×3, m².
    pub position_cov_m2: [f32; 9],
    /// Heading variance, rad².
    pub yaw_var_rad2: f32,
    /// `inlock_core::Health` bits.
    pub health: u32,
}

/// Variance given to what a version 1 estimate did not carry (roll and pitch), in the unit
/// squared: large and finite, "not observed" (the same value as `inlock_core`'s).
pub const V1_UNOBSERVED_VAR: f32 = 1.0e6;

fn v1_unobserved_var() -> f32 {
    V1_UNOBSERVED_VAR
}

impl From<EstimateV1Msg> for EstimateMsg {
    fn from(m: EstimateV1Msg) -> Self {
        EstimateMsg {
            t_us: m.t_us,
            position_m: m.position_m,
            velocity_body_m_s: m.velocity_body_m_s,
            q_wxyz: m.q_wxyz,
            position_cov_m2: m.position_cov_m2,
            yaw_var_rad2: m.yaw_var_rad2,
            yaw_xy_cov_m_rad: [0.0; 2],
            tilt_var_rad2: V1_UNOBSERVED_VAR,
            health: m.health,
        }
    }
}

/// The estimator's output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EstimateMsg {
    /// Time of the optical frame it follows, µs.
    pub t_us: u64,
    /// Position `[x, y, z]` in the world frame, m.
    pub position_m: [f32; 3],
    /// Velocity in the robot frame `[forward, left]`, m/s.
    pub velocity_body_m_s: [f32; 2],
    /// Orientation body → world `[w, x, y, z]`.
    pub q_wxyz: [f32; 4],
    /// Position covariance, row-major 3×3, m².
    pub position_cov_m2: [f32; 9],
    /// Heading variance, rad².
    pub yaw_var_rad2: f32,
    /// Covariance of the heading with x and with y, m·rad. (The serde defaults, zero and
    /// [`V1_UNOBSERVED_VAR`], apply to self-describing formats only: the JSON copies that
    /// version 1 recordings hold. postcard always carries every field.)
    #[serde(default)]
    pub yaw_xy_cov_m_rad: [f32; 2],
    /// Variance of roll and of pitch each, rad².
    #[serde(default = "v1_unobserved_var")]
    pub tilt_var_rad2: f32,
    /// `inlock_core::Health` bits.
    pub health: u32,
}

impl DeviceMsg {
    /// The estimate this message carries, of either protocol version.
    pub fn estimate(&self) -> Option<EstimateMsg> {
        match self {
            DeviceMsg::Estimate(e) => Some(*e),
            DeviceMsg::EstimateV1(e) => Some((*e).into()),
            _ => None,
        }
    }

    /// The status this message carries, of any protocol version.
    pub fn status(&self) -> Option<Status> {
        match self {
            DeviceMsg::Status(s) => Some(*s),
            DeviceMsg::StatusV2(s) => Some((*s).into()),
            _ => None,
        }
    }

    /// The self-test report this message carries, of any protocol version.
    pub fn selftest_report(&self) -> Option<SelftestReport> {
        match self {
            DeviceMsg::SelftestReport(r) => Some(*r),
            DeviceMsg::SelftestReportV3(r) => Some((*r).into()),
            _ => None,
        }
    }
}

/// Device counters and loop timing as protocol versions 1 and 2 sent them.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StatusV2Msg {
    /// Time of the report, µs.
    pub t_us: u64,
    /// Frames sent since start.
    pub frames_sent: u32,
    /// Frames dropped because the transmit buffer was full.
    pub tx_dropped: u32,
    /// Host frames received with a bad CRC or framing.
    pub rx_errors: u32,
    /// Control-loop overruns (a slot's work did not finish within the slot).
    pub overruns: u32,
    /// Worst estimator step since the last report, µs.
    pub step_max_us: u32,
    /// Mean estimator step since the last report, µs.
    pub step_mean_us: u32,
    /// I2C errors talking to the IMU.
    pub i2c_errors: u32,
    /// ADC samples at full scale.
    pub adc_saturations: u32,
    /// Device-side `Health` bits.
    pub health: u32,
}

/// Device counters and loop timing.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Status {
    /// Time of the report, µs.
    pub t_us: u64,
    /// Frames sent since start.
    pub frames_sent: u32,
    /// Frames dropped because the transmit buffer was full.
    pub tx_dropped: u32,
    /// Host frames received with a bad CRC or framing.
    pub rx_errors: u32,
    /// Control-loop overruns (a slot's work did not finish within the slot).
    pub overruns: u32,
    /// Worst estimator step since the last report, µs.
    pub step_max_us: u32,
    /// Mean estimator step since the last report, µs.
    pub step_mean_us: u32,
    /// I2C errors talking to the IMU.
    pub i2c_errors: u32,
    /// ADC samples at full scale.
    pub adc_saturations: u32,
    /// Device-side `Health` bits.
    pub health: u32,
    /// The receiver's lock onto the beacon's slots: [`LOCK_SEARCHING`], [`LOCK_TRACKING`] or
    /// [`LOCK_LOCKED`] (locked: optical frames are the slots' settled means).
    pub lock_state: u8,
    /// Where the receiver's sample clock stood in the beacon's frame, µs from LED1's slot start.
    pub lock_phase_us: f32,
    /// The beacon's clock against the receiver's as the lock learned it, ppm (positive: the
    /// beacon runs fast).
    pub clock_error_ppm: f32,
    /// True once `dark_v` holds a locked frame's dark levels.
    pub dark_valid: bool,
    /// Each channel's level in the beacon's dark slot, every LED off (the demodulator's
    /// offset), V, in [`Optical`]'s amplitude order; 0 for channels not sampled.
    pub dark_v: [f32; 9],
}

/// [`Status::lock_state`]: no beacon phase known (optical frames free-run).
pub const LOCK_SEARCHING: u8 = 0;
/// [`Status::lock_state`]: a phase found, not yet confirmed.
pub const LOCK_TRACKING: u8 = 1;
/// [`Status::lock_state`]: locked to the beacon's slots.
pub const LOCK_LOCKED: u8 = 2;

impl From<StatusV2Msg> for Status {
    /// Versions 1 and 2 had no slot lock: searching, no dark levels.
    fn from(s: StatusV2Msg) -> Status {
        Status {
            t_us: s.t_us,
            frames_sent: s.frames_sent,
            tx_dropped: s.tx_dropped,
            rx_errors: s.rx_errors,
            overruns: s.overruns,
            step_max_us: s.step_max_us,
            step_mean_us: s.step_mean_us,
            i2c_errors: s.i2c_errors,
            adc_saturations: s.adc_saturations,
            health: s.health,
            ..Status::default()
        }
    }
}

/// ADC channels a [`SelftestReport`] has room for (three photodiodes × up to three LEDs), in
/// [`Optical`]'s amplitude order `[A1, A2, A3, B1, B2, B3, C1, C2, C3]` (photodiode letter, LED
/// number): channel `pd * 3 + led`.
pub const SELFTEST_ADC_CHANNELS: usize = 9;
/// ADC channels a [`SelftestReportV3Msg`] carried (three photodiodes × two LEDs), in the two-LED
/// board's sampling order `[A1, A2, B1, B2, C1, C2]`.
pub const SELFTEST_V3_ADC_CHANNELS: usize = 6;
/// Where each of a [`SelftestReportV3Msg`]'s channels sits in a [`SelftestReport`].
const V3_CHANNEL_INDEX: [usize; SELFTEST_V3_ADC_CHANNELS] = [0, 1, 3, 4, 6, 7];

/// The device's answer to [`HostMsg::Selftest`]: what a first bring-up needs to know.
///
/// The ADC figures are fixed nine-entry arrays in [`Optical`]'s order with
/// [`adc_led_count`](Self::adc_led_count) saying which entries hold figures, the layout of
/// [`Optical::amplitude_v`] and [`Status::dark_v`], rather than a list as long as the image's
/// channel table: a channel has the same index on the six- and the nine-channel image, so a
/// reader names it (and matches it with the status frame's dark levels) without knowing which
/// image answered. The longest encoding is the same as a `heapless::Vec<_, 9>`'s (its length
/// prefix in place of the count); a six-channel report spends a byte per absent entry (a zero
/// varint) in a message sent once per `inlock selftest`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SelftestReport {
    /// Time of the report, µs.
    pub t_us: u64,
    /// Reset cause: the K20's RCM_SRS0 and RCM_SRS1 as read at start (reference manual, Reset
    /// Control Module, "System Reset Status Register 0/1").
    pub reset_srs: [u8; 2],
    /// Core clock the firmware configured, Hz.
    pub core_hz: u32,
    /// Clock check read back from MCG_S now: bit 0 crystal oscillator initialised (OSCINIT0),
    /// bit 1 PLL locked (LOCK0), bit 2 PLL output selected (CLKST = 3, PEE mode).
    pub clock_flags: u8,
    /// IMU CHIP_ID as last read (0xA0 for a BNO055; 0 when nothing answered).
    pub imu_chip_id: u8,
    /// I2C address the IMU answered at (0 when none did).
    pub imu_address: u8,
    /// Times the IMU was found reset and configured again since start.
    pub imu_reconfigurations: u32,
    /// I2C bus clears after repeated bus errors since start.
    pub imu_bus_clears: u32,
    /// LEDs whose channels the image samples (2: six channels, 3: nine): the entries
    /// `pd * 3 + led` with `led < adc_led_count` of the two arrays below hold figures, the
    /// others are 0.
    pub adc_led_count: u8,
    /// Mean raw ADC counts per channel over the measurement, in 1/16 count (the dark level
    /// when the beacon is off or covered).
    pub adc_mean_x16: [u16; SELFTEST_ADC_CHANNELS],
    /// Standard deviation of the raw counts per channel, in 1/16 count (the noise).
    pub adc_noise_x16: [u16; SELFTEST_ADC_CHANNELS],
    /// Samples per channel the two figures above are taken over.
    pub adc_samples: u16,
    /// ADC conversions that timed out since start.
    pub adc_timeouts: u32,
    /// The link this answer travels on: 0 = UART0, 1 = native USB (CDC-ACM).
    pub link: u8,
    /// Deepest stack use since start, bytes.
    pub stack_peak_bytes: u32,
    /// Stack the image may use, bytes.
    pub stack_capacity_bytes: u32,
    /// Firmware version, `[major, minor, patch]`.
    pub firmware_version: [u16; 3],
    /// FNV-1a 32-bit hash of the image's flash bytes as loaded (vector table to the end of the
    /// initialised data's load image); `cargo xtask flash --hex-only` prints the same hash.
    pub image_hash: u32,
}

impl SelftestReport {
    /// True when channel `i` ([`SELFTEST_ADC_CHANNELS`] order) holds figures.
    pub fn adc_channel_sampled(&self, i: usize) -> bool {
        i < SELFTEST_ADC_CHANNELS && i % 3 < usize::from(self.adc_led_count)
    }
}

/// The self-test report as protocol versions 1 to 3 sent it: six ADC channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SelftestReportV3Msg {
    /// See [`SelftestReport::t_us`].
    pub t_us: u64,
    /// See [`SelftestReport::reset_srs`].
    pub reset_srs: [u8; 2],
    /// See [`SelftestReport::core_hz`].
    pub core_hz: u32,
    /// See [`SelftestReport::clock_flags`].
    pub clock_flags: u8,
    /// See [`SelftestReport::imu_chip_id`].
    pub imu_chip_id: u8,
    /// See [`SelftestReport::imu_address`].
    pub imu_address: u8,
    /// See [`SelftestReport::imu_reconfigurations`].
    pub imu_reconfigurations: u32,
    /// See [`SelftestReport::imu_bus_clears`].
    pub imu_bus_clears: u32,
    /// Mean raw ADC counts per channel, 1/16 count, order `[A1, A2, B1, B2, C1, C2]`.
    pub adc_mean_x16: [u16; SELFTEST_V3_ADC_CHANNELS],
    /// Standard deviation of the raw counts per channel, 1/16 count, the same order.
    pub adc_noise_x16: [u16; SELFTEST_V3_ADC_CHANNELS],
    /// See [`SelftestReport::adc_samples`].
    pub adc_samples: u16,
    /// See [`SelftestReport::adc_timeouts`].
    pub adc_timeouts: u32,
    /// See [`SelftestReport::link`].
    pub link: u8,
    /// See [`SelftestReport::stack_peak_bytes`].
    pub stack_peak_bytes: u32,
    /// See [`SelftestReport::stack_capacity_bytes`].
    pub stack_capacity_bytes: u32,
    /// See [`SelftestReport::firmware_version`].
    pub firmware_version: [u16; 3],
    /// See [`SelftestReport::image_hash`].
    pub image_hash: u32,
}

impl From<SelftestReportV3Msg> for SelftestReport {
    /// Versions 1 to 3 sampled the two-LED board's six channels: LED3's entries stay 0.
    fn from(r: SelftestReportV3Msg) -> SelftestReport {
        let mut adc_mean_x16 = [0; SELFTEST_ADC_CHANNELS];
        let mut adc_noise_x16 = [0; SELFTEST_ADC_CHANNELS];
        for (v3, &i) in V3_CHANNEL_INDEX.iter().enumerate() {
            adc_mean_x16[i] = r.adc_mean_x16[v3];
            adc_noise_x16[i] = r.adc_noise_x16[v3];
        }
        SelftestReport {
            t_us: r.t_us,
            reset_srs: r.reset_srs,
            core_hz: r.core_hz,
            clock_flags: r.clock_flags,
            imu_chip_id: r.imu_chip_id,
            imu_address: r.imu_address,
            imu_reconfigurations: r.imu_reconfigurations,
            imu_bus_clears: r.imu_bus_clears,
            adc_led_count: 2,
            adc_mean_x16,
            adc_noise_x16,
            adc_samples: r.adc_samples,
            adc_timeouts: r.adc_timeouts,
            link: r.link,
            stack_peak_bytes: r.stack_peak_bytes,
            stack_capacity_bytes: r.stack_capacity_bytes,
            firmware_version: r.firmware_version,
            image_hash: r.image_hash,
        }
    }
}

/// Severity of a [`Log`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LogLevel {
    /// Informational.
    Info,
    /// Something unexpected that the device handled.
    Warn,
    /// A failure (panic reports use this before the reset).
    Error,
}

/// Log text.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Log {
    /// Time, µs.
    pub t_us: u64,
    /// Severity.
    pub level: LogLevel,
    /// UTF-8 text, at most [`LOG_TEXT_MAX`] bytes.
    pub text: String<LOG_TEXT_MAX>,
}

/// A new estimator configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetConfig {
    /// FNV-1a 32-bit hash of `bytes`.
    pub config_hash: u32,
    /// postcard encoding of `inlock_core` configuration.
    pub bytes: heapless::Vec<u8, SET_CONFIG_MAX>,
}

/// FNV-1a, 32 bit: the configuration hash of [`SetConfig::config_hash`] and `Hello`.
pub fn config_hash(bytes: &[u8]) -> u32 {
    fnv1a32_update(FNV1A32_INIT, bytes)
}

/// FNV-1a 32-bit offset basis: the hash of no bytes.
pub const FNV1A32_INIT: u32 = 0x811C_9DC5;

/// FNV-1a 32 of `h`'s bytes followed by `bytes` (for data hashed in pieces, such as the
/// firmware image of [`SelftestReport::image_hash`]).
pub fn fnv1a32_update(mut h: u32, bytes: &[u8]) -> u32 {
    for &b in bytes {
        h ^= u32::from(b);
        h = h.wrapping_mul(0x0100_0193);
    }
    h
}

impl SetConfig {
    /// The request carrying `postcard` (the postcard form of an `inlock_core::Config`) with its
    /// hash; `None` when it is longer than [`SET_CONFIG_MAX`].
    pub fn from_postcard(postcard: &[u8]) -> Option<SetConfig> {
        Some(SetConfig {
            config_hash: config_hash(postcard),
            bytes: heapless::Vec::from_slice(postcard).ok()?,
        })
    }
}

#[cfg(test)]
mod set_config_tests {
    use super::*;

    #[test]
    fn config_hash_is_fnv1a_32() {
        // Published FNV-1a 32-bit test vectors.
        assert_eq!(config_hash(b""), 0x811C_9DC5);
        assert_eq!(config_hash(b"a"), 0xE40C_292C);
        assert_eq!(config_hash(b"foobar"), 0xBF9C_F968);
    }

    #[test]
    fn from_postcard_hashes_and_bounds_the_bytes() {
        let m = SetConfig::from_postcard(b"foobar").unwrap();
        assert_eq!(m.config_hash, 0xBF9C_F968);
        assert_eq!(&m.bytes[..], b"foobar");
        assert!(SetConfig::from_postcard(&[0; SET_CONFIG_MAX]).is_some());
        assert!(SetConfig::from_postcard(&[0; SET_CONFIG_MAX + 1]).is_none());
    }
}
