//! Recordings: write, read back, cut at arbitrary offsets, refuse foreign and damaged files.

use std::path::Path;

use inlock_host::recording::*;
use inlock_host::scan;
use inlock_test_device::frames::{device_stream, encode_all};
use inlock_wire::{DeviceMsg, ErrorCause};

fn meta() -> RecordingMeta {
    RecordingMeta {
        source: "test:synthetic".into(),
        config_toml: "mode = \"paper\"\n".into(),
        calibration_toml: "k = [1.0, 1.0, 1.0]\n".into(),
        scenario_toml: Some("[receiver]\nheight_m = 0.0\n".into()),
    }
}

fn truth(i: u64) -> GroundTruth {
    GroundTruth {
        t_us: 1_000_000 + i * 10_000,
        position_m: [i as f64 * 0.01, 0.9, 0.0],
        q_wxyz: [1.0, 0.0, 0.0, 0.0],
    }
}

/// Writes `n` frames (ground truth after every third) and returns the raw frames.
fn write(path: &Path, n: usize) -> Vec<Vec<u8>> {
    let raws = encode_all(&device_stream(n));
    let mut w = RecordingWriter::create(path, &meta()).unwrap();
    for (i, raw) in raws.iter().enumerate() {
        w.write_raw(5_000 + i as u64 * 1000, raw).unwrap();
        if i % 3 == 2 {
            w.write_ground_truth(&truth(i as u64)).unwrap();
        }
    }
    w.write_rejected(9_999_999, &[1, 2, 3, 0], ErrorCause::Crc, "CRC mismatch", 4)
        .unwrap();
    w.finish().unwrap();
    raws
}

#[test]
fn roundtrip_keeps_every_byte_and_the_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    let raws = write(&path, 500);
    let rec = Recording::open(&path).unwrap();
    assert_eq!(rec.truncated_at, None);
    assert_eq!(rec.meta(), &meta());
    assert_eq!(rec.frames().len(), raws.len());
    for (i, (f, raw)) in rec.frames().iter().zip(&raws).enumerate() {
        assert_eq!(&f.raw, raw, "frame {i}");
        assert_eq!(f.receive_time_ns, 5_000 + i as u64 * 1000);
        assert_eq!(f.frame.seq, i as u32);
    }
    assert_eq!(rec.ground_truth().len(), 500 / 3);
    assert_eq!(rec.ground_truth()[0], truth(2));
    let n_imu = rec
        .frames()
        .iter()
        .filter(|f| matches!(f.frame.msg, DeviceMsg::Imu(_)))
        .count();
    let n_opt = rec
        .frames()
        .iter()
        .filter(|f| matches!(f.frame.msg, DeviceMsg::Optical(_)))
        .count();
    assert_eq!(rec.inputs().len(), n_imu + n_opt);
    assert!(n_opt > 80);
    assert_eq!(rec.estimates().len(), n_opt);
    assert_eq!(rec.rejected.len(), 1);
    assert_eq!(rec.recomputed_stats().crc, 1);
    assert_eq!(rec.recomputed_stats().dropped, 0);
    let pose = rec
        .channels
        .iter()
        .find(|c| c.topic == "/inlock/pose")
        .unwrap();
    assert_eq!(pose.messages, n_opt as u64);
    assert_eq!(pose.message_encoding, "cdr");
    let gt_pose = rec
        .channels
        .iter()
        .find(|c| c.topic == TOPIC_GROUND_TRUTH_POSE)
        .unwrap();
    assert_eq!(gt_pose.messages, rec.ground_truth().len() as u64);
    assert!(
        gt_pose
            .schema
            .starts_with("geometry_msgs/msg/PoseStamped (ros2msg)")
    );
    assert!(
        pose.schema
            .starts_with("geometry_msgs/msg/PoseWithCovarianceStamped (ros2msg)")
    );
    // The official reader agrees with ours on the complete file.
    let bytes = std::fs::read(&path).unwrap();
    let n_raw = mcap::MessageStream::new(&bytes)
        .unwrap()
        .filter(|m| m.as_ref().unwrap().channel.topic == "/inlock/raw")
        .count();
    assert_eq!(n_raw, raws.len());
}

/// End offsets of the records on `topic`, from the tolerant scan of the complete file.
fn record_ends(bytes: &[u8], topic: &str) -> Vec<usize> {
    let (records, _) = scan::scan(bytes).unwrap();
    let mut ids = Vec::new();
    let mut ends = Vec::new();
    for r in records {
        match r.record {
            mcap::records::Record::Channel(c) if c.topic == topic => ids.push(c.id),
            mcap::records::Record::Message { header, .. } if ids.contains(&header.channel_id) => {
                let o = r.offset as usize;
                let len = u64::from_le_bytes(bytes[o + 1..o + 9].try_into().unwrap()) as usize;
                ends.push(o + 9 + len);
            }
            _ => {}
        }
    }
    ends
}

