//! `inlock-sim sweep`: Monte Carlo over seeds and a matrix of heights, speeds and trajectories,
//! one row per cell.

use anyhow::Result;
use inlock_sim::scenario::Scenario;
use inlock_sim::sweep;

use super::{ScenarioArgs, base_config, progress};

/// Command-line arguments of `inlock-sim sweep`.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    #[command(flatten)]
    scenarios: ScenarioArgs,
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
    /// Print JSON lines instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(a: SweepArgs) -> Result<()> {
    let SweepArgs {
        scenarios,
        heights,
        speeds,
        trajectories,
        seeds,
        duration,
        json,
    } = a;
    let sc = Scenario::load(&scenarios.scenario, &scenarios.set)?;
    let base = base_config(&sc, scenarios.config.as_deref())?;
    let mut cells = Vec::new();
    for &h in &heights {
        for &v in &speeds {
            for t in &trajectories {
                let mut o = scenarios.set.clone();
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
        &scenarios.scenario,
        &scenarios.calibration_scenario,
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
    Ok(())
}
