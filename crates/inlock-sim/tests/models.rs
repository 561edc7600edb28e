//! Properties of the twin's models: the robot respects the TurtleBot3 Burger limits and stays
//! on its path, the floor's slopes have the configured spread, the BNO055 at rest reads gravity
//! and zero rate, multiplexing samples the LEDs at different poses, the occlusion schedule
//! darkens the photodiodes it names, and `--noise off` removes the randomness.

use inlock_sim::robot::{Floor, Motion, build_path, drive};
use inlock_sim::run::{Event, simulate};
use inlock_sim::scenario::{Scenario, TrajectoryCfg};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

mod common;

fn default(over: &[&str]) -> Scenario {
    common::scenario("default", over)
}

#[test]
fn robot_respects_speed_and_acceleration_limits_on_every_trajectory() {
    let sc = default(&[]);
    let trajectories = [
        TrajectoryCfg::FigureEight {
            center_m: [0.0, 0.8],
            length_m: 1.0,
            width_m: 0.5,
        },
        TrajectoryCfg::Circle {
            center_m: [0.0, 0.8],
            radius_m: 0.25,
        },
        TrajectoryCfg::Line {
            center_m: [0.0, 0.8],
            length_m: 1.0,
            direction_rad: 0.3,
        },
        TrajectoryCfg::Lawnmower {
            center_m: [0.0, 0.8],
            size_m: [1.0, 0.5],
            spacing_m: 0.125,
        },
        TrajectoryCfg::RandomWaypoints {
            center_m: [0.0, 0.8],
            size_m: [1.0, 0.5],
            count: 10,
        },
        TrajectoryCfg::CalibrationSweep {
            center_m: [0.0, 0.8],
            size_m: [1.0, 0.5],
            spacing_m: 0.1,
            dwells: 4,
            dwell_s: 3.0,
        },
    ];
    for t in &trajectories {
        let path = build_path(t, &mut ChaCha8Rng::seed_from_u64(3));
        let states = drive(&sc.robot, &path, 60.0);
        let r = &sc.robot;
        let mut dist = 0.0;
        for w in states.windows(2) {
            let (a, b) = (w[0], w[1]);
            // Limits hold exactly (tiny slack for f64 rounding).
            assert!(a.v.abs() <= r.max_speed_m_s + 1e-12, "{t:?}: speed {}", a.v);
            assert!(
                a.w.abs() <= r.max_yaw_rate_rad_s + 1e-12,
                "{t:?}: yaw rate {}",
                a.w
            );
            assert!(
                ((b.v - a.v) / r.step_s).abs() <= r.max_accel_m_s2 + 1e-9,
                "{t:?}: accel"
            );
            assert!(
                ((b.w - a.w) / r.step_s).abs() <= r.max_yaw_accel_rad_s2 + 1e-9,
                "{t:?}: yaw accel"
            );
            dist += ((b.x - a.x).powi(2) + (b.y - a.y).powi(2)).sqrt();
        }
        // It really drives (at least a third of the cruise distance, turns included) ...
        assert!(
            dist > 60.0 * r.cruise_speed_m_s / 3.0,
            "{t:?}: only {dist:.2} m in 60 s"
        );
        // ... and stays near the area (look-ahead corner cutting and turn overshoot: < 0.15 m).
        for s in &states {
            assert!(
                s.x.abs() < 0.5 + 0.15 && (s.y - 0.8).abs() < 0.25 + 0.15,
                "{t:?}: left the area at ({:.2}, {:.2})",
                s.x,
                s.y
            );
        }
    }
}

#[test]
fn floor_slopes_have_the_configured_spread() {
    let sc = default(&["floor.tilt_std_rad=0.01", "floor.components=32"]);
    let floor = Floor::new(&sc.floor, &mut ChaCha8Rng::seed_from_u64(9));
    let mut sum2 = 0.0;
    let n = 200 * 200;
    for i in 0..200 {
        for j in 0..200 {
            let g = floor.gradient(i as f64 * 0.05, j as f64 * 0.05);
            sum2 += g[0] * g[0];
        }
    }
    let std = (sum2 / n as f64).sqrt();
    // One random floor: its slope std scatters around the target (32 random waves, ~±25 %).
    assert!((0.006..0.014).contains(&std), "slope std {std}");
}

