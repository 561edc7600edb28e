//! The twin's own optics: eq. 1 reproduced when configured as eq. 1, the shipped tables, the
//! room's reflections converging with the discretisation, hardware units fixed by their seeds,
//! and the ambient light reaching the channels.

use inlock_sim::optics::Optics;
use inlock_sim::robot::TruePose;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod common;
use common::scenario as load;

fn random_pose(rng: &mut ChaCha8Rng) -> TruePose {
    let roll: f64 = rng.random_range(-0.2..0.2);
    let pitch: f64 = rng.random_range(-0.2..0.2);
    let yaw: f64 = rng.random_range(-3.1..3.1);
    let (cr, sr) = ((roll / 2.0).cos(), (roll / 2.0).sin());
    let (cp, sp) = ((pitch / 2.0).cos(), (pitch / 2.0).sin());
    let (cy, sy) = ((yaw / 2.0).cos(), (yaw / 2.0).sin());
    TruePose {
        position_m: [
            rng.random_range(-1.5..1.5),
            rng.random_range(-1.5..1.5),
            -rng.random_range(1.0..3.5),
        ],
        // ZYX roll-pitch-yaw.
        q: [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
    }
}

/// Configured with eq. 1's Gaussian pattern and cosine response, a black room and no ambient
/// light (default.toml, its three-LED variant with an offset LED), the twin's optics give
/// `inlock_core::model::amplitudes` to a relative 1e-4 over many poses. The tolerance is the
/// reference's f32 arithmetic (acosf and expf near 0 lose ~1e-6 relative), with margin.
#[test]
fn independent_optics_reproduce_eq1() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for (name, over) in [
        ("default", vec![]),
        (
            "three-leds",
            vec!["beacon.leds.2.offset_m=[0.01, -0.02, 0.005]"],
        ),
        (
            "default",
            vec!["beacon.led_separation_m=0.0", "beacon.leds.1.tilt_rad=0.6"],
        ),
    ] {
        let sc = load(name, &over);
        assert!(sc.room.is_none() && sc.ambient.is_none());
        let optics = Optics::new(&sc);
        let g = inlock_sim::sensors::Geometry::new(&sc);
        let mut compared = 0;
        for _ in 0..3000 {
            let pose = random_pose(&mut rng);
            let core_pose = inlock_core::model::Pose {
                position_m: pose.position_m.map(|v| v as f32),
                q_wxyz: pose.q.map(|v| v as f32),
            };
            let want = inlock_core::model::amplitudes(&g.beacon, &g.receiver, &core_pose);
            let got = optics.amplitudes(&pose);
            for j in 0..3 {
                for i in 0..sc.beacon.leds.len() {
                    let w = f64::from(want[j][i]);
                    let rel = (got[j][i] - w).abs() / w.abs().max(1e-30);
                    if w == 0.0 {
                        assert_eq!(got[j][i], 0.0, "{name}: pd {j} led {i} at {pose:?}");
                        continue;
                    }
                    // Below f32's resolution of the exponent the reference is not 1e-4 exact.
                    if w < 1e-12 {
                        continue;
                    }
                    assert!(
                        rel < 1e-4,
                        "{name}: pd {j} led {i}: {} vs eq. 1 {w} (rel {rel:e}) at {pose:?}",
                        got[j][i]
                    );
                    compared += 1;
                }
            }
        }
        assert!(
            compared > 10_000,
            "{name}: only {compared} amplitudes compared"
        );
    }
}