fn check_cut(
    path: &Path,
    bytes: &[u8],
    cut: usize,
    raws: &[Vec<u8>],
    raw_ends: &[usize],
    gt_ends: &[usize],
) {
    if cut == 0 {
        // Nothing at all was written: refused as an empty file rather than read as a recording.
        assert!(Recording::from_bytes(path, &[]).is_err());
        return;
    }
    let rec =
        Recording::from_bytes(path, &bytes[..cut]).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
    let want = raw_ends.iter().filter(|&&e| e <= cut).count();
    assert_eq!(rec.frames().len(), want, "cut at {cut}");
    for (f, raw) in rec.frames().iter().zip(raws) {
        assert_eq!(&f.raw, raw, "cut at {cut}");
    }
    assert_eq!(
        rec.ground_truth().len(),
        gt_ends.iter().filter(|&&e| e <= cut).count(),
        "cut at {cut}"
    );
    if cut < bytes.len() {
        assert!(rec.truncated_at.is_some(), "cut at {cut} not reported");
    }
}

#[test]
fn truncated_at_every_offset_keeps_every_complete_message() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("small.mcap");
    let raws = write(&path, 12);
    let bytes = std::fs::read(&path).unwrap();
    let raw_ends = record_ends(&bytes, TOPIC_RAW);
    let gt_ends = record_ends(&bytes, TOPIC_GROUND_TRUTH);
    assert_eq!(raw_ends.len(), 12);
    for cut in 0..=bytes.len() {
        check_cut(&path, &bytes, cut, &raws, &raw_ends, &gt_ends);
    }
}

#[test]
fn truncated_at_random_offsets_of_a_long_recording() {
    use rand::{Rng, SeedableRng};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("long.mcap");
    let raws = write(&path, 3000);
    let bytes = std::fs::read(&path).unwrap();
    let raw_ends = record_ends(&bytes, TOPIC_RAW);
    let gt_ends = record_ends(&bytes, TOPIC_GROUND_TRUTH);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..150 {
        let cut = rng.random_range(0..bytes.len());
        check_cut(&path, &bytes, cut, &raws, &raw_ends, &gt_ends);
    }
    // Exactly at a record boundary and one byte short of it.
    for &e in raw_ends.iter().step_by(97) {
        check_cut(&path, &bytes, e, &raws, &raw_ends, &gt_ends);
        check_cut(&path, &bytes, e - 1, &raws, &raw_ends, &gt_ends);
    }
}

#[test]
fn foreign_files_are_refused_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "hello, this is not MCAP\n").unwrap();
    let e = Recording::open(&text).unwrap_err().to_string();
    assert!(
        e.contains("notes.txt") && e.contains("not an MCAP file"),
        "{e}"
    );

    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let e = Recording::open(&empty).unwrap_err().to_string();
    assert!(e.contains("empty.mcap") && e.contains("empty file"), "{e}");

    let missing = dir.path().join("missing.mcap");
    let e = Recording::open(&missing).unwrap_err().to_string();
    assert!(e.contains("missing.mcap"), "{e}");

    // A valid MCAP file from another tool.
    let other = dir.path().join("other.mcap");
    {
        let f = std::io::BufWriter::new(std::fs::File::create(&other).unwrap());
        let mut w = mcap::WriteOptions::new().profile("ros2").create(f).unwrap();
        let ch = w
            .add_channel(0, "/chatter", "cdr", &Default::default())
            .unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 0,
                log_time: 1,
                publish_time: 1,
            },
            &[0, 1, 0, 0],
        )
        .unwrap();
        w.finish().unwrap();
    }
    let e = Recording::open(&other).unwrap_err().to_string();
    assert!(
        e.contains("other.mcap") && e.contains("not an InLock recording") && e.contains("ros2"),
        "{e}"
    );
}

#[test]
fn other_protocol_versions_are_refused_naming_both() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v99.mcap");
    {
        let f = std::io::BufWriter::new(std::fs::File::create(&p).unwrap());
        let mut w = mcap::WriteOptions::new()
            .profile(PROFILE)
            .use_chunks(false)
            .create(f)
            .unwrap();
        let mut md = std::collections::BTreeMap::new();
        md.insert("protocol_version".to_string(), "99".to_string());
        w.write_metadata(&mcap::records::Metadata {
            name: "inlock".into(),
            metadata: md,
        })
        .unwrap();
        w.finish().unwrap();
    }
    let e = Recording::open(&p).unwrap_err().to_string();
    let supported = supported_versions();
    assert!(
        e.contains("v99.mcap") && e.contains("version 99") && e.contains(&supported),
        "{e}"
    );
}

