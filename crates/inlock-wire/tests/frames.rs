//! Encoding, decoding, size bounds and the accumulator, from the outside of the crate. These
//! encode every variant, as the host's build does; the `device` feature's encoder, which refuses
//! the read-only ones, is tested in `device_encoder.rs`.
#![cfg(not(feature = "device"))]

use inlock_wire::*;
use proptest::prelude::*;

fn device_frames() -> Vec<Frame<DeviceMsg>> {
    let text = heapless::String::try_from("beacon lost").unwrap();
    vec![
        Frame {
            seq: 0,
            // Version 1's Hello (the golden bytes below); the field is a plain number.
            msg: DeviceMsg::Hello(Hello {
                protocol_version: 1,
                firmware_version: [0, 1, 0],
                config_hash: 0x811C_9DC5,
                led_count: 2,
                optical_scheme: 0,
            }),
        },
        Frame {
            seq: 1,
            msg: DeviceMsg::Imu(Imu {
                t_us: 1_000_000,
                gyro_rad_s: [0.01, -0.02, 0.5],
                accel_m_s2: [0.1, -0.2, 9.81],
            }),
        },
        Frame {
            seq: 2,
            msg: DeviceMsg::Optical(Optical {
                t_us: 1_030_000,
                slot_end_us: [1_010_000, 1_020_000, 1_030_000],
                led_count: 2,
                amplitude_v: [0.8, 0.6, 0.0, 0.75, 0.55, 0.0, 0.7, 0.5, 0.0],
            }),
        },
        Frame {
            seq: 3,
            msg: DeviceMsg::EstimateV1(EstimateV1Msg {
                t_us: 1_030_000,
                position_m: [0.5, -0.25, 0.0],
                velocity_body_m_s: [0.2, 0.0],
                q_wxyz: [1.0, 0.0, 0.0, 0.0],
                position_cov_m2: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 0.0],
                yaw_var_rad2: 1e-3,
                health: 1,
            }),
        },
        Frame {
            seq: 4,
            msg: DeviceMsg::StatusV2(StatusV2Msg {
                t_us: 2_000_000,
                frames_sent: 200,
                tx_dropped: 1,
                rx_errors: 0,
                overruns: 0,
                step_max_us: 900,
                step_mean_us: 450,
                i2c_errors: 0,
                adc_saturations: 3,
                health: 1,
            }),
        },
        Frame {
            seq: 5,
            msg: DeviceMsg::Log(Log {
                t_us: 5,
                level: LogLevel::Warn,
                text,
            }),
        },
        Frame {
            seq: 6,
            msg: DeviceMsg::Pong(0xDEAD_BEEF),
        },
        Frame {
            seq: 7,
            msg: DeviceMsg::Estimate(EstimateMsg {
                t_us: 1_030_000,
                position_m: [0.5, -0.25, 0.0],
                velocity_body_m_s: [0.2, 0.0],
                q_wxyz: [1.0, 0.0, 0.0, 0.0],
                position_cov_m2: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 0.0],
                yaw_var_rad2: 1e-3,
                yaw_xy_cov_m_rad: [2e-5, -1e-5],
                tilt_var_rad2: 4e-4,
                health: 1,
            }),
        },
        Frame {
            seq: 8,
            msg: DeviceMsg::Status(Status {
                t_us: 2_000_000,
                frames_sent: 200,
                tx_dropped: 1,
                rx_errors: 0,
                overruns: 0,
                step_max_us: 900,
                step_mean_us: 450,
                i2c_errors: 0,
                adc_saturations: 3,
                // A locked receiver's device flags: DEVICE_SLOT_LOCKED (inlock_core::Health).
                health: 1 << 20,
                lock_state: LOCK_LOCKED,
                lock_phase_us: 13_750.0,
                clock_error_ppm: -98.5,
                dark_valid: true,
                dark_v: [0.02, 0.0125, 0.0, 0.021, 0.013, 0.0, 0.0195, 0.012, 0.0],
            }),
        },
        Frame {
            seq: 9,
            msg: DeviceMsg::SelftestReportV3(SelftestReportV3Msg {
                adc_mean_x16: [192, 208, 176, 192, 224, 192],
                adc_noise_x16: [20, 18, 22, 19, 25, 21],
                link: 1,
                ..selftest_v3_fields()
            }),
        },
        Frame {
            seq: 10,
            msg: DeviceMsg::SelftestReport(SelftestReport {
                adc_led_count: 3,
                adc_mean_x16: [192, 208, 200, 176, 192, 184, 224, 192, 216],
                adc_noise_x16: [20, 18, 17, 22, 19, 23, 25, 21, 24],
                link: 0,
                ..selftest_v3_fields().into()
            }),
        },
        Frame {
            seq: 11,
            msg: DeviceMsg::SelftestReport(SelftestReport {
                adc_led_count: 2,
                adc_mean_x16: [192, 208, 0, 176, 192, 0, 224, 192, 0],
                adc_noise_x16: [20, 18, 0, 22, 19, 0, 25, 21, 0],
                link: 1,
                ..selftest_v3_fields().into()
            }),
        },
    ]
}

