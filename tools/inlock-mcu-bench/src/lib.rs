//! The host side of the Cortex-M4 estimator benchmark.
//!
//! 1. [`encode_inputs`] writes the configuration, calibration and inputs in the little-endian
//!    record format the QEMU harness (`firmware/qemu-bench`) reads by semihosting.
//! 2. [`run_qemu`] runs the harness on `qemu-system-arm -M mps2-an386 -icount shift=0`.
//! 3. [`parse_output`] reads its estimates and SysTick counts; [`host_estimates`] runs the same
//!    inputs through `inlock-core` on this machine; [`compare`] checks them bit for bit.
//! 4. [`Figures`] turns the counts into instructions per optical step.
//!
//! Bit identity holds because both builds do the same IEEE-754 single-precision operations in
//! the same order: `inlock-core` uses libm for every transcendental, Rust never contracts
//! `a * b + c` into a fused multiply-add, and the soft-float routines on the M4 round exactly
//! like SSE on x86_64.

use anyhow::{Context, Result, bail, ensure};
use inlock_core::full::{ModelCalibration, ModelParams};
use inlock_core::{Calibration, Config, Estimate, Estimator, Health, Input, MAX_LEDS, Mode};
use std::path::Path;
use std::time::{Duration, Instant};

/// First bytes of the input file.
pub const MAGIC: &[u8; 8] = b"ILBENCH1";
/// Input file name the harness opens (relative to QEMU's working directory).
pub const INPUT_FILE: &str = "mcu-bench-input.bin";
/// Output file name the harness writes.
pub const OUTPUT_FILE: &str = "mcu-bench-output.txt";
/// Instructions per SysTick tick under `-icount shift=0` on mps2-an386 (25 MHz SysTick, 1 ns per
/// instruction); checked against the harness's calibration loop on every run.
pub const NOMINAL_INSNS_PER_TICK: f64 = 40.0;

