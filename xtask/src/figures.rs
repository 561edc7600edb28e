//! `cargo xtask figures`: runs the commands behind the project's figures and writes
//! `docs/results.md` from their output, so the long tables cannot go stale.
//!
//! Each section of the file sits between `<!-- figures:NAME -->` and `<!-- /figures:NAME -->`;
//! `--only NAME` regenerates one and keeps the others as they are. Commands with `--json` are
//! rendered as Markdown tables; the others' printed output is kept verbatim. A command that fails
//! writes its error into its section, and the whole run then exits non-zero.

use crate::util::{capture, cargo, root};
use anyhow::{Context, Result, bail};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Arguments of `cargo xtask figures`.
#[derive(Debug, clap::Args)]
pub struct FiguresArgs {
    /// Regenerate only this section (repeatable); the others are kept from the existing file.
    #[arg(long, value_name = "NAME")]
    pub only: Vec<String>,
    /// Run `inlock-sim compare` over its full default sweep instead of the reduced one.
    #[arg(long)]
    pub full: bool,
    /// Output file (default: docs/results.md).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// List the sections and their commands, run nothing.
    #[arg(long)]
    pub list: bool,
}

/// How a section's standard output becomes Markdown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Render {
    /// One JSON object: a table of its flattened keys and values.
    JsonObject,
    /// One JSON object per line: a table with one row per line.
    JsonLines,
    /// The printed output, verbatim in a code block.
    Text,
}

/// One figure: what it measures, the command that measures it, how to render its output.
struct Section {
    name: &'static str,
    title: &'static str,
    /// What the figures mean, in one or two sentences.
    about: &'static str,
    /// The command as a reader would type it (shown in the file).
    shown: String,
    /// The command as run.
    command: Command,
    render: Render,
}

/// The compare sweep `figures` runs unless `--full`: two heights, two speeds, both occlusions,
/// four seeds (the sweep the project checks each numerics change with).
const REDUCED_COMPARE: [&str; 8] = [
    "--heights",
    "2.0,3.0",
    "--speeds",
    "0.1,0.5",
    "--occlusion",
    "0,0.1",
    "--seeds",
    "4",
];

/// The realistic world's sweep: every height of the goals, both speeds, no occlusion, two seeds.
const REALISTIC_COMPARE: [&str; 12] = [
    "--scenario",
    "data/scenarios/realistic.toml",
    "--calibration-scenario",
    "data/scenarios/realistic-calibration.toml",
    "--heights",
    "1.5,2.0,3.0",
    "--speeds",
    "0.1,0.5",
    "--occlusion",
    "0",
    "--seeds",
    "2",
];

/// The solvers' round-trip test alone (a looser filter picks up other modules' round trips).
const SOLVER_ROUND_TRIP: &str = "solver::tests::round_trip_heights_headings";

fn cargo_with(args: &[&str]) -> Command {
    let mut cmd = cargo();
    cmd.args(args);
    cmd
}

/// `cargo run --release --quiet -p inlock-sim -- ARGS`: the twin's commands, optimised.
fn sim_with(args: &[&str]) -> Command {
    let mut cmd = cargo_with(&["run", "--release", "--quiet", "-p", "inlock-sim", "--"]);
    cmd.args(args);
    cmd
}

/// This xtask binary again (for the subcommands that build firmware first).
fn xtask_with(args: &[&str]) -> Command {
    let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("cargo-xtask"));
    let mut cmd = Command::new(exe);
    cmd.current_dir(root());
    cmd.args(args);
    cmd
}

