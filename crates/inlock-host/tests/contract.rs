//! Contracts between the wire protocol and the estimator that only the host sees both sides of.

use inlock_core::Config;
use inlock_wire::{HostMsg, SET_CONFIG_MAX, SetConfig};

#[test]
fn the_paper_configuration_fits_in_set_config() {
    let mut buf = [0u8; 2048];
    let bytes = postcard::to_slice(&Config::paper_default(), &mut buf).expect("serialises");
    assert!(
        bytes.len() <= SET_CONFIG_MAX,
        "{} > {SET_CONFIG_MAX}",
        bytes.len()
    );
    let v = heapless::Vec::from_slice(bytes).expect("fits");
    let f = inlock_wire::Frame {
        seq: 1,
        msg: HostMsg::SetConfig(SetConfig {
            config_hash: 0,
            bytes: v,
        }),
    };
    let mut out = [0u8; inlock_wire::HOST_MAX_FRAME_LEN];
    let raw = inlock_wire::encode(&f, &mut out).expect("fits in a host frame");
    assert_eq!(inlock_wire::decode::<HostMsg>(raw).unwrap(), f);
}
