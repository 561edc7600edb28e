//! Sweep of the complementary filter's accelerometer settings on the four BROAD trials; the
//! gain used by `tests/broad.rs` was chosen from this table (one setting for all trials).
//!
//! `cargo run --release -p inlock-core --example broad_sweep`
//!
//! Columns per trial: inclination RMSE without heading / with the emulated optical heading,
//! and heading RMSE with it, degrees.

#[path = "../tests/broad_common/mod.rs"]
mod broad_common;

use broad_common::*;
use inlock_core::config::ComplementaryConfig;

fn main() {
    let trials: Vec<Trial> = TRIALS.iter().map(|n| load(n)).collect();
    println!("trials: {}", TRIALS.join(", "));
    for adaptive in [false, true] {
        for bias in [false, true] {
            for g in [0.001f32, 0.002, 0.005, 0.01, 0.02, 0.05] {
                let cfg = ComplementaryConfig {
                    gain_acc: g,
                    do_adaptive_gain: adaptive,
                    do_bias_estimation: bias,
                    ..ComplementaryConfig::paper_default()
                };
                let mut line = format!("adaptive {adaptive:5} bias {bias:5} gain_acc {g:6}:");
                let mut sum = 0.0;
                for t in &trials {
                    let (i, _) = score(t, &run_cf(t, &cfg, None));
                    let (i2, h2) = score(t, &run_cf(t, &cfg, Some(&OPTICAL)));
                    sum += i;
                    line += &format!(" {i:5.2}/{i2:5.2}/{h2:5.2}");
                }
                println!("{line}  mean inclination {:.2}", sum / trials.len() as f64);
            }
        }
    }
}