/// The serialised input: header, postcard configuration and calibration, then one record per
/// input (tag 1: IMU, `t_us` u64 + gyro 3×f32 + accel 3×f32; tag 2: optical, `t_us` u64 +
/// `led_count` u8 + 9×f32 `amplitude_v[pd][led]` row-major).
pub fn encode_inputs(cfg: &Config, cal: &Calibration, inputs: &[Input]) -> Result<Vec<u8>> {
    let mut out = Vec::with_capacity(64 + inputs.len() * 46);
    out.extend_from_slice(MAGIC);
    for (what, bytes) in [
        ("configuration", postcard_bytes(cfg)?),
        ("calibration", postcard_bytes(cal)?),
    ] {
        ensure!(
            bytes.len() <= 2048,
            "{what} is {} postcard bytes; the harness reads up to 2048",
            bytes.len()
        );
        out.extend_from_slice(&(bytes.len() as u32).to_le_bytes());
        out.extend_from_slice(&bytes);
    }
    out.extend_from_slice(
        &u32::try_from(inputs.len())
            .context("too many inputs")?
            .to_le_bytes(),
    );
    for input in inputs {
        match input {
            Input::Imu(s) => {
                out.push(1);
                out.extend_from_slice(&s.t_us.to_le_bytes());
                for v in s.gyro_rad_s.iter().chain(s.accel_m_s2.iter()) {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
            Input::Optical(f) => {
                out.push(2);
                out.extend_from_slice(&f.t_us.to_le_bytes());
                out.push(f.led_count);
                for v in f.amplitude_v.iter().flatten() {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
    }
    Ok(out)
}

fn postcard_bytes<T: serde::Serialize>(value: &T) -> Result<Vec<u8>> {
    let mut buf = vec![0u8; 4096];
    let n = postcard::to_slice(value, &mut buf)
        .context("postcard encoding")?
        .len();
    buf.truncate(n);
    Ok(buf)
}

/// One estimate as the harness printed it, with its cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct McuStep {
    /// The estimate, rebuilt bit for bit from the printed words.
    pub estimate: Estimate,
    /// SysTick ticks of `push_optical`.
    pub optical_ticks: u32,
    /// SysTick ticks of the `push_imu` calls since the previous optical frame.
    pub imu_ticks: u32,
    /// Number of those IMU samples.
    pub imu_samples: u32,
}

/// Everything the harness wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct McuRun {
    /// Instructions of the calibration loop.
    pub cal_insns: u32,
    /// Ticks the calibration loop took.
    pub cal_ticks: u32,
    /// Ticks of an empty measurement (two SysTick reads).
    pub overhead_ticks: u32,
    /// One entry per optical frame.
    pub steps: Vec<McuStep>,
    /// Peak stack use of the harness, bytes.
    pub stack_peak_bytes: u32,
}

// The harness's own word order, compiled here too so that the two cannot disagree.
#[path = "../../../firmware/qemu-bench/src/estimate_words.rs"]
mod estimate_words;
pub mod lock_replay;
pub use estimate_words::{ESTIMATE_WORDS, estimate_words};

/// The estimate at `t_us` with `health` whose floats are the bits `w` ([`estimate_words`]'s
/// inverse).
pub fn estimate_from_words(t_us: u64, w: &[u32; ESTIMATE_WORDS], health: Health) -> Estimate {
    let f = w.map(f32::from_bits);
    Estimate {
        t_us,
        position_m: [f[0], f[1], f[2]],
        velocity_body_m_s: [f[3], f[4]],
        q_wxyz: [f[5], f[6], f[7], f[8]],
        position_cov_m2: [f[9], f[10], f[11], f[12], f[13], f[14], f[15], f[16], f[17]],
        yaw_var_rad2: f[18],
        yaw_xy_cov_m_rad: [f[19], f[20]],
        tilt_var_rad2: f[21],
        health,
    }
}

/// Fields of an `E` line: the tag, `t_us`, the words, health and three counts.
const E_LINE_FIELDS: usize = 2 + ESTIMATE_WORDS + 4;

fn word(s: &str, what: &str) -> Result<u32> {
    u32::from_str_radix(s, 16).with_context(|| format!("{what}: `{s}` is not a hex word"))
}

/// Parses the harness output (format in `firmware/qemu-bench/src/harness.rs`).
pub fn parse_output(text: &str) -> Result<McuRun> {
    let mut run = McuRun {
        cal_insns: 0,
        cal_ticks: 0,
        overhead_ticks: 0,
        steps: Vec::new(),
        stack_peak_bytes: 0,
    };
    let mut ended = false;
    for (i, line) in text.lines().enumerate() {
        let f: Vec<&str> = line.split_whitespace().collect();
        let at = || format!("harness output line {}", i + 1);
        match f.first().copied() {
            Some("CAL") if f.len() == 4 => {
                run.cal_insns = f[1].parse().with_context(at)?;
                run.cal_ticks = f[2].parse().with_context(at)?;
                run.overhead_ticks = f[3].parse().with_context(at)?;
            }
            Some("E") if f.len() == E_LINE_FIELDS => {
                let mut w = [0u32; ESTIMATE_WORDS];
                for (k, v) in w.iter_mut().enumerate() {
                    *v = word(f[2 + k], &at())?;
                }
                let health = Health(word(f[2 + ESTIMATE_WORDS], &at())?);
                let estimate = estimate_from_words(f[1].parse().with_context(at)?, &w, health);
                run.steps.push(McuStep {
                    estimate,
                    optical_ticks: f[3 + ESTIMATE_WORDS].parse().with_context(at)?,
                    imu_ticks: f[4 + ESTIMATE_WORDS].parse().with_context(at)?,
                    imu_samples: f[5 + ESTIMATE_WORDS].parse().with_context(at)?,
                });
            }
            Some("END") if f.len() == 3 => {
                let n: usize = f[1].parse().with_context(at)?;
                ensure!(
                    n == run.steps.len(),
                    "harness reports {n} estimates, printed {}",
                    run.steps.len()
                );
                run.stack_peak_bytes = f[2].parse().with_context(at)?;
                ended = true;
            }
            Some("ERROR") | Some("PANIC") => bail!("the harness failed: {line}"),
            _ => bail!("{}: unexpected `{line}`", at()),
        }
    }
    ensure!(
        ended,
        "the harness output has no END line (it stopped early)"
    );
    ensure!(
        run.cal_ticks > 0,
        "the harness output has no calibration line"
    );
    Ok(run)
}

/// Runs the harness ELF under QEMU in `dir` (which holds [`INPUT_FILE`]); returns its output.
pub fn run_qemu(qemu: &Path, harness: &Path, dir: &Path, timeout: Duration) -> Result<String> {
    let mut child = std::process::Command::new(qemu)
        .args([
            "-M",
            "mps2-an386",
            "-cpu",
            "cortex-m4",
            "-nographic",
            "-monitor",
            "none",
            "-serial",
            "none",
        ])
        .args([
            "-semihosting-config",
            "enable=on,target=native",
            "-icount",
            "shift=0",
            "-kernel",
        ])
        .arg(harness)
        .current_dir(dir)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start {}", qemu.display()))?;
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if started.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            bail!("QEMU did not finish within {} s", timeout.as_secs());
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = child.wait_with_output()?;
    let output_path = dir.join(OUTPUT_FILE);
    let text = std::fs::read_to_string(&output_path).unwrap_or_default();
    if !status.success() {
        bail!(
            "QEMU exited with {status}; harness output: {}; stderr: {}",
            text.lines().last().unwrap_or("(none)"),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    ensure!(
        !text.is_empty(),
        "QEMU ran but {} is empty",
        output_path.display()
    );
    Ok(text)
}

/// The estimates of `inputs` computed on this machine, by the estimator of `cfg.mode` (an error
/// when the calibration lacks what that mode needs, never a silent fallback to another mode).
pub fn host_estimates(cfg: &Config, cal: &Calibration, inputs: &[Input]) -> Result<Vec<Estimate>> {
    let mut est = Estimator::try_new(cfg, cal).context("host estimator")?;
    Ok(inputs.iter().filter_map(|i| est.push(i)).collect())
}

/// Where full mode's physical-model calibration came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelSource {
    /// The calibration's fitted `model` table.
    Fitted,
    /// No `model` table: `ModelCalibration::nominal(ModelParams::from_geometry(beacon, receiver))`.
    Nominal,
}

/// The measurement time of each LED relative to its frame's timestamp (the twin's comparison
/// and `inlock-sim eval --mode full` use the same function).
pub use inlock_core::full::config::led_time_offsets;

/// The configuration and calibration full mode runs with: `cfg` with `mode = Full` and the given
/// LED measurement-time offsets (the rest of its `full` table as it is), and `cal` with its
/// fitted `model`, or the nominal model of the configured geometry when it has none.
pub fn full_mode_setup(
    cfg: &Config,
    cal: &Calibration,
    led_time_offset_s: [f32; MAX_LEDS],
) -> (Config, Calibration, ModelSource) {
    let mut cfg = cfg.clone();
    cfg.mode = Mode::Full;
    cfg.full.led_time_offset_s = led_time_offset_s;
    let mut cal = cal.clone();
    let source = if cal.model.is_some() {
        ModelSource::Fitted
    } else {
        cal.model = Some(ModelCalibration::nominal(ModelParams::from_geometry(
            &cfg.beacon,
            &cfg.receiver,
        )));
        ModelSource::Nominal
    };
    (cfg, cal, source)
}

/// The first difference between the two runs, if any: time, health and the bits of every float
/// ([`estimate_words`]).
pub fn compare(host: &[Estimate], mcu: &[Estimate]) -> Option<String> {
    if host.len() != mcu.len() {
        return Some(format!(
            "{} estimates on the host, {} on the MCU",
            host.len(),
            mcu.len()
        ));
    }
    for (i, (h, m)) in host.iter().zip(mcu).enumerate() {
        if h.t_us != m.t_us || h.health != m.health || estimate_words(h) != estimate_words(m) {
            return Some(format!(
                "estimate {i} (t = {} µs) differs:\n host {h:?}\n mcu  {m:?}",
                h.t_us
            ));
        }
    }
    None
}

/// Steady-state steps: the estimate and the previous one are both initialised, so the step
/// is one of tracking (prediction and updates), not an (re-)acquisition by a multi-start solve.
pub fn tracking_steps(run: &McuRun) -> Vec<bool> {
    let init = |s: &McuStep| s.estimate.health.contains(Health::INITIALISED);
    let mut out = vec![false; run.steps.len()];
    for (o, w) in out.iter_mut().skip(1).zip(run.steps.windows(2)) {
        *o = init(&w[0]) && init(&w[1]);
    }
    out
}

/// The figures a run gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Figures {
    /// Instructions per SysTick tick measured by the calibration loop.
    pub insns_per_tick: f64,
    /// Optical steps measured.
    pub steps: usize,
    /// Mean instructions per optical step, its IMU samples included.
    pub per_step_mean: f64,
    /// Largest such step.
    pub per_step_max: f64,
    /// Mean instructions of `push_optical` alone.
    pub optical_mean: f64,
    /// Largest `push_optical`.
    pub optical_max: f64,
    /// Mean instructions of one `push_imu`.
    pub imu_mean: f64,
    /// Mean instructions of the `push_imu` calls of one step (all its IMU samples).
    pub imu_per_step_mean: f64,
    /// Largest such sum.
    pub imu_per_step_max: f64,
}

impl Figures {
    /// Instructions from ticks, less the measurement overhead (one per timed call), over every
    /// step.
    pub fn from_run(run: &McuRun) -> Result<Figures> {
        Figures::from_steps(run, &vec![true; run.steps.len()])
    }

    /// The same over the steps `keep` marks (one flag per step).
    pub fn from_steps(run: &McuRun, keep: &[bool]) -> Result<Figures> {
        ensure!(keep.len() == run.steps.len(), "one flag per step");
        let steps: Vec<McuStep> = run
            .steps
            .iter()
            .zip(keep)
            .filter(|(_, k)| **k)
            .map(|(s, _)| *s)
            .collect();
        let run = &McuRun {
            steps,
            ..run.clone()
        };
        ensure!(!run.steps.is_empty(), "no optical step was measured");
        let k = f64::from(run.cal_insns)
            / f64::from(run.cal_ticks.saturating_sub(run.overhead_ticks).max(1));
        let oh = f64::from(run.overhead_ticks);
        let insns =
            |ticks: u32, calls: u32| (f64::from(ticks) - oh * f64::from(calls)).max(0.0) * k;
        let optical: Vec<f64> = run
            .steps
            .iter()
            .map(|s| insns(s.optical_ticks, 1))
            .collect();
        let imu: Vec<f64> = run
            .steps
            .iter()
            .map(|s| insns(s.imu_ticks, s.imu_samples))
            .collect();
        let per_step: Vec<f64> = optical.iter().zip(&imu).map(|(o, i)| o + i).collect();
        let n = per_step.len() as f64;
        let imu_calls: u32 = run.steps.iter().map(|s| s.imu_samples).sum();
        let imu_total: f64 = imu.iter().sum();
        Ok(Figures {
            insns_per_tick: k,
            steps: per_step.len(),
            per_step_mean: per_step.iter().sum::<f64>() / n,
            per_step_max: per_step.iter().copied().fold(0.0, f64::max),
            optical_mean: optical.iter().sum::<f64>() / n,
            optical_max: optical.iter().copied().fold(0.0, f64::max),
            imu_mean: if imu_calls == 0 {
                0.0
            } else {
                imu_total / f64::from(imu_calls)
            },
            imu_per_step_mean: imu_total / n,
            imu_per_step_max: imu.iter().copied().fold(0.0, f64::max),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inlock_core::{ImuSample, OpticalFrame};

    fn setup() -> (Config, Calibration) {
        let cfg = Config::paper_default();
        let cal =
            Calibration::from_model_grid(&cfg.beacon, &cfg.receiver, cfg.height_m, 1.0).unwrap();
        (cfg, cal)
    }

    #[test]
    fn input_file_layout() {
        let (cfg, cal) = setup();
        let inputs = [
            Input::Imu(ImuSample {
                t_us: 7,
                gyro_rad_s: [1.0, 2.0, 3.0],
                accel_m_s2: [4.0, 5.0, 6.0],
            }),
            Input::Optical(OpticalFrame {
                t_us: 9,
                amplitude_v: [[0.5; 3]; 3],
                led_count: 2,
            }),
        ];
        let b = encode_inputs(&cfg, &cal, &inputs).unwrap();
        assert_eq!(&b[..8], MAGIC);
        let cfg_len = u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize;
        let cfg_back: Config = postcard::from_bytes(&b[12..12 + cfg_len]).unwrap();
        assert_eq!(cfg_back, cfg);
        let p = 12 + cfg_len;
        let cal_len = u32::from_le_bytes(b[p..p + 4].try_into().unwrap()) as usize;
        let cal_back: Calibration = postcard::from_bytes(&b[p + 4..p + 4 + cal_len]).unwrap();
        assert_eq!(cal_back, cal);
        let p = p + 4 + cal_len;
        assert_eq!(u32::from_le_bytes(b[p..p + 4].try_into().unwrap()), 2);
        // IMU record: tag + u64 + 6 f32 = 33 bytes; optical: tag + u64 + u8 + 9 f32 = 46 bytes.
        assert_eq!(b.len(), p + 4 + 33 + 46);
        assert_eq!(b[p + 4], 1);
        assert_eq!(b[p + 4 + 33], 2);
        assert_eq!(
            f32::from_le_bytes(b[p + 4 + 9..p + 4 + 13].try_into().unwrap()),
            1.0
        );
    }

    fn line(e: &Estimate, opt: u32, imu: u32, n: u32) -> String {
        let mut s = format!("E {}", e.t_us);
        for w in estimate_words(e) {
            s += &format!(" {w:08x}");
        }
        s + &format!(" {:08x} {opt} {imu} {n}\n", e.health.0)
    }

    /// Every float gets a value of its own, so a field printed in another's place or not at all
    /// fails the round trip.
    fn distinct_estimate() -> Estimate {
        let w: [u32; ESTIMATE_WORDS] =
            core::array::from_fn(|k| (0.5f32 + k as f32 * 0.125).to_bits());
        estimate_from_words(30_000, &w, Health(0x10001))
    }

    #[test]
    fn every_field_survives_the_harness_line() {
        let e = distinct_estimate();
        let text = format!("CAL 200001 5001 1\n{}END 1 1234\n", line(&e, 1001, 303, 3));
        let run = parse_output(&text).unwrap();
        assert_eq!(run.steps[0].estimate, e);
        assert_eq!(estimate_words(&run.steps[0].estimate), estimate_words(&e));
    }

    #[test]
    fn a_flipped_bit_in_any_field_is_found() {
        let e = distinct_estimate();
        for k in 0..ESTIMATE_WORDS {
            let mut w = estimate_words(&e);
            w[k] ^= 1;
            let m = estimate_from_words(e.t_us, &w, e.health);
            assert!(compare(&[e], &[m]).is_some(), "word {k}");
        }
        let mut m = e;
        m.health = Health(e.health.0 ^ 4);
        assert!(compare(&[e], &[m]).is_some(), "health");
        m = e;
        m.t_us += 1;
        assert!(compare(&[e], &[m]).is_some(), "time");
        assert_eq!(compare(&[e], &[e]), None);
    }

    #[test]
    fn output_parses_bit_exactly_and_figures_follow() {
        let e = Estimate {
            t_us: 30_000,
            position_m: [0.1, -0.0, f32::MIN_POSITIVE / 2.0], // a negative zero and a subnormal
            velocity_body_m_s: [0.25, 0.0],
            q_wxyz: [1.0, 0.0, 0.0, 0.0],
            position_cov_m2: [1e-4; 9],
            yaw_var_rad2: 0.07,
            yaw_xy_cov_m_rad: [0.0; 2],
            tilt_var_rad2: 0.0,
            health: Health(0x10001),
        };
        let text = format!(
            "CAL 200001 5001 1\n{}{}END 2 1234\n",
            line(&e, 1001, 303, 3),
            line(&e, 501, 0, 0)
        );
        let run = parse_output(&text).unwrap();
        assert_eq!(run.steps.len(), 2);
        assert_eq!(
            run.steps[0].estimate.position_m[1].to_bits(),
            (-0.0f32).to_bits()
        );
        assert_eq!(
            compare(&[e, e], &[run.steps[0].estimate, run.steps[1].estimate]),
            None
        );
        let fig = Figures::from_run(&run).unwrap();
        // 200001 instructions in 5000 net ticks: 40.0002 per tick.
        assert!((fig.insns_per_tick - 40.0002).abs() < 1e-9);
        // Step 1: (1001 - 1) + (303 - 3) = 1300 ticks; step 2: 500 ticks.
        assert!((fig.per_step_max - 1300.0 * fig.insns_per_tick).abs() < 1e-6);
        assert!((fig.per_step_mean - 900.0 * fig.insns_per_tick).abs() < 1e-6);
        assert!((fig.imu_mean - 100.0 * fig.insns_per_tick).abs() < 1e-6);
        // Optical: 1000 and 500 ticks; IMU per step: 300 and 0.
        assert!((fig.optical_max - 1000.0 * fig.insns_per_tick).abs() < 1e-6);
        assert!((fig.imu_per_step_max - 300.0 * fig.insns_per_tick).abs() < 1e-6);
        assert!((fig.imu_per_step_mean - 150.0 * fig.insns_per_tick).abs() < 1e-6);
        // Both estimates are initialised (health bit 0): only the second one is tracking.
        assert_eq!(tracking_steps(&run), vec![false, true]);
        let track = Figures::from_steps(&run, &tracking_steps(&run)).unwrap();
        assert_eq!(track.steps, 1);
        assert!((track.per_step_max - 500.0 * fig.insns_per_tick).abs() < 1e-6);
        assert!(Figures::from_steps(&run, &[false, false]).is_err());
    }

    #[test]
    fn led_time_offsets_follow_the_slots() {
        // Two 15 ms slots ending at 15 ms and 30 ms, frame at 30 ms: slot centres at -22.5 ms
        // and -7.5 ms.
        let o = led_time_offsets(30_000, [15_000, 30_000, 30_000], 2);
        assert!((o[0] + 0.0225).abs() < 1e-7 && (o[1] + 0.0075).abs() < 1e-7);
        assert_eq!(o[2], 0.0);
        // Frequency division: every slot ends at the frame time, no offsets.
        assert_eq!(led_time_offsets(30_000, [30_000; 3], 3), [0.0; 3]);
    }

    #[test]
    fn full_mode_setup_falls_back_to_the_nominal_model() {
        let (cfg, cal) = setup();
        assert!(cal.model.is_none());
        let (fcfg, fcal, src) = full_mode_setup(&cfg, &cal, [-0.02, -0.01, 0.0]);
        assert_eq!(src, ModelSource::Nominal);
        assert_eq!(fcfg.mode, Mode::Full);
        assert_eq!(fcfg.full.led_time_offset_s, [-0.02, -0.01, 0.0]);
        let model = fcal.model.unwrap();
        assert_eq!(
            model.params,
            ModelParams::from_geometry(&cfg.beacon, &cfg.receiver)
        );
        // A calibration that has a model keeps it.
        let (_, again, src) = full_mode_setup(&fcfg, &fcal, [0.0; 3]);
        assert_eq!(src, ModelSource::Fitted);
        assert_eq!(again.model, fcal.model);
        // The host runs full mode on it (no silent fallback to paper).
        let inputs = [Input::Optical(inlock_core::OpticalFrame {
            t_us: 30_000,
            amplitude_v: [[0.4, 0.3, 0.0]; 3],
            led_count: 2,
        })];
        assert_eq!(host_estimates(&fcfg, &fcal, &inputs).unwrap().len(), 1);
        let mut no_model = fcal.clone();
        no_model.model = None;
        assert!(host_estimates(&fcfg, &no_model, &inputs).is_err());
    }

    #[test]
    fn one_flipped_bit_is_found() {
        let (cfg, cal) = setup();
        let inputs: Vec<Input> = (0..4)
            .map(|k| {
                Input::Optical(OpticalFrame {
                    t_us: 30_000 * (k + 1),
                    amplitude_v: [[0.4, 0.3, 0.0]; 3],
                    led_count: 2,
                })
            })
            .collect();
        let host = host_estimates(&cfg, &cal, &inputs).unwrap();
        assert_eq!(host.len(), 4);
        let mut mcu = host.clone();
        assert_eq!(compare(&host, &mcu), None);
        mcu[2].q_wxyz[3] = f32::from_bits(mcu[2].q_wxyz[3].to_bits() ^ 1);
        assert!(compare(&host, &mcu).unwrap().starts_with("estimate 2"));
        assert!(compare(&host, &mcu[..3]).is_some());
    }

    #[test]
    fn truncated_or_failed_output_is_an_error() {
        assert!(
            parse_output("CAL 1 1 0\n")
                .unwrap_err()
                .to_string()
                .contains("END")
        );
        assert!(
            parse_output("CAL 1 1 0\nERROR bad magic\n")
                .unwrap_err()
                .to_string()
                .contains("bad magic")
        );
        assert!(parse_output("CAL 1 1 0\nE 1 2\nEND 0 0\n").is_err());
    }
}
