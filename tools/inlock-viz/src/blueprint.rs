//! The default viewer layout, sent as a blueprint: the 3D scene and the top view on the left, a
//! grid of time-series plots on the right.
//!
//! Rerun 0.36's Rust blueprint API (`rerun::blueprint`) has no way to set view properties (eye,
//! visual bounds) or per-entity visible time ranges, which the growing trajectories need. So
//! this module logs the blueprint archetypes itself into a blueprint store, the way the SDKs do:
//! `viewport` → `container/<id>` → `view/<id>` (+ `view/<id>/<Property>` and
//! `view/<id>/ViewContents/overrides/<entity>/visualizers`). Ids are derived from names so the
//! same recording always produces the same blueprint.

use crate::paths;
use rerun::external::re_log_types::{BlueprintActivationCommand, LogMsg, RecordingId};
use rerun::external::re_sdk_types::blueprint::archetypes::{
    ContainerBlueprint, EyeControls3D, PanelBlueprint, TimePanelBlueprint, ViewBlueprint,
    ViewContents, ViewportBlueprint, VisibleTimeRanges, VisualBounds2D,
};
use rerun::external::re_sdk_types::blueprint::components::{
    AutoLayout, AutoViews, ColumnShare, ContainerKind, Eye3DKind, GridColumns, IncludedContent,
    PanelState, PlayState, QueryExpression, RootContainer, RowShare, ViewClass,
    VisualBounds2D as VisualBounds2DRange,
};
use rerun::external::re_sdk_types::datatypes::{
    Bool, Float32, Range1D, Range2D, TimeInt, TimeRange, TimeRangeBoundary, UInt32,
    VisibleTimeRange,
};
use rerun::{RecordingStream, RecordingStreamBuilder, RecordingStreamResult};

/// The timeline every InLock entity is logged on (seconds since the start of the recording).
pub const TIMELINE: &str = "time";

/// Deterministic UUID-shaped id from a name (FNV-1a, version-4 and variant bits set so the
/// viewer parses it like any other UUID).
fn id_of(name: &str) -> [u8; 16] {
    let mut h1: u64 = 0xcbf2_9ce4_8422_2325;
    let mut h2: u64 = 0x8422_2325_cbf2_9ce4;
    for b in name.bytes() {
        h1 = (h1 ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        h2 = (h2 ^ u64::from(b))
            .wrapping_mul(0x0000_0100_0000_01b3)
            .rotate_left(5);
    }
    let mut out = [0u8; 16];
    out[..8].copy_from_slice(&h1.to_be_bytes());
    out[8..].copy_from_slice(&h2.to_be_bytes());
    out[6] = (out[6] & 0x0f) | 0x40;
    out[8] = (out[8] & 0x3f) | 0x80;
    out
}

fn uuid_string(id: &[u8; 16]) -> String {
    let hex: String = id.iter().map(|b| format!("{b:02x}")).collect();
    format!(
        "{}-{}-{}-{}-{}",
        &hex[0..8],
        &hex[8..12],
        &hex[12..16],
        &hex[16..20],
        &hex[20..32]
    )
}

/// The kinds of view the layout uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewKind {
    /// 3D spatial view.
    Spatial3D,
    /// 2D spatial view.
    Spatial2D,
    /// Time-series plot.
    TimeSeries,
}

impl ViewKind {
    fn class(self) -> &'static str {
        match self {
            ViewKind::Spatial3D => "3D",
            ViewKind::Spatial2D => "2D",
            ViewKind::TimeSeries => "TimeSeries",
        }
    }
}

/// One view of the layout.
#[derive(Debug, Clone)]
pub struct ViewSpec {
    /// Shown as the view's title.
    pub name: String,
    /// View class.
    pub kind: ViewKind,
    /// Space origin (entity path).
    pub origin: String,
    /// Entities whose visible time range is "everything up to the time cursor" (trajectories).
    pub accumulate: Vec<String>,
    /// 3D: eye position and look target (world, m).
    pub eye: Option<([f32; 3], [f32; 3])>,
    /// 2D: visual bounds `[[x_min, x_max], [y_min, y_max]]` in the view's coordinates.
    pub bounds: Option<[[f64; 2]; 2]>,
}

impl ViewSpec {
    fn new(name: &str, kind: ViewKind, origin: &str) -> Self {
        ViewSpec {
            name: name.into(),
            kind,
            origin: origin.into(),
            accumulate: Vec::new(),
            eye: None,
            bounds: None,
        }
    }
    fn id(&self) -> [u8; 16] {
        id_of(&format!("view:{}:{}", self.name, self.origin))
    }
    fn path(&self) -> String {
        format!("view/{}", uuid_string(&self.id()))
    }
}

