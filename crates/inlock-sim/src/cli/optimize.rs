//! `inlock-sim optimize`: search the LED2 tilt and the photodiode legs by the one-frame
//! Cramér–Rao bound and print the optimum beside the paper's default.

use std::path::PathBuf;

use anyhow::{Result, bail};
use inlock_sim::optimize;
use inlock_sim::scenario::Scenario;

use super::progress;

/// Command-line arguments of `inlock-sim optimize`.
#[derive(Debug, clap::Args)]
pub struct OptimizeArgs {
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
}

pub fn run(a: OptimizeArgs) -> Result<()> {
    let OptimizeArgs {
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
    } = a;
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
        "design", "LED2 tilt", "leg AB", "leg AC", "x std", "y std", "heading std", "unusable"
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
    Ok(())
}
