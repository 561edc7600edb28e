//! `inlock set-config`: send an estimator configuration to the device (`HostMsg::SetConfig`) and
//! wait for its answer. The firmware answers an accepted configuration with a new `Hello` carrying
//! its hash, and a refused one with a `Log` line starting "SetConfig rejected: " and the reason
//! (for example full mode asked of the paper-only image). Generic over the port so tests drive
//! it with an in-memory device.

use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use inlock_core::{Config, MAX_LEDS, Mode};
use inlock_wire::{DeviceMsg, Frame, HOST_MAX_FRAME_LEN, HostMsg, SET_CONFIG_MAX, SetConfig};

use crate::reader::{Event, FrameReader};

/// How the firmware's refusal log lines start (the wire crate's, which the firmware writes).
pub const REJECTED_PREFIX: &str = inlock_wire::SET_CONFIG_REJECTED;

/// Slot length of the firmware's time multiplexing, µs (`inlock_wire::schedule::SLOT_US`, which
/// the firmware runs).
pub const FIRMWARE_SLOT_US: u64 = inlock_wire::schedule::SLOT_US;

/// The device's answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Answer {
    /// A `Hello` with the new configuration's hash: the device runs it.
    Accepted {
        /// The hash the device reports.
        config_hash: u32,
    },
    /// The device's refusal (its log text); it keeps the configuration it had.
    Rejected(String),
}

/// Why no answer could be had.
#[derive(Debug, thiserror::Error)]
pub enum SetConfigError {
    /// The configuration does not fit a SetConfig.
    #[error("the configuration is {len} postcard bytes, a SetConfig carries at most {max}")]
    TooLong {
        /// Its postcard length.
        len: usize,
        /// [`SET_CONFIG_MAX`].
        max: usize,
    },
    /// postcard or frame encoding failed.
    #[error("encoding the SetConfig: {0}")]
    Encode(String),
    /// The link failed.
    #[error("link: {0}")]
    Io(#[from] io::Error),
    /// The link closed before an answer.
    #[error("the link closed before the device answered")]
    Closed,
    /// Nothing conclusive within the timeout.
    #[error(
        "no answer within {0:?}: neither a Hello with config hash {1:08x} nor a rejection \
         (is the device running InLock firmware, at this baud rate?)"
    )]
    Timeout(Duration, u32),
}

/// The LED measurement times of the firmware's schedule (two [`FIRMWARE_SLOT_US`] slots per
/// frame, stamped at the end of the second): what `full.led_time_offset_s` should be for the
/// device (-22.5 ms, -7.5 ms; `inlock_wire::schedule::led_time_offsets_s`).
pub fn firmware_led_time_offsets() -> [f32; MAX_LEDS] {
    inlock_wire::schedule::led_time_offsets_s()
}

/// `cfg` for the device: a full-mode configuration whose LED time offsets are all zero (the
/// frequency-division value) gets the firmware's time-multiplexing offsets. Returns whether it
/// changed them.
pub fn for_device(cfg: &mut Config) -> bool {
    if cfg.mode == Mode::Full && cfg.full.led_time_offset_s == [0.0; MAX_LEDS] {
        cfg.full.led_time_offset_s = firmware_led_time_offsets();
        true
    } else {
        false
    }
}

/// The host frame (delimiter included) carrying `cfg`, and the configuration hash.
pub fn request(cfg: &Config) -> Result<(Vec<u8>, u32), SetConfigError> {
    let mut buf = vec![0u8; 4 * SET_CONFIG_MAX];
    let bytes =
        postcard::to_slice(cfg, &mut buf).map_err(|e| SetConfigError::Encode(e.to_string()))?;
    let len = bytes.len();
    let msg = SetConfig::from_postcard(bytes).ok_or(SetConfigError::TooLong {
        len,
        max: SET_CONFIG_MAX,
    })?;
    let hash = msg.config_hash;
    let mut out = [0u8; HOST_MAX_FRAME_LEN];
    let frame = inlock_wire::encode(
        &Frame {
            seq: 0,
            msg: HostMsg::SetConfig(msg),
        },
        &mut out,
    )
    .map_err(|e| SetConfigError::Encode(format!("{e:?}")))?;
    Ok((frame.to_vec(), hash))
}

/// Sends `cfg` on `port` and reads device frames until the device accepts or refuses it, or
/// `timeout` passes. The port's own read timeout bounds each wait (a serial port's `Idle`).
pub fn send<P: Read + Write>(
    port: &mut P,
    cfg: &Config,
    timeout: Duration,
) -> Result<Answer, SetConfigError> {
    let (frame, hash) = request(cfg)?;
    port.write_all(&frame)?;
    port.flush()?;
    let started = Instant::now();
    let mut reader = FrameReader::new(port);
    while started.elapsed() < timeout {
        match reader.next_event()? {
            Event::Frame { frame, .. } => match frame.msg {
                DeviceMsg::Hello(h) if h.config_hash == hash => {
                    return Ok(Answer::Accepted {
                        config_hash: h.config_hash,
                    });
                }
                DeviceMsg::Log(l) if l.text.starts_with(REJECTED_PREFIX) => {
                    return Ok(Answer::Rejected(l.text.to_string()));
                }
                _ => {}
            },
            Event::Eof => return Err(SetConfigError::Closed),
            Event::Rejected { .. } | Event::Idle => {}
        }
    }
    Err(SetConfigError::Timeout(timeout, hash))
}

