//! The `device` feature's encoder (the firmware's): the variants only older protocol versions
//! sent are refused, every other variant keeps its index, and decoding still reads them all.
//! `cargo test -p inlock-wire --features device`.
#![cfg(feature = "device")]

use inlock_wire::*;

fn enc(msg: DeviceMsg) -> Result<Vec<u8>, EncodeError> {
    let mut buf = [0u8; DEVICE_MAX_FRAME_LEN];
    encode(&Frame { seq: 1, msg }, &mut buf).map(<[u8]>::to_vec)
}

#[test]
fn read_only_variants_are_refused() {
    for msg in [
        DeviceMsg::EstimateV1(EstimateV1Msg {
            t_us: 1,
            position_m: [0.0; 3],
            velocity_body_m_s: [0.0; 2],
            q_wxyz: [1.0, 0.0, 0.0, 0.0],
            position_cov_m2: [0.0; 9],
            yaw_var_rad2: 0.0,
            health: 0,
        }),
        DeviceMsg::StatusV2(StatusV2Msg::default()),
        DeviceMsg::SelftestReportV3(SelftestReportV3Msg::default()),
    ] {
        assert!(enc(msg.clone()).is_err(), "{msg:?} encoded");
    }
}

#[test]
fn sent_variants_keep_their_indices() {
    // postcard: the sequence number (1), then the variant index, then the payload; COBS puts
    // one code byte in front (no zero byte among the first two here).
    let pong = enc(DeviceMsg::Pong(7)).unwrap();
    assert_eq!(&pong[1..3], &[1, 6]);
    let status = enc(DeviceMsg::Status(Status {
        t_us: 1,
        ..Status::default()
    }))
    .unwrap();
    assert_eq!(&status[1..3], &[1, 9]);
    let report = SelftestReport {
        t_us: 1,
        adc_led_count: 3,
        ..SelftestReport::default()
    };
    let raw = enc(DeviceMsg::SelftestReport(report)).unwrap();
    assert_eq!(&raw[1..3], &[1, 10]);
    assert_eq!(
        decode::<DeviceMsg>(&raw).unwrap().msg,
        DeviceMsg::SelftestReport(report)
    );
}
