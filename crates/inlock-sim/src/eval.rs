//! Scoring an estimator run against the reference: errors in x, y and heading at every estimate,
//! and their mean, standard deviation, RMSE, 95th percentile and maximum.

use inlock_core::calibration::Calibration;
use inlock_core::config::Config;
use inlock_core::{Estimate, Estimator, Health, Input};
use serde::Serialize;

use crate::math::{wrap, yaw};
use crate::run::{Truth, interpolate};

/// The paper's table (docs/model.md §8): (mean, std) for x and y in m, heading in rad.
pub const PAPER: PaperFigures = PaperFigures {
    x_m: (-0.00036, 0.011),
    y_m: (-0.021, 0.032),
    heading_rad: (-0.03, 0.07),
};

/// The paper's figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperFigures {
    /// x (mean, std), m.
    pub x_m: (f64, f64),
    /// y (mean, std), m.
    pub y_m: (f64, f64),
    /// heading (mean, std), rad.
    pub heading_rad: (f64, f64),
}

/// Statistics of one error series (estimate − reference).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Stats {
    /// Mean (bias).
    pub mean: f64,
    /// Standard deviation (population).
    pub std: f64,
    /// Root mean square.
    pub rmse: f64,
    /// 95th percentile of the absolute error.
    pub p95: f64,
    /// Largest absolute error.
    pub max: f64,
}

impl Stats {
    /// From a series (empty → all zero).
    pub fn of(e: &[f64]) -> Stats {
        if e.is_empty() {
            return Stats::default();
        }
        let n = e.len() as f64;
        let mean = e.iter().sum::<f64>() / n;
        let var = e.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
        let rmse = (e.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
        let mut a: Vec<f64> = e.iter().map(|v| v.abs()).collect();
        a.sort_by(f64::total_cmp);
        let idx = ((0.95 * n).ceil() as usize).clamp(1, a.len()) - 1;
        Stats {
            mean,
            std: var.sqrt(),
            rmse,
            p95: a[idx],
            max: a[a.len() - 1],
        }
    }
}

/// Scores of one or more runs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Metrics {
    /// x error, m.
    pub x: Stats,
    /// y error, m.
    pub y: Stats,
    /// Heading error, rad (wrapped to (-pi, pi]).
    pub heading: Stats,
    /// Estimates scored.
    pub frames: usize,
    /// Estimates not scored (before initialisation or the warm-up, or without reference).
    pub skipped: usize,
}

impl Metrics {
    /// The JSON object `eval --json` prints (plus `skipped` and the paper's figures).
    pub fn to_json(&self) -> serde_json::Value {
        let lin = |s: &Stats| serde_json::json!({"mean_m": s.mean, "std_m": s.std, "rmse_m": s.rmse, "p95_m": s.p95, "max_m": s.max});
        serde_json::json!({
            "x": lin(&self.x),
            "y": lin(&self.y),
            "heading": {"mean_rad": self.heading.mean, "std_rad": self.heading.std,
                        "rmse_rad": self.heading.rmse, "p95_rad": self.heading.p95,
                        "max_rad": self.heading.max},
            "frames": self.frames,
            "skipped": self.skipped,
            "paper": {"x": {"mean_m": PAPER.x_m.0, "std_m": PAPER.x_m.1},
                      "y": {"mean_m": PAPER.y_m.0, "std_m": PAPER.y_m.1},
                      "heading": {"mean_rad": PAPER.heading_rad.0, "std_rad": PAPER.heading_rad.1}},
        })
    }

    /// A text table in the paper's units (cm, rad) beside the paper's figures.
    pub fn table(&self) -> String {
        let mut s = String::new();
        s.push_str(&format!(
            "{:<8} {:>9} {:>9} {:>9} {:>9} {:>9} | {:>10} {:>9} {:>8}\n",
            "", "mean", "std", "RMSE", "p95", "max", "paper mean", "paper std", "std/paper"
        ));
        let row = |name: &str, st: &Stats, k: f64, unit: &str, p: (f64, f64)| {
            format!(
                "{:<8} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} | {:>10.3} {:>9.3} {:>8.2}  ({unit})\n",
                name,
                st.mean * k,
                st.std * k,
                st.rmse * k,
                st.p95 * k,
                st.max * k,
                p.0 * k,
                p.1 * k,
                st.std / p.1
            )
        };
        s.push_str(&row("x", &self.x, 100.0, "cm", PAPER.x_m));
        s.push_str(&row("y", &self.y, 100.0, "cm", PAPER.y_m));
        s.push_str(&row(
            "heading",
            &self.heading,
            1.0,
            "rad",
            PAPER.heading_rad,
        ));
        s.push_str(&format!(
            "{} estimates scored, {} skipped\n",
            self.frames, self.skipped
        ));
        s
    }
}

