//! Logging the scene and the replay rows to Rerun.
//!
//! Two ways of sending the same content:
//! - [`log_columns`]: columnar (`send_columns`), one chunk per entity and batch of rows; this is
//!   how recordings are replayed (an hour takes seconds);
//! - [`RowLogger`]: one `log` call per entity and frame (live streaming, and the baseline of
//!   the replay benchmark).
//!
//! Both derive what to draw for a frame with the same code ([`derive`]), so they produce the same
//! entities and values.

use crate::blueprint::TIMELINE;
use crate::frame::{
    LedSpec, ReplayFrame, Scene, cone_footprint, ellipse_2x2, ellipse_points, rotate, wrap_pi,
    yaw_of,
};
use crate::paths::{self, PD_NAMES};
use inlock_core::{Health, MAX_LEDS, PD_COUNT};
use rerun::{
    Arrows3D, Color, LineStrips2D, LineStrips3D, Points2D, Points3D, Quaternion, Radius,
    RecordingStream, RecordingStreamResult, Scalars, SeriesLines, SeriesPoints, TextLog,
    TextLogLevel, TimeColumn, Transform3D, ViewCoordinates,
};

/// Colour of everything estimated.
pub const ESTIMATE_RGB: [u8; 3] = [255, 140, 0];
/// Colour of everything from the reference (ground truth).
pub const REFERENCE_RGB: [u8; 3] = [60, 200, 120];
/// ADC full scale (docs/model.md §2), V: top of the ray colour map.
pub const FULL_SCALE_V: f32 = 3.3;
/// Sigma multiple of the drawn covariance ellipse.
pub const COVARIANCE_SIGMA: f64 = 2.0;
/// Rows per chunk in columnar logging (keeps viewer queries fast on hour-long recordings).
pub const CHUNK_ROWS: usize = 4096;

/// What to draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogOptions {
    /// Light rays LED → photodiode coloured by amplitude (6 or 9 line strips per frame).
    pub rays: bool,
}

impl Default for LogOptions {
    fn default() -> Self {
        LogOptions { rays: true }
    }
}

fn rgb(c: [u8; 3]) -> Color {
    Color::from_rgb(c[0], c[1], c[2])
}

fn rgba(c: [u8; 3], a: u8) -> Color {
    Color::from_unmultiplied_rgba(c[0], c[1], c[2], a)
}

/// Colours of the LEDs (index 0..3).
const LED_RGB: [[u8; 3]; MAX_LEDS] = [[255, 70, 70], [80, 140, 255], [200, 90, 255]];
/// Colours of the photodiodes A, B, C.
const PD_RGB: [[u8; 3]; PD_COUNT] = [[230, 80, 80], [80, 170, 255], [240, 200, 60]];