/// The shipped super-Gaussian table is its formula, sampled every degree and interpolated:
/// within 0.2 % of the formula's value wherever the lobe carries light (relative > 1e-3).
#[test]
fn shipped_super_gaussian_table_matches_its_formula() {
    let sc = load("super-gaussian", &[]);
    let o = Optics::new(&sc);
    let sigma = 0.3_f64;
    for led in &o.leds {
        for k in 0..=900 {
            let t = (k as f64 * 0.1).to_radians();
            let want = 0.97 * (-0.5 * (t / (1.07 * sigma)).powi(3)).exp() + 0.03 * t.cos().powi(2);
            let got = led.relative(t);
            if want > 1e-3 {
                assert!(
                    ((got - want) / want).abs() < 2e-3,
                    "{} deg: {got} vs {want}",
                    k as f64 * 0.1
                );
            }
        }
    }
}

/// The realistic world's units: the same seeds give the same hardware whatever the run (the
/// calibration and evaluation runs share it), other seeds another unit.
#[test]
fn hardware_units_come_from_their_own_seeds() {
    let cal = load("realistic-calibration", &[]);
    let eval = load("realistic", &["receiver.height_m=2.5"]);
    let a = Optics::new(&cal);
    let b = Optics::new(&eval);
    for i in 0..2 {
        assert_eq!(a.leds[i].gain_v_m2, b.leds[i].gain_v_m2);
        assert_eq!(a.leds[i].width_scale, b.leds[i].width_scale);
        assert!(
            a.leds[i].width_scale != 1.0,
            "the realistic LEDs have a spread"
        );
    }
    for j in 0..3 {
        assert_eq!(a.pds[j].normal_body, b.pds[j].normal_body);
        assert!(
            a.pds[j].normal_body[0] != 0.0,
            "the realistic photodiodes are tilted"
        );
    }
    let other = Optics::new(&load(
        "realistic",
        &["beacon.unit_seed=2", "receiver.unit_seed=2"],
    ));
    assert!(other.leds[0].gain_v_m2 != a.leds[0].gain_v_m2);
    assert!(other.pds[0].normal_body != a.pds[0].normal_body);
}

/// Indirect light (two bounces) at three photodiode positions in a 4 x 4 x 3 m room for patch
/// edges of 0.5, 0.25 and 0.125 m (dividing the room evenly): halving the patch at least halves
/// the change. The midpoint rule is second order for a smooth integrand (changes falling 4x);
/// the kernel's 1/d² between neighbouring patches of two surfaces at the room's edges could make
/// it first order (2x), which is the bound asserted. What Richardson extrapolation leaves after the finest is < 1 %.
#[test]
fn room_reflections_converge() {
    let base = [
        "room={size_m=[4.0, 4.0, 3.0], beacon_position_m=[2.0, 1.5, 3.0], albedo_floor=0.3, \
         albedo_walls=0.8, albedo_ceiling=0.8, bounces=2}",
    ];
    let points = [[0.0, 0.8, -2.0], [1.2, 1.8, -1.5], [-1.5, -1.0, -2.5]];
    let mut values = Vec::new();
    for patch in [0.5, 0.25, 0.125] {
        let mut o: Vec<&str> = base.to_vec();
        let p = format!("room.patch_m={patch}");
        o.push(&p);
        let optics = Optics::new(&load("default", &o));
        let v: Vec<f64> = points
            .iter()
            .map(|&position_m| {
                let pose = TruePose {
                    position_m,
                    q: [1.0, 0.0, 0.0, 0.0],
                };
                (0..2).map(|i| optics.indirect(i, 0, &pose)).sum::<f64>()
            })
            .collect();
        values.push(v);
    }
    for (k, ((&a, &b), &c)) in values[0].iter().zip(&values[1]).zip(&values[2]).enumerate() {
        assert!(a > 0.0 && b > 0.0 && c > 0.0);
        let d1 = (b - a).abs();
        let d2 = (c - b).abs();
        println!("point {k}: {a:.6} {b:.6} {c:.6} V, changes {d1:.2e} {d2:.2e}");
        assert!(d2 <= 0.5 * d1, "point {k}: changes {d1:e} then {d2:e}");
        // Richardson: with changes shrinking by d2/d1 per halving, what is left after the finest
        // is d2 · (d2/d1) / (1 - d2/d1).
        let left = d2 * d2 / (d1 - d2);
        assert!(left / c < 0.01, "point {k}: {left:e} of {c:e} left");
    }
}