/// Extent of the driven area (world x–y, m), used to frame the views.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extent {
    /// Minimum x, y (m).
    pub min: [f64; 2],
    /// Maximum x, y (m).
    pub max: [f64; 2],
}

impl Default for Extent {
    fn default() -> Self {
        Extent {
            min: [-1.0, -1.0],
            max: [1.0, 1.0],
        }
    }
}

/// The time-series plots: (title, origin).
pub const SERIES_VIEWS: &[(&str, &str)] = &[
    ("x (m): estimate vs reference", paths::SERIES_X),
    ("y (m): estimate vs reference", paths::SERIES_Y),
    (
        "heading (rad): estimate vs reference",
        paths::SERIES_HEADING,
    ),
    ("errors (m, rad)", paths::SERIES_ERROR),
    ("amplitudes (V)", paths::SERIES_AMPLITUDE),
    ("l = ln(V2/V1) per photodiode", paths::SERIES_L),
    ("model innovation ln(V/V_model)", paths::SERIES_INNOVATION),
    (
        "filter update: NIS, row innovations ν/√S",
        paths::SERIES_UPDATE,
    ),
    ("covariance trace (m², rad²)", paths::SERIES_COVARIANCE),
    ("health flags (events)", paths::SERIES_HEALTH),
];

/// The default layout's views, framed on `extent` with the receiver at `receiver_z_m`.
pub fn default_views(extent: Extent, receiver_z_m: f32) -> (ViewSpec, ViewSpec, Vec<ViewSpec>) {
    let mut scene = ViewSpec::new("Scene (world, z up)", ViewKind::Spatial3D, paths::WORLD);
    scene.accumulate = vec![paths::TRAJ_EST_3D.into(), paths::TRAJ_REF_3D.into()];
    let cx = 0.5 * (extent.min[0] + extent.max[0]) as f32;
    let cy = 0.5 * (extent.min[1] + extent.max[1]) as f32;
    let span = ((extent.max[0] - extent.min[0]).max(extent.max[1] - extent.min[1]) as f32).max(1.0);
    let depth = -receiver_z_m.min(-0.5);
    // From the front-right, slightly above the beacon, so cones, beacon and floor all show.
    scene.eye = Some((
        [
            cx + 0.9 * span + 0.6 * depth,
            cy - 1.1 * span - 0.9 * depth,
            0.25 * depth,
        ],
        [cx, cy, 0.55 * receiver_z_m],
    ));

    let mut top = ViewSpec::new("Top view (x right, y up)", ViewKind::Spatial2D, paths::TOP);
    top.accumulate = vec![paths::TRAJ_EST_2D.into(), paths::TRAJ_REF_2D.into()];
    let margin = 0.15 * span as f64 + 0.2;
    // The map entity flips y (scale y = -1), so view y = -world y.
    top.bounds = Some([
        [extent.min[0] - margin, extent.max[0] + margin],
        [-extent.max[1] - margin, -extent.min[1] + margin],
    ]);

    let series = SERIES_VIEWS
        .iter()
        .map(|(name, origin)| ViewSpec::new(name, ViewKind::TimeSeries, origin))
        .collect();
    (scene, top, series)
}

fn log_view(bp: &RecordingStream, view: &ViewSpec) -> RecordingStreamResult<()> {
    let path = view.path();
    bp.log(
        format!("{path}/ViewContents"),
        &ViewContents::new([QueryExpression("$origin/**".into())]),
    )?;
    bp.log(
        path.as_str(),
        &ViewBlueprint::new(ViewClass(view.kind.class().into()))
            .with_display_name(view.name.as_str())
            .with_space_origin(view.origin.as_str()),
    )?;
    if let Some((eye, target)) = view.eye {
        bp.log(
            format!("{path}/EyeControls3D"),
            &EyeControls3D::new()
                .with_kind(Eye3DKind::Orbital)
                .with_position(eye)
                .with_look_target(target)
                .with_eye_up([0.0, 0.0, 1.0]),
        )?;
    }
    if let Some([[x0, x1], [y0, y1]]) = view.bounds {
        bp.log(
            format!("{path}/VisualBounds2D"),
            &VisualBounds2D::new(VisualBounds2DRange(Range2D {
                x_range: Range1D([x0, x1]),
                y_range: Range1D([y0, y1]),
            })),
        )?;
    }
    let up_to_cursor = VisibleTimeRanges::new([VisibleTimeRange {
        timeline: TIMELINE.into(),
        range: TimeRange {
            start: TimeRangeBoundary::Infinite,
            end: TimeRangeBoundary::CursorRelative(TimeInt(0)),
        },
    }]);
    for entity in &view.accumulate {
        let entity = entity.trim_start_matches('/');
        bp.log(
            format!("{path}/ViewContents/overrides/{entity}/visualizers"),
            &up_to_cursor,
        )?;
    }
    Ok(())
}

