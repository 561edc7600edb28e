//! `cargo xtask test`: every check of the project, in order, each timed; failures are collected
//! and reported together in a closing summary table. Exit status is non-zero if any step failed.

use crate::provision::{self, MCU_TARGET, Tools};
use crate::util::{cargo, firmware_cargo, root, run as sh};
use anyhow::{Result, anyhow};
use std::time::{Duration, Instant};

/// Arguments of `cargo xtask test`.
#[derive(Debug, clap::Args)]
pub struct TestArgs {
    /// Skip the slow external checks (QEMU, teensy_loader_cli, the Rerun viewer, the Python
    /// readers); the summary lists each skipped step.
    #[arg(long)]
    pub quick: bool,
}

/// What a step can use: the provisioned tools, or why they are missing.
#[derive(Debug)]
pub struct Ctx {
    tools: Result<Tools, String>,
    /// `--quick`: external checks are skipped, and so are the #[ignore]d tests that need them.
    pub quick: bool,
}

impl Ctx {
    /// The provisioned tools, or the provisioning error.
    pub fn tools(&self) -> Result<&Tools> {
        self.tools
            .as_ref()
            .map_err(|e| anyhow!("provisioning failed earlier: {e}"))
    }
}

/// What a step runs.
pub type Action = Box<dyn Fn(&Ctx) -> Result<()>>;

/// One check.
pub struct Step {
    /// Shown in the log and the summary, e.g. `test inlock-core`.
    pub name: String,
    /// Needs real external programs and is skipped (and said so) by `--quick`.
    pub external: bool,
    /// The check itself.
    pub action: Action,
}

impl Step {
    pub fn new(name: impl Into<String>, action: impl Fn(&Ctx) -> Result<()> + 'static) -> Self {
        Step {
            name: name.into(),
            external: false,
            action: Box::new(action),
        }
    }
    pub fn external(
        name: impl Into<String>,
        action: impl Fn(&Ctx) -> Result<()> + 'static,
    ) -> Self {
        Step {
            name: name.into(),
            external: true,
            action: Box::new(action),
        }
    }
}

enum Outcome {
    Passed,
    Failed(String),
    Skipped,
}

/// Host workspace members, read from the folders the workspace globs.
fn members() -> Vec<String> {
    let mut names = Vec::new();
    for dir in ["crates", "tools"] {
        let Ok(entries) = std::fs::read_dir(root().join(dir)) else {
            continue;
        };
        let mut found: Vec<String> = entries
            .filter_map(|e| e.ok())
            .filter(|e| e.path().join("Cargo.toml").is_file())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        found.sort();
        names.extend(found);
    }
    names.push("xtask".into());
    names
}

fn firmware_exists() -> bool {
    root().join("firmware/Cargo.toml").is_file()
}

fn steps() -> Vec<Step> {
    let mut steps = vec![
        Step::new("fmt (root)", |_| {
            sh(cargo().args(["fmt", "--all", "--", "--check"]))
        }),
        Step::new("clippy (root)", |_| {
            sh(cargo().args([
                "clippy",
                "--workspace",
                "--all-targets",
                "--",
                "-D",
                "warnings",
            ]))
        }),
    ];
    if firmware_exists() {
        steps.push(Step::new("fmt (firmware)", |_| {
            sh(firmware_cargo().args(["fmt", "--all", "--", "--check"]))
        }));
        steps.push(Step::new("clippy (firmware)", |_| {
            sh(firmware_cargo().args(["clippy", "--workspace", "--", "-D", "warnings"]))
        }));
    }
    for member in members() {
        let name = member.clone();
        steps.push(Step::new(format!("test {member}"), move |ctx| {
            let mut cmd = cargo();
            cmd.args(["test", "-p", &name]);
            // Tests that need external programs are #[ignore]d for plain `cargo test` and run
            // here with the provisioned tools passed in the environment.
            match ctx.tools() {
                Ok(tools) => {
                    cmd.env("INLOCK_PYTHON", &tools.python)
                        .env("INLOCK_RERUN", &tools.rerun);
                    if !ctx.quick {
                        // Tests named `*_from_the_environment` are diagnostics on a file the user
                        // names (e.g. INLOCK_STACK_ELF), not checks: they stay out of the run.
                        cmd.args(["--", "--include-ignored", "--skip", "_from_the_environment"]);
                    }
                }
                // Without the tools the #[ignore]d tests cannot run: fail rather than skip them.
                Err(e) if !ctx.quick => return Err(e),
                Err(_) => {}
            }
            sh(&mut cmd)
        }));
    }
    steps.push(Step::new(format!("no_std build for {MCU_TARGET}"), |_| {
        sh(cargo().args([
            "build",
            "-p",
            "inlock-core",
            "-p",
            "inlock-wire",
            "--no-default-features",
            "--features",
            "inlock-wire/core",
            "--target",
            MCU_TARGET,
        ]))
    }));
    steps.push(Step::new(
        "inlock-wire with the firmware's `device` feature".to_string(),
        |_| {
            // The workspace run builds inlock-wire without it; `tests/device_encoder.rs` checks
            // that the firmware encodes only what the current protocol sends.
            sh(cargo().args(["test", "-p", "inlock-wire", "--features", "device"]))
        },
    ));
    steps.extend(crate::flash::test_steps());
    steps.extend(crate::mcu_bench::test_steps());
    steps.extend(crate::replay::test_steps());
    steps
}