/// Ray colour for amplitude `v` (V): a log scale from 10 mV (dark blue) to full scale (yellow).
pub fn amplitude_colour(v: f32) -> Color {
    let lo = 0.01f32.ln();
    let hi = FULL_SCALE_V.ln();
    let t = if v > 0.0 && v.is_finite() {
        ((v.ln() - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let r = (40.0 + 215.0 * t) as u8;
    let g = (40.0 + 190.0 * t) as u8;
    let b = (160.0 * (1.0 - t) + 30.0) as u8;
    Color::from_unmultiplied_rgba(r, g, b, (90.0 + 165.0 * t) as u8)
}

/// Every scalar series: (entity path, legend name, colour, width in UI points).
pub fn scalar_series(led_count: usize) -> Vec<(String, String, [u8; 3])> {
    let mut s: Vec<(String, String, [u8; 3])> = Vec::new();
    for (group, unit) in [
        (paths::SERIES_X, "m"),
        (paths::SERIES_Y, "m"),
        (paths::SERIES_HEADING, "rad"),
    ] {
        s.push((
            format!("{group}/estimate"),
            format!("estimate ({unit})"),
            ESTIMATE_RGB,
        ));
        s.push((
            format!("{group}/reference"),
            format!("reference ({unit})"),
            REFERENCE_RGB,
        ));
    }
    s.push((
        format!("{}/x", paths::SERIES_ERROR),
        "x error (m)".into(),
        [255, 90, 90],
    ));
    s.push((
        format!("{}/y", paths::SERIES_ERROR),
        "y error (m)".into(),
        [90, 160, 255],
    ));
    s.push((
        format!("{}/heading", paths::SERIES_ERROR),
        "heading error (rad)".into(),
        [230, 200, 60],
    ));
    for (j, pd) in PD_NAMES.iter().enumerate() {
        for i in 0..led_count.min(MAX_LEDS) {
            let base = PD_RGB[j];
            // LED2/3 in lighter shades of the photodiode's colour.
            let k = i as f32 * 0.35;
            let c = base.map(|x| (x as f32 + (255.0 - x as f32) * k) as u8);
            s.push((
                format!("{}/{pd}_LED{}", paths::SERIES_AMPLITUDE, i + 1),
                format!("V {pd} LED{} (V)", i + 1),
                c,
            ));
        }
    }
    for (j, pd) in PD_NAMES.iter().enumerate() {
        s.push((
            format!("{}/{pd}", paths::SERIES_L),
            format!("l {pd}"),
            PD_RGB[j],
        ));
    }
    for (j, pd) in PD_NAMES.iter().enumerate() {
        s.push((
            format!("{}/{pd}", paths::SERIES_INNOVATION),
            format!("ln(V/V_model) {pd} LED1"),
            PD_RGB[j],
        ));
    }
    s.push((
        format!("{}/nis", paths::SERIES_UPDATE),
        "NIS (applied rows)".into(),
        [200, 200, 200],
    ));
    for (k, name) in crate::frame::UPDATE_ROW_NAMES.iter().enumerate() {
        // Ratio rows in the photodiodes' colours, range rows in lighter shades.
        let base = PD_RGB[k % PD_COUNT];
        let c = if k < PD_COUNT {
            base
        } else {
            base.map(|x| (x as f32 + (255.0 - x as f32) * 0.45) as u8)
        };
        s.push((
            format!("{}/row/{name}", paths::SERIES_UPDATE),
            format!("ν/√S {name}"),
            c,
        ));
    }
    s.push((
        format!("{}/position", paths::SERIES_COVARIANCE),
        "trace P_xy (m²)".into(),
        ESTIMATE_RGB,
    ));
    s.push((
        format!("{}/heading", paths::SERIES_COVARIANCE),
        "var heading (rad²)".into(),
        [230, 200, 60],
    ));
    s
}

/// Health flags drawn as events: (bit, name), every named bit of
/// [`inlock_host::health::NAMES`] (the names `inlock info` and the bridge print) but
/// `INITIALISED`, a state the text log spells out; the plot value is the row number.
pub const HEALTH_EVENTS: &[(Health, &str)] = {
    let names = &inlock_host::health::NAMES;
    assert!(names[0].0.0 == Health::INITIALISED.0);
    names.split_at(1).1
};

/// Flags that report a good state, not a problem: a frame with only these is no warning.
const GOOD_STATES: u32 = Health::INITIALISED.0 | Health::DEVICE_SLOT_LOCKED.0;

/// The entity path of flag `k`'s event series: its name in lower case, spaces as `_`.
pub fn health_event_path(k: usize) -> String {
    let name = HEALTH_EVENTS[k].1.to_lowercase().replace(' ', "_");
    format!("{}/{name}", paths::SERIES_HEALTH)
}

/// Names of the set flags of `h`, comma-separated ("ok" when none of the event flags is set).
pub fn health_text(h: Health) -> String {
    let names: Vec<&str> = HEALTH_EVENTS
        .iter()
        .filter(|(f, _)| h.contains(*f))
        .map(|(_, n)| *n)
        .collect();
    let init = if h.contains(Health::INITIALISED) {
        "initialised"
    } else {
        "not initialised"
    };
    if names.is_empty() {
        format!("{init}, ok")
    } else {
        format!("{init}, {}", names.join(", "))
    }
}

fn board_outline(pds: &[[f32; 3]; PD_COUNT]) -> Vec<[f32; 3]> {
    // The triangle A–B–C, closed, lifted 1 mm so it does not z-fight the grid.
    let mut v: Vec<[f32; 3]> = pds.iter().map(|p| [p[0], p[1], p[2] + 0.001]).collect();
    v.push(v[0]);
    v
}

/// Logs everything that does not change: coordinates, beacon, cones, floor, receiver geometry,
/// series styles, the top view's frame.
pub fn log_static(
    rec: &RecordingStream,
    scene: &Scene,
    extent: crate::blueprint::Extent,
) -> RecordingStreamResult<()> {
    rec.log_static(paths::WORLD, &ViewCoordinates::RIGHT_HAND_Z_UP())?;

    let leds = &scene.leds;
    rec.log_static(
        paths::BEACON_LEDS,
        &Points3D::new(leds.iter().map(|l| l.position_m))
            .with_labels(leds.iter().enumerate().map(|(i, l)| l.label(i)))
            .with_colors(
                leds.iter()
                    .enumerate()
                    .map(|(i, _)| rgb(LED_RGB[i % MAX_LEDS])),
            )
            .with_radii([Radius::new_scene_units(0.015)])
            .with_show_labels(true),
    )?;
    rec.log_static(
        paths::BEACON_AXES,
        &Arrows3D::from_vectors(leds.iter().map(|l| l.axis.map(|a| a * 0.5)))
            .with_origins(leds.iter().map(|l| l.position_m))
            .with_colors(
                leds.iter()
                    .enumerate()
                    .map(|(i, _)| rgb(LED_RGB[i % MAX_LEDS])),
            )
            .with_radii([Radius::new_scene_units(0.006)]),
    )?;
    let (strips, colours) = cone_strips(leds, scene.receiver_plane_z_m);
    rec.log_static(
        paths::BEACON_CONES,
        &LineStrips3D::new(strips)
            .with_colors(colours)
            .with_radii([Radius::new_ui_points(1.0)]),
    )?;

    // Floor grid at the receiver plane, 0.5 m spacing, covering the driven area.
    let z = scene.receiver_plane_z_m;
    let (x0, x1, y0, y1) = grid_bounds(extent);
    let mut grid: Vec<Vec<[f32; 3]>> = Vec::new();
    let mut x = x0;
    while x <= x1 + 1e-6 {
        grid.push(vec![[x as f32, y0 as f32, z], [x as f32, y1 as f32, z]]);
        x += 0.5;
    }
    let mut y = y0;
    while y <= y1 + 1e-6 {
        grid.push(vec![[x0 as f32, y as f32, z], [x1 as f32, y as f32, z]]);
        y += 0.5;
    }
    rec.log_static(
        paths::FLOOR,
        &LineStrips3D::new(grid.clone())
            .with_colors([Color::from_unmultiplied_rgba(150, 150, 150, 90)])
            .with_radii([Radius::new_ui_points(0.5)]),
    )?;

    let pds = &scene.photodiodes_body_m;
    for (board, pd_path, colour, alpha) in [
        (paths::ROBOT_BOARD, paths::ROBOT_PDS, ESTIMATE_RGB, 255u8),
        (paths::GHOST_BOARD, paths::GHOST_PDS, REFERENCE_RGB, 150u8),
    ] {
        rec.log_static(
            board,
            &LineStrips3D::new([board_outline(pds)])
                .with_colors([rgba(colour, alpha)])
                .with_radii([Radius::new_ui_points(2.0)]),
        )?;
        let mut pd_points = Points3D::new(pds.iter().copied())
            .with_colors(PD_RGB.iter().map(|c| rgba(*c, alpha)))
            .with_radii([Radius::new_scene_units(0.012)]);
        if board == paths::ROBOT_BOARD {
            pd_points = pd_points
                .with_labels(PD_NAMES.iter().map(|n| format!("PD {n}")))
                .with_show_labels(true);
        }
        rec.log_static(pd_path, &pd_points)?;
    }
    for (path, colour) in [
        (paths::TRAJ_EST_3D, ESTIMATE_RGB),
        (paths::TRAJ_REF_3D, REFERENCE_RGB),
    ] {
        rec.log_static(
            path,
            &LineStrips3D::update_fields()
                .with_colors([rgb(colour)])
                .with_radii([Radius::new_ui_points(1.5)]),
        )?;
    }
    rec.log_static(
        paths::COVARIANCE_3D,
        &LineStrips3D::update_fields()
            .with_colors([rgba(ESTIMATE_RGB, 200)])
            .with_radii([Radius::new_ui_points(1.0)]),
    )?;
    rec.log_static(
        paths::RAYS,
        &LineStrips3D::update_fields().with_radii([Radius::new_ui_points(1.0)]),
    )?;

    // Top view: the map frame flips y so +y points up on screen.
    rec.log_static(paths::TOP_MAP, &Transform3D::from_scale([1.0, -1.0, 1.0]))?;
    let grid2: Vec<Vec<[f32; 2]>> = grid
        .iter()
        .map(|s| s.iter().map(|p| [p[0], p[1]]).collect())
        .collect();
    rec.log_static(
        paths::TOP_GRID,
        &LineStrips2D::new(grid2)
            .with_colors([Color::from_unmultiplied_rgba(150, 150, 150, 110)])
            .with_radii([Radius::new_ui_points(0.5)])
            .with_draw_order(0.0f32),
    )?;
    rec.log_static(
        paths::TOP_BEACON,
        &Points2D::new([[0.0f32, 0.0]])
            .with_labels(["beacon"])
            .with_colors([rgb(LED_RGB[0])])
            .with_radii([Radius::new_ui_points(5.0)])
            .with_draw_order(5.0f32),
    )?;
    for (path, colour) in [
        (paths::TRAJ_EST_2D, ESTIMATE_RGB),
        (paths::TRAJ_REF_2D, REFERENCE_RGB),
    ] {
        rec.log_static(
            path,
            &LineStrips2D::update_fields()
                .with_colors([rgb(colour)])
                .with_radii([Radius::new_ui_points(1.5)])
                .with_draw_order(2.0f32),
        )?;
    }
    for (path, colour, label) in [
        (paths::TOP_ROBOT, ESTIMATE_RGB, "estimate"),
        (paths::TOP_GHOST, REFERENCE_RGB, "reference"),
    ] {
        rec.log_static(
            path,
            &Points2D::update_fields()
                .with_colors([rgb(colour)])
                .with_radii([Radius::new_ui_points(5.0)])
                .with_labels([label])
                .with_draw_order(4.0f32),
        )?;
    }
    rec.log_static(
        paths::COVARIANCE_2D,
        &LineStrips2D::update_fields()
            .with_colors([rgba(ESTIMATE_RGB, 220)])
            .with_radii([Radius::new_ui_points(1.0)])
            .with_draw_order(3.0f32),
    )?;

    let led_count = scene.leds.len();
    for (path, name, colour) in scalar_series(led_count) {
        rec.log_static(
            path,
            &SeriesLines::new()
                .with_names([name])
                .with_colors([rgb(colour)])
                .with_widths([1.5f32]),
        )?;
    }
    for (k, (_, name)) in HEALTH_EVENTS.iter().enumerate() {
        let hue = (k as f32 / HEALTH_EVENTS.len() as f32 * 360.0) as u16;
        rec.log_static(
            health_event_path(k),
            &SeriesPoints::new()
                .with_names([*name])
                .with_colors([hue_colour(hue)])
                .with_marker_sizes([3.0f32]),
        )?;
    }
    Ok(())
}

fn hue_colour(h: u16) -> Color {
    let h = f32::from(h % 360) / 60.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    Color::from_rgb((r * 230.0) as u8, (g * 230.0) as u8, (b * 230.0) as u8)
}

fn grid_bounds(extent: crate::blueprint::Extent) -> (f64, f64, f64, f64) {
    let f = |v: f64| (v * 2.0).floor() / 2.0;
    let c = |v: f64| (v * 2.0).ceil() / 2.0;
    (
        f(extent.min[0].min(0.0) - 0.5),
        c(extent.max[0].max(0.0) + 0.5),
        f(extent.min[1].min(0.0) - 0.5),
        c(extent.max[1].max(0.0) + 0.5),
    )
}

/// The 1σ and 2σ cones of each LED: the footprint on the receiver plane plus four generators.
fn cone_strips(leds: &[LedSpec], plane_z: f32) -> (Vec<Vec<[f32; 3]>>, Vec<Color>) {
    let mut strips = Vec::new();
    let mut colours = Vec::new();
    for (i, led) in leds.iter().enumerate() {
        for (k, alpha) in [(1.0f32, 200u8), (2.0, 110)] {
            let ring = cone_footprint(led, k, plane_z, 64, 6.0);
            for g in 0..4 {
                strips.push(vec![led.position_m, ring[g * 16]]);
                colours.push(rgba(LED_RGB[i % MAX_LEDS], alpha / 2));
            }
            strips.push(ring);
            colours.push(rgba(LED_RGB[i % MAX_LEDS], alpha));
        }
    }
    (strips, colours)
}

/// What one frame draws (shared by the columnar and the row loggers).
#[derive(Debug, Clone, Default)]
pub struct Derived {
    /// Estimated position (m) and orientation.
    pub estimate: Option<([f32; 3], [f32; 4])>,
    /// Reference position (m) and orientation.
    pub reference: Option<([f32; 3], [f32; 4])>,
    /// Trajectory segments since the previous frame (estimate, reference).
    pub est_segment: Option<[[f32; 3]; 2]>,
    /// Reference trajectory segment.
    pub ref_segment: Option<[[f32; 3]; 2]>,
    /// Covariance ellipse (world x, y at the estimate's z).
    pub covariance: Option<Vec<[f32; 3]>>,
    /// Rays LED → PD with their colours.
    pub rays: Vec<([[f32; 3]; 2], Color)>,
    /// Scalar values, indexed like [`scalar_series`].
    pub scalars: Vec<(usize, f64)>,
    /// Health event flags set in this frame, indexed like [`HEALTH_EVENTS`].
    pub events: Vec<usize>,
    /// A health transition to report in the text log (text, warning?).
    pub transition: Option<(String, bool)>,
}

/// State carried from frame to frame (previous positions and health).
#[derive(Debug, Clone, Default)]
pub struct DeriveState {
    prev_est: Option<[f32; 3]>,
    prev_ref: Option<[f32; 3]>,
    prev_health: Option<Health>,
}

fn f32x3(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

fn finite3(v: [f32; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Index of each named series in [`scalar_series`] (layout depends only on the LED count).
#[derive(Debug, Clone)]
pub struct SeriesIndex {
    led_count: usize,
}

impl SeriesIndex {
    /// Index for a beacon with `led_count` LEDs.
    pub fn new(led_count: usize) -> Self {
        SeriesIndex {
            led_count: led_count.min(MAX_LEDS),
        }
    }
    const X_EST: usize = 0;
    const X_REF: usize = 1;
    const Y_EST: usize = 2;
    const Y_REF: usize = 3;
    const H_EST: usize = 4;
    const H_REF: usize = 5;
    const E_X: usize = 6;
    const E_Y: usize = 7;
    const E_H: usize = 8;
    fn amplitude(&self, pd: usize, led: usize) -> usize {
        9 + pd * self.led_count + led
    }
    fn l(&self, pd: usize) -> usize {
        9 + PD_COUNT * self.led_count + pd
    }
    fn innovation(&self, pd: usize) -> usize {
        9 + PD_COUNT * self.led_count + PD_COUNT + pd
    }
    fn nis(&self) -> usize {
        9 + PD_COUNT * self.led_count + 2 * PD_COUNT
    }
    fn update_row(&self, k: usize) -> usize {
        self.nis() + 1 + k
    }
    fn cov_pos(&self) -> usize {
        self.nis() + 1 + crate::frame::UPDATE_ROWS
    }
    fn cov_heading(&self) -> usize {
        self.cov_pos() + 1
    }
}

/// What frame `f` draws, given the scene; updates `state`.
pub fn derive(
    scene: &Scene,
    f: &ReplayFrame,
    idx: &SeriesIndex,
    opts: LogOptions,
    state: &mut DeriveState,
) -> Derived {
    let mut d = Derived::default();
    let mut est_yaw = None;
    let mut ref_yaw = None;
    let mut est_pos = None;
    let mut ref_pos = None;

    if let Some(e) = f.estimate {
        let p = e.position_m;
        let q = e.q_wxyz.map(f64::from);
        // Before initialisation the estimate's pose is a placeholder: draw only its flags.
        let initialised = e.health.contains(Health::INITIALISED);
        if initialised && finite3(p) && q.iter().all(|x| x.is_finite()) {
            d.estimate = Some((p, e.q_wxyz));
            if let Some(prev) = state.prev_est {
                d.est_segment = Some([prev, p]);
            }
            state.prev_est = Some(p);
            est_pos = Some(p);
            let yaw = yaw_of(q);
            est_yaw = Some(yaw);
            d.scalars.push((SeriesIndex::X_EST, f64::from(p[0])));
            d.scalars.push((SeriesIndex::Y_EST, f64::from(p[1])));
            d.scalars.push((SeriesIndex::H_EST, yaw));
            let c = e.position_cov_m2.map(f64::from);
            if let Some((ra, rb, ang)) =
                ellipse_2x2(c[0], 0.5 * (c[1] + c[3]), c[4], COVARIANCE_SIGMA)
            {
                let pts = ellipse_points(f64::from(p[0]), f64::from(p[1]), ra, rb, ang, 48);
                d.covariance = Some(
                    pts.iter()
                        .map(|q| [q[0] as f32, q[1] as f32, p[2]])
                        .collect(),
                );
            }
            let trace = c[0] + c[4];
            if trace.is_finite() {
                d.scalars.push((idx.cov_pos(), trace));
            }
            if e.yaw_var_rad2.is_finite() {
                d.scalars
                    .push((idx.cov_heading(), f64::from(e.yaw_var_rad2)));
            }
            if opts.rays {
                for (i, led) in scene.leds.iter().enumerate().take(usize::from(f.led_count)) {
                    for (j, pd_body) in scene.photodiodes_body_m.iter().enumerate() {
                        let w = rotate(q, pd_body.map(f64::from));
                        let pd_world = [p[0] + w[0] as f32, p[1] + w[1] as f32, p[2] + w[2] as f32];
                        d.rays.push((
                            [led.position_m, pd_world],
                            amplitude_colour(f.amplitude_v[j][i]),
                        ));
                    }
                }
            }
        }
    }
    if let Some(r) = f.reference {
        let p = f32x3(r.position_m);
        if finite3(p) && r.q_wxyz.iter().all(|x| x.is_finite()) {
            let q = r.q_wxyz.map(|x| x as f32);
            d.reference = Some((p, q));
            if let Some(prev) = state.prev_ref {
                d.ref_segment = Some([prev, p]);
            }
            state.prev_ref = Some(p);
            ref_pos = Some(r.position_m);
            let yaw = yaw_of(r.q_wxyz);
            ref_yaw = Some(yaw);
            d.scalars.push((SeriesIndex::X_REF, r.position_m[0]));
            d.scalars.push((SeriesIndex::Y_REF, r.position_m[1]));
            d.scalars.push((SeriesIndex::H_REF, yaw));
        }
    }
    if let (Some(e), Some(r)) = (est_pos, ref_pos) {
        d.scalars.push((SeriesIndex::E_X, f64::from(e[0]) - r[0]));
        d.scalars.push((SeriesIndex::E_Y, f64::from(e[1]) - r[1]));
    }
    if let (Some(e), Some(r)) = (est_yaw, ref_yaw) {
        d.scalars.push((SeriesIndex::E_H, wrap_pi(e - r)));
    }
    let leds = usize::from(f.led_count).min(idx.led_count);
    for j in 0..PD_COUNT {
        for i in 0..leds {
            let v = f.amplitude_v[j][i];
            if v.is_finite() {
                d.scalars.push((idx.amplitude(j, i), f64::from(v)));
            }
        }
    }
    for (j, l) in f.log_ratio().iter().enumerate() {
        if let Some(l) = l {
            d.scalars.push((idx.l(j), f64::from(*l)));
        }
    }
    if let Some(inn) = f.innovation {
        for (j, v) in inn.iter().enumerate() {
            if v.is_finite() {
                d.scalars.push((idx.innovation(j), f64::from(*v)));
            }
        }
    }
    if let Some(nis) = f.nis.filter(|v| v.is_finite()) {
        d.scalars.push((idx.nis(), f64::from(nis)));
    }
    if let Some(rows) = f.update_rows {
        for (k, v) in rows.iter().enumerate() {
            if v.is_finite() {
                d.scalars.push((idx.update_row(k), f64::from(*v)));
            }
        }
    }
    if f.estimate.is_some() {
        let h = f.health();
        for (k, (flag, _)) in HEALTH_EVENTS.iter().enumerate() {
            if h.contains(*flag) {
                d.events.push(k);
            }
        }
        if state.prev_health != Some(h) {
            let warn = h.0 & !GOOD_STATES != 0 || !h.contains(Health::INITIALISED);
            d.transition = Some((health_text(h), warn));
            state.prev_health = Some(h);
        }
    }
    d
}

/// Extent of the positions in `frames` (estimate and reference), for framing the views.
pub fn extent_of(frames: &[ReplayFrame]) -> crate::blueprint::Extent {
    let mut min = [f64::INFINITY; 2];
    let mut max = [f64::NEG_INFINITY; 2];
    let mut add = |x: f64, y: f64| {
        if x.is_finite() && y.is_finite() && x.abs() < 100.0 && y.abs() < 100.0 {
            min = [min[0].min(x), min[1].min(y)];
            max = [max[0].max(x), max[1].max(y)];
        }
    };
    for f in frames {
        if let Some(e) = f.estimate {
            add(f64::from(e.position_m[0]), f64::from(e.position_m[1]));
        }
        if let Some(r) = f.reference {
            add(r.position_m[0], r.position_m[1]);
        }
    }
    if min[0].is_finite() {
        crate::blueprint::Extent { min, max }
    } else {
        crate::blueprint::Extent::default()
    }
}

/// Accumulates the columns of one entity: times plus per-row data.
#[derive(Debug, Default)]
struct Col<T> {
    t: Vec<f64>,
    rows: Vec<T>,
}

impl<T> Col<T> {
    fn push(&mut self, t: f64, v: T) {
        self.t.push(t);
        self.rows.push(v);
    }
}

fn time_col(t: &[f64]) -> TimeColumn {
    TimeColumn::new_duration_secs(TIMELINE, t.iter().copied())
}

/// Counts of what [`log_columns`] sent, per kind, for reports and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogStats {
    /// Frames logged.
    pub frames: usize,
    /// Scalar samples over all series.
    pub scalars: usize,
    /// Chunks sent.
    pub chunks: usize,
}

/// Logs `frames` columnar (`send_columns`), in chunks of [`CHUNK_ROWS`] rows per entity.
pub fn log_columns(
    rec: &RecordingStream,
    scene: &Scene,
    frames: &[ReplayFrame],
    opts: LogOptions,
) -> RecordingStreamResult<LogStats> {
    let mut stats = LogStats {
        frames: frames.len(),
        ..LogStats::default()
    };
    let idx = SeriesIndex::new(scene.leds.len());
    let series = scalar_series(scene.leds.len());
    let mut state = DeriveState::default();
    for batch in frames.chunks(CHUNK_ROWS) {
        let mut robot: Col<([f32; 3], [f32; 4])> = Col::default();
        let mut ghost: Col<([f32; 3], [f32; 4])> = Col::default();
        let mut seg_est: Col<[[f32; 3]; 2]> = Col::default();
        let mut seg_ref: Col<[[f32; 3]; 2]> = Col::default();
        let mut cov: Col<Vec<[f32; 3]>> = Col::default();
        let mut rays: Col<Vec<([[f32; 3]; 2], Color)>> = Col::default();
        let mut scalars: Vec<Col<f64>> = (0..series.len()).map(|_| Col::default()).collect();
        let mut events: Vec<Col<f64>> = (0..HEALTH_EVENTS.len()).map(|_| Col::default()).collect();
        let mut texts: Col<(String, bool)> = Col::default();
        for f in batch {
            let t = f.t_s;
            let d = derive(scene, f, &idx, opts, &mut state);
            if let Some(v) = d.estimate {
                robot.push(t, v);
            }
            if let Some(v) = d.reference {
                ghost.push(t, v);
            }
            if let Some(v) = d.est_segment {
                seg_est.push(t, v);
            }
            if let Some(v) = d.ref_segment {
                seg_ref.push(t, v);
            }
            if let Some(v) = d.covariance {
                cov.push(t, v);
            }
            if !d.rays.is_empty() {
                rays.push(t, d.rays);
            }
            for (i, v) in d.scalars {
                scalars[i].push(t, v);
            }
            for k in d.events {
                events[k].push(t, (k + 1) as f64);
            }
            if let Some(tr) = d.transition {
                texts.push(t, tr);
            }
        }
        for (path, col) in [(paths::ROBOT, &robot), (paths::GHOST, &ghost)] {
            if col.t.is_empty() {
                continue;
            }
            rec.send_columns(
                path,
                [time_col(&col.t)],
                Transform3D::update_fields()
                    .with_many_translation(col.rows.iter().map(|r| r.0))
                    .with_many_quaternion(col.rows.iter().map(|r| {
                        let [w, x, y, z] = r.1;
                        Quaternion::from_xyzw([x, y, z, w])
                    }))
                    .columns_of_unit_batches()?,
            )?;
            stats.chunks += 1;
            let top = if path == paths::ROBOT {
                paths::TOP_ROBOT
            } else {
                paths::TOP_GHOST
            };
            rec.send_columns(
                top,
                [time_col(&col.t)],
                Points2D::update_fields()
                    .with_positions(col.rows.iter().map(|r| [r.0[0], r.0[1]]))
                    .columns_of_unit_batches()?,
            )?;
            stats.chunks += 1;
        }
        for (p3, p2, col) in [
            (paths::TRAJ_EST_3D, paths::TRAJ_EST_2D, &seg_est),
            (paths::TRAJ_REF_3D, paths::TRAJ_REF_2D, &seg_ref),
        ] {
            if col.t.is_empty() {
                continue;
            }
            rec.send_columns(
                p3,
                [time_col(&col.t)],
                LineStrips3D::update_fields()
                    .with_strips(col.rows.iter().map(|s| s.to_vec()))
                    .columns_of_unit_batches()?,
            )?;
            rec.send_columns(
                p2,
                [time_col(&col.t)],
                LineStrips2D::update_fields()
                    .with_strips(
                        col.rows
                            .iter()
                            .map(|s| vec![[s[0][0], s[0][1]], [s[1][0], s[1][1]]]),
                    )
                    .columns_of_unit_batches()?,
            )?;
            stats.chunks += 2;
        }
        if !cov.t.is_empty() {
            rec.send_columns(
                paths::COVARIANCE_3D,
                [time_col(&cov.t)],
                LineStrips3D::update_fields()
                    .with_strips(cov.rows.iter().cloned())
                    .columns_of_unit_batches()?,
            )?;
            rec.send_columns(
                paths::COVARIANCE_2D,
                [time_col(&cov.t)],
                LineStrips2D::update_fields()
                    .with_strips(
                        cov.rows
                            .iter()
                            .map(|s| s.iter().map(|p| [p[0], p[1]]).collect::<Vec<_>>()),
                    )
                    .columns_of_unit_batches()?,
            )?;
            stats.chunks += 2;
        }
        if !rays.t.is_empty() {
            let lengths: Vec<usize> = rays.rows.iter().map(Vec::len).collect();
            rec.send_columns(
                paths::RAYS,
                [time_col(&rays.t)],
                LineStrips3D::update_fields()
                    .with_strips(rays.rows.iter().flatten().map(|(s, _)| s.to_vec()))
                    .with_colors(rays.rows.iter().flatten().map(|(_, c)| *c))
                    .columns(lengths)?,
            )?;
            stats.chunks += 1;
        }
        for (i, col) in scalars.iter().enumerate() {
            if col.t.is_empty() {
                continue;
            }
            stats.scalars += col.t.len();
            rec.send_columns(
                series[i].0.as_str(),
                [time_col(&col.t)],
                Scalars::new(col.rows.iter().copied()).columns_of_unit_batches()?,
            )?;
            stats.chunks += 1;
        }
        for (k, col) in events.iter().enumerate() {
            if col.t.is_empty() {
                continue;
            }
            rec.send_columns(
                health_event_path(k),
                [time_col(&col.t)],
                Scalars::new(col.rows.iter().copied()).columns_of_unit_batches()?,
            )?;
            stats.chunks += 1;
        }
        if !texts.t.is_empty() {
            rec.send_columns(
                paths::EVENTS,
                [time_col(&texts.t)],
                TextLog::update_fields()
                    .with_many_text(texts.rows.iter().map(|(s, _)| s.clone()))
                    .with_many_level(texts.rows.iter().map(|(_, w)| {
                        if *w {
                            TextLogLevel::WARN
                        } else {
                            TextLogLevel::INFO
                        }
                    }))
                    .columns_of_unit_batches()?,
            )?;
            stats.chunks += 1;
        }
    }
    Ok(stats)
}

/// Row-by-row logger: one `log` call per entity and frame (live streaming; benchmark baseline).
#[derive(Debug)]
pub struct RowLogger {
    scene: Scene,
    idx: SeriesIndex,
    series: Vec<(String, String, [u8; 3])>,
    opts: LogOptions,
    state: DeriveState,
}

impl RowLogger {
    /// Logger for `scene` (call [`log_static`] once before the first frame).
    pub fn new(scene: Scene, opts: LogOptions) -> Self {
        let n = scene.leds.len();
        RowLogger {
            scene,
            idx: SeriesIndex::new(n),
            series: scalar_series(n),
            opts,
            state: DeriveState::default(),
        }
    }

    /// Logs one frame at its time.
    pub fn log(&mut self, rec: &RecordingStream, f: &ReplayFrame) -> RecordingStreamResult<()> {
        let d = derive(&self.scene, f, &self.idx, self.opts, &mut self.state);
        rec.set_duration_secs(TIMELINE, f.t_s);
        if let Some((p, [w, x, y, z])) = d.estimate {
            rec.log(
                paths::ROBOT,
                &Transform3D::from_translation(p)
                    .with_quaternion(Quaternion::from_xyzw([x, y, z, w])),
            )?;
            rec.log(
                paths::TOP_ROBOT,
                &Points2D::update_fields().with_positions([[p[0], p[1]]]),
            )?;
        }
        if let Some((p, [w, x, y, z])) = d.reference {
            rec.log(
                paths::GHOST,
                &Transform3D::from_translation(p)
                    .with_quaternion(Quaternion::from_xyzw([x, y, z, w])),
            )?;
            rec.log(
                paths::TOP_GHOST,
                &Points2D::update_fields().with_positions([[p[0], p[1]]]),
            )?;
        }
        for (p3, p2, seg) in [
            (paths::TRAJ_EST_3D, paths::TRAJ_EST_2D, d.est_segment),
            (paths::TRAJ_REF_3D, paths::TRAJ_REF_2D, d.ref_segment),
        ] {
            if let Some(s) = seg {
                rec.log(p3, &LineStrips3D::update_fields().with_strips([s.to_vec()]))?;
                rec.log(
                    p2,
                    &LineStrips2D::update_fields()
                        .with_strips([vec![[s[0][0], s[0][1]], [s[1][0], s[1][1]]]]),
                )?;
            }
        }
        if let Some(c) = d.covariance {
            let c2: Vec<[f32; 2]> = c.iter().map(|p| [p[0], p[1]]).collect();
            rec.log(
                paths::COVARIANCE_3D,
                &LineStrips3D::update_fields().with_strips([c]),
            )?;
            rec.log(
                paths::COVARIANCE_2D,
                &LineStrips2D::update_fields().with_strips([c2]),
            )?;
        }
        if !d.rays.is_empty() {
            rec.log(
                paths::RAYS,
                &LineStrips3D::update_fields()
                    .with_strips(d.rays.iter().map(|(s, _)| s.to_vec()))
                    .with_colors(d.rays.iter().map(|(_, c)| *c)),
            )?;
        }
        for (i, v) in d.scalars {
            rec.log(self.series[i].0.as_str(), &Scalars::single(v))?;
        }
        for k in d.events {
            rec.log(health_event_path(k), &Scalars::single((k + 1) as f64))?;
        }
        if let Some((text, warn)) = d.transition {
            rec.log(
                paths::EVENTS,
                &TextLog::new(text).with_level(if warn {
                    TextLogLevel::WARN
                } else {
                    TextLogLevel::INFO
                }),
            )?;
        }
        Ok(())
    }
}