/// A healthy board's self-test figures besides the ADC channels and the link.
fn selftest_v3_fields() -> SelftestReportV3Msg {
    SelftestReportV3Msg {
        t_us: 5_000_000,
        reset_srs: [0x80, 0x00],
        core_hz: 72_000_000,
        clock_flags: 0b111,
        imu_chip_id: 0xA0,
        imu_address: 0x28,
        imu_reconfigurations: 0,
        imu_bus_clears: 1,
        adc_samples: 128,
        adc_timeouts: 0,
        stack_peak_bytes: 3_100,
        stack_capacity_bytes: 32_768,
        firmware_version: [0, 1, 0],
        image_hash: 0x1234_ABCD,
        ..SelftestReportV3Msg::default()
    }
}

fn host_frames() -> Vec<Frame<HostMsg>> {
    let bytes = heapless::Vec::from_slice(&[1, 2, 3, 0, 4]).unwrap();
    vec![
        Frame {
            seq: 0,
            msg: HostMsg::Ping(42),
        },
        Frame {
            seq: 1,
            msg: HostMsg::SetConfig(SetConfig {
                config_hash: 0x1234_5678,
                bytes,
            }),
        },
        Frame {
            seq: 2,
            msg: HostMsg::Start,
        },
        Frame {
            seq: 3,
            msg: HostMsg::Stop,
        },
    ]
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn enc<M: serde::Serialize>(f: &Frame<M>) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    encode(f, &mut buf).unwrap().to_vec()
}

/// The exact bytes of one frame of each message. These pin the protocol: if one changes, the
/// firmware, recordings and this table disagree, so the change needs a protocol version bump.
/// `Pong` was derived by hand (`pong_frame_by_hand`, CRC from Python's zlib.crc32); the others
/// were produced by this encoder once and reviewed against the postcard wire format. The first
/// seven are protocol version 1's frames (its estimate now decodes as `EstimateV1`: version 1
/// recordings still read; its status now decodes as `StatusV2`); the eighth is version 2's
/// estimate and the ninth version 3's status of a locked receiver (its health the slot-lock
/// bit), both derived independently of this encoder (Python: struct.pack("<f"), LEB128,
/// zlib.crc32, COBS), which reproduces the first seven. The last three are self-test reports,
/// derived the same way: versions 1 to 3's six-channel one (now `SelftestReportV3`, variant 7),
/// and version 4's (variant 10) from a nine-channel image and from a six-channel one.
const GOLDEN_DEVICE: [&str; 12] = [
    "01010201020107c5bbf2880802054870951100",
    "0e0101c0843d0ad7233c0ad7a3bc0101123fcdcccc3dcdcc4cbec3f51c41d19a9cbc00",
    "180202f0ee3ed0d23de0a03ef0ee3e02cdcc4c3f9a99193f010101010107403fcdcc0c3f010101053333333f0101023f01010105f9473fc400",
    "060303f0ee3e0101023f010380be01010105cdcc4c3e010101010103803f01010101010101010101010517b7d13801010101010101010101010517b7d1380101010101010101010101010101010a6f12833a01f4b137ce00",
    "09040480897ac8010101058407c20307030107f32d4900",
    "15050505010b626561636f6e206c6f7374c8cf084800",
    "0c0606effdb6f50dca7cc42000",
    "060708f0ee3e0101023f010380be01010105cdcc4c3e010101010103803f01010101010101010101010517b7d13801010101010101010101010517b7d138010101010101010101010101010101166f12833aacc5a737acc527b717b7d139012dcea05600",
    "09080980897ac8010101058407c20306038080400204d85646010cc5c2010ad7a33ccdcc4c3c010101093108ac3cf4fd543c0101010977be9f3ca69b443c01010105e0920acc00",
    "080907c096b102800880c4aa2207a0281601c001d001b001c001e001c001141216131915800107019c1880800202010acdd7d29101598daf7c00",
    "080a0ac096b102800880c4aa2207a028200103c001d001c801b001c001b801e001c001d801141211161317191518800101069c1880800202010acdd7d291011f7e983e00",
    "080b0ac096b102800880c4aa2207a028070102c001d00105b001c00105e001c00103141203161303191503800107019c1880800202010acdd7d291012e73a40700",
];
const GOLDEN_HOST: [&str; 4] = [
    "0101062ac410fa2400",
    "0c0101f8acd19101050102030604775f8d4d00",
    "0702025111e19d00",
    "0703038610fdf300",
];