fn sections(full_compare: bool) -> Vec<Section> {
    let mut compare = vec!["compare", "--json"];
    if !full_compare {
        compare.extend(REDUCED_COMPARE);
    }
    let compare_shown = if full_compare {
        "cargo run --release -p inlock-sim -- compare --json".to_string()
    } else {
        format!(
            "cargo run --release -p inlock-sim -- compare --json {}",
            REDUCED_COMPARE.join(" ")
        )
    };
    let mut broad = cargo_with(&[
        "test",
        "--release",
        "-p",
        "inlock-core",
        "--test",
        "broad",
        "--",
        "--include-ignored",
        "--nocapture",
    ]);
    let venv_python = root().join("target/venv/bin/python");
    if std::env::var_os("INLOCK_PYTHON").is_none() && venv_python.is_file() {
        broad.env("INLOCK_PYTHON", venv_python);
    }
    vec![
        Section {
            name: "paper-table",
            title: "Paper mode in the digital twin, against the paper",
            about: "Calibrated on one simulated run (seed 1), evaluated on another (seed 2): \
                    errors in metres and radians beside the paper's mean and standard deviation.",
            shown: "cargo run --release -p inlock-sim -- paper-table --json".into(),
            command: sim_with(&["paper-table", "--json"]),
            render: Render::JsonObject,
        },
        Section {
            name: "compare",
            title: "Full mode against paper mode",
            about: if full_compare {
                "Both modes on identical simulated runs, one row per cell (height, speed, \
                 occlusion): position, heading and height RMSE, diverged runs, and the \
                 paper/full position ratio. Full default sweep."
            } else {
                "Both modes on identical simulated runs, one row per cell (height, speed, \
                 occlusion): position, heading and height RMSE, diverged runs, and the \
                 paper/full position ratio. Reduced sweep (the full one, `--full`, takes \
                 several minutes of both cores)."
            },
            shown: compare_shown,
            command: sim_with(&compare),
            render: Render::JsonLines,
        },
        Section {
            name: "compare-realistic",
            title: "Full mode against paper mode in the realistic world",
            about: "The same comparison in the twin's independent optics (datasheet LED and \
                    photodiode tables, a reflecting room, ambient light; \
                    `data/scenarios/realistic.toml`), each calibration from its own run in that \
                    world. `inadequate` counts calibrations the verdict rejected (full mode then \
                    runs paper mode). Two seeds per cell; the ten-seed cells are in the README.",
            shown: format!(
                "cargo run --release -p inlock-sim -- compare --json {}",
                REALISTIC_COMPARE.join(" ")
            ),
            command: {
                let mut args = vec!["compare", "--json"];
                args.extend(REALISTIC_COMPARE);
                sim_with(&args)
            },
            render: Render::JsonLines,
        },
        Section {
            name: "mcu-bench-paper",
            title: "Paper mode's cost on the Teensy's core",
            about: "Instructions per optical step on QEMU's Cortex-M4 (`-icount shift=0`), the \
                    Teensy image's flash and RAM, bit-identity with the host.",
            shown: "cargo xtask mcu-bench --json".into(),
            command: xtask_with(&["mcu-bench", "--json"]),
            render: Render::JsonObject,
        },
        Section {
            name: "mcu-bench-full",
            title: "Full mode's cost on the Teensy's core",
            about: "The same for full mode: tracking frames and the multi-start acquisition \
                    frame apart.",
            shown: "cargo xtask mcu-bench --mode full --json".into(),
            command: xtask_with(&["mcu-bench", "--mode", "full", "--json"]),
            render: Render::JsonObject,
        },
        Section {
            name: "broad",
            title: "The complementary filter on real data (BROAD)",
            about: "Four trials of the BROAD dataset (Laidig et al., Data 6(7):72, 2021, CC BY \
                    4.0): inclination and heading RMSE in degrees, beside the `ahrs` package's \
                    AQUA filter when its Python is available (`INLOCK_PYTHON`).",
            shown: "INLOCK_PYTHON=target/venv/bin/python cargo test --release -p inlock-core \
                    --test broad -- --include-ignored --nocapture"
                .into(),
            command: broad,
            render: Render::Text,
        },
        Section {
            name: "solvers",
            title: "Solvers",
            about: "Noise-free ratios from a grid of poses solved back to the pose: worst errors.",
            shown: format!(
                "cargo test -p inlock-core --lib {SOLVER_ROUND_TRIP} -- --exact --nocapture"
            ),
            command: cargo_with(&[
                "test",
                "-p",
                "inlock-core",
                "--lib",
                SOLVER_ROUND_TRIP,
                "--",
                "--exact",
                "--nocapture",
            ]),
            render: Render::Text,
        },
        Section {
            name: "step-bench",
            title: "The estimator step on the host",
            about: "Time per step and the paper-variant Jacobian against the full one, in the \
                    same run.",
            shown: "cargo bench -p inlock-core --bench step".into(),
            command: cargo_with(&["bench", "-p", "inlock-core", "--bench", "step"]),
            render: Render::Text,
        },
        Section {
            name: "host-throughput",
            title: "Protocol and recorder throughput",
            about: "Verify-and-decode and record-to-MCAP rates, each against a plain baseline \
                    in the same run (the ratios matter more than the rates on a shared machine).",
            shown: "cargo bench -p inlock-host --bench throughput".into(),
            command: cargo_with(&["bench", "-p", "inlock-host", "--bench", "throughput"]),
            render: Render::Text,
        },
        Section {
            name: "sim-throughput",
            title: "The twin's speed",
            about: "Simulated seconds per wall second (simulation plus paper-mode estimation) \
                    on one thread and on all cores, and their ratio.",
            shown: "cargo bench -p inlock-sim --bench throughput".into(),
            command: cargo_with(&["bench", "-p", "inlock-sim", "--bench", "throughput"]),
            render: Render::Text,
        },
        Section {
            name: "replay-speed",
            title: "Replay speed",
            about: "An hour of recording re-estimated and logged to `.rrd`, columnar against \
                    row-by-row logging in the same run (builds Rerun: slow the first time).",
            shown: "cargo run -p inlock-viz -- bench data/recordings/demo.mcap --duration-s 3600 \
                    --baseline-s 300"
                .into(),
            command: cargo_with(&[
                "run",
                "--quiet",
                "-p",
                "inlock-viz",
                "--",
                "bench",
                "data/recordings/demo.mcap",
                "--duration-s",
                "3600",
                "--baseline-s",
                "300",
            ]),
            render: Render::Text,
        },
    ]
}