#[test]
fn imu_at_rest_reads_gravity_and_no_rotation_without_noise() {
    // A 1 mm circle at 1e-6 m/s: the robot is effectively at rest and level.
    let sc = default(&["robot.cruise_speed_m_s=0.000001"]).without_noise();
    let out = simulate(&sc, 1);
    let mut n = 0;
    for e in &out.events {
        if let Event::Imu(s) = e {
            n += 1;
            // Resolution of the BNO055 outputs: 0.01 m/s², 1/16 °/s.
            assert!(
                (f64::from(s.accel_m_s2[2]) - 9.80665).abs() <= 0.006,
                "{s:?}"
            );
            assert!(
                s.accel_m_s2[0].abs() <= 0.006 && s.accel_m_s2[1].abs() <= 0.006,
                "{s:?}"
            );
            assert!(s.gyro_rad_s.iter().all(|g| g.abs() < 1e-3), "{s:?}");
        }
    }
    assert_eq!(n, 6001, "100 Hz for 60 s, both ends included");
}

#[test]
fn gyro_integrates_to_the_true_heading_change() {
    let sc = default(&["duration_s=20"]).without_noise();
    let motion = Motion::new(
        &sc,
        &mut ChaCha8Rng::seed_from_u64(1),
        &mut ChaCha8Rng::seed_from_u64(2),
    );
    let (mut yaw, dt) = (0.0, 0.001);
    let mut t = 0.0;
    while t < 19.0 {
        yaw += motion.gyro_body(t)[2] * dt;
        t += dt;
    }
    let truth = motion.state(19.0).psi - motion.state(0.0).psi;
    // Level floor: body z rate = yaw rate; 1 kHz rectangle integration of a smooth rate.
    assert!((yaw - truth).abs() < 5e-3, "integrated {yaw}, true {truth}");
}

#[test]
fn multiplexing_samples_the_leds_at_different_poses() {
    let on = default(&["duration_s=10", "beacon.led_separation_m=0.0"]).without_noise();
    let off = default(&[
        "duration_s=10",
        "beacon.led_separation_m=0.0",
        "optics.multiplexing=false",
        "optics.frame_rate_hz=33.333333333333336",
    ])
    .without_noise();
    let frames = |sc: &Scenario| -> Vec<_> {
        simulate(sc, 1)
            .events
            .into_iter()
            .filter_map(|e| match e {
                Event::Optical(f, ends) => Some((f, ends)),
                _ => None,
            })
            .collect()
    };
    let (a, b) = (frames(&on), frames(&off));
    assert_eq!(a.len(), b.len());
    let (f, ends) = a[10];
    assert_eq!(ends[1] - ends[0], 15_000, "15 ms slots");
    assert_eq!(ends[1], f.t_us);
    assert_eq!(b[10].1, [b[10].0.t_us, b[10].0.t_us, 0]);
    // Same frame times; LED2 sampled 7.5 ms before the frame end vs at it: values differ a bit
    // while the robot moves (0.2 m/s), but not much.
    let mut differ = 0;
    for ((fa, _), (fb, _)) in a.iter().zip(&b) {
        assert_eq!(fa.t_us, fb.t_us);
        for j in 0..3 {
            let rel = (fa.amplitude_v[j][1] - fb.amplitude_v[j][1]).abs() / fb.amplitude_v[j][1];
            assert!(rel < 0.05, "{rel}");
            if rel > 1e-5 {
                differ += 1;
            }
        }
    }
    assert!(
        differ > a.len(),
        "multiplexing should change most LED2 samples ({differ})"
    );
}

#[test]
fn occlusions_darken_the_named_photodiode() {
    let sc = default(&[
        "optics.occlusion.rate_per_s=0.5",
        "optics.occlusion.attenuation=0.0",
        "optics.additive_noise_v=0.0",
        "optics.ambient_offset_std_v=0.0",
    ]);
    let out = simulate(&sc, 4);
    assert!(
        out.occlusions.len() >= 10,
        "{} occlusions in 60 s at 0.5/s",
        out.occlusions.len()
    );
    let mut dark = 0;
    for e in &out.events {
        if let Event::Optical(f, ends) = e {
            for &(a, b, pd) in &out.occlusions {
                // LED1 is sampled at the middle of its slot.
                let t1 = (ends[0] as f64 - 7_500.0) * 1e-6;
                if t1 >= a && t1 < b {
                    assert_eq!(f.amplitude_v[pd][0], 0.0, "PD {pd} at {t1} s");
                    dark += 1;
                }
            }
        }
    }
    assert!(dark > 50, "{dark} dark samples");
}

#[test]
fn noise_off_is_seed_independent() {
    let sc = default(&[
        "duration_s=5",
        "trajectory={kind=\"circle\", center_m=[0.0, 0.8], radius_m=0.25}",
    ])
    .without_noise();
    assert_eq!(simulate(&sc, 1).events, simulate(&sc, 2).events);
    let noisy = default(&["duration_s=5"]);
    assert_ne!(simulate(&noisy, 1).events, simulate(&noisy, 2).events);
}