#[test]
fn golden_device_frames() {
    for (f, want) in device_frames().iter().zip(GOLDEN_DEVICE) {
        assert_eq!(hex(&enc(f)), want, "frame {f:?}");
        let mut raw = enc(f);
        assert_eq!(&decode::<DeviceMsg>(&raw).unwrap(), f);
        assert_eq!(&decode_in_place::<DeviceMsg>(&mut raw).unwrap(), f);
    }
}

#[test]
fn a_version_3_selftest_report_reads_with_its_channels_in_place() {
    let frames = device_frames();
    let DeviceMsg::SelftestReportV3(old) = frames[9].msg else {
        panic!("frame 9 is version 3's report");
    };
    let r = frames[9].msg.selftest_report().unwrap();
    // A1, A2, B1, B2, C1, C2 land at their nine-channel indices; LED3's stay empty.
    for (v3, nine) in [0, 1, 3, 4, 6, 7].into_iter().enumerate() {
        assert_eq!(r.adc_mean_x16[nine], old.adc_mean_x16[v3]);
        assert_eq!(r.adc_noise_x16[nine], old.adc_noise_x16[v3]);
        assert!(r.adc_channel_sampled(nine));
    }
    for led3 in [2, 5, 8] {
        assert_eq!((r.adc_mean_x16[led3], r.adc_noise_x16[led3]), (0, 0));
        assert!(!r.adc_channel_sampled(led3));
    }
    assert_eq!(r.adc_led_count, 2);
    // Everything else is carried over: the same report as a six-channel image's version 4 one.
    assert_eq!(frames[11].msg.selftest_report(), Some(r));
    assert_eq!(
        frames[10].msg.selftest_report().map(|r| r.adc_led_count),
        Some(3)
    );
    assert_eq!(frames[0].msg.selftest_report(), None);
}

#[test]
fn golden_host_frames() {
    for (f, want) in host_frames().iter().zip(GOLDEN_HOST) {
        assert_eq!(hex(&enc(f)), want, "frame {f:?}");
        assert_eq!(&decode::<HostMsg>(&enc(f)).unwrap(), f);
    }
}

#[test]
fn pong_frame_by_hand() {
    // postcard: seq 6 → 06; variant Pong (index 6) → 06; 0xDEADBEEF as LEB128 → ef fd b6 f5 0d.
    // CRC-32 of those 7 bytes, little-endian: ca 7c c4 20 (zlib.crc32). No zero byte, so COBS is
    // one code byte 0x0c (11 data bytes follow) and the delimiter.
    let want = [
        0x0c, 0x06, 0x06, 0xef, 0xfd, 0xb6, 0xf5, 0x0d, 0xca, 0x7c, 0xc4, 0x20, 0x00,
    ];
    assert_eq!(
        enc(&Frame {
            seq: 6,
            msg: DeviceMsg::Pong(0xDEAD_BEEF)
        }),
        want
    );
}

