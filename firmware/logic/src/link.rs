//! The host link, independent of the transport: device messages become `inlock-wire` frames in the
//! transmit ring (whole frames or nothing, counted when dropped), and received bytes become host
//! commands through the wire crate's COBS accumulator (bad frames counted, never fatal).

use crate::hw::ByteSink;
use inlock_wire::{
    Chunk, DEVICE_MAX_FRAME_LEN, DeviceMsg, FRAME_DELIMITER, Frame, FrameAccumulator,
    HOST_MAX_FRAME_LEN, HostMsg,
};

/// Receive ring of the UART (firmware/teensy/src/uart.rs), bytes: host frames wait there while
/// the main loop is in an estimator step, so a whole SetConfig must fit (the app's test
/// `a_full_mode_set_config_fits_the_uart_receive_ring`); the protocol's largest possible host
/// frame, `HOST_MAX_FRAME_LEN`, is larger.
pub const RX_RING: usize = 512;

/// Frames out: sequence numbers and counters.
#[derive(Debug)]
pub struct Link<S> {
    sink: S,
    seq: u32,
    /// Frames queued since start.
    pub frames_sent: u32,
    /// Frames dropped because the ring was full or the message did not encode.
    pub tx_dropped: u32,
}

impl<S: ByteSink> Link<S> {
    /// A link writing into `sink`; the first byte is a delimiter that closes whatever the host
    /// had half-read before a reset.
    pub fn new(mut sink: S) -> Self {
        let _ = sink.push_all(&[FRAME_DELIMITER]);
        Link {
            sink,
            seq: 0,
            frames_sent: 0,
            tx_dropped: 0,
        }
    }

    /// Queues `msg` as one frame; false (and counted) if it was dropped.
    pub fn send(&mut self, msg: DeviceMsg) -> bool {
        let mut buf = [0u8; DEVICE_MAX_FRAME_LEN];
        let frame = Frame { seq: self.seq, msg };
        let ok = match inlock_wire::encode(&frame, &mut buf) {
            Ok(bytes) => self.sink.push_all(bytes),
            Err(_) => false,
        };
        // The sequence number advances for dropped frames too, so the host sees the gap.
        self.seq = self.seq.wrapping_add(1);
        if ok {
            self.frames_sent = self.frames_sent.wrapping_add(1);
        } else {
            self.tx_dropped = self.tx_dropped.wrapping_add(1);
        }
        ok
    }

    /// The sink (tests read what was sent).
    pub fn sink_mut(&mut self) -> &mut S {
        &mut self.sink
    }
}

/// Frames in: host commands from raw received bytes.
#[derive(Debug, Default)]
pub struct CommandReader {
    acc: FrameAccumulator<HOST_MAX_FRAME_LEN>,
    /// Frames that did not decode (CRC, COBS, postcard) or were too long.
    pub rx_errors: u32,
}

impl CommandReader {
    /// A reader with nothing pending.
    pub fn new() -> Self {
        CommandReader {
            acc: FrameAccumulator::new(),
            rx_errors: 0,
        }
    }

    /// Takes received bytes from the front of `bytes` up to and including the next command that
    /// decodes, and returns it; `None` once `bytes` is used up (a partial frame stays pending).
    /// One command at a time, so that the caller acts on each before the next is decoded and
    /// never holds several (a `SetConfig` is half a kilobyte) on its stack.
    pub fn next_command(&mut self, bytes: &mut &[u8]) -> Option<HostMsg> {
        while !bytes.is_empty() {
            let (used, chunk) = self.acc.feed(bytes);
            let cmd = match chunk {
                Some(Chunk::Frame(raw)) => match inlock_wire::decode::<HostMsg>(raw) {
                    Ok(frame) => Some(frame.msg),
                    Err(_) => {
                        self.rx_errors = self.rx_errors.wrapping_add(1);
                        None
                    }
                },
                Some(Chunk::TooLong { .. }) => {
                    self.rx_errors = self.rx_errors.wrapping_add(1);
                    None
                }
                Some(Chunk::Empty) | None => None,
            };
            *bytes = &bytes[used..];
            if cmd.is_some() {
                return cmd;
            }
        }
        None
    }
}

/// FNV-1a, 32 bit: the configuration hash carried in `Hello` and `SetConfig` (the wire
/// crate's, which the host uses too).
pub use inlock_wire::config_hash as fnv1a32;

#[cfg(test)]
mod tests {
    use super::*;