/// Flattens nested objects into `a.b.c` keys (arrays are kept as their JSON text).
fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, Value)>) {
    match v {
        Value::Object(map) => {
            for (k, x) in map {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, out);
            }
        }
        other => out.push((prefix.to_string(), other.clone())),
    }
}

/// A JSON scalar as a table cell: floats to four significant digits, `null` as a dash.
fn cell(v: &Value) -> String {
    match v {
        Value::Null => "–".into(),
        Value::Number(n) => match (n.as_i64(), n.as_f64()) {
            (Some(i), _) => i.to_string(),
            (None, Some(f)) => significant(f, 4),
            _ => n.to_string(),
        },
        Value::String(s) => s.replace('|', "\\|"),
        other => other.to_string().replace('|', "\\|"),
    }
}

/// `f` with `digits` significant digits, without exponent for ordinary magnitudes.
fn significant(f: f64, digits: i32) -> String {
    if f == 0.0 || !f.is_finite() {
        return format!("{f}");
    }
    let magnitude = f.abs().log10().floor() as i32;
    if !(-5..=9).contains(&magnitude) {
        return format!("{f:.*e}", (digits - 1) as usize);
    }
    let decimals = (digits - 1 - magnitude).max(0) as usize;
    format!("{f:.decimals$}")
}

