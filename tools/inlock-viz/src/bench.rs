//! `inlock-viz bench`: replay speed as a multiple of real time.
//!
//! Both methods log the same rows ([`inlock_viz::log::derive`]) to an .rrd file: columnar
//! (`send_columns`, what `replay` uses) and the baseline, one `log` call per entity and frame.
//! With a recording the estimator is re-run on its inputs (tiled to the requested duration)
//! and timed too; without one the rows are synthetic.

use crate::{SinkArgs, finish, log_replay, open_stream};
use anyhow::{Context, Result};
use inlock_viz::{APP_ID, LogOptions, ReplayFrame, RowLogger, Scene};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Recording whose inputs are re-estimated (tiled to --duration-s); synthetic rows if absent.
    #[arg(value_name = "REC.mcap")]
    recording: Option<PathBuf>,
    /// Length of recording to replay, s.
    #[arg(long, default_value_t = 3600.0)]
    duration_s: f64,
    /// Length replayed by the row-by-row baseline, s (its speed is compared per second of
    /// recording, so it may be shorter).
    #[arg(long, default_value_t = 600.0)]
    baseline_s: f64,
    /// Directory for the .rrd files (default: a temporary one, removed afterwards).
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// Estimator mode for a recording.
    #[arg(long, default_value = "paper")]
    mode: String,
    /// Do not draw the light rays.
    #[arg(long)]
    no_rays: bool,
}

struct Measured {
    label: &'static str,
    recording_s: f64,
    wall_s: f64,
    bytes: u64,
}

impl Measured {
    fn speed(&self) -> f64 {
        self.recording_s / self.wall_s.max(1e-9)
    }
}

fn duration_of(frames: &[ReplayFrame]) -> f64 {
    match (frames.first(), frames.last()) {
        (Some(a), Some(b)) => b.t_s - a.t_s,
        _ => 0.0,
    }
}

pub fn run(args: &BenchArgs) -> Result<()> {
    let opts = LogOptions {
        rays: !args.no_rays,
    };
    let tmp;
    let dir = match &args.out_dir {
        Some(d) => {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            d.clone()
        }
        None => {
            tmp = tempfile::tempdir().context("creating a temporary directory")?;
            tmp.path().to_path_buf()
        }
    };

    let t0 = Instant::now();
    let (scene, frames, source) = match &args.recording {
        Some(path) => {
            let r = inlock_viz::replay::load_tiled(path, &args.mode, args.duration_s)
                .with_context(|| format!("re-estimating {}", path.display()))?;
            (
                r.scene,
                r.frames,
                format!("{} (re-estimated)", path.display()),
            )
        }
        None => {
            let scene = Scene::paper_default();
            let frames = inlock_viz::synthetic::frames(&scene, args.duration_s, 1.0 / 0.030);
            (scene, frames, "synthetic rows".to_string())
        }
    };
    let prepare_s = t0.elapsed().as_secs_f64();
    let total_s = duration_of(&frames);
    eprintln!(
        "bench: {} frames, {total_s:.0} s of {source}, prepared in {prepare_s:.2} s",
        frames.len()
    );

    // Columnar (what `replay` does).
    let col_path = dir.join("columnar.rrd");
    let t = Instant::now();
    let sink = SinkArgs {
        save: Some(col_path.clone()),
        viewer: None,
        connect: None,
    };
    let rec = open_stream(&sink, "bench columnar")?;
    log_replay(&rec, &scene, &frames, opts)?;
    finish(rec, &sink)?;
    let columnar = Measured {
        label: "columnar (send_columns)",
        recording_s: total_s,
        wall_s: t.elapsed().as_secs_f64(),
        bytes: std::fs::metadata(&col_path).map(|m| m.len()).unwrap_or(0),
    };

    // Row-by-row baseline on a prefix.
    let n_base = frames
        .iter()
        .take_while(|f| f.t_s - frames[0].t_s <= args.baseline_s)
        .count();
    let base_frames = &frames[..n_base];
    let row_path = dir.join("rows.rrd");
    let t = Instant::now();
    let sink = SinkArgs {
        save: Some(row_path.clone()),
        viewer: None,
        connect: None,
    };
    let rec = open_stream(&sink, "bench rows")?;
    let extent = inlock_viz::log::extent_of(base_frames);
    inlock_viz::blueprint::send_default_blueprint(&rec, APP_ID, extent, scene.receiver_plane_z_m)?;
    inlock_viz::log_static(&rec, &scene, extent)?;
    let mut rows = RowLogger::new(scene.clone(), opts);
    for f in base_frames {
        rows.log(&rec, f)?;
    }
    finish(rec, &sink)?;
    let baseline = Measured {
        label: "row by row (log)",
        recording_s: duration_of(base_frames),
        wall_s: t.elapsed().as_secs_f64(),
        bytes: std::fs::metadata(&row_path).map(|m| m.len()).unwrap_or(0),
    };

    println!(
        "\n{:<26} {:>12} {:>10} {:>14} {:>10}",
        "method", "recording s", "wall s", "× real time", "rrd MB"
    );
    for m in [&columnar, &baseline] {
        println!(
            "{:<26} {:>12.0} {:>10.2} {:>14.0} {:>10.1}",
            m.label,
            m.recording_s,
            m.wall_s,
            m.speed(),
            m.bytes as f64 / 1e6
        );
    }
    let hour_s = 3600.0 / columnar.speed() + prepare_s * 3600.0 / total_s.max(1e-9);
    println!(
        "columnar / row-by-row speed ratio: {:.1}×",
        columnar.speed() / baseline.speed().max(1e-9)
    );
    println!(
        "an hour of recording: preparation (estimator) {:.2} s + logging {:.2} s = {hour_s:.2} s \
         (goal < 20 s)",
        prepare_s * 3600.0 / total_s.max(1e-9),
        3600.0 / columnar.speed()
    );
    Ok(())
}