#[test]
fn a_device_speaking_another_protocol_is_refused() {
    use inlock_wire::{Frame, Hello};
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("hello7.mcap");
    let mut w = RecordingWriter::create(&p, &meta()).unwrap();
    let hello = Frame {
        seq: 0,
        msg: DeviceMsg::Hello(Hello {
            protocol_version: 7,
            firmware_version: [9, 0, 0],
            config_hash: 0,
            led_count: 2,
            optical_scheme: 0,
        }),
    };
    let mut buf = [0u8; inlock_wire::MAX_FRAME_LEN];
    w.write_raw(1, inlock_wire::encode(&hello, &mut buf).unwrap())
        .unwrap();
    w.finish().unwrap();
    let e = Recording::open(&p).unwrap_err().to_string();
    let supported = supported_versions();
    assert!(
        e.contains("hello7.mcap") && e.contains("version 7") && e.contains(&supported),
        "{e}"
    );
}

#[test]
fn damaged_files_name_the_offset() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.mcap");
    write(&path, 40);
    let bytes = std::fs::read(&path).unwrap();
    let raw_ends = record_ends(&bytes, TOPIC_RAW);

    // A flipped bit inside the 10th raw frame's payload: its CRC no longer matches.
    let mut damaged = bytes.clone();
    damaged[raw_ends[9] - 6] ^= 0x04;
    let e = Recording::from_bytes(&path, &damaged).unwrap_err();
    assert!(
        matches!(e, RecordingError::BadRawFrame { index: 9, .. }),
        "{e}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("d.mcap") && msg.contains("byte offset"),
        "{msg}"
    );

    // A message record whose length is too short for its header.
    let mut bad = bytes[..raw_ends[0]].to_vec();
    bad.extend_from_slice(&[0x05, 3, 0, 0, 0, 0, 0, 0, 0, 1, 2, 3]);
    bad.extend_from_slice(&bytes[raw_ends[0]..]);
    let msg = Recording::from_bytes(&path, &bad).unwrap_err().to_string();
    assert!(
        msg.contains("d.mcap") && msg.contains(&format!("byte offset {}", raw_ends[0])),
        "{msg}"
    );
}

/// The ground truth's ROS 2 channel, decoded by `mcap-ros2-support`.
#[test]
#[ignore = "needs INLOCK_PYTHON (cargo xtask test provides it)"]
fn python_decodes_the_ground_truth_pose() {
    let python = std::env::var("INLOCK_PYTHON").expect("INLOCK_PYTHON");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("gt.mcap");
    write(&path, 300);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/read_with_python.py");
    let out = std::process::Command::new(python)
        .arg(script)
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let gt = v["gt_poses"].as_array().unwrap();
    assert_eq!(gt.len(), 100);
    assert_eq!(gt[0]["schema"], "geometry_msgs/msg/PoseStamped");
    assert_eq!(gt[0]["frame_id"], "map");
    // f64 written, f64 read: serde_json may differ by an ulp, so 1e-12 m.
    let x = gt[5]["position"][0].as_f64().unwrap();
    assert!((x - truth(17).position_m[0]).abs() < 1e-12, "{x}");
    assert_eq!(
        gt[0]["orientation_xyzw"],
        serde_json::json!([0.0, 0.0, 0.0, 1.0])
    );
}

/// A recording re-written by another tool with chunks (e.g. `mcap recover`/`mcap compress`
/// without compression) still reads: the scanner expands chunks in place.
#[test]
fn chunked_files_from_other_tools_read_too() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("chunked.mcap");
    let raws = encode_all(&device_stream(200));
    {
        let f = std::io::BufWriter::new(std::fs::File::create(&p).unwrap());
        let mut w = mcap::WriteOptions::new()
            .profile(PROFILE)
            .compression(None)
            .chunk_size(Some(1024))
            .create(f)
            .unwrap();
        let mut md = std::collections::BTreeMap::new();
        md.insert("protocol_version".to_string(), "1".to_string());
        w.write_metadata(&mcap::records::Metadata {
            name: "inlock".into(),
            metadata: md,
        })
        .unwrap();
        let ch = w
            .add_channel(0, TOPIC_RAW, RAW_ENCODING, &Default::default())
            .unwrap();
        for (i, r) in raws.iter().enumerate() {
            let h = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i as u32,
                log_time: i as u64,
                publish_time: i as u64,
            };
            w.write_to_known_channel(&h, r).unwrap();
        }
        w.finish().unwrap();
    }
    let rec = Recording::open(&p).unwrap();
    assert_eq!(rec.truncated_at, None);
    let got: Vec<&Vec<u8>> = rec.frames().iter().map(|f| &f.raw).collect();
    assert_eq!(got, raws.iter().collect::<Vec<_>>());
}

/// How the refusal names the versions this build reads.
fn supported_versions() -> String {
    format!(
        "versions {} to {}",
        inlock_wire::OLDEST_READABLE_PROTOCOL_VERSION,
        inlock_wire::PROTOCOL_VERSION
    )
}
