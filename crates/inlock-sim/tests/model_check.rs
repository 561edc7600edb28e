//! With `--noise off`, LED multiplexing off and zero LED separation (data/scenarios/model-check.toml),
//! every amplitude in the recording equals eq. 1 at the recorded true pose.
//!
//! Eq. 1 is recomputed here in f64 from the scenario's parameters, independently of the
//! `inlock_core::model::amplitudes` (f32) that the simulator uses, and compared with what the
//! recording holds after the wire (f32) and the recorder.

use inlock_host::recording::Recording;
use inlock_sim::scenario::Scenario;
use inlock_wire::DeviceMsg;

mod common;

/// Hamilton rotation of v by q = [w, x, y, z].
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    let t = [
        2.0 * (y * v[2] - z * v[1]),
        2.0 * (z * v[0] - x * v[2]),
        2.0 * (x * v[1] - y * v[0]),
    ];
    [
        v[0] + w * t[0] + (y * t[2] - z * t[1]),
        v[1] + w * t[1] + (z * t[0] - x * t[2]),
        v[2] + w * t[2] + (x * t[1] - y * t[0]),
    ]
}

/// V_ij = gamma_i exp(-theta² / (2 sigma²)) cos(phi_j) / D² (docs/model.md §3), f64.
fn eq1(sc: &Scenario, led: usize, pd_world: [f64; 3], normal: [f64; 3]) -> f64 {
    let l = &sc.beacon.leds[led];
    let pos = sc.led_positions_m()[led];
    let axis = [
        l.tilt_rad.sin() * l.azimuth_rad.cos(),
        l.tilt_rad.sin() * l.azimuth_rad.sin(),
        -l.tilt_rad.cos(),
    ];
    let to_pd = [
        pd_world[0] - pos[0],
        pd_world[1] - pos[1],
        pd_world[2] - pos[2],
    ];
    let d2 = to_pd.iter().map(|v| v * v).sum::<f64>();
    let d = d2.sqrt();
    let cos_phi = -(normal[0] * to_pd[0] + normal[1] * to_pd[1] + normal[2] * to_pd[2]) / d;
    if cos_phi <= 0.0 {
        return 0.0;
    }
    let cos_theta = (axis[0] * to_pd[0] + axis[1] * to_pd[1] + axis[2] * to_pd[2]) / d;
    let theta = cos_theta.clamp(-1.0, 1.0).acos();
    l.gamma_v_m2 * (-theta * theta / (2.0 * l.sigma_rad * l.sigma_rad)).exp() * cos_phi / d2
}

#[test]
fn noise_free_amplitudes_equal_eq1_at_the_recorded_true_pose() {
    let path = common::scenario_path("model-check");
    let sc = Scenario::load(&path, &[])
        .expect("model-check scenario")
        .without_noise();
    assert!(
        !sc.optics.multiplexing && sc.beacon.led_separation_m == 0.0 && sc.optics.adc_bits == 0
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let rec_path = dir.path().join("mc.mcap");
    let out = inlock_sim::run::simulate(&sc, 5);
    let cfg = inlock_core::config::Config::paper_default();
    inlock_sim::record::write_recording(
        &rec_path,
        &sc,
        &out,
        &inlock_sim::record::RecordOptions {
            estimator: None,
            config: &cfg,
            calibration_toml: String::new(),
            source: "test".into(),
            created_unix_ns: 0,
        },
    )
    .expect("write");

    let rec = Recording::open(&rec_path).expect("read back");
    let truth: std::collections::HashMap<u64, _> =
        rec.ground_truth().iter().map(|g| (g.t_us, *g)).collect();
    let (mut compared, mut frames, mut worst) = (0usize, 0usize, 0.0f64);
    for f in rec.frames() {
        let DeviceMsg::Optical(o) = &f.frame.msg else {
            continue;
        };
        frames += 1;
        // Without multiplexing both LEDs are sampled at the frame time, which the 100 Hz
        // reference grid contains (30 ms frames).
        let g = truth
            .get(&o.t_us)
            .unwrap_or_else(|| panic!("no ground truth at {} us", o.t_us));
        let normal = rotate(g.q_wxyz, [0.0, 0.0, 1.0]);
        for (j, p) in sc.receiver.pd_positions_m.iter().enumerate() {
            let r = rotate(g.q_wxyz, *p);
            let w = [
                g.position_m[0] + r[0],
                g.position_m[1] + r[1],
                g.position_m[2] + r[2],
            ];
            for i in 0..sc.beacon.leds.len() {
                let expect = eq1(&sc, i, w, normal);
                let got = f64::from(o.amplitude_v[j * 3 + i]);
                assert!(
                    expect > 0.05 && expect < sc.optics.adc_full_scale_v,
                    "amplitude {expect} V out of the unclipped range: the scenario must avoid clipping"
                );
                let rel = (got - expect).abs() / expect;
                worst = worst.max(rel);
                // 1e-4 is the goal's bound; the chain is f32 (model and wire), ~1e-6 expected.
                assert!(
                    rel <= 1e-4,
                    "t {} us PD {j} LED {}: recorded {got} V, eq. 1 {expect} V (rel {rel:e})",
                    o.t_us,
                    i + 1
                );
                compared += 1;
            }
        }
    }
    assert_eq!(
        frames,
        (sc.duration_s / 0.03).round() as usize,
        "one frame per 30 ms"
    );
    assert_eq!(compared, frames * 6);
    eprintln!("{compared} amplitudes compared, worst relative error {worst:e}");
}
