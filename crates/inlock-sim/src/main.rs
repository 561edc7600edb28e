//! `inlock-sim`: the InLock digital twin's command line.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use inlock_core::calibration::Calibration;
use inlock_core::config::{Config, Mode};
use inlock_sim::eval::{self, Metrics};
use inlock_sim::record::{self, RecordOptions};
use inlock_sim::run::simulate;
use inlock_sim::scenario::Scenario;
use inlock_sim::{calibrate, optimize, sweep};

#[derive(Parser, Debug)]
#[command(
    name = "inlock-sim",
    version,
    about = "InLock digital twin: simulate, calibrate, evaluate, sweep, optimise"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum OnOff {
    On,
    Off,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ModeArg {
    /// docs/model.md §4–7 exactly (calibrated curves, complementary filter, 4-state EKF).
    Paper,
    /// Full mode (physical model, 9-state EKF); needs a calibration with a `model`
    /// table (e.g. `--calibration data/calibration/full-sim.toml`).
    Full,
    /// Whatever mode the recording's configuration names.
    Recorded,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Simulate a scenario and write a recording (wire frames + ground truth), as the host
    /// recorder writes one from the real device.
    Run {
        /// Scenario TOML.
        #[arg(long)]
        scenario: PathBuf,
        /// Output MCAP recording.
        #[arg(long)]
        out: PathBuf,
        /// Seed of every random term (default: the scenario's `seed`).
        #[arg(long)]
        seed: Option<u64>,
        /// Simulated duration, s (default: the scenario's `duration_s`).
        #[arg(long)]
        duration: Option<f64>,
        /// `off` removes every random term (noise, offsets, biases, drifts, floor, occlusions).
        #[arg(long, value_enum, default_value = "on")]
        noise: OnOff,
        /// Override a scenario key by dotted path (repeatable), e.g. `receiver.height_m=2.5`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Calibration the simulated firmware runs (default: the scenario's `estimator.calibration`).
        #[arg(long)]
        calibration: Option<PathBuf>,
        /// Estimator configuration (default: the scenario's `estimator.config`).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Fit the paper's calibration curves f and g per photodiode from a recording with a
    /// reference (ground-truth) channel; with `--model` also full mode's physical model.
    Calibrate {
        /// Recording with optical frames and a ground-truth channel.
        recording: PathBuf,
        /// Output calibration TOML.
        #[arg(long)]
        out: PathBuf,
        /// Also fit full mode's physical model (the `model` table `--mode full` needs) by
        /// nonlinear least squares, starting from the geometry in the recording's configuration.
        #[arg(long)]
        model: bool,
        /// Text recorded as the calibration's provenance (default: the command and the
        /// recording's source).
        #[arg(long)]
        provenance: Option<String>,
    },
    /// Run the estimator on recordings and score x, y and heading against the reference.
    Eval {
        /// Recordings (pooled).
        #[arg(required = true)]
        recordings: Vec<PathBuf>,
        /// Estimator mode.
        #[arg(long, value_enum, default_value = "paper")]
        mode: ModeArg,
        /// Calibration (default: the one stored in each recording).
        #[arg(long)]
        calibration: Option<PathBuf>,
        /// Configuration (default: the one stored in each recording).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Score the estimates the device recorded instead of re-running the estimator.
        #[arg(long)]
        device: bool,
        /// Seconds after initialisation not scored.
        #[arg(long, default_value_t = eval::DEFAULT_WARMUP_S)]
        warmup_s: f64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Simulate a calibration run and fit both calibrations from it: the paper's curves and
    /// full mode's physical model (the `model` table `--mode full` needs).
    CalibrateBoth {
        /// Calibration scenario.
        #[arg(long, default_value = "data/scenarios/calibration.toml")]
        scenario: PathBuf,
        /// Seed of the calibration run.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Scenario overrides `KEY=VALUE`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Output calibration TOML.
        #[arg(long)]
        out: PathBuf,
    },
    /// Calibrate on one run and evaluate paper mode on another (different seed and trajectory),
    /// and compare the standard deviations with the paper's (±30 % band).
    PaperTable {
        /// Evaluation scenario.
        #[arg(long, default_value = "data/scenarios/default.toml")]
        scenario: PathBuf,
        /// Calibration scenario.
        #[arg(long, default_value = "data/scenarios/calibration.toml")]
        calibration_scenario: PathBuf,
        /// Seed of the calibration run.
        #[arg(long, default_value_t = 1)]
        cal_seed: u64,
        /// Seeds of the evaluation runs (pooled).
        #[arg(long, value_delimiter = ',', default_value = "2")]
        seeds: Vec<u64>,
        /// Overrides for both scenarios.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Estimator configuration (default: the scenario's).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Monte Carlo over seeds and a scenario matrix (heights × speeds × trajectories), both
    /// cores; one row per cell.
    Sweep {
        /// Evaluation scenario.
        #[arg(long, default_value = "data/scenarios/default.toml")]
        scenario: PathBuf,
        /// Calibration scenario (run at each cell's height and speed).
        #[arg(long, default_value = "data/scenarios/calibration.toml")]
        calibration_scenario: PathBuf,
        /// Heights below the beacon, m.
        #[arg(long, value_delimiter = ',', default_value = "1.5,2.0,2.5,3.0")]
        heights: Vec<f64>,
        /// Cruise speeds, m/s.
        #[arg(long, value_delimiter = ',', default_value = "0.1,0.2")]
        speeds: Vec<f64>,
        /// Trajectories (figure_eight, circle, line, lawnmower, random_waypoints).
        #[arg(long, value_delimiter = ',', default_value = "figure_eight,lawnmower")]
        trajectories: Vec<String>,
        /// Seeds per cell.
        #[arg(long, default_value_t = 4)]
        seeds: u64,
        /// Evaluation duration per run, s.
        #[arg(long, default_value_t = 60.0)]
        duration: f64,
        /// Extra overrides for every cell.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Estimator configuration (default: the scenario's).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print JSON lines instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Paper mode against full mode on identical runs: heights × speeds × occlusion, one row per cell.
    Compare(inlock_sim::compare::CompareArgs),
    /// The posterior Cramér–Rao bound on x, y, height and heading along a recording's (or a
    /// simulated run's) true trajectory, for full mode's declared model and the twin's noise.
    Bound(inlock_sim::bound::BoundArgs),
    /// The twin's optics: indirect (room) over direct light at angles out to each LED's lobe edge.
    Optics(inlock_sim::optics::report::OpticsArgs),
    /// Search the LED2 tilt and the photodiode leg lengths for a height range and an area,
    /// scored by the one-frame Cramér–Rao bound; prints the optimum beside the paper's default.
    Optimize {
        /// Scenario giving the beacon, receiver and noise.
        #[arg(long, default_value = "data/scenarios/default.toml")]
        scenario: PathBuf,
        /// Lowest height, m.
        #[arg(long, default_value_t = 1.5)]
        height_min: f64,
        /// Highest height, m.
        #[arg(long, default_value_t = 3.0)]
        height_max: f64,
        /// Heights sampled in that range.
        #[arg(long, default_value_t = 4)]
        heights: usize,
        /// Area centre x,y, m.
        #[arg(long, value_delimiter = ',', default_value = "0.0,0.8")]
        center: Vec<f64>,
        /// Area size x,y, m.
        #[arg(long, value_delimiter = ',', default_value = "1.0,0.5")]
        size: Vec<f64>,
        /// LED2 tilt range min,max,steps (rad).
        #[arg(long, value_delimiter = ',', default_value = "0.05,0.8,31")]
        tilt: Vec<f64>,
        /// Leg length range min,max,steps (m); the receiver board limits the maximum.
        #[arg(long, value_delimiter = ',', default_value = "0.05,0.25,21")]
        leg: Vec<f64>,
        /// Grid points per area axis.
        #[arg(long, default_value_t = 7)]
        grid: usize,
        /// Headings per grid point.
        #[arg(long, default_value_t = 8)]
        headings: usize,
        /// Overrides.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
}

fn progress(n: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(n);
    pb.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// The configuration a scenario names (paper defaults when the file is empty or missing).
fn scenario_config(sc: &Scenario, over: Option<&Path>) -> Result<Config> {
    let path = match over {
        Some(p) => Some(p.to_path_buf()),
        None if !sc.estimator.config.is_empty() => Some(sc.resolve(&sc.estimator.config)),
        None => None,
    };
    let base = match path {
        Some(p) if p.exists() || over.is_some() => {
            Config::load(&p).with_context(|| format!("loading configuration {}", p.display()))?
        }
        Some(p) => {
            eprintln!(
                "note: {} not found; using the built-in paper configuration",
                p.display()
            );
            Config::paper_default()
        }
        None => Config::paper_default(),
    };
    Ok(sweep::config_for(sc, &base))
}

fn load_calibration(p: &Path) -> Result<Calibration> {
    Calibration::load(p).with_context(|| format!("loading calibration {}", p.display()))
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Run {
            scenario,
            out,
            seed,
            duration,
            noise,
            set,
            calibration,
            config,
        } => {
            let mut sc = Scenario::load(&scenario, &set)?;
            if let Some(d) = duration {
                if !(d.is_finite() && d > 0.0) {
                    bail!("--duration: expected a positive number of seconds, found {d}");
                }
                sc.duration_s = d;
            }
            if noise == OnOff::Off {
                sc = sc.without_noise();
            }
            let seed = seed.unwrap_or(sc.seed);
            let cfg = scenario_config(&sc, config.as_deref())?;
            let cal_path = match calibration {
                Some(p) => Some(p),
                None if sc.estimator.enabled && !sc.estimator.calibration.is_empty() => {
                    Some(sc.resolve(&sc.estimator.calibration))
                }
                None => None,
            };
            let cal = match &cal_path {
                Some(p) if p.exists() => Some(load_calibration(p)?),
                Some(p) => {
                    eprintln!(
                        "warning: calibration {} not found: the recording gets no Estimate frames",
                        p.display()
                    );
                    None
                }
                None => None,
            };
            let t0 = std::time::Instant::now();
            let sim = simulate(&sc, seed);
            let mut source = format!("sim:{} seed {seed}", scenario.display());
            for s in &set {
                source.push_str(&format!(" --set {s}"));
            }
            if noise == OnOff::Off {
                source.push_str(" --noise off");
            }
            let calibration_toml = match &cal {
                Some(c) => c
                    .to_toml_string()
                    .context("writing the calibration metadata")?,
                None => String::new(),
            };
            let opts = RecordOptions {
                estimator: cal
                    .as_ref()
                    .filter(|_| sc.estimator.enabled)
                    .map(|c| (&cfg, c)),
                config: &cfg,
                calibration_toml,
                source,
                created_unix_ns: sc.link.host_epoch_ns,
            };
            record::write_recording(&out, &sc, &sim, &opts)?;
            let size = std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0);
            eprintln!(
                "{}: {:.1} s simulated (seed {seed}) in {:.2} s, {} events, {} saturated amplitudes, {} occlusions, {:.2} MB",
                out.display(),
                sc.duration_s,
                t0.elapsed().as_secs_f64(),
                sim.events.len(),
                sim.saturated_amplitudes,
                sim.occlusions.len(),
                size as f64 / 1e6
            );
        }
        Cmd::Calibrate {
            recording,
            out,
            model,
            provenance,
        } => {
            let rec = record::load(&recording)?;
            if rec.reference.is_empty() {
                bail!(
                    "{}: no ground-truth channel (/inlock/ground_truth): calibration needs a reference",
                    recording.display()
                );
            }
            let cfg = if rec.meta.config_toml.trim().is_empty() {
                Config::paper_default()
            } else {
                Config::from_toml_str(
                    &rec.meta.config_toml,
                    &format!("{} (config metadata)", recording.display()),
                )
                .with_context(|| format!("{}: configuration metadata", recording.display()))?
            };
            let opt = calibrate::FitOptions {
                saturation_v: cfg.gates.adc_full_scale_v - cfg.gates.saturation_margin_v,
                ..calibrate::FitOptions::default()
            };
            let prov = provenance
                .unwrap_or_else(|| format!("inlock-sim calibrate {}", recording.display()));
            let mut cal =
                calibrate::fit_paper(&rec.frames, &rec.reference, &cfg.receiver, &opt, &prov)
                    .with_context(|| format!("{}: calibration", recording.display()))?;
            if model {
                let frames = rec
                    .frames
                    .iter()
                    .map(|t| &t.frame)
                    .zip(rec.slot_ends_us.iter().copied());
                let samples = inlock_sim::compare::model_samples(frames, &rec.reference, 1);
                let init =
                    inlock_core::full::ModelParams::from_geometry(&cfg.beacon, &cfg.receiver);
                let m = inlock_sim::compare::fit_physical_model(&samples, &init, opt.saturation_v)
                    .with_context(|| format!("{}: physical-model fit", recording.display()))?;
                cal.model = Some(m);
            }
            let mut text = String::new();
            text.push_str("# InLock paper-mode calibration (f_j(l) = k0 + k1 l + k2 l^2, g_j(V1) = b0 + b1 V1 + b2 V1^2)\n");
            if model {
                text.push_str(
                    "# and full mode's physical model (docs/model.md eq. 1, nonlinear least squares)\n",
                );
            }
            text.push_str(&format!("# fitted by: {prov}\n"));
            text.push_str(&format!("# recording source: {}\n", rec.meta.source));
            text.push_str(&format!(
                "# {} optical frames, {} reference samples\n",
                rec.frames.len(),
                rec.reference.len()
            ));
            write_calibration(&out, &text, &cal)?;
            for (j, name) in ["A", "B", "C"].iter().enumerate() {
                let r = &cal.residuals;
                println!(
                    "PD {name}: f rms {:.2e} (max {:.2e}, {} samples), g rms {:.2e} (max {:.2e}, {} samples)",
                    r.ratio_rms[j],
                    r.ratio_max_abs[j],
                    r.samples[j][0],
                    r.tan2_rms[j],
                    r.tan2_max_abs[j],
                    r.samples[j][1]
                );
            }
            if let Some(m) = &cal.model {
                print_model_residuals(m);
            }
        }
        Cmd::Eval {
            recordings,
            mode,
            calibration,
            config,
            device,
            warmup_s,
            json,
        } => {
            let cal_over = calibration.as_deref().map(load_calibration).transpose()?;
            let cfg_over = config
                .as_deref()
                .map(|p| {
                    Config::load(p)
                        .with_context(|| format!("loading configuration {}", p.display()))
                })
                .transpose()?;
            let mut all = Vec::new();
            let mut skipped = 0;
            for path in &recordings {
                let rec = record::load(path)?;
                if rec.reference.is_empty() {
                    bail!(
                        "{}: no ground-truth channel to score against",
                        path.display()
                    );
                }
                let estimates = if device {
                    rec.estimates.clone()
                } else {
                    let mut cfg = match &cfg_over {
                        Some(c) => c.clone(),
                        None => Config::from_toml_str(
                            &rec.meta.config_toml,
                            &format!("{} (config metadata)", path.display()),
                        )
                        .with_context(|| format!("{}: configuration metadata", path.display()))?,
                    };
                    match mode {
                        ModeArg::Paper => cfg.mode = Mode::Paper,
                        ModeArg::Full => {
                            cfg.mode = Mode::Full;
                            // The LEDs' slot times as this recording's frames report them:
                            // the last frame's (a locked receiver's frames before the lock
                            // are free-running ones).
                            if let (Some(f), Some(ends)) =
                                (rec.frames.last(), rec.slot_ends_us.last())
                            {
                                cfg.full.led_time_offset_s =
                                    inlock_sim::compare::led_time_offsets(&f.frame, *ends);
                            }
                        }
                        ModeArg::Recorded => {}
                    }
                    let cal = match &cal_over {
                        Some(c) => c.clone(),
                        None => Calibration::from_toml_str(
                            &rec.meta.calibration_toml,
                            &format!("{} (calibration metadata)", path.display()),
                        )
                        .with_context(|| {
                            format!(
                                "{}: calibration metadata (give --calibration)",
                                path.display()
                            )
                        })?,
                    };
                    if let Some(v) = inlock_core::estimator::full_mode_refusal(&cfg, &cal) {
                        eprintln!(
                            "warning: {}: full mode refused by the calibration's verdict, running paper mode (health flag MODEL_INADEQUATE): {v}",
                            path.display()
                        );
                    }
                    eval::try_run_estimator(&cfg, &cal, &rec.inputs).with_context(|| {
                        format!(
                            "{}: estimator (full mode: give a calibration with a model table, \
                                 e.g. --calibration data/calibration/full-sim.toml)",
                            path.display()
                        )
                    })?
                };
                let (e, s) = eval::errors(&estimates, &rec.reference, warmup_s);
                all.extend(e);
                skipped += s;
            }
            let m = eval::metrics_of(&all, skipped);
            if json {
                println!("{}", m.to_json());
            } else {
                print!("{}", m.table());
            }
        }
        Cmd::CalibrateBoth {
            scenario,
            seed,
            set,
            out,
        } => {
            let sc = Scenario::load(&scenario, &set)
                .with_context(|| format!("loading {}", scenario.display()))?;
            let cal = inlock_sim::compare::calibrate_both(&sc, seed)
                .with_context(|| format!("{}: calibration", scenario.display()))?;
            let header = format!(
                "# InLock calibration: paper-mode curves and full mode's physical model\n\
                 # fitted by: inlock-sim calibrate-both --scenario {} --seed {seed}{}\n",
                scenario.display(),
                set.iter()
                    .map(|s| format!(" --set {s}"))
                    .collect::<String>()
            );
            write_calibration(&out, &header, &cal)?;
            if let Some(m) = &cal.model {
                print_model_residuals(m);
            }
        }
        Cmd::PaperTable {
            scenario,
            calibration_scenario,
            cal_seed,
            seeds,
            set,
            config,
            json,
        } => {
            let cal_sc = Scenario::load(&calibration_scenario, &set)?;
            let sc = Scenario::load(&scenario, &set)?;
            let cfg = scenario_config(&sc, config.as_deref())?;
            let cal = sweep::calibrate_sim(&cal_sc, cal_seed, "paper-table")
                .context("calibration run")?;
            let mut all = Vec::new();
            let mut skipped = 0;
            for &s in &seeds {
                let out = simulate(&sc, s);
                let est = eval::run_estimator(&cfg, &cal, &out.inputs());
                let (e, k) = eval::errors(&est, &out.reference(), eval::DEFAULT_WARMUP_S);
                all.extend(e);
                skipped += k;
            }
            let m = eval::metrics_of(&all, skipped);
            if json {
                println!("{}", m.to_json());
            } else {
                println!(
                    "paper mode: calibrated on {} (seed {cal_seed}), evaluated on {} (seeds {:?})",
                    calibration_scenario.display(),
                    scenario.display(),
                    seeds
                );
                print!("{}", m.table());
                println!("{}", band_verdict(&m));
            }
        }
        Cmd::Sweep {
            scenario,
            calibration_scenario,
            heights,
            speeds,
            trajectories,
            seeds,
            duration,
            set,
            config,
            json,
        } => {
            let sc = Scenario::load(&scenario, &set)?;
            let base = match &config {
                Some(p) => Config::load(p)
                    .with_context(|| format!("loading configuration {}", p.display()))?,
                None => {
                    let p = sc.resolve(&sc.estimator.config);
                    if sc.estimator.config.is_empty() || !p.exists() {
                        Config::paper_default()
                    } else {
                        Config::load(&p)
                            .with_context(|| format!("loading configuration {}", p.display()))?
                    }
                }
            };
            let mut cells = Vec::new();
            for &h in &heights {
                for &v in &speeds {
                    for t in &trajectories {
                        let mut o = set.clone();
                        o.push(format!("receiver.height_m={h}"));
                        o.push(format!("robot.cruise_speed_m_s={v}"));
                        let mut e = sweep::trajectory_overrides(t).map_err(anyhow::Error::msg)?;
                        e.push(format!("duration_s={duration}"));
                        cells.push(sweep::Cell {
                            label: format!("h={h:.2} v={v:.2} {t}"),
                            overrides: o,
                            eval_overrides: e,
                        });
                    }
                }
            }
            let seed_list: Vec<u64> = (0..seeds).collect();
            let pb = progress((cells.len() * seed_list.len()) as u64, "sweep");
            let t0 = std::time::Instant::now();
            let res = sweep::run_matrix(
                &scenario,
                &calibration_scenario,
                &cells,
                &seed_list,
                &base,
                &|| pb.inc(1),
            )?;
            pb.finish_and_clear();
            if !json {
                println!(
                    "{:<32} {:>5} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9}",
                    "cell",
                    "runs",
                    "x std",
                    "x rmse",
                    "y std",
                    "y rmse",
                    "y mean",
                    "h std",
                    "h rmse",
                    "h p95"
                );
                println!(
                    "{:<32} {:>5} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9}",
                    "", "", "cm", "cm", "cm", "cm", "cm", "rad", "rad", "rad"
                );
            }
            for r in &res {
                let m = r.mean();
                if json {
                    let mut j = m.to_json();
                    j["cell"] = serde_json::json!(r.cell.label);
                    j["runs"] = serde_json::json!(r.runs.len());
                    j["failed"] = serde_json::json!(r.failed);
                    println!("{j}");
                } else {
                    println!(
                        "{:<32} {:>5} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.3} {:>9.3} {:>9.3}{}",
                        r.cell.label,
                        r.runs.len(),
                        m.x.std * 100.0,
                        m.x.rmse * 100.0,
                        m.y.std * 100.0,
                        m.y.rmse * 100.0,
                        m.y.mean * 100.0,
                        m.heading.std,
                        m.heading.rmse,
                        m.heading.p95,
                        if r.failed > 0 {
                            format!("  ({} calibrations failed)", r.failed)
                        } else {
                            String::new()
                        }
                    );
                }
            }
            eprintln!(
                "{} runs in {:.1} s on {} threads",
                cells.len() as u64 * seeds,
                t0.elapsed().as_secs_f64(),
                rayon::current_num_threads()
            );
        }
        Cmd::Compare(a) => inlock_sim::compare::run_cli(&a)?,
        Cmd::Bound(a) => inlock_sim::bound::run_cli(&a)?,
        Cmd::Optics(a) => inlock_sim::optics::report::run_cli(&a)?,
        Cmd::Optimize {
            scenario,
            height_min,
            height_max,
            heights,
            center,
            size,
            tilt,
            leg,
            grid,
            headings,
            set,
        } => {
            let sc = Scenario::load(&scenario, &set)?;
            let three = |v: &[f64], name: &str| -> Result<(f64, f64, usize)> {
                if v.len() != 3 || v.iter().any(|x| !x.is_finite()) || v[2] < 1.0 || v[1] < v[0] {
                    bail!("--{name}: expected min,max,steps with min <= max and steps >= 1");
                }
                Ok((v[0], v[1], v[2] as usize))
            };
            let two = |v: &[f64], name: &str| -> Result<[f64; 2]> {
                if v.len() != 2 {
                    bail!("--{name}: expected x,y");
                }
                Ok([v[0], v[1]])
            };
            let (t0, t1, tn) = three(&tilt, "tilt")?;
            let (l0, l1, ln) = three(&leg, "leg")?;
            let s = optimize::Search {
                heights_m: optimize::Search::linspace(height_min, height_max, heights),
                center_m: two(&center, "center")?,
                size_m: two(&size, "size")?,
                tilts_rad: optimize::Search::linspace(t0, t1, tn),
                legs_m: optimize::Search::linspace(l0, l1, ln),
                grid,
                headings,
            };
            let pb = progress((tn * ln * ln) as u64, "designs");
            let o = optimize::search(&sc, &s, &|| pb.inc(1));
            pb.finish_and_clear();
            let (d0, s0) = o.default;
            let (d1, s1) = o.best;
            println!(
                "one-frame Cramér–Rao bound, RMS over heights {height_min}–{height_max} m ({heights}), area centre {:?} size {:?} m, {grid}×{grid} points × {headings} headings; {} designs",
                s.center_m, s.size_m, o.evaluated
            );
            println!(
                "{:<10} {:>10} {:>8} {:>8} {:>9} {:>9} {:>11} {:>9}",
                "design",
                "LED2 tilt",
                "leg AB",
                "leg AC",
                "x std",
                "y std",
                "heading std",
                "unusable"
            );
            println!(
                "{:<10} {:>10} {:>8} {:>8} {:>9} {:>9} {:>11} {:>9}",
                "", "rad", "m", "m", "cm", "cm", "rad", "%"
            );
            for (name, d, sc_) in [("default", d0, s0), ("optimum", d1, s1)] {
                println!(
                    "{:<10} {:>10.3} {:>8.3} {:>8.3} {:>9.3} {:>9.3} {:>11.4} {:>9.1}",
                    name,
                    d.led2_tilt_rad,
                    d.leg_b_m,
                    d.leg_c_m,
                    sc_.x_m * 100.0,
                    sc_.y_m * 100.0,
                    sc_.heading_rad,
                    sc_.unusable * 100.0
                );
            }
            println!(
                "gain (default / optimum): x {:.2}×, y {:.2}×, heading {:.2}×",
                s0.x_m / s1.x_m,
                s0.y_m / s1.y_m,
                s0.heading_rad / s1.heading_rad
            );
            if (d1.leg_b_m - l1).abs() < 1e-9 || (d1.leg_c_m - l1).abs() < 1e-9 {
                println!(
                    "note: the optimum sits at the largest leg allowed ({l1} m): the board size is the binding constraint"
                );
            }
        }
    }
    Ok(())
}

/// The ±30 % band check against the paper as text.
fn band_verdict(m: &Metrics) -> String {
    let p = eval::PAPER;
    let r = [
        ("x", m.x.std / p.x_m.1),
        ("y", m.y.std / p.y_m.1),
        ("heading", m.heading.std / p.heading_rad.1),
    ];
    let all = r.iter().all(|(_, v)| (0.7..=1.3).contains(v));
    let parts: Vec<String> = r
        .iter()
        .map(|(n, v)| {
            format!(
                "{n} {v:.2}{}",
                if (0.7..=1.3).contains(v) {
                    ""
                } else {
                    " (outside)"
                }
            )
        })
        .collect();
    format!(
        "std / paper: {} -> {}",
        parts.join(", "),
        if all {
            "within ±30 %"
        } else {
            "NOT within ±30 %"
        }
    )
}

/// Writes a calibration TOML after its comment `header` (creating the folder) and says so.
/// The physical model's residuals, per channel (as the paper curves' are printed).
fn print_model_residuals(m: &inlock_core::full::ModelCalibration) {
    for (j, name) in ["A", "B", "C"].iter().enumerate() {
        let per_led: Vec<String> = (0..m.params.leds_used())
            .map(|i| {
                format!(
                    "LED{} ln V rms {:.2e} (V rms {:.2e} V)",
                    i + 1,
                    m.residual_rms_ln[j][i],
                    m.residual_rms_v[j][i]
                )
            })
            .collect();
        println!("PD {name} model: {}", per_led.join(", "));
    }
    println!(
        "model noise: {:.2e} relative + {:.2e} V; {} channel samples used, {} rejected",
        m.noise_rel, m.noise_abs_v, m.samples_used, m.samples_rejected
    );
    print_model_verdict(m);
}

/// The calibration's verdict on its physical model, and what full mode will do with it.
fn print_model_verdict(m: &inlock_core::full::ModelCalibration) {
    match &m.verdict {
        Some(v) => {
            println!("model verdict: {v}");
            if !v.adequate {
                println!(
                    "model verdict: full mode will run paper mode instead (health flag MODEL_INADEQUATE)"
                );
            }
        }
        None => println!("model verdict: none (calibration from before the verdict)"),
    }
}

fn write_calibration(out: &Path, header: &str, cal: &Calibration) -> Result<()> {
    let body = cal
        .to_toml_string()
        .with_context(|| format!("{}: writing the calibration", out.display()))?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(out, format!("{header}{body}"))
        .with_context(|| format!("writing {}", out.display()))?;
    println!("{}: written", out.display());
    Ok(())
}