#[test]
fn crc_is_iso_hdlc() {
    // The standard check value of CRC-32/ISO-HDLC (zlib crc32) over "123456789".
    assert_eq!(
        inlock_wire::frame::CRC32.checksum(b"123456789"),
        0xCBF4_3926
    );
}

/// The largest message of each variant: every varint at its longest, text and bytes full.
fn largest_device_frames() -> Vec<Frame<DeviceMsg>> {
    let s = u32::MAX;
    let t = u64::MAX;
    let text: heapless::String<LOG_TEXT_MAX> =
        heapless::String::try_from("x".repeat(LOG_TEXT_MAX).as_str()).unwrap();
    [
        DeviceMsg::Hello(Hello {
            protocol_version: u16::MAX,
            firmware_version: [u16::MAX; 3],
            config_hash: s,
            led_count: 255,
            optical_scheme: 255,
        }),
        DeviceMsg::Imu(Imu {
            t_us: t,
            gyro_rad_s: [f32::MAX; 3],
            accel_m_s2: [f32::MIN; 3],
        }),
        DeviceMsg::Optical(Optical {
            t_us: t,
            slot_end_us: [t; 3],
            led_count: 255,
            amplitude_v: [f32::NAN; 9],
        }),
        DeviceMsg::Estimate(EstimateMsg {
            t_us: t,
            position_m: [1.0; 3],
            velocity_body_m_s: [1.0; 2],
            q_wxyz: [1.0; 4],
            position_cov_m2: [1.0; 9],
            yaw_var_rad2: 1.0,
            yaw_xy_cov_m_rad: [1.0; 2],
            tilt_var_rad2: 1.0,
            health: s,
        }),
        DeviceMsg::EstimateV1(EstimateV1Msg {
            t_us: t,
            position_m: [1.0; 3],
            velocity_body_m_s: [1.0; 2],
            q_wxyz: [1.0; 4],
            position_cov_m2: [1.0; 9],
            yaw_var_rad2: 1.0,
            health: s,
        }),
        DeviceMsg::StatusV2(StatusV2Msg {
            t_us: t,
            frames_sent: s,
            tx_dropped: s,
            rx_errors: s,
            overruns: s,
            step_max_us: s,
            step_mean_us: s,
            i2c_errors: s,
            adc_saturations: s,
            health: s,
        }),
        DeviceMsg::Status(Status {
            t_us: t,
            frames_sent: s,
            tx_dropped: s,
            rx_errors: s,
            overruns: s,
            step_max_us: s,
            step_mean_us: s,
            i2c_errors: s,
            adc_saturations: s,
            health: s,
            lock_state: u8::MAX,
            lock_phase_us: f32::MAX,
            clock_error_ppm: f32::MIN,
            dark_valid: true,
            dark_v: [f32::NAN; 9],
        }),
        DeviceMsg::Log(Log {
            t_us: t,
            level: LogLevel::Error,
            text,
        }),
        DeviceMsg::Pong(s),
        DeviceMsg::SelftestReportV3(largest_selftest_v3()),
        DeviceMsg::SelftestReport(largest_selftest()),
    ]
    .into_iter()
    .map(|msg| Frame { seq: s, msg })
    .collect()
}

fn largest_selftest() -> SelftestReport {
    SelftestReport {
        t_us: u64::MAX,
        reset_srs: [0xFF; 2],
        core_hz: u32::MAX,
        clock_flags: 0xFF,
        imu_chip_id: 0xFF,
        imu_address: 0xFF,
        imu_reconfigurations: u32::MAX,
        imu_bus_clears: u32::MAX,
        adc_led_count: 0xFF,
        adc_mean_x16: [u16::MAX; SELFTEST_ADC_CHANNELS],
        adc_noise_x16: [u16::MAX; SELFTEST_ADC_CHANNELS],
        adc_samples: u16::MAX,
        adc_timeouts: u32::MAX,
        link: 0xFF,
        stack_peak_bytes: u32::MAX,
        stack_capacity_bytes: u32::MAX,
        firmware_version: [u16::MAX; 3],
        image_hash: u32::MAX,
    }
}

