//! End to end over real pseudo-terminal pairs: a writer plays the device on the master side,
//! the real `inlock record` binary reads the slave like a serial port, and the recording must
//! hold every frame byte for byte; faults are counted by cause; an unplug is survived.

use std::io::ErrorKind;
use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use inlock_host::recording::Recording;
use inlock_test_device::frames::{device_stream, encode_all};
use inlock_test_device::pty::{pair, write_all};
use inlock_wire::{Chunk, DeviceMsg, ErrorCause, FrameAccumulator, decode};
use rand::{Rng, SeedableRng};
use serialport::TTYPort;

/// The tests spawn recorders: one at a time, so no child inherits another test's pty (which
/// would keep it alive past an "unplug").
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial_guard() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn spawn_record(port: &Path, out: &Path) -> Child {
    let child = Command::new(env!("CARGO_BIN_EXE_inlock"))
        .args(["record", "--port"])
        .arg(port)
        .arg("--out")
        .arg(out)
        .spawn()
        .expect("start inlock record");
    // The recorder opens the port, then creates the file: once the file exists it is reading.
    let deadline = Instant::now() + Duration::from_secs(20);
    while !out.exists() {
        assert!(Instant::now() < deadline, "inlock record did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(100));
    child
}

/// Waits until the recording (still being written: read tolerantly) holds `n` frames.
fn wait_for_frames(out: &Path, n: usize) -> Recording {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Ok(rec) = Recording::open(out)
            && rec.frames().len() >= n
        {
            return rec;
        }
        assert!(
            Instant::now() < deadline,
            "recording never reached {n} frames"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Ctrl-C: SIGINT to the recorder, which must close the file cleanly and exit 0.
fn interrupt(mut child: Child) {
    let status = Command::new("kill")
        .arg("-INT")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(status.success());
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            assert!(s.success(), "inlock record exited with {s}");
            return;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("inlock record did not stop on SIGINT");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn thousands_of_frames_come_back_byte_identical() {
    let _guard = serial_guard();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pty.mcap");
    let (mut master, _slave, name) = pair();
    let child = spawn_record(&name, &out);
    let raws = encode_all(&device_stream(5000));
    let mut stream = vec![0u8]; // the sender's start-of-stream delimiter
    for r in &raws {
        stream.extend_from_slice(r);
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut rest = &stream[..];
    while !rest.is_empty() {
        let n = rng.random_range(1..600).min(rest.len());
        write_all(&mut master, &rest[..n]);
        rest = &rest[n..];
    }
    wait_for_frames(&out, raws.len());
    interrupt(child);

    let rec = Recording::open(&out).unwrap();
    assert_eq!(rec.truncated_at, None, "Ctrl-C must leave a finished file");
    assert_eq!(rec.frames().len(), raws.len());
    for (i, (f, r)) in rec.frames().iter().zip(&raws).enumerate() {
        assert_eq!(&f.raw, r, "frame {i}");
    }
    let s = rec.recomputed_stats();
    assert_eq!((s.dropped, s.errors()), (0, 0));
    assert_eq!(
        rec.link_stats.get("frames").map(String::as_str),
        Some("5000")
    );
    assert_eq!(rec.link_stats.get("crc").map(String::as_str), Some("0"));
}

/// What an ideal receiver makes of `stream`: the frames that arrive intact, and the rejected
/// ones by cause.
fn reference(stream: &[u8]) -> (Vec<Vec<u8>>, std::collections::BTreeMap<ErrorCause, u64>) {
    let mut acc = FrameAccumulator::<{ inlock_wire::DEVICE_MAX_FRAME_LEN }>::new();
    let mut good = Vec::new();
    let mut bad = std::collections::BTreeMap::new();
    let mut rest = stream;
    while !rest.is_empty() {
        let (used, chunk) = acc.feed(rest);
        rest = &rest[used..];
        let cause = match chunk {
            None => continue,
            Some(Chunk::Frame(raw)) => match decode::<DeviceMsg>(raw) {
                Ok(_) => {
                    good.push(raw.to_vec());
                    continue;
                }
                Err(e) => e.cause(),
            },
            Some(Chunk::Empty) => ErrorCause::Empty,
            Some(Chunk::TooLong { .. }) => ErrorCause::TooLong,
        };
        *bad.entry(cause).or_insert(0) += 1;
    }
    (good, bad)
}

#[test]
fn faults_are_counted_by_cause_and_no_good_frame_is_lost() {
    let _guard = serial_guard();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("faults.mcap");
    let (mut master, _slave, name) = pair();
    let child = spawn_record(&name, &out);
    let raws = encode_all(&device_stream(3000));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);

    // Build the faulty stream as a list of writes (a pause after some: the writer "closes
    // mid-frame and reopens").
    let mut writes: Vec<(Vec<u8>, bool)> = vec![(vec![0], false)];
    let mut intact = Vec::new(); // frames sent untouched and cleanly delimited
    let mut counts = [0usize; 6];
    let mut prev_delimited = true;
    for r in &raws {
        let fault = if rng.random_bool(0.1) {
            rng.random_range(0..6)
        } else {
            6
        };
        let mut w = Vec::new();
        let pause = false;
        let mut this_intact = false;
        match fault {
            0 => {
                // one random bit flip inside the frame (never in the delimiter)
                let mut f = r.clone();
                let i = rng.random_range(0..f.len() - 1);
                f[i] ^= 1 << rng.random_range(0..8);
                w.extend_from_slice(&f);
            }
            1 => {
                // garbage between frames, closed by a delimiter
                let n = rng.random_range(1..400);
                w.extend((0..n).map(|_| rng.random_range(1..=255u8)));
                w.push(0);
                w.extend_from_slice(r);
                this_intact = true;
            }
            2 => {
                // truncated delimiter: this frame loses its 0x00 and merges with the next
                w.extend_from_slice(&r[..r.len() - 1]);
            }
            3 => {
                // doubled delimiters
                w.extend_from_slice(r);
                w.extend_from_slice(&[0, 0]);
                this_intact = true;
            }
            4 => {
                // the writer dies mid-frame, restarts, and begins with a delimiter
                let cut = rng.random_range(1..r.len() - 1);
                writes.push((r[..cut].to_vec(), true));
                w.push(0);
                w.extend_from_slice(r);
                this_intact = true;
            }
            5 => {
                // a frame split into 1-byte writes
                for &b in r {
                    writes.push((vec![b], false));
                }
                this_intact = true;
            }
            _ => {
                w.extend_from_slice(r);
                this_intact = true;
            }
        }
        if fault != 6 {
            counts[fault] += 1;
        }
        // A frame right after a lost delimiter is merged with the previous one's bytes unless
        // the fault itself starts with a delimiter (garbage and restart do).
        if !prev_delimited && !matches!(fault, 1 | 4) {
            this_intact = false;
        }
        if this_intact {
            intact.push(r.clone());
        }
        prev_delimited = fault != 2;
        if !w.is_empty() {
            writes.push((w, pause));
        }
    }
    assert!(
        counts.iter().all(|&c| c > 10),
        "every fault kind exercised: {counts:?}"
    );
    let stream: Vec<u8> = writes.iter().flat_map(|(w, _)| w.iter().copied()).collect();
    let (want_good, want_bad) = reference(&stream);

    let mut pending = Vec::new();
    for (w, pause) in &writes {
        pending.extend_from_slice(w);
        if *pause || pending.len() > 512 || rng.random_bool(0.05) {
            write_all(&mut master, &pending);
            pending.clear();
            if *pause || rng.random_bool(0.02) {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }
    write_all(&mut master, &pending);
    wait_for_frames(&out, want_good.len());
    std::thread::sleep(Duration::from_millis(300));
    interrupt(child);

    let rec = Recording::open(&out).unwrap();
    assert_eq!(rec.frames().len(), want_good.len());
    for (f, g) in rec.frames().iter().zip(&want_good) {
        assert_eq!(&f.raw, g);
    }
    // Every frame we left intact is there (the ideal receiver may keep a few more: a bit flip
    // can leave a frame intact only by luck of the CRC, 2^-32).
    let kept: std::collections::HashSet<&Vec<u8>> = rec.frames().iter().map(|f| &f.raw).collect();
    for (i, f) in intact.iter().enumerate() {
        assert!(kept.contains(f), "intact frame {i} lost");
    }
    // Counted by cause, in the file and by the recorder, exactly as the ideal receiver.
    let s = rec.recomputed_stats();
    for cause in [
        ErrorCause::TooLong,
        ErrorCause::Cobs,
        ErrorCause::Crc,
        ErrorCause::Postcard,
    ] {
        let want = want_bad.get(&cause).copied().unwrap_or(0);
        assert_eq!(s.by_cause(cause), want, "{cause}");
        assert_eq!(
            rec.link_stats.get(cause.name()).cloned(),
            Some(want.to_string()),
            "{cause} (recorder)"
        );
    }
    assert_eq!(
        rec.link_stats.get("empty").cloned(),
        want_bad.get(&ErrorCause::Empty).map(|n| n.to_string())
    );
    assert!(s.crc > 0 && s.cobs > 0 && s.too_long > 0, "{s:?}");
    // Lost frames show as sequence gaps: every frame not kept is a drop.
    assert_eq!(s.dropped, (raws.len() - want_good.len()) as u64);
}

#[test]
fn an_unplugged_device_is_waited_for_and_the_gap_marked() {
    let _guard = serial_guard();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("unplug.mcap");
    let link = dir.path().join("ttyINLOCK");
    let (mut master, slave, name) = pair();
    std::os::unix::fs::symlink(&name, &link).unwrap();
    let child = spawn_record(&link, &out);
    let raws = encode_all(&device_stream(1000));
    let mut first = vec![0u8];
    for r in &raws[..500] {
        first.extend_from_slice(r);
    }
    first.extend_from_slice(&raws[500][..7]); // unplugged mid-frame
    write_all(&mut master, &first);
    wait_for_frames(&out, 500);
    drop(master);
    drop(slave);
    std::thread::sleep(Duration::from_millis(600));

    // The device comes back as a new node; the path (a udev-style symlink) follows it.
    let (mut master, _slave, name) = pair();
    let tmp = dir.path().join("ttyINLOCK.new");
    std::os::unix::fs::symlink(&name, &tmp).unwrap();
    std::fs::rename(&tmp, &link).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let mut second = vec![0u8];
    for r in &raws[500..] {
        second.extend_from_slice(r);
    }
    write_all(&mut master, &second);
    wait_for_frames(&out, 1000);
    interrupt(child);

    let rec = Recording::open(&out).unwrap();
    assert_eq!(rec.frames().len(), 1000);
    for (f, r) in rec.frames().iter().zip(&raws) {
        assert_eq!(&f.raw, r);
    }
    let kinds: Vec<&str> = rec.link_events.iter().map(|e| e.kind.as_str()).collect();
    assert_eq!(kinds, ["connected", "disconnected", "reconnected"]);
    let gap = rec.link_events[2].gap_s.unwrap();
    // The device was away at least the 600 ms we slept (and less than the whole test).
    assert!(gap > 0.5 && gap < 20.0, "gap {gap}");
    let s = rec.recomputed_stats();
    assert_eq!(s.disconnects, 1);
    assert_eq!(
        s.truncated, 1,
        "the half frame at the unplug is counted as truncated"
    );
    assert_eq!(s.dropped, 0);
}

/// The independent reader: a recording made by `inlock record` over a pty, read with the Python
/// `mcap` package, its ROS 2 pose channel decoded by `mcap-ros2-support`.
#[test]
#[ignore = "needs INLOCK_PYTHON (cargo xtask test provides it)"]
fn python_mcap_reads_what_inlock_record_wrote() {
    let python = std::env::var("INLOCK_PYTHON")
        .expect("INLOCK_PYTHON: a Python with mcap and mcap-ros2-support");
    let _guard = serial_guard();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("py.mcap");
    let (mut master, _slave, name) = pair();
    let child = spawn_record(&name, &out);
    let frames = device_stream(2000);
    let raws = encode_all(&frames);
    let mut stream = vec![0u8];
    for r in &raws {
        stream.extend_from_slice(r);
    }
    write_all(&mut master, &stream);
    wait_for_frames(&out, raws.len());
    interrupt(child);

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/read_with_python.py");
    let output = Command::new(&python)
        .arg(&script)
        .arg(&out)
        .output()
        .expect("run the Python reader");
    assert!(
        output.status.success(),
        "Python reader failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("JSON from the script");

    let rec = Recording::open(&out).unwrap();
    assert_eq!(v["profile"], "inlock");
    assert_eq!(v["has_summary"], true);
    for c in &rec.channels {
        let py = v["counts"][&c.topic].as_u64().unwrap_or(0);
        assert_eq!(py, c.messages, "{}", c.topic);
    }
    let hex: Vec<String> = raws
        .iter()
        .map(|r| r.iter().map(|b| format!("{b:02x}")).collect())
        .collect();
    let py_hex: Vec<String> = v["raw_hex"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect();
    assert_eq!(py_hex, hex, "raw frames as Python reads them");
    assert_eq!(
        v["attachments"],
        serde_json::json!(["calibration.toml", "config.toml"])
    );
    assert_eq!(
        v["metadata"]["inlock"]["protocol_version"],
        inlock_wire::PROTOCOL_VERSION.to_string()
    );

    let device: Vec<&inlock_wire::EstimateMsg> = frames
        .iter()
        .filter_map(|f| match &f.msg {
            DeviceMsg::Estimate(e) => Some(e),
            _ => None,
        })
        .collect();
    let poses = v["poses"].as_array().unwrap();
    assert_eq!(poses.len(), device.len());
    // Stamps are measurement times on the host's clock (the device clock mapped by the online
    // clock model). This test writes every frame in one burst, so arrival times say nothing of
    // the device's rate and the model cannot fit a rate here: the stamps must still never go
    // backwards (the clock model against a drifting device clock is tested in `ros2::clock`).
    let stamps_ns: Vec<u128> = poses
        .iter()
        .map(|p| {
            u128::from(p["sec"].as_u64().unwrap()) * 1_000_000_000
                + u128::from(p["nanosec"].as_u64().unwrap())
        })
        .collect();
    assert!(
        stamps_ns.windows(2).all(|w| w[0] <= w[1]),
        "stamps go backwards"
    );
    for (p, e) in poses.iter().zip(device) {
        assert_eq!(p["schema"], "geometry_msgs/msg/PoseWithCovarianceStamped");
        assert_eq!(p["frame_id"], "map");
        assert!(p["nanosec"].as_u64().unwrap() < 1_000_000_000);
        // The CDR holds f32 values widened to f64 exactly; serde_json's default float parser may
        // be 1 ulp (of f64) off, which cannot change the value rounded back to f32: compare
        // as f32, exactly.
        let f = |x: &serde_json::Value| x.as_f64().unwrap() as f32;
        let pos: Vec<f32> = p["position"].as_array().unwrap().iter().map(f).collect();
        assert_eq!(pos, e.position_m.to_vec());
        let q: Vec<f32> = p["orientation_xyzw"]
            .as_array()
            .unwrap()
            .iter()
            .map(f)
            .collect();
        assert_eq!(q, vec![e.q_wxyz[1], e.q_wxyz[2], e.q_wxyz[3], e.q_wxyz[0]]);
        let cov = p["covariance"].as_array().unwrap();
        assert_eq!(cov.len(), 36);
        assert_eq!(f(&cov[0]), e.position_cov_m2[0]);
        assert_eq!(f(&cov[35]), e.yaw_var_rad2);
        assert_eq!(f(&cov[21]), 0.0, "roll variance is not estimated");
    }
}

#[test]
fn duration_ends_a_silent_recording_cleanly() {
    let _guard = serial_guard();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("quiet.mcap");
    let (_master, _slave, name) = pair();
    let t = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_inlock"))
        .args(["record", "--duration", "1", "--port"])
        .arg(&name)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // 1 s plus start-up; the 100 ms read timeout bounds the overshoot.
    assert!(t.elapsed() < Duration::from_secs(10));
    let rec = Recording::open(&out).unwrap();
    assert_eq!(rec.truncated_at, None);
    assert!(rec.frames().is_empty());
    assert_eq!(rec.link_events.len(), 1);
    assert!(String::from_utf8_lossy(&o.stderr).contains("duration reached"));
}

/// Plays the device for one `inlock set-config`: reads the SetConfig from the master side,
/// checks its hash, and answers with `reply(config, hash)`. Returns the configuration it got.
fn answer_set_config(
    master: &mut TTYPort,
    reply: impl Fn(&inlock_core::Config, u32) -> DeviceMsg,
) -> inlock_core::Config {
    use inlock_wire::{Frame, HOST_MAX_FRAME_LEN, HostMsg};
    let mut acc = FrameAccumulator::<{ HOST_MAX_FRAME_LEN }>::new();
    let mut buf = [0u8; 256];
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        assert!(Instant::now() < deadline, "no SetConfig arrived");
        let n = match std::io::Read::read(master, &mut buf) {
            Ok(n) => n,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                std::thread::sleep(Duration::from_millis(5));
                continue;
            }
            Err(e) => panic!("reading the pty: {e}"),
        };
        let mut rest = &buf[..n];
        while !rest.is_empty() {
            let (used, chunk) = acc.feed(rest);
            rest = &rest[used..];
            let Some(Chunk::Frame(raw)) = chunk else {
                continue;
            };
            let Ok(Frame {
                msg: HostMsg::SetConfig(m),
                ..
            }) = decode::<HostMsg>(raw)
            else {
                continue;
            };
            assert_eq!(m.config_hash, inlock_wire::config_hash(&m.bytes));
            let cfg: inlock_core::Config = postcard::from_bytes(&m.bytes).unwrap();
            let mut out = vec![0u8; inlock_wire::DEVICE_MAX_FRAME_LEN];
            let msg = reply(&cfg, m.config_hash);
            let f = inlock_wire::encode(&Frame { seq: 7, msg }, &mut out).unwrap();
            write_all(master, f);
            return cfg;
        }
    }
}

fn set_config_child(port: &Path, mode: &str) -> Child {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/config/paper.toml");
    Command::new(env!("CARGO_BIN_EXE_inlock"))
        .args(["set-config", "--timeout", "20", "--mode", mode, "--port"])
        .arg(port)
        .arg("--config")
        .arg(config)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start inlock set-config")
}

#[test]
fn set_config_reports_the_devices_answer() {
    use inlock_core::Mode;
    use inlock_wire::{Hello, Log, LogLevel};
    let _guard = serial_guard();
    let (mut master, _slave, port) = pair();

    // Full mode asked of a paper-only device: its refusal is printed and the exit status is 1.
    let child = set_config_child(&port, "full");
    let cfg = answer_set_config(&mut master, |_, _| {
        DeviceMsg::Log(Log {
            t_us: 5,
            level: LogLevel::Warn,
            text: "SetConfig rejected: mode full is not linked in this firmware \
                   (cargo xtask flash --mode full)"
                .try_into()
                .unwrap(),
        })
    });
    assert_eq!(cfg.mode, Mode::Full);
    assert_eq!(
        cfg.full.led_time_offset_s,
        inlock_host::setconfig::firmware_led_time_offsets(),
        "the firmware's slot schedule is filled in"
    );
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("refused the configuration: SetConfig rejected: mode full is not linked"),
        "{err}"
    );

    // Paper mode: the device's Hello with the new hash is the acceptance.
    let child = set_config_child(&port, "paper");
    let cfg = answer_set_config(&mut master, |_, hash| {
        DeviceMsg::Hello(Hello {
            protocol_version: inlock_wire::PROTOCOL_VERSION,
            firmware_version: [0, 1, 0],
            config_hash: hash,
            led_count: 2,
            optical_scheme: 0,
        })
    });
    assert_eq!(
        cfg,
        inlock_core::Config::paper_default(),
        "paper.toml as sent"
    );
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("accepted: the device now runs paper mode"),
        "{text}"
    );
}

/// A healthy two-LED board's self-test report, as the firmware would send it: six channels.
fn healthy_selftest() -> inlock_wire::SelftestReport {
    inlock_wire::SelftestReport {
        t_us: 2_000_000,
        reset_srs: [0x80, 0x00],
        core_hz: 72_000_000,
        clock_flags: 0b111,
        imu_chip_id: 0xA0,
        imu_address: 0x28,
        imu_reconfigurations: 0,
        imu_bus_clears: 0,
        adc_led_count: 2,
        adc_mean_x16: [200, 200, 0, 200, 200, 0, 200, 200, 0],
        adc_noise_x16: [24, 24, 0, 24, 24, 0, 24, 24, 0],
        adc_samples: 128,
        adc_timeouts: 0,
        link: 0,
        stack_peak_bytes: 2_900,
        stack_capacity_bytes: 32_768,
        firmware_version: [0, 1, 0],
        image_hash: 0xCAFE_F00D,
    }
}

/// Plays the device for one `inlock selftest`: streams a Status frame, waits for the Selftest
/// request on the master side and answers with `report`.
fn answer_selftest(master: &mut TTYPort, report: inlock_wire::SelftestReport) {
    answer_selftest_with(master, DeviceMsg::SelftestReport(report));
}

/// [`answer_selftest`] with any answer (another protocol version's report).
fn answer_selftest_with(master: &mut TTYPort, answer: DeviceMsg) {
    use inlock_wire::{Frame, HOST_MAX_FRAME_LEN, HostMsg, Status};
    let mut out = vec![0u8; inlock_wire::DEVICE_MAX_FRAME_LEN];
    let f = inlock_wire::encode(
        &Frame {
            seq: 1,
            msg: DeviceMsg::Status(Status::default()),
        },
        &mut out,
    )
    .unwrap()
    .to_vec();
    write_all(master, &f);
    let mut acc = FrameAccumulator::<{ HOST_MAX_FRAME_LEN }>::new();
    let mut buf = [0u8; 64];
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        assert!(Instant::now() < deadline, "no Selftest request arrived");
        let n = match std::io::Read::read(master, &mut buf) {
            Ok(n) => n,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                std::thread::sleep(Duration::from_millis(5));
                continue;
            }
            Err(e) => panic!("reading the pty: {e}"),
        };
        let mut rest = &buf[..n];
        while !rest.is_empty() {
            let (used, chunk) = acc.feed(rest);
            rest = &rest[used..];
            if let Some(Chunk::Frame(raw)) = chunk
                && let Ok(Frame {
                    msg: HostMsg::Selftest,
                    ..
                }) = decode::<HostMsg>(raw)
            {
                let f = inlock_wire::encode(
                    &Frame {
                        seq: 2,
                        msg: answer,
                    },
                    &mut out,
                )
                .unwrap();
                write_all(master, f);
                return;
            }
        }
    }
}

fn selftest_child(port: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_inlock"))
        .args(["selftest", "--timeout", "20", "--port"])
        .arg(port)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start inlock selftest")
}

#[test]
fn selftest_prints_the_devices_report() {
    let _guard = serial_guard();
    let (mut master, _slave, port) = pair();

    let child = selftest_child(&port);
    answer_selftest(&mut master, healthy_selftest());
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for want in [
        "firmware 0.1.0, image hash cafef00d",
        "last reset: power-on",
        "chip id 0xa0 (BNO055) at 0x28",
        "A1: level    12.5 counts",
        "noise  1.50 counts rms",
        "selftest passed",
    ] {
        assert!(text.contains(want), "missing {want:?} in\n{text}");
    }

    // A board whose IMU did not answer: printed as a failure, exit status 1.
    let mut broken = healthy_selftest();
    broken.imu_chip_id = 0;
    broken.imu_address = 0;
    let child = selftest_child(&port);
    answer_selftest(&mut master, broken);
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success());
    assert!(
        text.lines()
            .any(|l| l.starts_with("FAIL") && l.contains("no BNO055 answered")),
        "{text}"
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("found failures"));
}

/// The text `inlock selftest` printed for `answer`, which must pass.
fn selftest_text(master: &mut TTYPort, port: &Path, answer: DeviceMsg) -> String {
    let child = selftest_child(port);
    answer_selftest_with(master, answer);
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

#[test]
fn selftest_prints_every_channel_the_device_reports() {
    let _guard = serial_guard();
    let (mut master, _slave, port) = pair();

    // The three-LED receiver's image: nine channels, LED3's with their own levels.
    let mut nine = healthy_selftest();
    nine.adc_led_count = 3;
    nine.adc_mean_x16 = [200, 200, 40 * 16, 200, 200, 41 * 16, 200, 200, 42 * 16];
    nine.adc_noise_x16 = [24, 24, 32, 24, 24, 36, 24, 24, 40];
    let text = selftest_text(&mut master, &port, DeviceMsg::SelftestReport(nine));
    assert!(text.contains("adc: 9 channels, 128 samples"), "{text}");
    for want in [
        "A3: level    40.0 counts",
        "B3: level    41.0 counts",
        "C3: level    42.0 counts (  33.8 mV), noise  2.50 counts rms",
    ] {
        assert!(text.contains(want), "missing {want:?} in\n{text}");
    }
    let channel_lines = text.lines().filter(|l| l.contains(": level")).count();
    assert_eq!(channel_lines, 9, "{text}");

    // Firmware of protocol version 3 answers with its six-channel report: read, six printed.
    let old = inlock_wire::SelftestReportV3Msg {
        adc_mean_x16: [200; 6],
        adc_noise_x16: [24; 6],
        adc_samples: 128,
        imu_chip_id: 0xA0,
        imu_address: 0x28,
        clock_flags: 0b111,
        reset_srs: [0x80, 0],
        stack_capacity_bytes: 32_768,
        ..Default::default()
    };
    let text = selftest_text(&mut master, &port, DeviceMsg::SelftestReportV3(old));
    assert!(text.contains("adc: 6 channels, 128 samples"), "{text}");
    // Each channel line reads "ok      A1: level ...": the verdict, then the name.
    let channels: Vec<&str> = text
        .lines()
        .filter(|l| l.contains(": level"))
        .filter_map(|l| l.split_whitespace().nth(1))
        .collect();
    assert_eq!(
        channels,
        ["A1:", "A2:", "B1:", "B2:", "C1:", "C2:"],
        "{text}"
    );
}