/// The JSON objects of `stdout`: the whole text as one value, or one per non-empty line.
fn parse_json(stdout: &str, render: Render) -> Result<Vec<Value>> {
    let lines: Vec<&str> = stdout
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with('{'))
        .collect();
    if lines.is_empty() {
        bail!("the command printed no JSON object");
    }
    let values = lines
        .iter()
        .map(|l| serde_json::from_str::<Value>(l).with_context(|| format!("not JSON: {l}")))
        .collect::<Result<Vec<_>>>()?;
    if render == Render::JsonObject && values.len() != 1 {
        bail!("expected one JSON object, found {}", values.len());
    }
    Ok(values)
}

/// One object as a `key | value` table.
fn object_table(v: &Value) -> String {
    let mut rows = Vec::new();
    flatten("", v, &mut rows);
    let mut s = String::from("| key | value |\n|---|---|\n");
    for (k, x) in rows {
        s.push_str(&format!("| {k} | {} |\n", cell(&x)));
    }
    s
}

/// Objects as one table: a row each, the columns every key any of them has (first seen first).
fn lines_table(values: &[Value]) -> String {
    let mut columns: Vec<String> = Vec::new();
    let mut rows: Vec<BTreeMap<String, Value>> = Vec::new();
    for v in values {
        let mut flat = Vec::new();
        flatten("", v, &mut flat);
        for (k, _) in &flat {
            if !columns.contains(k) {
                columns.push(k.clone());
            }
        }
        rows.push(flat.into_iter().collect());
    }
    let mut s = format!("| {} |\n", columns.join(" | "));
    s.push_str(&format!("|{}\n", "---|".repeat(columns.len())));
    for r in rows {
        let cells: Vec<String> = columns
            .iter()
            .map(|c| r.get(c).map(cell).unwrap_or_default())
            .collect();
        s.push_str(&format!("| {} |\n", cells.join(" | ")));
    }
    s
}

/// Printed output as a fenced block (a fence longer than any backtick run inside).
fn text_block(text: &str) -> String {
    let longest = text.split(|c| c != '`').map(str::len).max().unwrap_or(0);
    let fence = "`".repeat(longest.max(2) + 1);
    format!("{fence}text\n{}\n{fence}\n", text.trim_end())
}

/// Printed output without what changes from run to run and measures nothing: libtest's notices
/// of a slow test (a loaded machine's) and the names of scratch directories under `tmp`.
fn tidy(text: &str, tmp: &str) -> String {
    text.lines()
        .filter(|l| !(l.starts_with("test ") && l.contains(" has been running for over ")))
        .map(|l| without_scratch_dirs(l, tmp))
        .collect::<Vec<_>>()
        .join("\n")
}