fn largest_selftest_v3() -> SelftestReportV3Msg {
    let r = largest_selftest();
    SelftestReportV3Msg {
        t_us: r.t_us,
        reset_srs: r.reset_srs,
        core_hz: r.core_hz,
        clock_flags: r.clock_flags,
        imu_chip_id: r.imu_chip_id,
        imu_address: r.imu_address,
        imu_reconfigurations: r.imu_reconfigurations,
        imu_bus_clears: r.imu_bus_clears,
        adc_mean_x16: [u16::MAX; SELFTEST_V3_ADC_CHANNELS],
        adc_noise_x16: [u16::MAX; SELFTEST_V3_ADC_CHANNELS],
        adc_samples: r.adc_samples,
        adc_timeouts: r.adc_timeouts,
        link: r.link,
        stack_peak_bytes: r.stack_peak_bytes,
        stack_capacity_bytes: r.stack_capacity_bytes,
        firmware_version: r.firmware_version,
        image_hash: r.image_hash,
    }
}

#[test]
fn selftest_report_bound_is_tight_and_within_the_device_frame() {
    let f = Frame {
        seq: u32::MAX,
        msg: DeviceMsg::SelftestReport(largest_selftest()),
    };
    let mut buf = [0u8; MAX_FRAME_LEN];
    let postcard = postcard::to_slice(&f, &mut buf).unwrap();
    // seq varint + variant index + the payload at its bound.
    assert_eq!(
        postcard.len(),
        inlock_wire::size::VARINT_U32_MAX + 1 + inlock_wire::size::SELFTEST_REPORT_MAX
    );
    // The longest device message: it sets the device frame bound.
    assert_eq!(enc(&f).len(), DEVICE_MAX_FRAME_LEN);
    assert_eq!(decode::<DeviceMsg>(&enc(&f)).unwrap(), f);
    let old = Frame {
        seq: u32::MAX,
        msg: DeviceMsg::SelftestReportV3(largest_selftest_v3()),
    };
    assert_eq!(
        postcard::to_slice(&old, &mut buf).unwrap().len(),
        inlock_wire::size::VARINT_U32_MAX + 1 + inlock_wire::size::SELFTEST_REPORT_V3_MAX
    );
    assert_eq!(decode::<DeviceMsg>(&enc(&old)).unwrap(), old);
    let req = Frame {
        seq: 9,
        msg: HostMsg::Selftest,
    };
    assert_eq!(decode::<HostMsg>(&enc(&req)).unwrap(), req);
}

#[test]
fn largest_messages_fit_and_bounds_are_tight() {
    let mut longest = 0;
    for f in largest_device_frames() {
        let raw = enc(&f);
        assert!(
            raw.len() <= DEVICE_MAX_FRAME_LEN,
            "{} > {DEVICE_MAX_FRAME_LEN}",
            raw.len()
        );
        longest = longest.max(raw.len());
        let back = decode::<DeviceMsg>(&raw).unwrap();
        // NaN != NaN, so compare the re-encoding instead of the values.
        assert_eq!(enc(&back), raw);
    }
    assert_eq!(
        longest, DEVICE_MAX_FRAME_LEN,
        "the device bound is not reached: loosen or fix it"
    );

    let bytes = heapless::Vec::from_slice(&[0xAB; SET_CONFIG_MAX]).unwrap();
    let f = Frame {
        seq: u32::MAX,
        msg: HostMsg::SetConfig(SetConfig {
            config_hash: u32::MAX,
            bytes,
        }),
    };
    let raw = enc(&f);
    assert_eq!(raw.len(), HOST_MAX_FRAME_LEN);
    assert_eq!(decode::<HostMsg>(&raw).unwrap(), f);
    assert_eq!(MAX_FRAME_LEN, HOST_MAX_FRAME_LEN.max(DEVICE_MAX_FRAME_LEN));
}

