//! Full mode on the sample-level twin (`receiver.sample_level`): over a grid of beacon slot
//! phases (across the whole frame) and clock errors (to ±150 ppm), the device's receiver locks
//! within a second and full mode's position and heading RMSE stay within 10 % of the
//! synchronised receiver's (the true beacon phase handed to it) on the same samples and seeds;
//! without the lock (the largest-2-ms-mean envelope, fixed LED times) the error is larger.
//! Full mode takes each frame's LED times as the receiver stamps them (the lock's settled
//! windows; before the lock the free-running frames' own slots); the free-running receiver's
//! frames get the fixed schedule of a synchronised beacon.
//!
//! `cargo test -p inlock-sim --test lock_full_mode -- --nocapture` prints every cell.

use inlock_core::Estimator;
use inlock_core::calibration::Calibration;
use inlock_core::config::{Config, Mode};
use inlock_sim::compare::{RunScore, full_config_for, led_time_offsets, score};
use inlock_sim::run::{Event, SampleLevelRun, SimOutput, simulate_sample_level};
use inlock_sim::scenario::Scenario;
use rayon::prelude::*;

mod common;

/// Simulated seconds per cell: the lock (under 1 s), full mode's acquisition and warm-up
/// (`compare::WARMUP_S` after it), then a few seconds of scored frames (~20 frames/s).
const DURATION_S: f64 = 8.0;
/// Slot phases, fractions of the 45 ms beacon frame.
const PHASES: [f64; 4] = [0.0, 0.27, 0.51, 0.83];
/// Clock errors, ppm.
const ERRORS_PPM: [f64; 3] = [-150.0, 0.0, 150.0];

/// How full mode times each frame's LEDs.
#[derive(Clone, Copy)]
enum LedTimes {
    /// Each frame's own (`Estimator::push_optical_timed`): what the lock stamps.
    PerFrame,
    /// The fixed schedule of the configuration, here the free-running receiver's (LED i in
    /// slot i of the beacon frame).
    Fixed,
}

/// Full mode on one run's frames.
fn full_mode(sc: &Scenario, out: &SimOutput, times: LedTimes, cal: &Calibration) -> RunScore {
    let mut cfg = inlock_sim::sweep::config_for(sc, &Config::paper_default());
    cfg.mode = Mode::Full;
    cfg.full = full_config_for(sc, out, &cfg.full);
    let mut est = Estimator::try_new(&cfg, cal).expect("estimator");
    let mut estimates = Vec::new();
    for e in &out.events {
        match e {
            Event::Imu(s) => {
                est.push_imu(s);
            }
            Event::Optical(f, ends) => estimates.push(match times {
                LedTimes::PerFrame => est.push_optical_timed(f, &led_time_offsets(f, *ends)),
                LedTimes::Fixed => est.push_optical(f),
            }),
            Event::Reference(_) => {}
        }
    }
    score(&estimates, &out.truth)
}

/// The synchronised receiver handed the true phase when the device declares its lock: the
/// device's frames before that moment, the settled means at the true phase after. Full mode
/// keeps the memory of its first frames for longer than a short run (its slow states: the
/// learned offsets, the gain drift, the IMU biases), so two runs that differ there differ in
/// their RMSE by tens of percent whatever came later; sharing the frames up to the lock leaves
/// only what the lock's tracking changes. The lock time itself is checked on its own.
fn handed_over_at_lock(run: &SampleLevelRun) -> SimOutput {
    let t_us = (run.locked_after_s.expect("locked") * 1e6) as u64;
    let optical_from = |e: &Event| matches!(e, Event::Optical(f, _) if f.t_us >= t_us);
    let mut out = run.synchronised.clone();
    out.events = run
        .locked
        .events
        .iter()
        .filter(|e| !optical_from(e))
        .chain(run.synchronised.events.iter().filter(|e| optical_from(e)))
        .copied()
        .collect();
    // Time order; at equal times IMU, then optics, then reference (as `run::simulate`).
    out.events.sort_by_key(|e| match e {
        Event::Imu(s) => (s.t_us, 0),
        Event::Optical(f, _) => (f.t_us, 1),
        Event::Reference(r) => (r.t_us, 2),
    });
    out
}

fn rmse(s: &RunScore) -> (f64, f64) {
    let n = s.frames.max(1) as f64;
    ((s.pos_sq / n).sqrt(), (s.heading_sq / n).sqrt())
}

struct Cell {
    phase: f64,
    ppm: f64,
    locked_after_s: Option<f64>,
    losses: u32,
    learned_ppm: f64,
    locked: RunScore,
    handed_over: RunScore,
    synchronised: RunScore,
    free: RunScore,
}