/// `line` with every `TMP/NAME/` (a scratch directory named per run) written `$TMPDIR/…/`.
fn without_scratch_dirs(line: &str, tmp: &str) -> String {
    let mut out = String::new();
    let mut rest = line;
    while let Some(i) = rest.find(tmp) {
        out.push_str(&rest[..i]);
        let after = &rest[i + tmp.len()..];
        match after.find('/') {
            Some(j) if !after[..j].contains(char::is_whitespace) => {
                out.push_str("$TMPDIR/…/");
                rest = &after[j + 1..];
            }
            _ => {
                out.push_str(tmp);
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out
}

/// The machine's temporary directory with a trailing slash, as the commands print it.
fn temp_prefix() -> String {
    let tmp = std::env::temp_dir();
    format!("{}/", tmp.display().to_string().trim_end_matches('/'))
}

/// The Markdown of one section's output, or the reason it could not be rendered.
fn render_output(stdout: &str, render: Render) -> Result<String> {
    match render {
        Render::Text => Ok(text_block(&tidy(stdout, &temp_prefix()))),
        Render::JsonObject => Ok(object_table(&parse_json(stdout, render)?[0])),
        Render::JsonLines => Ok(lines_table(&parse_json(stdout, render)?)),
    }
}

fn open_marker(name: &str) -> String {
    format!("<!-- figures:{name} -->")
}

fn close_marker(name: &str) -> String {
    format!("<!-- /figures:{name} -->")
}

/// A section's full text, markers included.
fn section_text(title: &str, about: &str, shown: &str, name: &str, body: &str) -> String {
    format!(
        "{}\n## {title}\n\n{about}\n\n`{shown}`\n\n{}\n{}\n",
        open_marker(name),
        body.trim_end(),
        close_marker(name)
    )
}

/// The existing text of section `name` in `doc`, markers included.
fn find_section<'a>(doc: &'a str, name: &str) -> Option<&'a str> {
    let open = open_marker(name);
    let close = close_marker(name);
    let start = doc.find(&open)?;
    let end = doc[start..].find(&close)? + start + close.len();
    Some(&doc[start..end])
}

/// What the header says about the machine: cores, architecture, OS and CPU model when known.
fn machine_class() -> String {
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .map(|m| format!(" ({m})"))
        .unwrap_or_default();
    format!(
        "a {cores}-core {} {} machine{cpu}",
        std::env::consts::ARCH,
        std::env::consts::OS
    )
}

fn header(machine: &str, reduced: bool) -> String {
    let sweep = if reduced {
        "The compare sweep is the reduced one; `cargo xtask figures --full` runs the full sweep."
    } else {
        "The compare sweep is the full default one."
    };
    format!(
        "# Measured figures\n\n\
         Generated by `cargo xtask figures` (one section: `cargo xtask figures --only NAME`) \
         on {machine}. Each section names the command that produced it; do not edit by hand. \
         Timings vary with the machine's load; instruction counts and accuracies do not. \
         {sweep}\n\n"
    )
}

/// The whole file: the header, then every section in order, each from `fresh` when it was
/// regenerated, else from `old`, else a placeholder naming the command that fills it.
fn assemble(
    header: &str,
    order: &[(&str, String)],
    fresh: &BTreeMap<String, String>,
    old: &str,
) -> String {
    let mut doc = header.to_string();
    for (name, placeholder) in order {
        let text = fresh
            .get(*name)
            .cloned()
            .or_else(|| find_section(old, name).map(|s| format!("{s}\n")))
            .unwrap_or_else(|| placeholder.clone());
        doc.push_str(&text);
        doc.push('\n');
    }
    doc
}

fn run_section(s: &mut Section) -> Result<String> {
    // A failure's last lines should be its message, not a backtrace.
    s.command.env("RUST_BACKTRACE", "0");
    let out = capture(&mut s.command)?;
    let stdout = relative_to_root(&String::from_utf8_lossy(&out.stdout));
    if !out.status.success() {
        let stderr = relative_to_root(&String::from_utf8_lossy(&out.stderr));
        let tail: Vec<&str> = stderr.lines().rev().take(30).collect();
        let tail: Vec<&str> = tail.into_iter().rev().collect();
        bail!(
            "exited with {}; last lines of its error output:\n{}",
            out.status,
            tail.join("\n")
        );
    }
    render_output(&stdout, s.render)
}

/// `text` with the workspace's absolute path removed, so the file does not name this checkout.
fn relative_to_root(text: &str) -> String {
    let root = format!("{}/", root().display());
    text.replace(&root, "")
}

fn failure_body(err: &anyhow::Error) -> String {
    format!(
        "**This command failed**:\n\n{}",
        text_block(&format!("{err:#}"))
    )
}

pub fn run(args: &FiguresArgs) -> Result<()> {
    let mut all = sections(args.full);
    if args.list {
        for s in &all {
            println!("{:<16} {}", s.name, s.shown);
        }
        return Ok(());
    }
    for name in &args.only {
        if !all.iter().any(|s| s.name == name) {
            let names: Vec<&str> = all.iter().map(|s| s.name).collect();
            bail!(
                "--only {name}: no such section (sections: {})",
                names.join(", ")
            );
        }
    }
    let out_path = args
        .out
        .clone()
        .unwrap_or_else(|| root().join("docs/results.md"));
    let old = read_existing(&out_path)?;
    let order: Vec<(&str, String)> = all
        .iter()
        .map(|s| {
            let body = format!(
                "Not generated yet: `cargo xtask figures --only {}`.",
                s.name
            );
            (
                s.name,
                section_text(s.title, s.about, &s.shown, s.name, &body),
            )
        })
        .collect();
    let head = header(&machine_class(), !args.full);
    let mut fresh = BTreeMap::new();
    let mut failed = Vec::new();
    for s in all.iter_mut() {
        if !args.only.is_empty() && !args.only.iter().any(|n| n == s.name) {
            continue;
        }
        eprintln!("figures: {}", s.name);
        let body = match run_section(s) {
            Ok(body) => body,
            Err(e) => {
                eprintln!("figures: {} failed: {e:#}", s.name);
                failed.push(s.name);
                failure_body(&e)
            }
        };
        fresh.insert(
            s.name.to_string(),
            section_text(s.title, s.about, &s.shown, s.name, &body),
        );
        // Written after every section: an interrupted run keeps what it has measured.
        let doc = assemble(&head, &order, &fresh, &old);
        std::fs::write(&out_path, doc)
            .with_context(|| format!("writing {}", out_path.display()))?;
    }
    eprintln!("figures: wrote {}", out_path.display());
    if !failed.is_empty() {
        bail!("{} section(s) failed: {}", failed.len(), failed.join(", "));
    }
    Ok(())
}

fn read_existing(path: &Path) -> Result<String> {
    match std::fs::read_to_string(path) {
        Ok(s) => Ok(s),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(String::new()),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nested_objects_flatten_to_dotted_keys() {
        let v: Value = serde_json::json!({"x": {"std_m": 0.5, "n": 3}, "label": "a"});
        let mut flat = Vec::new();
        flatten("", &v, &mut flat);
        let keys: Vec<&str> = flat.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(keys, ["label", "x.n", "x.std_m"]);
    }

    #[test]
    fn numbers_keep_four_significant_digits() {
        assert_eq!(significant(0.012762876, 4), "0.01276");
        assert_eq!(significant(49450.0, 4), "49450");
        assert_eq!(significant(-1.23456, 4), "-1.235");
        assert_eq!(significant(1.5e-7, 4), "1.500e-7");
        assert_eq!(cell(&serde_json::json!(1933)), "1933");
        assert_eq!(cell(&Value::Null), "–");
        assert_eq!(cell(&serde_json::json!("a|b")), "a\\|b");
    }

    #[test]
    fn one_object_renders_as_key_value_rows() {
        let out = render_output(
            "note on stdout\n{\"frames\": 10, \"x\": {\"rmse_m\": 0.25}}\n",
            Render::JsonObject,
        )
        .unwrap();
        assert_eq!(
            out,
            "| key | value |\n|---|---|\n| frames | 10 |\n| x.rmse_m | 0.2500 |\n"
        );
    }

    #[test]
    fn json_lines_share_one_header_with_missing_cells_empty() {
        let out = render_output(
            "{\"h\": 2.0, \"paper\": {\"pos\": 0.03}}\n{\"h\": 3.0, \"extra\": 1}\n",
            Render::JsonLines,
        )
        .unwrap();
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines[0], "| h | paper.pos | extra |");
        assert_eq!(lines[1], "|---|---|---|");
        assert_eq!(lines[2], "| 2.000 | 0.03000 |  |");
        assert_eq!(lines[3], "| 3.000 |  | 1 |");
    }

    #[test]
    fn missing_or_broken_json_is_an_error() {
        assert!(render_output("no json here\n", Render::JsonObject).is_err());
        assert!(render_output("{\"a\": \n", Render::JsonLines).is_err());
        assert!(render_output("{\"a\":1}\n{\"a\":2}\n", Render::JsonObject).is_err());
    }

    #[test]
    fn paths_are_relative_to_the_workspace() {
        let abs = format!("{}/data/recordings/demo.mcap", root().display());
        assert_eq!(relative_to_root(&abs), "data/recordings/demo.mcap");
    }

    #[test]
    fn text_output_drops_slow_test_notices_and_scratch_dir_names() {
        let out = tidy(
            "test a ... ok\n\
             test broad_peer_aqua has been running for over 60 seconds\n\
             02: 53240 quaternions -> /tmp/inlock-core-aqua-10284/02_aqua.csv\n\
             kept /tmp/plain and /tmp/ alone",
            "/tmp/",
        );
        assert_eq!(
            out,
            "test a ... ok\n02: 53240 quaternions -> $TMPDIR/…/02_aqua.csv\n\
             kept /tmp/plain and /tmp/ alone"
        );
    }

    #[test]
    fn text_fence_outgrows_backticks_inside() {
        let out = text_block("a ``` b\n");
        assert!(out.starts_with("````text\n"), "{out}");
        assert!(out.ends_with("\n````\n"), "{out}");
    }

    #[test]
    fn only_the_regenerated_section_changes() {
        let order = vec![
            (
                "a",
                section_text("A", "about a", "cmd a", "a", "placeholder a"),
            ),
            (
                "b",
                section_text("B", "about b", "cmd b", "b", "placeholder b"),
            ),
        ];
        let mut first = BTreeMap::new();
        first.insert(
            "a".to_string(),
            section_text("A", "x", "cmd a", "a", "old a"),
        );
        first.insert(
            "b".to_string(),
            section_text("B", "x", "cmd b", "b", "old b"),
        );
        let old = assemble("# H\n\n", &order, &first, "");
        let mut fresh = BTreeMap::new();
        fresh.insert(
            "b".to_string(),
            section_text("B", "x", "cmd b", "b", "new b"),
        );
        let doc = assemble("# H\n\n", &order, &fresh, &old);
        assert!(doc.contains("old a"), "{doc}");
        assert!(doc.contains("new b") && !doc.contains("old b"), "{doc}");
        // Regenerating everything from the assembled file again is a fixed point.
        assert_eq!(assemble("# H\n\n", &order, &BTreeMap::new(), &doc), doc);
    }

    #[test]
    fn a_section_never_generated_gets_its_placeholder() {
        let order = vec![("a", section_text("A", "about", "cmd", "a", "run me"))];
        let doc = assemble("# H\n\n", &order, &BTreeMap::new(), "");
        assert!(find_section(&doc, "a").unwrap().contains("run me"));
    }

    #[test]
    fn a_failed_command_is_written_into_its_section() {
        let err = anyhow::anyhow!("exited with 101");
        let body = failure_body(&err);
        assert!(body.contains("This command failed") && body.contains("exited with 101"));
    }

    #[test]
    fn each_section_runs_the_command_it_shows() {
        for s in sections(false).into_iter().chain(sections(true)) {
            // The shown command without its environment, `cargo` and `xtask`; the run one
            // without `--quiet`, which only hides cargo's progress.
            let shown: Vec<&str> = s
                .shown
                .split_whitespace()
                .skip_while(|w| *w != "cargo")
                .skip(1)
                .filter(|w| *w != "xtask")
                .collect();
            let run: Vec<String> = s
                .command
                .get_args()
                .map(|a| a.to_string_lossy().into_owned())
                .filter(|a| a != "--quiet")
                .collect();
            assert_eq!(shown, run, "section {}", s.name);
        }
    }

    #[test]
    fn every_section_has_a_unique_name_and_the_reduced_sweep_is_default() {
        let all = sections(false);
        let mut names: Vec<&str> = all.iter().map(|s| s.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), all.len());
        let compare = all.iter().find(|s| s.name == "compare").unwrap();
        assert!(compare.shown.contains("--seeds 4"));
        let full = sections(true);
        let compare = full.iter().find(|s| s.name == "compare").unwrap();
        assert!(!compare.shown.contains("--seeds"));
    }
}