#[test]
fn encode_reports_small_buffers() {
    let f = &device_frames()[2];
    let need = enc(f).len();
    let mut small = vec![0u8; need - 1];
    assert!(matches!(
        encode(f, &mut small),
        Err(EncodeError::BufferTooSmall { .. })
    ));
}

#[test]
fn decode_errors_by_cause() {
    let good = enc(&device_frames()[1]);
    assert_eq!(
        decode::<DeviceMsg>(&[0]).unwrap_err().cause(),
        ErrorCause::Empty
    );
    assert_eq!(
        decode::<DeviceMsg>(&[]).unwrap_err().cause(),
        ErrorCause::Empty
    );
    let long = vec![0x01u8; DEVICE_MAX_FRAME_LEN];
    assert_eq!(
        decode::<DeviceMsg>(&long).unwrap_err().cause(),
        ErrorCause::TooLong
    );
    // A code byte pointing past the end.
    assert_eq!(
        decode::<DeviceMsg>(&[0x09, 1, 2, 0]).unwrap_err().cause(),
        ErrorCause::Cobs
    );
    // A flipped data bit.
    let mut flipped = good.clone();
    flipped[5] ^= 0x10;
    assert_eq!(
        decode::<DeviceMsg>(&flipped).unwrap_err().cause(),
        ErrorCause::Crc
    );
    // Too short for a CRC.
    assert_eq!(
        decode::<DeviceMsg>(&[0x03, 1, 2, 0]).unwrap_err().cause(),
        ErrorCause::Crc
    );
    // Valid CRC, unknown variant (a newer protocol's message).
    let mut payload = vec![0x01, 0x7F];
    payload.extend_from_slice(&inlock_wire::frame::CRC32.checksum(&payload).to_le_bytes());
    let mut raw = vec![0u8; 16];
    let n = inlock_wire::cobs::encode(&payload, &mut raw).unwrap();
    raw.truncate(n);
    raw.push(0);
    assert_eq!(
        decode::<DeviceMsg>(&raw).unwrap_err().cause(),
        ErrorCause::Postcard
    );
    // Valid CRC, a Pong followed by a stray byte.
    let mut payload = vec![0x01, 0x06, 0x05, 0x09];
    payload.extend_from_slice(&inlock_wire::frame::CRC32.checksum(&payload).to_le_bytes());
    let mut raw2 = vec![0u8; 16];
    let n2 = inlock_wire::cobs::encode(&payload, &mut raw2).unwrap();
    raw2.truncate(n2);
    let e = decode::<DeviceMsg>(&raw2).unwrap_err();
    assert_eq!(e, DecodeError::TrailingBytes { extra: 1 });
    assert_eq!(e.cause(), ErrorCause::Postcard);
}

/// Feeds `stream` to an accumulator in pieces of `piece` bytes; returns what came out.
fn split(stream: &[u8], piece: usize) -> (Vec<Vec<u8>>, Vec<ErrorCause>) {
    let mut acc = FrameAccumulator::<{ DEVICE_MAX_FRAME_LEN }>::new();
    let mut good = Vec::new();
    let mut bad = Vec::new();
    for mut input in stream.chunks(piece.max(1)) {
        while !input.is_empty() {
            let (used, chunk) = acc.feed(input);
            match chunk {
                Some(Chunk::Frame(raw)) => match decode::<DeviceMsg>(raw) {
                    Ok(_) => good.push(raw.to_vec()),
                    Err(e) => bad.push(e.cause()),
                },
                Some(Chunk::Empty) => bad.push(ErrorCause::Empty),
                Some(Chunk::TooLong { .. }) => bad.push(ErrorCause::TooLong),
                None => {}
            }
            input = &input[used..];
        }
    }
    (good, bad)
}