#[test]
fn locked_full_mode_matches_the_synchronised_receiver_and_beats_the_free_running_one() {
    let path = common::scenario_path("default");
    let cal = common::calibration("full-sim");
    let grid: Vec<(usize, f64, f64)> = PHASES
        .iter()
        .flat_map(|&p| ERRORS_PPM.iter().map(move |&e| (p, e)))
        .enumerate()
        .map(|(i, (p, e))| (i, p, e))
        .collect();
    let cells: Vec<Cell> = grid
        .par_iter()
        .map(|&(i, phase, ppm)| {
            let frame_s = 0.045;
            let sc = Scenario::load(
                &path,
                &[
                    format!("duration_s={DURATION_S}"),
                    format!("beacon.slot_phase_s={}", phase * frame_s),
                    format!("beacon.clock_error_ppm={ppm}"),
                    "receiver.sample_level=locked".into(),
                ],
            )
            .expect("scenario");
            let run = simulate_sample_level(&sc, 100 + i as u64);
            let handed = handed_over_at_lock(&run);
            Cell {
                phase,
                ppm,
                locked_after_s: run.locked_after_s,
                losses: run.lock_losses,
                learned_ppm: f64::from(run.learned_clock_error) * 1e6,
                locked: full_mode(&sc, &run.locked, LedTimes::PerFrame, &cal),
                handed_over: full_mode(&sc, &handed, LedTimes::PerFrame, &cal),
                synchronised: full_mode(&sc, &run.synchronised, LedTimes::PerFrame, &cal),
                free: full_mode(&sc, &run.free_running, LedTimes::Fixed, &cal),
            }
        })
        .collect();
    // Per cell: (position, heading) RMSE ratios free-running / locked.
    let mut free_ratio = Vec::new();
    for c in &cells {
        let (lp, lh) = rmse(&c.locked);
        let (hp, hh) = rmse(&c.handed_over);
        let (sp, sh) = rmse(&c.synchronised);
        let (fp, fh) = rmse(&c.free);
        println!(
            "phase {:.2} frame, {:+4.0} ppm: locked after {} (losses {}, learned {:+.1} ppm); \
             position RMSE locked {:.2} / synchronised at the lock {:.2} / synchronised from the \
             start {:.2} / free-running {:.2} mm; heading {:.2} / {:.2} / {:.2} / {:.2} mrad",
            c.phase,
            c.ppm,
            c.locked_after_s
                .map_or("never".into(), |t| format!("{t:.3} s")),
            c.losses,
            c.learned_ppm,
            lp * 1e3,
            hp * 1e3,
            sp * 1e3,
            fp * 1e3,
            lh * 1e3,
            hh * 1e3,
            sh * 1e3,
            fh * 1e3,
        );
        free_ratio.push((fp / lp, fh / lh));
    }
    for c in &cells {
        let at = c.locked_after_s.unwrap_or(f64::INFINITY);
        assert!(
            at <= 1.0,
            "phase {} {} ppm: locked after {at} s",
            c.phase,
            c.ppm
        );
        assert_eq!(c.losses, 0, "phase {} {} ppm: lock lost", c.phase, c.ppm);
        let ((lp, lh), (hp, hh)) = (rmse(&c.locked), rmse(&c.handed_over));
        assert!(c.locked.frames > 0 && c.handed_over.frames > 0);
        assert!(!c.locked.diverged() && !c.handed_over.diverged());
        // The goal of the lock: the device's receiver does as well as one handed the truth.
        assert!(
            lp <= 1.1 * hp,
            "phase {} {} ppm: position {lp} vs {hp}",
            c.phase,
            c.ppm
        );
        assert!(
            lh <= 1.1 * hh,
            "phase {} {} ppm: heading {lh} vs {hh}",
            c.phase,
            c.ppm
        );
    }
    // Without the lock: larger on average over the grid and in most cells. Runs that differ
    // from their first frames on scatter by tens of percent per cell (see
    // `handed_over_at_lock`), so the check is the mean of the per-cell ratios, a fifth above 1
    // (the cells' scatter puts the mean's own uncertainty near 0.1), and a majority of cells.
    let n = free_ratio.len() as f64;
    let mean = |f: fn(&(f64, f64)) -> f64| free_ratio.iter().map(f).sum::<f64>() / n;
    let worse = |f: fn(&(f64, f64)) -> f64| free_ratio.iter().filter(|r| f(r) > 1.0).count();
    let (mp, mh) = (mean(|r| r.0), mean(|r| r.1));
    let (wp, wh) = (worse(|r| r.0), worse(|r| r.1));
    println!(
        "free-running / locked RMSE over the grid: position {mp:.2} (worse in {wp} of {n}), \
         heading {mh:.2} (worse in {wh} of {n})"
    );
    for (what, m, w) in [("position", mp, wp), ("heading", mh, wh)] {
        assert!(
            m > 1.2 && 2 * w > free_ratio.len(),
            "{what}: mean ratio {m}, worse in {w} cells"
        );
    }
}
