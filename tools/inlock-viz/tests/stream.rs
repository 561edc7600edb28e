//! Logging into an in-memory Rerun stream and counting what arrived, per entity path.

use inlock_viz::log::{HEALTH_EVENTS, scalar_series};
use inlock_viz::{APP_ID, LogOptions, ReplayFrame, RowLogger, Scene, paths};
use rerun::log::{Chunk, LogMsg};
use rerun::{RecordingStreamBuilder, StoreKind};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Rows per entity path: (static rows, temporal rows), recording store only.
type Counts = BTreeMap<String, (usize, usize)>;

fn count(msgs: &[LogMsg]) -> (Counts, usize) {
    let mut counts = Counts::new();
    let mut blueprint_chunks = 0;
    for m in msgs {
        if let LogMsg::ArrowMsg(store, arrow) = m {
            let chunk = Chunk::from_arrow_msg(arrow).expect("a chunk the SDK wrote decodes");
            if store.kind() == StoreKind::Blueprint {
                blueprint_chunks += 1;
                continue;
            }
            let e = counts.entry(chunk.entity_path().to_string()).or_default();
            if chunk.is_static() {
                e.0 += chunk.num_rows();
            } else {
                e.1 += chunk.num_rows();
            }
        }
    }
    (counts, blueprint_chunks)
}

fn columnar(scene: &Scene, frames: &[ReplayFrame], opts: LogOptions) -> (Counts, usize) {
    let (rec, storage) = RecordingStreamBuilder::new(APP_ID)
        .memory()
        .expect("memory sink");
    let extent = inlock_viz::log::extent_of(frames);
    inlock_viz::blueprint::send_default_blueprint(&rec, APP_ID, extent, scene.receiver_plane_z_m)
        .unwrap();
    inlock_viz::log_static(&rec, scene, extent).unwrap();
    inlock_viz::log_columns(&rec, scene, frames, opts).unwrap();
    count(&storage.take())
}

fn rows(scene: &Scene, frames: &[ReplayFrame], opts: LogOptions) -> Counts {
    let (rec, storage) = RecordingStreamBuilder::new(APP_ID)
        .memory()
        .expect("memory sink");
    inlock_viz::log_static(&rec, scene, inlock_viz::log::extent_of(frames)).unwrap();
    let mut logger = RowLogger::new(scene.clone(), opts);
    for f in frames {
        logger.log(&rec, f).unwrap();
    }
    count(&storage.take()).0
}

fn temporal(c: &Counts, path: &str) -> usize {
    c.get(path).map(|v| v.1).unwrap_or(0)
}

/// Checks the counts of a replay of `frames` against what the frames contain.
fn check_counts(scene: &Scene, frames: &[ReplayFrame], c: &Counts) {
    let init = |f: &&ReplayFrame| {
        f.estimate
            .is_some_and(|e| e.health.contains(inlock_core::Health::INITIALISED))
    };
    let n_est = frames.iter().filter(init).count();
    let n_ref = frames.iter().filter(|f| f.reference.is_some()).count();
    assert!(n_est > 0, "no initialised estimate in the replay");

    // The static scene: one row each.
    for p in [
        paths::BEACON_LEDS,
        paths::BEACON_AXES,
        paths::BEACON_CONES,
        paths::ROBOT_BOARD,
        paths::ROBOT_PDS,
        paths::GHOST_PDS,
        paths::TOP_MAP,
        paths::TOP_GRID,
        paths::FLOOR,
    ] {
        assert_eq!(c.get(p).map(|v| v.0), Some(1), "static {p}");
    }
    // One transform per initialised estimate, one trajectory segment per pair of them.
    assert_eq!(temporal(c, paths::ROBOT), n_est);
    assert_eq!(temporal(c, paths::TOP_ROBOT), n_est);
    assert_eq!(temporal(c, paths::TRAJ_EST_3D), n_est - 1);
    assert_eq!(temporal(c, paths::TRAJ_EST_2D), n_est - 1);
    assert_eq!(temporal(c, "/series/x/estimate"), n_est);
    assert_eq!(temporal(c, paths::GHOST), n_ref);
    assert_eq!(temporal(c, "/series/x/reference"), n_ref);
    assert_eq!(temporal(c, paths::TRAJ_REF_3D), n_ref.saturating_sub(1));
    // Amplitudes: one sample per frame with a finite value.
    for (j, pd) in paths::PD_NAMES.iter().enumerate() {
        for i in 0..scene.leds.len() {
            let n = frames
                .iter()
                .filter(|f| f.amplitude_v[j][i].is_finite())
                .count();
            assert_eq!(
                temporal(c, &format!("/series/amplitude/{pd}_LED{}", i + 1)),
                n,
                "{pd} LED{}",
                i + 1
            );
        }
        let nl = frames.iter().filter(|f| f.log_ratio()[j].is_some()).count();
        assert_eq!(temporal(c, &format!("/series/l/{pd}")), nl, "l {pd}");
    }
    // The filter update: NIS per reported frame, each row where it was usable.
    let n_nis = frames
        .iter()
        .filter(|f| f.nis.is_some_and(f32::is_finite))
        .count();
    assert_eq!(temporal(c, "/series/update/nis"), n_nis, "NIS");
    for (k, name) in inlock_viz::frame::UPDATE_ROW_NAMES.iter().enumerate() {
        let n = frames
            .iter()
            .filter(|f| f.update_rows.is_some_and(|r| r[k].is_finite()))
            .count();
        assert_eq!(
            temporal(c, &format!("/series/update/row/{name}")),
            n,
            "row {name}"
        );
    }
    // Every series has its static style.
    for (path, _, _) in scalar_series(scene.leds.len()) {
        assert_eq!(c.get(&path).map(|v| v.0), Some(1), "style of {path}");
    }
}