/// Reflections are light the LEDs send into the room: zero in a black room, and the
/// one-bounce part scales with the walls' albedo.
#[test]
fn reflections_scale_with_albedo() {
    let room = |walls: f64, floor: f64| {
        format!(
            "room={{size_m=[6.0, 6.0, 3.0], beacon_position_m=[3.0, 2.5, 3.0], albedo_floor={floor}, \
             albedo_walls={walls}, albedo_ceiling=0.0, bounces=1}}"
        )
    };
    let pose = TruePose {
        position_m: [0.3, 0.8, -2.0],
        q: [1.0, 0.0, 0.0, 0.0],
    };
    let ind = |walls: f64, floor: f64| {
        let r = room(walls, floor);
        Optics::new(&load("default", &[r.as_str()])).indirect(0, 0, &pose)
    };
    assert_eq!(ind(0.0, 0.0), 0.0);
    // The floor is below the photodiode, which faces up: one bounce off the floor cannot reach it.
    assert_eq!(ind(0.0, 0.9), 0.0);
    let (a, b) = (ind(0.4, 0.0), ind(0.8, 0.0));
    assert!(a > 0.0 && ((b / a) - 2.0).abs() < 1e-12, "{a} {b}");
}

/// The generator interpolates the indirect light from a 0.1 m grid (`room.gather_grid_m`),
/// quadratic in the normal's tilt: at random poses of a robot on a floor (tilts up to 0.02 rad
/// besides the photodiodes' mounting error) it agrees with the gather over every patch to 1 %
/// of the indirect light (at most 0.1 % of the signal inside the lobe, where indirect/direct
/// stays below 0.1: `inlock-sim optics`). What is left is mostly the full gather's own
/// discretisation: wall patches near the photodiode's horizon, where the BPW34's response falls
/// steeply, enter and leave one by one as the normal tilts; the level-pose interpolation error
/// alone is ~1e-4.
#[test]
fn tabulated_indirect_light_matches_the_full_gather() {
    let sc = load("realistic", &[]);
    let o = Optics::new(&sc);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut worst = 0.0f64;
    for _ in 0..400 {
        let (tx, ty): (f64, f64) = (rng.random_range(-0.02..0.02), rng.random_range(-0.02..0.02));
        let yaw: f64 = rng.random_range(-3.1..3.1);
        let (cy, sy) = ((yaw / 2.0).cos(), (yaw / 2.0).sin());
        let qt = [1.0, tx / 2.0, ty / 2.0, 0.0];
        let n = (qt.iter().map(|v| v * v).sum::<f64>()).sqrt();
        let qt = qt.map(|v| v / n);
        let qy = [cy, 0.0, 0.0, sy];
        let q = [
            qt[0] * qy[0] - qt[3] * qy[3],
            qt[1] * qy[0] + qt[2] * qy[3],
            qt[2] * qy[0] - qt[1] * qy[3],
            qt[0] * qy[3] + qt[3] * qy[0],
        ];
        let pose = TruePose {
            position_m: [
                rng.random_range(-1.0..1.0),
                rng.random_range(-0.5..2.0),
                -rng.random_range(1.5..3.0),
            ],
            q,
        };
        for i in 0..2 {
            for j in 0..3 {
                let exact = o.indirect(i, j, &pose);
                let (p, nw) = o.pd_world(j, &pose);
                let tab = o.indirect_tabulated(i, j, p, nw);
                worst = worst.max(((tab - exact) / exact).abs());
                assert!(
                    ((tab - exact) / exact).abs() < 1e-2,
                    "led {i} pd {j}: {tab} vs {exact} at {pose:?}"
                );
            }
        }
    }
    println!("worst relative difference {worst:e}");
}
