//! `cargo xtask replay`: a recording through the estimator into the Rerun viewer.
//!
//! Runs `inlock-viz replay` (tools/inlock-viz), which re-runs inlock-core on the recording's
//! inputs and logs the scene, the top view and the time series with a default blueprint. With a
//! display and neither `--save` nor `--screenshot`, it spawns the pinned viewer from the venv
//! (provisioned when missing); otherwise it saves an .rrd and prints the command that opens it.
//! `--screenshot` renders the .rrd headless (`rerun --headless FILE --screenshot-to PNG`, Mesa's
//! software Vulkan is enough).

use crate::provision;
use crate::test::Step;
use crate::util::{capture, cargo, root, run as sh};
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Arguments of `cargo xtask replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// Recording to replay (default: data/recordings/demo.mcap).
    pub recording: Option<PathBuf>,
    /// Estimator mode.
    #[arg(long, default_value = "paper")]
    pub mode: String,
    /// Calibration TOML instead of the recording's. Without it, `--mode full` falls back to
    /// data/calibration/full-sim.toml when the recording's calibration has no `model` table
    /// (inlock-viz says so).
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// Save to this .rrd file instead of opening the viewer.
    #[arg(long, value_name = "OUT.rrd")]
    pub save: Option<PathBuf>,
    /// Render headless to this PNG.
    #[arg(long, value_name = "OUT.png")]
    pub screenshot: Option<PathBuf>,
}

/// Window size of the headless screenshot, logical points (the PNG is twice that).
const SCREENSHOT_WINDOW: &str = "1280x760";

fn default_recording() -> PathBuf {
    root().join("data/recordings/demo.mcap")
}

/// True when a native window can be opened.
fn display_available() -> bool {
    if cfg!(any(target_os = "macos", target_os = "windows")) {
        return true;
    }
    ["DISPLAY", "WAYLAND_DISPLAY"]
        .iter()
        .any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()))
}

/// Full mode's calibration when the recording's has no physical-model table.
fn full_mode_fallback() -> PathBuf {
    root().join("data/calibration/full-sim.toml")
}

/// `cargo run -p inlock-viz -- replay ...` with the common arguments.
fn inlock_viz(recording: &Path, args: &ReplayArgs) -> Command {
    let mut cmd = cargo();
    cmd.args([
        "run",
        "--quiet",
        "-p",
        "inlock-viz",
        "--bin",
        "inlock-viz",
        "--",
    ])
    .arg("replay")
    .arg(recording)
    .args(["--mode", &args.mode]);
    match &args.calibration {
        Some(c) => {
            cmd.arg("--calibration").arg(c);
        }
        None if args.mode == "full" => {
            cmd.arg("--model-fallback").arg(full_mode_fallback());
        }
        None => {}
    }
    cmd
}

/// Turns the viewer's anonymous usage analytics off (stored in the viewer's config).
fn analytics_off(rerun: &Path) {
    // Best effort: a failure here must not stop the replay.
    let _ = Command::new(rerun)
        .args(["analytics", "disable"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status();
}

/// Renders `rrd` headless into `png` with the pinned viewer.
pub fn screenshot(rerun: &Path, rrd: &Path, png: &Path) -> Result<()> {
    if let Some(dir) = png.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    analytics_off(rerun);
    sh(Command::new(rerun)
        .arg("--headless")
        .arg(rrd)
        .arg("--screenshot-to")
        .arg(png)
        .args([
            "--window-size",
            SCREENSHOT_WINDOW,
            "--new",
            "--hide-welcome-screen",
        ]))
    .context("the headless screenshot failed (is mesa-vulkan-drivers installed?)")?;
    if !png.is_file() {
        bail!("the viewer exited without writing {}", png.display());
    }
    Ok(())
}

pub fn run(args: &ReplayArgs) -> Result<()> {
    let recording = args.recording.clone().unwrap_or_else(default_recording);
    if !recording.is_file() {
        bail!(
            "no recording at {} (the demo is made by the simulator: see data/recordings/)",
            recording.display()
        );
    }
    let stem = recording
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "replay".into());

    if args.save.is_none() && args.screenshot.is_none() && display_available() {
        let tools = provision::python()?;
        analytics_off(&tools.rerun);
        return sh(inlock_viz(&recording, args)
            .arg("--viewer")
            .arg(&tools.rerun));
    }

    let rrd = args
        .save
        .clone()
        .unwrap_or_else(|| root().join("target/replay").join(format!("{stem}.rrd")));
    sh(inlock_viz(&recording, args).arg("--save").arg(&rrd))?;
    match &args.screenshot {
        Some(png) => {
            let tools = provision::python()?;
            screenshot(&tools.rerun, &rrd, png)?;
            eprintln!("replay: screenshot {}", png.display());
        }
        None => {
            let viewer = root().join("target/venv/bin/rerun");
            println!("replay: saved {}", rrd.display());
            println!("open it with: {} {}", viewer.display(), rrd.display());
            if !viewer.is_file() {
                println!("(the viewer is installed by `cargo xtask provision`)");
            }
        }
    }
    Ok(())
}

/// Entity paths `rerun rrd print` must list for the demo: the beacon, the photodiodes, both
/// trajectories and the time series (with the paper-mode filter's NIS and row innovations).
const REQUIRED_ENTITIES: &[&str] = &[
    "/world/beacon/leds",
    "/world/beacon/cones",
    "/world/robot/photodiodes",
    "/world/trajectory/estimate",
    "/world/trajectory/reference",
    "/top/map/trajectory/estimate",
    "/top/map/trajectory/reference",
    "/series/x/estimate",
    "/series/x/reference",
    "/series/error/x",
    "/series/amplitude/A_LED1",
    "/series/l/A",
    "/series/update/nis",
    "/series/update/row/r_A",
    "/series/update/row/g_C",
];

fn check_rrd(rerun: &Path, rrd: &Path) -> Result<()> {
    sh(Command::new(rerun).args(["rrd", "verify"]).arg(rrd))
        .with_context(|| format!("`rerun rrd verify` rejected {}", rrd.display()))?;
    let out = capture(
        Command::new(rerun)
            .args(["rrd", "print", "--verbose"])
            .arg(rrd),
    )?;
    if !out.status.success() {
        bail!(
            "`rerun rrd print` failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let missing: Vec<&str> = REQUIRED_ENTITIES
        .iter()
        .copied()
        .filter(|e| !text.contains(e))
        .collect();
    if !missing.is_empty() {
        bail!(
            "`rerun rrd print` of {} lacks {}",
            rrd.display(),
            missing.join(", ")
        );
    }
    eprintln!(
        "replay: {} verified; lists all {} required entities",
        rrd.display(),
        REQUIRED_ENTITIES.len()
    );
    Ok(())
}

/// Python (PIL + numpy, both dependencies of rerun-sdk) measuring the screenshot: grey-level
/// standard deviation of the left half (the 3D scene and the top view), and the share of pixels
/// in the estimate's orange and the reference's green (what the replay drew, not the UI).
const PNG_CHECK: &str = r#"
import sys
import numpy as np
from PIL import Image
im = np.asarray(Image.open(sys.argv[1]).convert("RGB")).astype(np.int32)
h, w, _ = im.shape
left = im[h // 10 : h - h // 10, : w // 2]
std = float(left.mean(axis=2).std())
def share(rgb, tol=40):
    d = np.abs(im - np.array(rgb)).max(axis=2)
    return float((d < tol).mean())
print(f"{w} {h} {std:.3f} {share((255, 140, 0)):.6f} {share((60, 200, 120)):.6f}")
"#;

/// Thresholds of the screenshot check. A uniform or UI-only image has a grey std of a few
/// levels in the view area; the replay's scene (grid, cones, trajectories) gives tens. The
/// trajectory lines, robot and plots in the estimate's colour cover well above 0.05 % of the
/// picture; 0.02 % is a few hundred pixels, far above antialiasing noise of other colours.
const MIN_STD: f64 = 8.0;
const MIN_COLOUR_SHARE: f64 = 0.0002;

fn check_png(python: &Path, png: &Path) -> Result<()> {
    let out = capture(Command::new(python).arg("-c").arg(PNG_CHECK).arg(png))?;
    if !out.status.success() {
        bail!(
            "reading {} failed: {}",
            png.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|s| s.parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("parsing the PNG statistics {text:?}"))?;
    let [w, h, std, orange, green] = v[..] else {
        bail!("unexpected PNG statistics {text:?}");
    };
    eprintln!(
        "replay: screenshot {w}x{h}, grey std {std:.1}, estimate colour {:.3} %, reference colour {:.3} %",
        orange * 100.0,
        green * 100.0
    );
    if std < MIN_STD {
        bail!("the screenshot looks blank: grey std {std:.2} < {MIN_STD}");
    }
    if orange < MIN_COLOUR_SHARE || green < MIN_COLOUR_SHARE {
        bail!(
            "the screenshot lacks the trajectories: estimate {orange:.5}, reference {green:.5} \
             (need {MIN_COLOUR_SHARE} each)"
        );
    }
    Ok(())
}

fn out_dir() -> PathBuf {
    root().join("target/xtask-replay")
}

/// Checks this subcommand contributes to `cargo xtask test`.
pub fn test_steps() -> Vec<crate::test::Step> {
    vec![
        Step::external("replay --save: rrd verify + print", |ctx| {
            let tools = ctx.tools()?;
            let rrd = out_dir().join("demo.rrd");
            let _ = std::fs::remove_file(&rrd);
            run(&ReplayArgs {
                recording: None,
                mode: "paper".into(),
                calibration: None,
                save: Some(rrd.clone()),
                screenshot: None,
            })?;
            check_rrd(&tools.rerun, &rrd)
        }),
        Step::external("replay --screenshot: PNG not blank", |ctx| {
            let tools = ctx.tools()?;
            let rrd = out_dir().join("demo-shot.rrd");
            let png = out_dir().join("demo.png");
            let _ = std::fs::remove_file(&png);
            run(&ReplayArgs {
                recording: None,
                mode: "paper".into(),
                calibration: None,
                save: Some(rrd),
                screenshot: Some(png.clone()),
            })?;
            check_png(&tools.python, &png)
        }),
    ]
}
