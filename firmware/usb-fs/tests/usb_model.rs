//! The driver and the CDC-ACM link against the model of the USB-FS engine (tests/engine), driven
//! by a host that runs USB 2.0 transfers token by token (tests/rig), every descriptor read back
//! and checked by an independent parser (tests/parse).

mod engine;
mod parse;
mod rig;

use engine::Handshake;
use inlock_usb_fs::identity;
use rig::{Rig, setup};
use usb_device::device::UsbDeviceState;

const GET_DESCRIPTOR: u8 = 6;
const SET_ADDRESS: u8 = 5;
const SET_FEATURE: u8 = 3;
const CLEAR_FEATURE: u8 = 1;
const SET_LINE_CODING: u8 = 0x20;
const GET_LINE_CODING: u8 = 0x21;
const SET_CONTROL_LINE_STATE: u8 = 0x22;
const ADDRESS: u8 = 7;

/// The control requests of a Linux host enumerating a device, in usbmon's text format
/// (Documentation/usb/usbmon.rst: "s bmRequestType bRequest wValue wIndex wLength"), as recorded
/// by usbmon on a Linux 3.x host: https://camelnote.blogspot.com/2013/11/usb-protocol.html (the
/// first device descriptor read at address 0 with wLength 64, then at the assigned address with
/// 18, the configuration with 9 and then wTotalLength (32 for that device, ours has its own),
/// string 0 and the strings in language 0x0409 with wLength 255). SET_ADDRESS does not appear in
/// usbmon's text (the host controller driver issues it); the hub driver sends it between the
/// first descriptor read and the second, after a second port reset. The class requests at the end
/// are the Linux cdc-acm driver's: SET_LINE_CODING 9600 8N1 when it binds, SET_CONTROL_LINE_STATE
/// DTR|RTS when a program opens /dev/ttyACM0 (CDC PSTN 1.2 6.3.10 / 6.3.12 layouts).
const LINUX_ENUMERATION: &[&str] = &[
    "S Ci:2:000:0 s 80 06 0100 0000 0040 64 <",
    "RESET",
    "SET_ADDRESS",
    "S Ci:2:007:0 s 80 06 0100 0000 0012 18 <",
    "S Ci:2:007:0 s 80 06 0200 0000 0009 9 <",
    "S Ci:2:007:0 s 80 06 0200 0000 TOTAL <",
    "S Ci:2:007:0 s 80 06 0300 0000 00ff 255 <",
    "S Ci:2:007:0 s 80 06 0302 0409 00ff 255 <",
    "S Ci:2:007:0 s 80 06 0301 0409 00ff 255 <",
    "S Ci:2:007:0 s 80 06 0303 0409 00ff 255 <",
    "S Co:2:007:0 s 00 09 0001 0000 0000 0",
    "S Co:2:007:0 s 21 20 0000 0000 0007 7 = 80250000 000008",
    "S Co:2:007:0 s 21 22 0003 0000 0000 0",
];

/// What the enumeration read back.
struct Enumerated {
    device: parse::Device,
    config: parse::Configuration,
    endpoints: (u8, u8, u8),
    strings: Vec<String>,
}

/// A usbmon `S` line's words and its setup fields (`S Cx:bus:dev:ep s bmRequestType bRequest
/// wValue wIndex wLength len [< | = data]`); a wLength of `TOTAL` stands for the configuration's
/// wTotalLength, `total`, read just before.
fn usbmon_setup(line: &str, total: u16) -> (Vec<&str>, u8, u8, u16, u16, u16) {
    let f: Vec<&str> = line.split_whitespace().collect();
    let rt = u8::from_str_radix(f[3], 16).unwrap();
    let req = u8::from_str_radix(f[4], 16).unwrap();
    let value = u16::from_str_radix(f[5], 16).unwrap();
    let index = u16::from_str_radix(f[6], 16).unwrap();
    let length = if f[7] == "TOTAL" {
        total
    } else {
        u16::from_str_radix(f[7], 16).unwrap()
    };
    (f, rt, req, value, index, length)
}