#[test]
fn synthetic_replay_entities_and_counts() {
    let scene = Scene::paper_default();
    let frames = inlock_viz::synthetic::frames(&scene, 60.0, 1.0 / 0.030);
    assert_eq!(frames.len(), 2000);
    let (c, bp) = columnar(&scene, &frames, LogOptions::default());
    assert!(bp > 5, "the blueprint went out ({bp} chunks)");
    check_counts(&scene, &frames, &c);
    // Rays: one row per initialised frame.
    assert_eq!(temporal(&c, paths::RAYS), 2000);
    // The synthetic drive is occluded for 0.3 s every 25 s (at 25 and 50 s): 10 frames each.
    let coasting = temporal(&c, &format!("{}/coasting", paths::SERIES_HEALTH));
    assert_eq!(coasting, 20);
    // Health transitions: start (ok), occlusion on/off twice.
    assert_eq!(temporal(&c, paths::EVENTS), 5);
    // Every named flag but the INITIALISED state, the slot lock included.
    assert_eq!(HEALTH_EVENTS.len(), inlock_host::health::NAMES.len() - 1);
    assert!(
        HEALTH_EVENTS
            .iter()
            .any(|(f, _)| *f == inlock_core::Health::DEVICE_SLOT_LOCKED)
    );

    let no_rays = columnar(&scene, &frames, LogOptions { rays: false }).0;
    assert_eq!(temporal(&no_rays, paths::RAYS), 0);
}

#[test]
fn row_logger_sends_the_same_rows_as_columnar() {
    let scene = Scene::paper_default();
    let frames = inlock_viz::synthetic::frames(&scene, 10.0, 1.0 / 0.030);
    let (c, _) = columnar(&scene, &frames, LogOptions::default());
    let r = rows(&scene, &frames, LogOptions::default());
    let keys_c: Vec<&String> = c.keys().collect();
    let keys_r: Vec<&String> = r.keys().collect();
    assert_eq!(keys_c, keys_r);
    for (k, v) in &c {
        assert_eq!(r[k], *v, "{k}");
    }
}

fn demo_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/recordings/demo.mcap")
}

#[test]
fn demo_replay_entities_and_counts() {
    let path = demo_path();
    assert!(
        path.is_file(),
        "the demo recording {} is missing (helper sim ships it)",
        path.display()
    );
    let replay = inlock_viz::replay::load(&inlock_viz::replay::Source {
        recording: &path,
        mode: "paper",
        config: None,
        calibration: None,
        recorded_estimates: false,
        model_fallback: None,
    })
    .expect("the demo replays");
    assert!(replay.frames.len() > 100, "{} frames", replay.frames.len());
    let (c, _) = columnar(&replay.scene, &replay.frames, LogOptions::default());
    check_counts(&replay.scene, &replay.frames, &c);
    assert!(
        temporal(&c, "/series/x/reference") > 0,
        "the demo has a reference"
    );
    // Re-estimated in paper mode: nearly every frame reports its update (all but the frames
    // before the filter exists and the one that initialises it), with six rows.
    let reported = replay.frames.iter().filter(|f| f.nis.is_some()).count();
    assert!(
        reported + 5 >= replay.frames.len(),
        "{reported} of {} frames report an update",
        replay.frames.len()
    );
    assert!(
        temporal(&c, "/series/update/row/g_C") + 5 >= replay.frames.len(),
        "range rows plotted"
    );
    // The demo's noise is the twin's, the filter's noise the configuration's: the mean NIS
    // per row is printed for the record, and must at least be a positive finite number.
    let (sum, dof) = replay
        .frames
        .iter()
        .filter_map(|f| f.nis.map(|n| (f64::from(n), f64::from(f.nis_dof))))
        .fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    let per_dof = sum / dof;
    eprintln!("demo: mean NIS per applied row {per_dof:.3} over {dof} rows");
    assert!(per_dof.is_finite() && per_dof > 0.0, "{per_dof}");
}
