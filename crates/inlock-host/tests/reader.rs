//! `FrameReader` over arbitrary `Read` implementations and arbitrary bytes.

use std::io::Read;

use inlock_host::{Event, FrameReader};
use inlock_test_device::frames::{device_stream, encode_all};
use proptest::prelude::*;

/// A reader that hands out its data in the given chunk sizes (cycled), like a serial port.
struct Chunky<'a> {
    data: &'a [u8],
    sizes: Vec<usize>,
    i: usize,
}

impl Read for Chunky<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let want = self.sizes[self.i % self.sizes.len()].max(1);
        self.i += 1;
        let n = want.min(buf.len()).min(self.data.len());
        buf[..n].copy_from_slice(&self.data[..n]);
        self.data = &self.data[n..];
        Ok(n)
    }
}

fn read_all<R: Read>(r: R) -> (Vec<Vec<u8>>, inlock_host::LinkStats) {
    let mut reader = FrameReader::new(r);
    let mut good = Vec::new();
    loop {
        match reader.next_event().expect("in-memory reads do not fail") {
            Event::Frame { raw, .. } => good.push(raw.to_vec()),
            Event::Eof => break,
            _ => {}
        }
    }
    (good, reader.stats().clone())
}

#[test]
fn reads_files_slices_and_chunked_streams_alike() {
    let raws = encode_all(&device_stream(300));
    let stream = raws.concat();
    let (a, sa) = read_all(&stream[..]);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("stream.bin");
    std::fs::write(&p, &stream).unwrap();
    let (b, _) = read_all(std::fs::File::open(&p).unwrap());
    let (c, _) = read_all(Chunky {
        data: &stream,
        sizes: vec![1, 7, 3, 200, 2],
        i: 0,
    });
    assert_eq!(a, raws);
    assert_eq!(b, raws);
    assert_eq!(c, raws);
    assert_eq!((sa.frames, sa.dropped, sa.errors()), (300, 0, 0));
    assert_eq!(sa.bytes, stream.len() as u64);
}

#[test]
fn sequence_gaps_count_drops_and_restarts() {
    let raws = encode_all(&device_stream(100));
    // Frames 10..15 lost; then the device restarts (sequence from 0 again).
    let mut s: Vec<u8> = raws[..10].concat();
    s.extend(raws[15..50].concat());
    s.extend(raws[..5].concat());
    let (_, st) = read_all(&s[..]);
    assert_eq!(st.dropped, 5);
    assert_eq!(st.seq_restarts, 1);
    assert_eq!(st.frames, 10 + 35 + 5);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Arbitrary noise between frames, arbitrary read sizes: never a panic, never an error,
    /// and every frame preceded by a delimiter comes out intact.
    #[test]
    fn noise_never_costs_a_delimited_frame(
        noise in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..200), 20),
        sizes in proptest::collection::vec(1usize..300, 1..8),
    ) {
        let raws = encode_all(&device_stream(20));
        let mut s = Vec::new();
        for (r, n) in raws.iter().zip(&noise) {
            s.extend_from_slice(n);
            s.push(0);
            s.extend_from_slice(r);
        }
        let (good, st) = read_all(Chunky { data: &s, sizes, i: 0 });
        let kept: Vec<&Vec<u8>> = good.iter().filter(|g| raws.contains(g)).collect();
        prop_assert_eq!(kept.len(), raws.len());
        prop_assert_eq!(st.bytes, s.len() as u64);
    }

    /// Pure noise: no panic, every byte accounted for.
    #[test]
    fn pure_noise(bytes in proptest::collection::vec(any::<u8>(), 0..3000)) {
        let (_, st) = read_all(&bytes[..]);
        prop_assert_eq!(st.bytes, bytes.len() as u64);
    }
}