#[test]
fn accumulator_splits_frames_across_any_read_size() {
    let frames: Vec<Vec<u8>> = device_frames().iter().map(enc).collect();
    let stream: Vec<u8> = frames.concat();
    for piece in [1, 2, 3, 7, 13, 64, 1000] {
        let (good, bad) = split(&stream, piece);
        assert_eq!(good, frames, "piece {piece}");
        assert!(bad.is_empty());
    }
}

#[test]
fn accumulator_survives_noise_and_counts_it() {
    let frames: Vec<Vec<u8>> = device_frames().iter().map(enc).collect();
    let mut stream = vec![0u8]; // restart marker
    stream.extend_from_slice(&frames[0]);
    stream.extend_from_slice(&[0x55; 300]); // garbage longer than any frame…
    stream.push(0); // …closed by a delimiter
    stream.extend_from_slice(&frames[1]);
    stream.push(0); // doubled delimiter
    stream.extend_from_slice(&frames[2][..10]); // truncated frame…
    stream.push(0); // …cut short by a delimiter
    stream.extend_from_slice(&frames[3]);
    let (good, bad) = split(&stream, 5);
    assert_eq!(
        good,
        vec![frames[0].clone(), frames[1].clone(), frames[3].clone()]
    );
    // The truncated optical frame's first code byte (0x18) points past its 10 bytes: COBS.
    assert_eq!(
        bad,
        vec![
            ErrorCause::Empty,
            ErrorCause::TooLong,
            ErrorCause::Empty,
            ErrorCause::Cobs
        ]
    );
}

#[test]
fn discard_pending_drops_a_partial_frame() {
    let raw = enc(&device_frames()[1]);
    let mut acc = FrameAccumulator::<{ MAX_FRAME_LEN }>::new();
    assert_eq!(acc.feed(&raw[..5]), (5, None));
    assert_eq!(acc.discard_pending(), 5);
    let (used, chunk) = acc.feed(&raw);
    assert_eq!(used, raw.len());
    assert_eq!(chunk, Some(Chunk::Frame(&raw[..])));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Arbitrary bytes never panic the decoder, in either form, and never decode to a frame
    /// whose re-encoding differs from the input (a CRC collision would show up here).
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let a = decode::<DeviceMsg>(&bytes);
        let mut copy = bytes.clone();
        let b = decode_in_place::<DeviceMsg>(&mut copy);
        prop_assert_eq!(a.is_ok(), b.is_ok());
        if let Ok(f) = a {
            let trimmed = bytes.strip_suffix(&[0]).unwrap_or(&bytes);
            let mut re = enc(&f);
            re.pop();
            prop_assert_eq!(re.as_slice(), trimmed);
        }
        let _ = decode::<HostMsg>(&bytes);
        let (_good, _bad) = split(&bytes, 17);
    }

    /// Every good frame survives any amount of noise between frames, provided the noise is
    /// closed by a delimiter.
    #[test]
    fn good_frames_survive_noise(
        // One noise burst before each of the twelve frames of `device_frames`.
        noise in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..300), 12),
        piece in 1usize..80,
    ) {
        let frames: Vec<Vec<u8>> = device_frames().iter().map(enc).collect();
        let mut stream = Vec::new();
        for (f, n) in frames.iter().zip(&noise) {
            stream.extend_from_slice(n);
            stream.push(0);
            stream.extend_from_slice(f);
        }
        let (good, _bad) = split(&stream, piece);
        // Noise may itself decode as a frame only with a matching CRC (2^-32): every good frame
        // must be there, in order.
        let kept: Vec<&Vec<u8>> = good.iter().filter(|g| frames.contains(g)).collect();
        prop_assert_eq!(kept.len(), frames.len());
    }

    /// Single bit flips are always caught (CRC-32 detects every 1-bit error).
    #[test]
    fn single_bit_flips_are_rejected(which in 0usize..7, bit in 0usize..1000) {
        let raw = enc(&device_frames()[which]);
        let body = raw.len() - 1; // flipping the delimiter's bits is a different fault
        let mut bad = raw.clone();
        bad[(bit / 8) % body] ^= 1 << (bit % 8);
        prop_assert!(decode::<DeviceMsg>(&bad).is_err());
    }
}