fn hex_bytes(s: &str) -> Vec<u8> {
    let s: String = s.chars().filter(|c| !c.is_whitespace()).collect();
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// Replays [`LINUX_ENUMERATION`] against the rig.
fn enumerate(rig: &mut Rig) -> Enumerated {
    rig.bus_reset();
    let mut device = None;
    let mut config_head = Vec::new();
    let mut config = None;
    let mut strings = Vec::new();
    for line in LINUX_ENUMERATION {
        match *line {
            "RESET" => rig.bus_reset(),
            "SET_ADDRESS" => {
                rig.control_out(setup(0x00, SET_ADDRESS, ADDRESS.into(), 0, 0), &[])
                    .expect("SET_ADDRESS");
                rig.addr = ADDRESS;
            }
            _ => {
                let total = match config_head.get(2..4) {
                    Some(t) => u16::from_le_bytes([t[0], t[1]]),
                    None => 0,
                };
                let (f, rt, req, value, index, length) = usbmon_setup(line, total);
                let s = setup(rt, req, value, index, length);
                if rt & 0x80 != 0 {
                    let answer = rig
                        .control_in(s)
                        .unwrap_or_else(|h| panic!("{line}: {h:?}"));
                    match (value >> 8, value & 0xFF) {
                        (1, _) => {
                            // With wLength 64 the device still sends exactly 18 bytes.
                            device = Some(parse::device(&answer).expect("device descriptor"));
                        }
                        (2, _) if length == 9 => {
                            assert_eq!(answer.len(), 9, "configuration header");
                            config_head = answer;
                        }
                        (2, _) => {
                            config = Some(parse::configuration(&answer).expect("configuration"));
                        }
                        (3, 0) => assert_eq!(answer, vec![4, 3, 0x09, 0x04], "LANGID en-US"),
                        (3, _) => strings.push(parse::string(&answer).expect("string")),
                        _ => unreachable!(),
                    }
                } else {
                    let data = f
                        .iter()
                        .position(|w| *w == "=")
                        .map(|p| hex_bytes(&f[p + 1..].join("")));
                    rig.control_out(s, data.as_deref().unwrap_or(&[]))
                        .unwrap_or_else(|h| panic!("{line}: {h:?}"));
                }
            }
        }
    }
    let config = config.expect("configuration read");
    let endpoints = parse::cdc_acm(&config).expect("CDC-ACM function");
    Enumerated {
        device: device.expect("device descriptor read"),
        config,
        endpoints,
        strings,
    }
}

fn configured_rig() -> (Rig, Enumerated) {
    let mut rig = Rig::new();
    let e = enumerate(&mut rig);
    assert_eq!(rig.link.state(), UsbDeviceState::Configured);
    (rig, e)
}

#[test]
fn enumerates_as_a_teensy_serial_device_like_a_linux_host_sees_it() {
    let (rig, e) = configured_rig();
    let d = &e.device;
    assert_eq!(d.bcd_usb, 0x0200);
    assert_eq!((d.vid, d.pid), (0x16C0, 0x0483), "PJRC's Teensy serial IDs");
    assert_eq!(d.class, 0x02, "CDC device class");
    assert_eq!(d.max_packet_size0, 64, "EP0 of 64 bytes");
    assert_eq!(d.num_configurations, 1);
    assert!(d.i_manufacturer != 0 && d.i_product != 0 && d.i_serial != 0);
    // Strings in the order read: product (index 2), manufacturer (1), serial (3).
    assert_eq!(
        e.strings,
        vec![identity::PRODUCT, identity::MANUFACTURER, rig::SERIAL]
    );
    assert!(e.strings[0].contains("InLock"));
    assert_eq!(e.config.interfaces.len(), 2);
    assert_eq!(e.config.value, 1);
    // The endpoints the descriptors name are the ones the engine was told to serve.
    let (notify, data_out, data_in) = e.endpoints;
    let eng = rig.model.engine();
    for (addr, tx) in [(notify, true), (data_out, false), (data_in, true)] {
        let bits = eng.endpt[usize::from(addr & 0x0F)];
        let dir = if tx { 0x04 } else { 0x08 };
        assert!(
            bits & dir != 0,
            "endpoint {addr:#04x}: ENDPT {bits:#04x} lacks its direction"
        );
        assert!(
            bits & 0x10 != 0,
            "endpoint {addr:#04x}: SETUP must be refused (EPCTLDIS)"
        );
    }
    assert_eq!(
        eng.endpt[0] & 0x0D,
        0x0D,
        "EP0: handshake, TX and RX enabled"
    );
    assert_eq!(
        eng.addr, ADDRESS,
        "address taken after the SET_ADDRESS status stage"
    );
}

/// A real CDC-ACM device's enumeration by a current Linux host (ehci-pci, full speed), in
/// usbmon's text: the trace of a 0658:0200 serial device posted to the linux-usb mailing list
/// ("Re: [REGRESSION] Re: [PATCH 0/3] USB: core: Don't overwrite device descriptor during
/// reinitialization", 27 March 2024), its control requests to the device in order, with each
/// completion's status (`0` done, `-32` stalled). Here SET_ADDRESS shows (address 5), and the host
/// asks three times for the device qualifier, which a full-speed-only device must refuse with a
/// request error (USB 2.0 9.6.2): that device stalled it, and so must ours, or the host reads
/// our answer as a high-speed capability. That device had no strings; the host then configures
/// and sets 9600 8N1 as the cdc-acm driver binds.
const LINUX_CDC_ACM_ENUMERATION: &[(&str, i32)] = &[
    ("S Ci:1:000:0 s 80 06 0100 0000 0040 64 <", 0),
    ("RESET", 0),
    ("S Co:1:000:0 s 00 05 0005 0000 0000 0", 0),
    ("S Ci:1:005:0 s 80 06 0100 0000 0012 18 <", 0),
    ("S Ci:1:005:0 s 80 06 0600 0000 000a 10 <", -32),
    ("S Ci:1:005:0 s 80 06 0600 0000 000a 10 <", -32),
    ("S Ci:1:005:0 s 80 06 0600 0000 000a 10 <", -32),
    ("S Ci:1:005:0 s 80 06 0200 0000 0009 9 <", 0),
    ("S Ci:1:005:0 s 80 06 0200 0000 TOTAL <", 0),
    ("S Co:1:005:0 s 00 09 0001 0000 0000 0", 0),
    ("S Co:1:005:0 s 21 20 0000 0000 0007 7 = 80250000 000008", 0),
];

#[test]
fn a_real_cdc_acm_enumeration_replays_with_the_same_outcomes() {
    let mut rig = Rig::new();
    rig.bus_reset();
    let mut total = 0u16;
    let mut config = None;
    for &(line, status) in LINUX_CDC_ACM_ENUMERATION {
        if line == "RESET" {
            rig.bus_reset();
            continue;
        }
        let (f, rt, req, value, index, length) = usbmon_setup(line, total);
        let s = setup(rt, req, value, index, length);
        let outcome = if rt & 0x80 != 0 {
            rig.control_in(s).map(|answer| match (value >> 8, length) {
                (1, _) => {
                    let d = parse::device(&answer).expect("device descriptor");
                    assert_eq!(d.max_packet_size0, 64, "{line}");
                }
                (2, 9) => total = u16::from_le_bytes([answer[2], answer[3]]),
                (2, _) => {
                    assert_eq!(answer.len(), usize::from(total), "{line}");
                    config = Some(parse::configuration(&answer).expect("configuration"));
                }
                _ => {}
            })
        } else {
            let data = f
                .iter()
                .position(|w| *w == "=")
                .map(|p| hex_bytes(&f[p + 1..].join("")));
            let r = rig.control_out(s, data.as_deref().unwrap_or(&[]));
            if req == SET_ADDRESS && r.is_ok() {
                rig.addr = value as u8;
            }
            r
        };
        match (status, outcome) {
            (0, Ok(())) | (-32, Err(Handshake::Stall)) => {}
            (want, got) => panic!("{line}: the real device completed with {want}, ours {got:?}"),
        }
    }
    let config = config.expect("configuration read");
    parse::cdc_acm(&config).expect("CDC-ACM function");
    assert_eq!(rig.link.state(), UsbDeviceState::Configured);
    assert_eq!(rig.model.engine().addr, 5, "the capture's address");
}

#[test]
fn line_coding_round_trips_and_134_baud_requests_the_bootloader() {
    let (mut rig, _) = configured_rig();
    assert!(
        !rig.reboot_requested,
        "9600 baud from the cdc-acm driver is no reboot request"
    );
    // 115200 8N1, read back.
    let coding = [0x00, 0xC2, 0x01, 0x00, 0x00, 0x00, 0x08];
    rig.control_out(setup(0x21, SET_LINE_CODING, 0, 0, 7), &coding)
        .unwrap();
    let back = rig
        .control_in(setup(0xA1, GET_LINE_CODING, 0, 0, 7))
        .unwrap();
    assert_eq!(back, coding);
    assert!(!rig.reboot_requested);
    // 134 baud: what teensy_loader_cli -s and `cargo xtask flash` send.
    let reboot = [134, 0, 0, 0, 0, 0, 8];
    rig.control_out(setup(0x21, SET_LINE_CODING, 0, 0, 7), &reboot)
        .unwrap();
    assert!(rig.reboot_requested, "134 baud must request the bootloader");
    assert_eq!(identity::REBOOT_BAUD, 134);
}

#[test]
fn bulk_out_fills_both_banks_and_arrives_in_order() {
    let (mut rig, e) = configured_rig();
    let ep = usize::from(e.endpoints.1);
    let data: Vec<u8> = (0..1000u32).map(|i| (i * 7 + 3) as u8).collect();
    // Two packets back to back without the device's interrupt in between: the second must land
    // in the other bank (ping-pong), not be NAKed.
    let (a, b) = (&data[..64], &data[64..128]);
    let bank0 = rig.model.engine().odd[ep][0];
    assert_eq!(rig.model.out(ADDRESS, ep, a, false), Handshake::Ack);
    assert_eq!(
        rig.model.out(ADDRESS, ep, b, true),
        Handshake::Ack,
        "second bank armed"
    );
    assert_eq!(
        rig.model.engine().odd[ep][0],
        bank0,
        "two packets: bank pointer back"
    );
    assert_eq!(
        rig.model.out(ADDRESS, ep, &data[128..192], false),
        Handshake::Nak,
        "both banks full until the device reads"
    );
    rig.settle();
    rig.out_data1 = false;
    rig.bulk_out(ep, &data[128..]).unwrap();
    rig.settle();
    assert_eq!(rig.rx.bytes, data, "every byte once, in order");
    assert_eq!(rig.model.engine().toggle_drops, 0);
}

#[test]
fn a_retried_out_packet_is_delivered_once() {
    let (mut rig, e) = configured_rig();
    let ep = usize::from(e.endpoints.1);
    rig.bulk_out(ep, b"first").unwrap();
    // The device's ACK was lost: the host sends the same packet with the same toggle again.
    rig.out_data1 = !rig.out_data1;
    rig.bulk_out(ep, b"first").unwrap();
    rig.bulk_out(ep, b"second").unwrap();
    rig.settle();
    assert_eq!(rig.rx.bytes, b"firstsecond");
    assert_eq!(
        rig.model.engine().toggle_drops,
        1,
        "the repeat was dropped by the DTS check"
    );
}

#[test]
fn bulk_in_uses_both_banks_with_alternating_toggles() {
    let (mut rig, e) = configured_rig();
    let ep = usize::from(e.endpoints.2 & 0x0F);
    let data: Vec<u8> = (0..700u32).map(|i| (i * 13 + 1) as u8).collect();
    rig.tx.0.extend(data.iter().copied());
    rig.isr(true);
    let owned = |rig: &Rig| {
        let eng = rig.model.engine();
        (
            eng.word0[ep * 4 + 2] & 0x80 != 0,
            eng.word0[ep * 4 + 3] & 0x80 != 0,
        )
    };
    assert_eq!(
        owned(&rig),
        (true, true),
        "two IN packets queued, EVEN and ODD"
    );
    let mut got = Vec::new();
    for _ in 0..100 {
        match rig.bulk_in(ep) {
            Ok(p) => got.extend(p),
            Err(Handshake::Nak) => rig.isr(true),
            Err(h) => panic!("bulk IN: {h:?}"),
        }
        if got.len() >= data.len() {
            break;
        }
    }
    assert_eq!(got, data);
}

#[test]
fn a_halted_bulk_endpoint_stalls_and_restarts_at_data0() {
    let (mut rig, e) = configured_rig();
    let in_addr = e.endpoints.2;
    let ep = usize::from(in_addr & 0x0F);
    rig.tx.0.extend(b"abc");
    rig.isr(true);
    assert_eq!(rig.bulk_in(ep).unwrap(), b"abc");
    assert!(rig.in_data1, "next toggle DATA1");
    rig.control_out(setup(0x02, SET_FEATURE, 0, in_addr.into(), 0), &[])
        .unwrap();
    assert_eq!(rig.model.in_token(ADDRESS, ep), Err(Handshake::Stall));
    rig.settle();
    rig.control_out(setup(0x02, CLEAR_FEATURE, 0, in_addr.into(), 0), &[])
        .unwrap();
    // USB 2.0 9.4.5: after ClearFeature(ENDPOINT_HALT) the toggle is DATA0 again.
    rig.in_data1 = false;
    rig.tx.0.extend(b"def");
    rig.isr(true);
    assert_eq!(rig.bulk_in(ep).unwrap(), b"def");
}

#[test]
fn an_unsupported_request_stalls_ep0_and_the_next_one_works() {
    let (mut rig, _) = configured_rig();
    // A vendor request: not ours.
    assert_eq!(
        rig.control_in(setup(0xC0, 0x55, 0, 0, 4)),
        Err(Handshake::Stall)
    );
    let d = rig
        .control_in(setup(0x80, GET_DESCRIPTOR, 0x0100, 0, 18))
        .unwrap();
    assert_eq!(parse::device(&d).unwrap().vid, 0x16C0);
}

#[test]
fn a_host_that_stops_reading_never_blocks_the_device() {
    let (mut rig, _) = configured_rig();
    // The host sends no IN token any more; the application keeps queueing telemetry.
    let mut queued = 0usize;
    for i in 0..200u32 {
        rig.tx.0.extend(std::iter::repeat_n(i as u8, 50));
        queued += 50;
        rig.isr(true);
    }
    // The device took what its buffers hold (two IN banks + usbd-serial's write buffer) and left
    // the rest to the firmware's ring, whose owner drops and counts frames once it is full.
    let taken = queued - rig.tx.0.len();
    assert!(
        taken > 0 && taken <= 2 * 64 + 128,
        "device took {taken} bytes"
    );
    assert!(rig.isr_runs >= 200);
}

#[test]
fn a_disconnected_host_then_a_new_enumeration() {
    let (mut rig, _) = configured_rig();
    rig.tx.0.extend(b"lost in the unplug");
    rig.isr(true);
    // Unplug (SE0 on the bus: the engine reports a reset) and plug into another host.
    rig.bus_reset();
    assert_eq!(rig.link.state(), UsbDeviceState::Default);
    assert_eq!(rig.model.engine().addr, 0, "address 0 after a bus reset");
    rig.isr(true); // the firmware keeps servicing: nothing blocks
    let e = enumerate(&mut rig);
    assert_eq!(rig.link.state(), UsbDeviceState::Configured);
    let ep = usize::from(e.endpoints.2 & 0x0F);
    rig.tx.0.clear();
    rig.in_data1 = false;
    rig.tx.0.extend(b"hello again");
    rig.isr(true);
    assert_eq!(
        rig.bulk_in(ep).unwrap(),
        b"hello again",
        "fresh toggles after the reset"
    );
}

#[test]
fn control_read_longer_than_ep0_spans_packets() {
    let (mut rig, _) = configured_rig();
    // The whole configuration descriptor in one request (more than 64 bytes: two packets,
    // DATA1 then DATA0, checked by the rig).
    let head = rig
        .control_in(setup(0x80, GET_DESCRIPTOR, 0x0200, 0, 9))
        .unwrap();
    let total = u16::from_le_bytes([head[2], head[3]]);
    assert!(total > 64, "a CDC-ACM configuration is {total} bytes");
    let all = rig
        .control_in(setup(0x80, GET_DESCRIPTOR, 0x0200, 0, 255))
        .unwrap();
    assert_eq!(all.len(), usize::from(total));
    parse::configuration(&all).unwrap();
    // SET_CONTROL_LINE_STATE reaches the class (DTR).
    rig.control_out(setup(0x21, SET_CONTROL_LINE_STATE, 1, 0, 0), &[])
        .unwrap();
}

#[test]
fn the_parser_catches_every_wrong_length_and_a_wrong_endpoint_address() {
    let mut rig = Rig::new();
    enumerate(&mut rig);
    let cfg = rig
        .control_in(setup(0x80, GET_DESCRIPTOR, 0x0200, 0, 255))
        .unwrap();
    let good = parse::configuration(&cfg).unwrap();
    assert!(parse::cdc_acm(&good).is_ok());
    // Each descriptor's bLength one too long or too short: refused (or, where the shifted walk
    // happens to stay in bounds, the function no longer parses as CDC-ACM).
    let mut starts = Vec::new();
    let mut i = 0;
    while i < cfg.len() {
        starts.push(i);
        i += usize::from(cfg[i]);
    }
    for &s in &starts {
        for delta in [1i16, -1] {
            let mut bad = cfg.clone();
            bad[s] = (i16::from(bad[s]) + delta) as u8;
            let ok = parse::configuration(&bad).and_then(|c| parse::cdc_acm(&c).map(|_| ()));
            assert!(
                ok.is_err(),
                "bLength {delta:+} at offset {s} went unnoticed"
            );
        }
    }
    let mut bad = cfg.clone();
    bad[2] = bad[2].wrapping_add(1);
    assert!(
        parse::configuration(&bad).is_err(),
        "wTotalLength off by one"
    );
    // An endpoint descriptor naming another endpoint than the one the engine serves.
    let ep_desc = starts.iter().copied().find(|&s| cfg[s + 1] == 5).unwrap();
    let mut bad = cfg.clone();
    bad[ep_desc + 2] ^= 0x04;
    let c = parse::configuration(&bad).unwrap();
    let (n, _, _) = parse::cdc_acm(&c).unwrap();
    let eng = rig.model.engine();
    assert_eq!(
        eng.endpt[usize::from(n & 0x0F)] & 0x04,
        0,
        "the mutated address {n:#04x} names an endpoint the engine does not transmit on"
    );
}

#[test]
fn a_transfer_ending_on_a_full_packet_is_closed_by_a_zero_length_packet() {
    let (mut rig, e) = configured_rig();
    let ep = usize::from(e.endpoints.2 & 0x0F);
    rig.tx.0.extend([7u8; 128]);
    rig.isr(true);
    assert_eq!(rig.bulk_in(ep).unwrap().len(), 64);
    assert_eq!(rig.bulk_in(ep).unwrap().len(), 64);
    // Without it, a host reading more than 128 bytes would wait for the rest of the transfer.
    assert_eq!(
        rig.bulk_in(ep).unwrap(),
        Vec::<u8>::new(),
        "zero-length packet"
    );
    assert_eq!(rig.bulk_in(ep), Err(Handshake::Nak), "then nothing");
}