/// Like [`run_estimator`], but refuses (instead of falling back) a configuration the
/// calibration cannot serve, e.g. full mode without a `model` table.
pub fn try_run_estimator(
    cfg: &Config,
    cal: &Calibration,
    inputs: &[Input],
) -> anyhow::Result<Vec<Estimate>> {
    let mut est = Estimator::try_new(cfg, cal).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(inputs.iter().filter_map(|i| est.push(i)).collect())
}

/// [`try_run_estimator`] with every optical frame at its own slot end times, as the device and
/// the host's replay run it (`Estimator::push_optical_stamped`): `slot_ends_us` holds one entry
/// per optical input, in order (`record::Loaded::slot_ends_us`).
pub fn try_run_estimator_stamped(
    cfg: &Config,
    cal: &Calibration,
    inputs: &[Input],
    slot_ends_us: &[[u64; 3]],
) -> anyhow::Result<Vec<Estimate>> {
    let mut est = Estimator::try_new(cfg, cal).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut ends = slot_ends_us.iter();
    let mut out = Vec::new();
    for i in inputs {
        match i {
            Input::Imu(s) => {
                est.push_imu(s);
            }
            Input::Optical(f) => {
                let Some(e) = ends.next() else {
                    anyhow::bail!("more optical frames than slot end times");
                };
                out.push(est.push_optical_stamped(f, *e));
            }
        }
    }
    Ok(out)
}

/// Runs the estimator over `inputs` as the firmware does, returning every estimate.
pub fn run_estimator(cfg: &Config, cal: &Calibration, inputs: &[Input]) -> Vec<Estimate> {
    let mut est = Estimator::new_or_paper(cfg, cal);
    inputs.iter().filter_map(|i| est.push(i)).collect()
}

/// Per-estimate errors (x m, y m, heading rad) against the reference, skipping estimates before
/// initialisation, during the first `warmup_s` after it, while coasting, and without reference.
pub fn errors(
    estimates: &[Estimate],
    reference: &[Truth],
    warmup_s: f64,
) -> (Vec<[f64; 3]>, usize) {
    let mut out = Vec::with_capacity(estimates.len());
    let mut skipped = 0;
    let mut init_at: Option<u64> = None;
    for e in estimates {
        if !e.health.contains(Health::INITIALISED) {
            skipped += 1;
            init_at = None;
            continue;
        }
        let t0 = *init_at.get_or_insert(e.t_us);
        let valid = e
            .position_m
            .iter()
            .chain(e.q_wxyz.iter())
            .all(|v| v.is_finite());
        if (e.t_us - t0) as f64 * 1e-6 < warmup_s || !valid {
            skipped += 1;
            continue;
        }
        let Some(r) = interpolate(reference, e.t_us, 50_000) else {
            skipped += 1;
            continue;
        };
        let q = e.q_wxyz.map(f64::from);
        out.push([
            f64::from(e.position_m[0]) - r.position_m[0],
            f64::from(e.position_m[1]) - r.position_m[1],
            wrap(yaw(q) - r.yaw_rad()),
        ]);
    }
    (out, skipped)
}

/// Metrics from error series.
pub fn metrics_of(errors: &[[f64; 3]], skipped: usize) -> Metrics {
    let col = |k: usize| errors.iter().map(|e| e[k]).collect::<Vec<_>>();
    Metrics {
        x: Stats::of(&col(0)),
        y: Stats::of(&col(1)),
        heading: Stats::of(&col(2)),
        frames: errors.len(),
        skipped,
    }
}

/// Metrics of `estimates` against `reference` (default warm-up).
pub fn metrics(estimates: &[Estimate], reference: &[Truth]) -> Metrics {
    let (e, s) = errors(estimates, reference, DEFAULT_WARMUP_S);
    metrics_of(&e, s)
}

/// Seconds after initialisation that are not scored (the filters converge).
pub const DEFAULT_WARMUP_S: f64 = 2.0;
