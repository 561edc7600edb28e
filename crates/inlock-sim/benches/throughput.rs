//! Simulator throughput: simulated seconds per wall-clock second, one thread against every core
//! (rayon), measured in the same run; prints both and their ratio.
//!
//! `cargo bench -p inlock-sim --bench throughput` (CARGO_TARGET_DIR of your choice).
//! Workload: 8 runs of the default scenario (30 s each, different seeds), simulation plus
//! paper-mode estimation, as one Monte Carlo cell does.

use std::path::PathBuf;
use std::time::Instant;

use rayon::prelude::*;

fn main() {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let sc = inlock_sim::scenario::Scenario::load(
        &repo.join("data/scenarios/default.toml"),
        &["duration_s=30".into()],
    )
    .expect("default scenario");
    let cal =
        inlock_core::calibration::Calibration::load(repo.join("data/calibration/paper-sim.toml"))
            .expect("shipped calibration");
    let cfg = inlock_sim::sweep::config_for(&sc, &inlock_core::config::Config::paper_default());
    let seeds: Vec<u64> = (100..108).collect();
    let job = |seed: u64| {
        let out = inlock_sim::run::simulate(&sc, seed);
        let est = inlock_sim::eval::run_estimator(&cfg, &cal, &out.inputs());
        inlock_sim::eval::metrics(&est, &out.reference()).frames
    };
    // Warm-up (page cache, allocator).
    std::hint::black_box(job(99));
    let simulated_s = sc.duration_s * seeds.len() as f64;

    // The machine is shared: interleave the two variants and keep the best of 3 of each.
    let threads = rayon::current_num_threads();
    let (mut single, mut multi) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..3 {
        let t = Instant::now();
        let n1: usize = seeds.iter().map(|&s| job(s)).sum();
        single = single.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let n2: usize = seeds.par_iter().map(|&s| job(s)).sum();
        multi = multi.min(t.elapsed().as_secs_f64());
        assert_eq!(n1, n2, "parallel runs must score the same frames");
    }

    let r1 = simulated_s / single;
    let r2 = simulated_s / multi;
    println!(
        "simulator throughput (sim + paper-mode estimator, {} runs × {} s, best of 3)",
        seeds.len(),
        sc.duration_s
    );
    println!("  1 thread : {r1:8.1} simulated s per wall s ({single:.2} s)");
    println!("  {threads} threads: {r2:8.1} simulated s per wall s ({multi:.2} s)");
    println!(
        "  ratio    : {:.2}× (baseline: 1 thread, same run)",
        r2 / r1
    );
}