fn log_container(
    bp: &RecordingStream,
    name: &str,
    kind: ContainerKind,
    children: &[String],
    shares: &[f32],
    grid_columns: Option<u32>,
) -> RecordingStreamResult<String> {
    let path = format!(
        "container/{}",
        uuid_string(&id_of(&format!("container:{name}")))
    );
    let mut arch = ContainerBlueprint::new(kind)
        .with_display_name(name)
        .with_contents(children.iter().map(|c| IncludedContent(c.as_str().into())));
    match kind {
        ContainerKind::Horizontal => {
            arch = arch.with_col_shares(shares.iter().map(|&s| ColumnShare(Float32(s))));
        }
        ContainerKind::Vertical => {
            arch = arch.with_row_shares(shares.iter().map(|&s| RowShare(Float32(s))));
        }
        _ => {}
    }
    if let Some(n) = grid_columns {
        arch = arch.with_grid_columns(GridColumns(UInt32(n)));
    }
    bp.log(path.as_str(), &arch)?;
    Ok(path)
}

/// The blueprint messages of the default layout for application `app_id`.
pub fn default_blueprint(
    app_id: &'static str,
    extent: Extent,
    receiver_z_m: f32,
) -> RecordingStreamResult<Vec<LogMsg>> {
    let (bp, storage) = RecordingStreamBuilder::new(app_id)
        .recording_id(RecordingId::from(format!("inlock-blueprint-{app_id}")))
        .blueprint()
        .memory()?;
    bp.set_time_sequence("blueprint", 0);

    let (scene, top, series) = default_views(extent, receiver_z_m);
    for v in std::iter::once(&scene)
        .chain(std::iter::once(&top))
        .chain(&series)
    {
        log_view(&bp, v)?;
    }
    let left = log_container(
        &bp,
        "scene",
        ContainerKind::Vertical,
        &[scene.path(), top.path()],
        &[3.0, 2.0],
        None,
    )?;
    let grid = log_container(
        &bp,
        "time series",
        ContainerKind::Grid,
        &series.iter().map(ViewSpec::path).collect::<Vec<_>>(),
        &[],
        Some(3),
    )?;
    let root = log_container(
        &bp,
        "root",
        ContainerKind::Horizontal,
        &[left, grid],
        &[1.0, 1.4],
        None,
    )?;
    let root_id = id_of("container:root");
    bp.log(
        "viewport",
        &ViewportBlueprint::new()
            .with_root_container(RootContainer(root_id.into()))
            .with_auto_layout(AutoLayout(Bool(false)))
            .with_auto_views(AutoViews(Bool(false))),
    )?;
    debug_assert_eq!(root, format!("container/{}", uuid_string(&root_id)));
    bp.log(
        "blueprint_panel",
        &PanelBlueprint::new().with_state(PanelState::Collapsed),
    )?;
    bp.log(
        "selection_panel",
        &PanelBlueprint::new().with_state(PanelState::Collapsed),
    )?;
    bp.log(
        "time_panel",
        &TimePanelBlueprint::new()
            .with_state(PanelState::Collapsed)
            .with_timeline(TIMELINE)
            .with_play_state(PlayState::Following),
    )?;
    // `take` flushes the blueprint stream's batcher first.
    Ok(storage.take())
}

/// Sends the default blueprint on `rec`, activated and made the default for the application.
pub fn send_default_blueprint(
    rec: &RecordingStream,
    app_id: &'static str,
    extent: Extent,
    receiver_z_m: f32,
) -> RecordingStreamResult<()> {
    let msgs = default_blueprint(app_id, extent, receiver_z_m)?;
    let Some(blueprint_id) = msgs.first().map(|m| m.store_id().clone()) else {
        return Ok(());
    };
    rec.send_blueprint(
        msgs,
        BlueprintActivationCommand {
            blueprint_id,
            make_active: true,
            make_default: true,
        },
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_uuid_shaped_and_distinct() {
        let a = uuid_string(&id_of("view:a"));
        let b = uuid_string(&id_of("view:b"));
        assert_ne!(a, b);
        assert_eq!(a.len(), 36);
        assert_eq!(a.as_bytes()[14], b'4', "version 4 nibble in {a}");
        assert_eq!(a, uuid_string(&id_of("view:a")), "deterministic");
    }

    #[test]
    fn every_series_view_has_a_distinct_path() {
        let (scene, top, series) = default_views(Extent::default(), -2.0);
        let mut paths: Vec<String> = series.iter().map(ViewSpec::path).collect();
        paths.push(scene.path());
        paths.push(top.path());
        let n = paths.len();
        paths.sort();
        paths.dedup();
        assert_eq!(paths.len(), n);
        assert_eq!(n, SERIES_VIEWS.len() + 2);
    }
}