#[cfg(test)]
mod tests {
    use super::*;
    use inlock_wire::{FrameAccumulator, Hello, Log, LogLevel};
    use std::os::unix::net::UnixStream;

    /// A device on the other end of `sock` that answers like the paper-only firmware: a paper
    /// configuration is accepted (Hello with its hash), full mode is refused with the firmware's
    /// text. It streams unrelated frames first, as a running device does.
    fn paper_only_device(mut sock: UnixStream) -> std::thread::JoinHandle<()> {
        std::thread::spawn(move || {
            let mut out = vec![0u8; inlock_wire::DEVICE_MAX_FRAME_LEN];
            let mut send = |sock: &mut UnixStream, msg: DeviceMsg| {
                let f = inlock_wire::encode(&Frame { seq: 1, msg }, &mut out).unwrap();
                sock.write_all(f).unwrap();
            };
            send(
                &mut sock,
                DeviceMsg::Log(Log {
                    t_us: 1,
                    level: LogLevel::Info,
                    text: "InLock firmware 0.1.0 started".try_into().unwrap(),
                }),
            );
            let mut acc = FrameAccumulator::<{ HOST_MAX_FRAME_LEN }>::new();
            let mut buf = [0u8; 256];
            loop {
                let n = match sock.read(&mut buf) {
                    Ok(0) | Err(_) => return,
                    Ok(n) => n,
                };
                let mut rest = &buf[..n];
                while !rest.is_empty() {
                    let (used, chunk) = acc.feed(rest);
                    rest = &rest[used..];
                    let Some(inlock_wire::frame::Chunk::Frame(raw)) = chunk else {
                        continue;
                    };
                    let Ok(Frame {
                        msg: HostMsg::SetConfig(m),
                        ..
                    }) = inlock_wire::decode::<HostMsg>(raw)
                    else {
                        continue;
                    };
                    assert_eq!(m.config_hash, inlock_wire::config_hash(&m.bytes));
                    let cfg: Config = postcard::from_bytes(&m.bytes).unwrap();
                    let reply = if cfg.mode == Mode::Paper {
                        DeviceMsg::Hello(Hello {
                            protocol_version: inlock_wire::PROTOCOL_VERSION,
                            firmware_version: [0, 1, 0],
                            config_hash: m.config_hash,
                            led_count: 2,
                            optical_scheme: 0,
                        })
                    } else {
                        DeviceMsg::Log(Log {
                            t_us: 2,
                            level: LogLevel::Warn,
                            text: "SetConfig rejected: mode full is not linked in this firmware \
                                   (cargo xtask flash --mode full)"
                                .try_into()
                                .unwrap(),
                        })
                    };
                    send(&mut sock, reply);
                }
            }
        })
    }

    #[test]
    fn paper_is_accepted_full_is_refused_with_the_device_text() {
        let (mut host, dev) = UnixStream::pair().unwrap();
        host.set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let device = paper_only_device(dev);
        let cfg = Config::paper_default();
        let answer = send(&mut host, &cfg, Duration::from_secs(5)).unwrap();
        let (_, hash) = request(&cfg).unwrap();
        assert_eq!(answer, Answer::Accepted { config_hash: hash });
        let mut full = cfg.clone();
        full.mode = Mode::Full;
        assert!(for_device(&mut full), "zero offsets replaced");
        match send(&mut host, &full, Duration::from_secs(5)).unwrap() {
            Answer::Rejected(t) => assert!(t.contains("mode full is not linked"), "{t}"),
            a => panic!("{a:?}"),
        }
        drop(host);
        device.join().unwrap();
    }

    #[test]
    fn a_silent_device_times_out_naming_the_hash() {
        let (mut host, _dev) = UnixStream::pair().unwrap();
        host.set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let err = send(
            &mut host,
            &Config::paper_default(),
            Duration::from_millis(100),
        )
        .unwrap_err();
        let (_, hash) = request(&Config::paper_default()).unwrap();
        assert!(err.to_string().contains(&format!("{hash:08x}")), "{err}");
    }

    #[test]
    fn firmware_offsets_are_the_middle_of_each_slot() {
        let o = firmware_led_time_offsets();
        assert!((o[0] + 0.0225).abs() < 1e-7 && (o[1] + 0.0075).abs() < 1e-7 && o[2] == 0.0);
        let mut full = Config::paper_default();
        full.mode = Mode::Full;
        full.full.led_time_offset_s = [-0.01, 0.0, 0.0];
        assert!(!for_device(&mut full), "explicit offsets are kept");
        assert_eq!(full.full.led_time_offset_s, [-0.01, 0.0, 0.0]);
    }
}