/// Free space below which a cold `cargo xtask test` cannot finish: its build folders (target/ and
/// firmware/target; `du -sh` them after a cold run for the current figure) plus the linker's
/// temporary files. An estimate with headroom, so a shortfall only warns above [`FAIL_BELOW_BYTES`].
const NEEDED_FREE_BYTES: u64 = 12 << 30;
/// Free space below which the run is refused outright: not even the host workspace's
/// dependencies fit.
const FAIL_BELOW_BYTES: u64 = 4 << 30;

/// Free bytes on the file system holding `path`, from POSIX `df -Pk`; `None` if `df` cannot tell.
fn free_bytes(path: &std::path::Path) -> Option<u64> {
    let out = std::process::Command::new("df")
        .arg("-Pk")
        .arg(path)
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let kib: u64 = text
        .lines()
        .nth(1)?
        .split_whitespace()
        .nth(3)?
        .parse()
        .ok()?;
    Some(kib * 1024)
}

/// Fails before building when the disk cannot hold the build: a build that runs out of space
/// half-way fails with linker crashes that do not say why.
fn check_free_space() -> Result<()> {
    let target = root().join("target");
    let probe = if target.is_dir() { target } else { root() };
    let Some(free) = free_bytes(&probe) else {
        eprintln!(
            "xtask: cannot read the free space of {} (no `df`)",
            probe.display()
        );
        return Ok(());
    };
    // What is already built does not need the space again.
    let built = dir_size(&root().join("target")) + dir_size(&crate::util::firmware_target_dir());
    let needed = NEEDED_FREE_BYTES.saturating_sub(built);
    let at_least = FAIL_BELOW_BYTES.saturating_sub(built);
    let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
    if free < at_least {
        return Err(anyhow!(
            "{:.1} GiB free on the disk of {}: a cold build needs at least {:.1} GiB and about \
             {:.1} GiB; free some space (e.g. `cargo clean` in other checkouts) and run again",
            gib(free),
            probe.display(),
            gib(at_least),
            gib(needed)
        ));
    }
    if free < needed {
        eprintln!(
            "xtask: warning: {:.1} GiB free on the disk of {}, a cold build may need {:.1} GiB: \
             if it fails with 'No space left on device' or linker bus errors, free some space",
            gib(free),
            probe.display(),
            gib(needed)
        );
    }
    Ok(())
}

/// Bytes in the files under `dir` (0 if it does not exist).
fn dir_size(dir: &std::path::Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .filter_map(|e| e.ok())
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => dir_size(&e.path()),
            Ok(t) if t.is_file() => e.metadata().map(|m| m.len()).unwrap_or(0),
            _ => 0,
        })
        .sum()
}

pub fn run(args: &TestArgs) -> Result<()> {
    let started = Instant::now();
    check_free_space()?;
    // A CI run builds once: incremental caches would only double the target folder.
    if std::env::var_os("CI").is_some() && std::env::var_os("CARGO_INCREMENTAL").is_none() {
        // SAFETY: set before any thread is started; every later cargo call inherits it.
        unsafe { std::env::set_var("CARGO_INCREMENTAL", "0") };
    }
    let mut results: Vec<(String, Outcome, Duration)> = Vec::new();

    // Provisioning comes first; its failure fails the steps that need the tools, by name.
    let t = Instant::now();
    let tools = provision::rust_target()
        .and_then(|_| {
            if args.quick {
                Ok(())
            } else {
                provision::debian()
            }
        })
        .and_then(|_| provision::python());
    let ctx = Ctx {
        tools: tools.map_err(|e| format!("{e:#}")),
        quick: args.quick,
    };
    results.push((
        "provision".into(),
        match &ctx.tools {
            Ok(_) => Outcome::Passed,
            Err(e) => Outcome::Failed(e.clone()),
        },
        t.elapsed(),
    ));

    for step in steps() {
        if args.quick && step.external {
            eprintln!("\n=== {} — skipped (--quick)", step.name);
            results.push((step.name, Outcome::Skipped, Duration::ZERO));
            continue;
        }
        eprintln!("\n=== {}", step.name);
        let t = Instant::now();
        let outcome = match (step.action)(&ctx) {
            Ok(()) => Outcome::Passed,
            Err(e) => {
                eprintln!("=== {} FAILED: {e:#}", step.name);
                Outcome::Failed(format!("{e:#}"))
            }
        };
        results.push((step.name, outcome, t.elapsed()));
    }

    println!("\n{:<44} {:>9}  result", "step", "time");
    let (mut passed, mut failed, mut skipped) = (0, 0, 0);
    for (name, outcome, took) in &results {
        let result = match outcome {
            Outcome::Passed => {
                passed += 1;
                "ok".to_string()
            }
            Outcome::Failed(why) => {
                failed += 1;
                format!("FAILED: {}", why.lines().next().unwrap_or(""))
            }
            Outcome::Skipped => {
                skipped += 1;
                "skipped (--quick)".to_string()
            }
        };
        println!("{name:<44} {:>8.1}s  {result}", took.as_secs_f64());
    }
    println!("total {:.1}s", started.elapsed().as_secs_f64());
    if args.quick {
        println!(
            "--quick: external checks and the #[ignore]d tests that need external programs were not run"
        );
    }
    println!("xtask: {passed} passed, {failed} failed, {skipped} skipped");
    if failed > 0 {
        Err(anyhow!("{failed} step(s) failed"))
    } else {
        Ok(())
    }
}