    use inlock_wire::Status;

    #[derive(Debug, Default)]
    pub struct VecSink {
        pub bytes: Vec<u8>,
        pub room: usize,
    }
    impl ByteSink for VecSink {
        fn push_all(&mut self, b: &[u8]) -> bool {
            if self.bytes.len() + b.len() > self.room {
                return false;
            }
            self.bytes.extend_from_slice(b);
            true
        }
    }

    fn frames(bytes: &[u8]) -> Vec<Frame<DeviceMsg>> {
        bytes
            .split_inclusive(|&b| b == 0)
            .filter(|f| f.len() > 1)
            .map(|f| inlock_wire::decode::<DeviceMsg>(f).expect("decodes"))
            .collect()
    }

    #[test]
    fn frames_decode_in_order_and_drops_leave_a_sequence_gap() {
        let mut link = Link::new(VecSink {
            bytes: vec![],
            room: 60,
        });
        assert_eq!(link.sink_mut().bytes, vec![0], "starts with a delimiter");
        assert!(link.send(DeviceMsg::Pong(7)));
        let status = Status {
            frames_sent: 123_456,
            ..Status::default()
        };
        // Fill until a frame no longer fits.
        let mut sent = 1;
        while link.send(DeviceMsg::Status(status)) {
            sent += 1;
        }
        assert_eq!(link.tx_dropped, 1);
        assert_eq!(link.frames_sent, sent);
        link.sink_mut().room = 1000;
        assert!(link.send(DeviceMsg::Pong(8)));
        let got = frames(&link.sink_mut().bytes);
        assert_eq!(got.len() as u32, sent + 1);
        assert_eq!(got[0].msg, DeviceMsg::Pong(7));
        assert_eq!(got.last().unwrap().msg, DeviceMsg::Pong(8));
        assert_eq!(
            got.last().unwrap().seq,
            sent + 1,
            "the dropped frame's seq is skipped"
        );
    }

    #[test]
    fn commands_survive_noise_split_reads_and_bad_crc() {
        let mut wire = Vec::new();
        let mut buf = [0u8; HOST_MAX_FRAME_LEN];
        wire.extend_from_slice(&[0x13, 0x37, 0x00]); // noise ending at a delimiter
        wire.extend_from_slice(
            inlock_wire::encode(
                &Frame {
                    seq: 0,
                    msg: HostMsg::Ping(42),
                },
                &mut buf,
            )
            .unwrap(),
        );
        let mut bad = inlock_wire::encode(
            &Frame {
                seq: 1,
                msg: HostMsg::Stop,
            },
            &mut buf,
        )
        .unwrap()
        .to_vec();
        bad[1] ^= 0x40; // corrupt a byte: CRC fails
        wire.extend_from_slice(&bad);
        wire.extend_from_slice(
            inlock_wire::encode(
                &Frame {
                    seq: 2,
                    msg: HostMsg::Start,
                },
                &mut buf,
            )
            .unwrap(),
        );
        let mut rx = CommandReader::new();
        let mut got = Vec::new();
        // Byte by byte, as the UART interrupt delivers them.
        for b in &wire {
            let mut rest = core::slice::from_ref(b);
            while let Some(m) = rx.next_command(&mut rest) {
                got.push(m);
            }
            assert!(rest.is_empty(), "every byte is taken");
        }
        assert_eq!(got, vec![HostMsg::Ping(42), HostMsg::Start]);
        assert_eq!(rx.rx_errors, 2, "the noise and the corrupted frame");
        // All at once: each command on its own call, the bytes after it left for the next.
        let mut rx = CommandReader::new();
        let mut rest = &wire[..];
        assert_eq!(rx.next_command(&mut rest), Some(HostMsg::Ping(42)));
        assert!(
            !rest.is_empty(),
            "the frames after the first are not consumed yet"
        );
        assert_eq!(rx.next_command(&mut rest), Some(HostMsg::Start));
        assert_eq!(rx.next_command(&mut rest), None);
        assert!(rest.is_empty());
        assert_eq!(rx.rx_errors, 2);
    }

    #[test]
    fn fnv1a_reference_values() {
        // Published FNV-1a 32-bit test vectors.
        assert_eq!(fnv1a32(b""), 0x811C_9DC5);
        assert_eq!(fnv1a32(b"a"), 0xE40C_292C);
        assert_eq!(fnv1a32(b"foobar"), 0xBF9C_F968);
    }
}
