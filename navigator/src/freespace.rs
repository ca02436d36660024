//! Free-space perception and the superpixel free-direction planner.
//!
//! The sweeping paper picks, every frame, the SLIC superpixel of the depth
//! map with the largest mean depth and heads for it. A real robot needs more
//! than that, and this module adds it:
//! - **Height bands.** Every depth pixel is back-projected with the camera
//!   mount into the robot frame: points on the floor are free, points between
//!   the floor tolerance and the robot's height (plus a margin) are
//!   obstacles, points above the robot are ignored (a table top the robot
//!   fits under, the ceiling). Flat litter lies below the floor tolerance,
//!   so the robot drives over it; litter that stands taller (a crumpled
//!   paper ball) does too where the litter detector has boxed it, when
//!   `litter_max_height_m` is set (opt-in).
//! - **The robot's width.** A direction is only as free as the corridor the
//!   body sweeps along it: the free distance of heading `theta` is the
//!   along-track distance to the first obstacle point within the body radius
//!   plus a margin of the ray. A far wall seen *above* a near box gets the
//!   box's distance, not the wall's.
//! - **Memory.** The camera cannot see the floor right in front of the
//!   bumper, so obstacle points are kept in the odometry frame for a while and
//!   cleared when the camera sees through their cell again.
//! - **Score.** A superpixel scores `min(mean depth, corridor free distance
//!   along its centroid bearing)`, times a novelty factor supplied by the
//!   caller (exploration coverage); the best one gives the heading.

use std::collections::BTreeMap;

use glam::Vec2;
use serde::{Deserialize, Serialize};

use crate::geometry::{CameraIntrinsics, CameraModel, Pose2};
use crate::image::DepthImage;
use crate::perception::{BoundingBox, SegClass, SegMask};
use crate::slic::Superpixels;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FreeSpaceConfig {
    /// Points lower than this above the floor are floor (litter included).
    pub floor_tolerance_m: f32,
    /// Points higher than this are above the robot and ignored.
    pub obstacle_max_height_m: f32,
    /// Smallest pixel stride when back-projecting depth (the stride also
    /// grows with the image so that about 80 columns are sampled).
    pub sample_step_px: u32,
    /// Depth beyond this is not used for obstacles.
    pub max_range_m: f32,
    /// Extra corridor half-width beyond the body radius.
    pub clearance_margin_m: f32,
    /// Obstacle memory: cell size, lifetime and radius kept around the robot.
    pub cell_m: f32,
    pub memory_secs: f64,
    pub memory_radius_m: f32,
    /// The memory's lifetime (`memory_secs`) counts only the time the robot
    /// moves (its odometry pose changes between frames): a cell beside or
    /// behind a robot that stands still, where the camera cannot look, is
    /// kept however long it waits. Forgetting stands in for odometry drift,
    /// which grows only while the robot moves, and for things that have
    /// moved away, which a camera that looks there sees through anyway.
    /// Without it, a chair beside a robot held for half a minute by what it
    /// sees ahead is forgotten all at once, and the robot's next turn meets
    /// its legs. False by default (the lifetime is wall-clock time); the
    /// simulator turns it on for learned sweeps
    /// (docs/decisions/0012-obstacle-memory-rules-for-learned-sweeps.md).
    pub memory_pauses_while_still: bool,
    /// How long a cell holding a detected obstacle's foot (`update_with`'s
    /// `detected`) is kept even when the depth map seems to see through it:
    /// monocular depth misses thin chair legs, so it must not erase what the
    /// detector found. 0 treats detections like depth points.
    pub detection_memory_secs: f64,
    /// A remembered foot of a solid-based object (see
    /// [`FreeSpacePlanner::set_solid_feet`]: a dustbin, a plant pot) gives
    /// way to a nearer view of it: it is forgotten when this frame's solid
    /// feet put the object's foot on the same bearing more than a cell
    /// farther, seen from nearer than the old foot was, and the segmentation
    /// sees floor where the old foot stood. A box's bottom edge lies on the
    /// object's nearest point only roughly (a learned box's edge sits a few
    /// pixels low, a round base rises towards the box's sides), and the
    /// error in metres grows with the square of the range: a foot placed
    /// 10 cm in front of a plant pot from a metre away would otherwise close
    /// the gap to litter beside it for `detection_memory_secs`. Feet of
    /// furniture are never replaced: a chair's box seen from nearby may lose
    /// its legs (they leave the image, or the box shrinks to the seat) and
    /// put its feet behind them, and the segmentation does not see thin legs
    /// to object. Needs the segmentation; false (the default) keeps every
    /// foot for its whole memory.
    pub nearer_view_replaces_feet: bool,
    /// A floor obstacle's box (furniture, a dustbin, a plant pot) that
    /// reaches the image's bottom edge hides where the object stands: it
    /// stands somewhere between the nearest floor the camera sees and the
    /// body, in the band below the view. Its feet then run along each
    /// sampled column's ground ray from that nearest floor point back to
    /// the body (a point every 2.5 cm, the last one a cell outside it)
    /// instead of lying only at the bottom row's floor. Without it the
    /// object is believed as far as the nearest visible floor (0.52 m from
    /// the TurtleBot2's centre, 0.35 m beyond its bumper), and a box corner
    /// left in that band as the
    /// robot turns away is driven into. Those band points (see
    /// [`FreeSpacePlanner::set_hidden_feet`]) are kept only in cells where
    /// the segmentation has not labelled floor within `memory_secs`: the
    /// world holds still, so floor seen there from farther back (the way to
    /// litter beside the object) stays open; without a segmentation every
    /// band point is kept. False by default.
    pub cut_off_feet_reach_the_body: bool,
    /// A column whose bottom pixel the segmentation calls wall (not inside a
    /// litter box) shows a wall nearer than the nearest floor the camera
    /// sees: its base lies in the band below the view, between that floor
    /// and the body. (Litter the detector lost at the bottom edge, and
    /// furniture, are "other": the rule leaves them to their own.) Without this the
    /// column gives one point, at that nearest floor (0.52 m from the
    /// TurtleBot2's centre, 0.35 m beyond its bumper), and a wall's end seen
    /// edge-on in a doorway, a few centimetres beyond the bumper, is
    /// believed that far and driven into as the robot turns past it. With
    /// it the column's points run along its ground ray from that floor
    /// back to the body (see [`FreeSpacePlanner::set_covered_bases`]), as
    /// `cut_off_feet_reach_the_body` does for boxes. They are kept only in
    /// cells where the segmentation has not labelled floor within
    /// `memory_secs`, in the cell and on its four sides (floor seen there
    /// from farther back, the way the robot came, stays open; a wall's end
    /// seen from the side shares its cell with the floor beside it, not
    /// with floor all round), then like detected feet, for
    /// `detection_memory_secs`, and below the view until the memory forgets
    /// them. Needs the segmentation. False by default.
    pub covered_columns_reach_the_body: bool,
    /// A remembered cell where the segmented floor ended inside a detected
    /// floor obstacle's box (see [`FreeSpacePlanner::set_boxed_bases`]: a
    /// chair leg's foot, seen by both the segmentation and the detector) is
    /// cleared only when the segmentation sees floor throughout the cell's
    /// projection just above the floor, or after `memory_secs`, not when the
    /// depth map sees past it. Monocular depth misses thin chair legs that
    /// the segmentation sees, and a leg whose cell the depth map has cleared
    /// is driven into once it is in the band below the view (the
    /// TurtleBot2's camera sees the floor from 0.52 m). False by default.
    pub boxed_bases_clear_only_on_floor: bool,
    /// A floor obstacle's box (furniture, a dustbin, a plant pot) whose
    /// bottom edge the segmentation sees as floor in every column, which
    /// otherwise gives no feet (a doorway taken for furniture stands on
    /// nothing), gives its bottom edge's feet as plain obstacle points:
    /// they block while the box is detected and are cleared like depth
    /// points once it is not. Light metal chair legs on a light floor are
    /// seen by neither the segmentation nor monocular depth, only by the
    /// detector; on the shipped worlds' frames (`unseen_worlds`) every such
    /// box at the detector's threshold overlaps a real floor obstacle, on
    /// `train_v3`'s test split 84 % (87 % of the boxes that stand on
    /// something). Needs the segmentation. False by default; the simulator
    /// turns it on for learned sweeps
    /// (docs/decisions/0011-retrace-tight-spots-and-baseless-boxes.md).
    pub baseless_boxes_block: bool,
    /// A remembered cell is not seen through where the segmentation calls a
    /// pixel of its projection neither floor nor wall (something standing
    /// there, a chair leg the depth map misses), whatever the depth map says.
    /// False by default.
    pub segmented_objects_keep_cells: bool,
    /// A remembered cell is cleared by what the camera sees at its base: it
    /// is kept while its base (its projection just above the floor) lies
    /// below the image, whatever the depth map sees past its upper part, and
    /// its base's depth samples see past it where they land on the floor
    /// beyond its point. Without it the floor just behind a cell is within
    /// the see-through margin, so cells are cleared almost only in the band
    /// below the view, where a thin leg or a wall's end the depth map misses
    /// is then driven into. False by default.
    pub band_keeps_cells: bool,
    /// A remembered cell is judged seen through by the depth this frame's
    /// own obstacle points believe, not by the raw depth map: a sample the
    /// segmentation calls floor, within the floor that runs up its column
    /// from the image bottom, sees past the cell when its ray meets the
    /// floor plane beyond the cell's point (the frame draws no obstacle on
    /// segmented floor, whatever the depth map says), and, with
    /// `wall_base_bound`, a sample it calls wall lies no nearer than that
    /// floor's end. Without it a cell that monocular depth once read
    /// short stays while the same depth map, read short again, keeps it,
    /// though every frame since has shown floor there: such cells, left
    /// 0.5-0.6 m ahead, block every heading of a robot facing open floor.
    /// Only cells that depth or the segmentation put there are judged so; a
    /// detector's feet stand where the segmentation may see floor (a
    /// baseless chair box's light legs) and keep the depth map's judgement.
    /// Needs the segmentation. False by default; the simulator turns it on
    /// for learned sweeps, with `memory_pauses_while_still`, whose kept
    /// memory guards the nearer courses it opens
    /// (docs/decisions/0012-obstacle-memory-rules-for-learned-sweeps.md).
    pub clearing_trusts_segmentation: bool,
    /// Superpixels smaller than this share of the image are not candidates.
    pub min_superpixel_share: f32,
    /// With a wall/floor segmentation, a pixel segmented as wall is placed
    /// no nearer than where the floor below it ends (see `update_with`):
    /// walls stand on the floor, and monocular depth reads them short.
    pub wall_base_bound: bool,
    /// Depth inside a detected litter item's box (see
    /// [`FreeSpacePlanner::set_litter_boxes`]) lower than this above the
    /// floor is the litter, not an obstacle: a crumpled paper ball stands
    /// 6.4 cm tall, above `floor_tolerance_m`, and would otherwise block
    /// the way to itself and to litter behind it. A remembered cell whose
    /// view lands on such litter counts as seen through. What stands taller
    /// inside a litter box (a chair leg taken for litter) still blocks above
    /// this height. Set it no higher than what the robot can drive over. 0
    /// (the default) treats litter like anything else.
    pub litter_max_height_m: f32,
}

impl Default for FreeSpaceConfig {
    fn default() -> Self {
        Self {
            floor_tolerance_m: 0.04,
            obstacle_max_height_m: 0.5,
            sample_step_px: 2,
            max_range_m: 5.0,
            clearance_margin_m: 0.04,
            cell_m: 0.05,
            memory_secs: 30.0,
            memory_radius_m: 3.0,
            memory_pauses_while_still: false,
            detection_memory_secs: 10.0,
            nearer_view_replaces_feet: false,
            cut_off_feet_reach_the_body: false,
            covered_columns_reach_the_body: false,
            boxed_bases_clear_only_on_floor: false,
            baseless_boxes_block: false,
            segmented_objects_keep_cells: false,
            band_keeps_cells: false,
            clearing_trusts_segmentation: false,
            min_superpixel_share: 0.002,
            wall_base_bound: true,
            litter_max_height_m: 0.0,
        }
    }
}

/// The top row of the floor that runs up column `u` of a `w x h` mask from
/// its bottom row (`h` when the bottom pixel is not floor). The run goes on
/// past something small lying on the floor (litter, a mislabelled blip): it
/// ends at a non-floor pixel only where at most a third of the `h / 12` rows
/// above it are floor, as at the base of a wall.
pub(crate) fn floor_run_top(px: &[SegClass], w: u32, h: u32, u: u32) -> u32 {
    let floor = |v: i64| px[v as usize * w as usize + u as usize] == SegClass::Floor;
    let rise = i64::from((h / 12).max(3));
    let mut top = i64::from(h);
    let mut v = i64::from(h) - 1;
    while v >= 0 {
        if floor(v) {
            top = v;
            v -= 1;
            continue;
        }
        let above = (v - rise + 1).max(0);
        let floor_above = (above..=v).filter(|&y| floor(y)).count() as i64;
        if floor_above * 3 <= v - above + 1 {
            break;
        }
        v -= 1;
    }
    top as u32
}

/// How far a point `p_robot` the segmentation calls wall must move out
/// along its ray from the eye (`eye_robot`) to lie no nearer than its
/// column's wall base, `base_m` horizontally from the eye: the factor that
/// scales its depth, or `None` when it already lies there (or the column
/// has no base, `base_m` 0). Walls stand on the floor and do not overhang
/// it (`FreeSpaceConfig::wall_base_bound`).
fn wall_base_factor(base_m: f32, p_robot: glam::Vec3, eye_robot: glam::Vec3A) -> Option<f32> {
    let across_m = (p_robot - glam::Vec3::from(eye_robot)).truncate().length();
    (base_m > 0.0 && across_m > 0.0 && across_m < base_m).then(|| base_m / across_m)
}

/// Whether pixel coordinates `(u, v)` lie inside any of `boxes` or within
/// 2 px of one (a box hugs its item; depth at its rim is the item's too).
fn in_boxes(boxes: &[BoundingBox], u: f32, v: f32) -> bool {
    const RIM_PX: f32 = 2.0;
    boxes
        .iter()
        .any(|b| u >= b.x_min - RIM_PX && u <= b.x_max + RIM_PX && v >= b.y_min - RIM_PX && v <= b.y_max + RIM_PX)
}

/// Where a remembered cell's point, raised to a height, falls in the image:
/// the square two cells wide around its projection, sampled 5 x 5 when the
/// memory decides whether the camera sees past the cell.
struct CellView {
    u0: f32,
    v0: f32,
    side_px: f32,
    /// Depth of the point along the optical axis.
    depth_m: f32,
}

impl CellView {
    /// `None` when the point is behind the camera.
    fn of(
        camera_from_robot: &glam::Affine3A,
        k: &CameraIntrinsics,
        cell_m: f32,
        point_in_robot: glam::Vec3,
    ) -> Option<Self> {
        let in_camera = camera_from_robot.transform_point3(point_in_robot);
        let px = k.project(in_camera)?;
        let half_px = (k.fx_px * cell_m / in_camera.z.max(0.05)).max(1.0);
        Some(Self {
            u0: px.x - half_px,
            v0: px.y - half_px,
            side_px: 2.0 * half_px,
            depth_m: in_camera.z,
        })
    }

    /// Whether the square lies wholly inside a `width_px x height_px` image.
    fn inside(&self, width_px: u32, height_px: u32) -> bool {
        self.u0 >= 0.0
            && self.v0 >= 0.0
            && self.u0 + self.side_px < width_px as f32
            && self.v0 + self.side_px < height_px as f32
    }

    /// Whether the square reaches below the image's bottom row.
    fn below(&self, height_px: u32) -> bool {
        self.v0 + self.side_px >= height_px as f32
    }

    fn samples(&self) -> impl Iterator<Item = (f32, f32)> + '_ {
        (0..5).flat_map(move |a| {
            (0..5).map(move |b| {
                (
                    self.u0 + self.side_px * a as f32 / 4.0,
                    self.v0 + self.side_px * b as f32 / 4.0,
                )
            })
        })
    }
}

/// Obstacle cells in the odometry frame: for each, the exact obstacle point
/// last seen in it (so corridor checks carry no quantisation error), when,
/// and whether that frame's segmentation saw an object's base in it.
#[derive(Clone, Debug, Default)]
pub struct ObstacleMemory {
    cells: BTreeMap<(i32, i32), MemoryCell>,
    /// The clock cells age by: the frames' stamps, or with
    /// `memory_pauses_while_still` only the time the robot moved.
    age_clock_secs: f64,
    /// The previous frame's stamp and odometry pose, to advance the clock.
    last_frame: Option<(f64, Pose2)>,
    /// When a detected obstacle last fell in a cell, its horizontal range
    /// from the camera then, and whether it was a solid-based object's foot.
    detected: BTreeMap<(i32, i32), (f64, f32, bool)>,
}

impl ObstacleMemory {
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    pub fn clear(&mut self) {
        self.cells.clear();
        self.detected.clear();
    }

    /// Advances the ageing clock to a frame at `stamp_secs`, the robot at
    /// `odom_from_robot`: by the time since the previous frame, or, when
    /// `pause_while_still`, only if the robot moved since (more than a
    /// millimetre or a milliradian).
    fn advance_clock(&mut self, stamp_secs: f64, odom_from_robot: &Pose2, pause_while_still: bool) {
        if let Some((last_secs, last_pose)) = self.last_frame {
            let dt_secs = (stamp_secs - last_secs).max(0.0);
            let moved = (odom_from_robot.x_m - last_pose.x_m).hypot(odom_from_robot.y_m - last_pose.y_m) > 1e-3
                || crate::geometry::wrap_angle(odom_from_robot.yaw_rad - last_pose.yaw_rad).abs() > 1e-3;
            if moved || !pause_while_still {
                self.age_clock_secs += dt_secs;
            }
        }
        self.last_frame = Some((stamp_secs, *odom_from_robot));
    }

    /// Remembered cells with what keeps them, for debugging pictures.
    pub fn cells(&self) -> impl Iterator<Item = RememberedCell> + '_ {
        self.cells.iter().map(|(key, c)| RememberedCell {
            point_odom: c.point_odom,
            last_secs: c.last_secs,
            age_secs: self.age_clock_secs - c.seen_clock_secs,
            detected: self.detected.contains_key(key),
            base: c.base,
            source: c.source,
        })
    }
}

/// One cell of the obstacle memory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RememberedCell {
    /// The obstacle point that bounds the cell, odometry frame.
    pub point_odom: [f64; 2],
    /// When something last fell in it.
    pub last_secs: f64,
    /// How long it has aged since then: `memory_secs` forgets it (the time
    /// since `last_secs`, less the time the robot stood still with
    /// `memory_pauses_while_still`).
    pub age_secs: f64,
    /// A detected foot keeps it whatever the depth map sees
    /// (`detection_memory_secs`).
    pub detected: bool,
    /// A boxed base (`boxed_bases_clear_only_on_floor`).
    pub base: bool,
    /// What put its point there last.
    pub source: PointSource,
}

/// What gave an obstacle point: for debugging (which perception put an
/// obstacle where), never for deciding.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointSource {
    /// Depth above the floor tolerance.
    #[default]
    Depth,
    /// Where the segmented floor ends below something (`extra_obstacles`).
    FloorEdge,
    /// The bottom edge of a detected box standing on nothing the
    /// segmentation shows (`set_baseless_feet`).
    BaselessBox,
    /// A base inside a detected floor obstacle's box (`set_boxed_bases`).
    BoxedBase,
    /// The feet of a detected floor obstacle's box (`detected`).
    BoxFeet,
    /// Where a box cut off by the image's bottom edge may stand (`set_hidden_feet`).
    HiddenFeet,
    /// Where a wall that covers a column's bottom pixel may stand, below
    /// the view (`set_covered_bases`).
    CoveredBase,
    /// The feet of a solid-based obstacle's box (`set_solid_feet`).
    SolidFeet,
}

/// A remembered cell.
#[derive(Clone, Copy, Debug)]
struct MemoryCell {
    /// Its bounding point, odometry frame.
    point_odom: [f64; 2],
    /// When something last fell in it (the frame's stamp).
    last_secs: f64,
    /// The memory's ageing clock then (`ObstacleMemory::age_clock_secs`).
    seen_clock_secs: f64,
    /// Whether it is a boxed base.
    base: bool,
    /// What gave the point.
    source: PointSource,
}

/// One obstacle point of a frame: its memory cell, squared range from the
/// robot, odometry position, whether it is a boxed base, and its source.
type FramePoint = ((i32, i32), f32, [f64; 2], bool, PointSource);

/// A chosen heading.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FreeDirection {
    /// Heading in the robot frame (positive = left).
    pub bearing_rad: f32,
    /// Corridor free distance along it.
    pub free_distance_m: f32,
    /// The superpixel that gave it.
    pub superpixel: u32,
    pub mean_depth_m: f32,
    pub score: f32,
}

/// Free distance per heading, for debugging and safety checks.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CorridorProfile {
    pub headings_rad: Vec<f32>,
    pub free_m: Vec<f32>,
}

/// Obstacle perception from depth and the superpixel direction choice.
#[derive(Clone, Debug)]
pub struct FreeSpacePlanner {
    cfg: FreeSpaceConfig,
    body_radius_m: f32,
    memory: ObstacleMemory,
    /// Obstacle points of this frame and memory, in the robot frame, and
    /// what gave each.
    points: Vec<Vec2>,
    point_sources: Vec<PointSource>,
    profile: CorridorProfile,
    /// Per-frame obstacle points: (cell, squared range, odometry position,
    /// a boxed base).
    scratch: Vec<FramePoint>,
    /// Floor seen in this frame within 4 m, odometry frame.
    floor: Vec<[f64; 2]>,
    /// Per sampled column, the top row of the floor run from the image bottom.
    run_top: Vec<u32>,
    /// Per sampled column, the horizontal distance from the camera to where
    /// that floor run ends (0 where the column has none): no wall pixel of
    /// the column is nearer.
    wall_base_m: Vec<f32>,
    fov_half_rad: f32,
    mount_yaw_rad: f32,
    /// Detected litter boxes of the frame the next update sees (pixels).
    litter_boxes: Vec<BoundingBox>,
    /// Detected feet of solid-based objects on the frame the next update
    /// sees (robot frame).
    solid_feet: Vec<Vec2>,
    /// Where an object cut off by the image's bottom edge may stand unseen,
    /// on the frame the next update sees (robot frame).
    hidden_feet: Vec<Vec2>,
    /// Where the segmented floor ends inside a detected floor obstacle's box,
    /// on the frame the next update sees (robot frame).
    boxed_bases: Vec<Vec2>,
    /// The bottom edges of detected boxes standing on nothing the
    /// segmentation shows, on the frame the next update sees (robot frame).
    baseless_feet: Vec<Vec2>,
    /// Where what covers a column's bottom pixel may stand, on the frame the
    /// next update sees (robot frame).
    covered_bases: Vec<Vec2>,
    /// With `cut_off_feet_reach_the_body` or `covered_columns_reach_the_body`:
    /// when floor was last seen in each memory cell (odometry frame).
    floor_seen: BTreeMap<(i32, i32), f64>,
    /// This frame's solid feet as (bearing, horizontal range) from the
    /// camera, and the remembered feet they replace.
    feet_polar: Vec<(f32, f32)>,
    replaced: Vec<(i32, i32)>,
}

impl FreeSpacePlanner {
    pub fn new(cfg: FreeSpaceConfig, body_radius_m: f32) -> Self {
        Self {
            cfg,
            body_radius_m,
            memory: ObstacleMemory::default(),
            points: Vec::new(),
            profile: CorridorProfile::default(),
            scratch: Vec::new(),
            point_sources: Vec::new(),
            baseless_feet: Vec::new(),
            floor: Vec::new(),
            run_top: Vec::new(),
            wall_base_m: Vec::new(),
            fov_half_rad: 0.5,
            mount_yaw_rad: 0.0,
            litter_boxes: Vec::new(),
            solid_feet: Vec::new(),
            hidden_feet: Vec::new(),
            covered_bases: Vec::new(),
            boxed_bases: Vec::new(),
            floor_seen: BTreeMap::new(),
            feet_polar: Vec::new(),
            replaced: Vec::new(),
        }
    }

    /// The litter detector's boxes, in the depth image's pixels, on the
    /// frame the next update sees (see `FreeSpaceConfig::litter_max_height_m`).
    /// That update uses them and forgets them.
    pub fn set_litter_boxes(&mut self, boxes: impl IntoIterator<Item = BoundingBox>) {
        self.litter_boxes.clear();
        self.litter_boxes.extend(boxes);
    }

    /// Detected feet (robot frame) of objects that stand on a solid base
    /// the camera sees (dustbins, plant pots), on the frame the next update
    /// sees: that update treats them like its `detected` feet and, with
    /// `FreeSpaceConfig::nearer_view_replaces_feet`, lets them replace the
    /// same object's feet remembered from farther away. Then it forgets them.
    pub fn set_solid_feet(&mut self, feet: impl IntoIterator<Item = Vec2>) {
        self.solid_feet.clear();
        self.solid_feet.extend(feet);
    }

    /// Points (robot frame) where an object whose box the image's bottom
    /// edge cuts off may stand, below the view, on the frame the next update
    /// sees. With `FreeSpaceConfig::cut_off_feet_reach_the_body` that update
    /// treats those in cells where no floor was seen within `memory_secs`
    /// as detected feet; without it, it ignores them. Then it forgets them.
    pub fn set_hidden_feet(&mut self, feet: impl IntoIterator<Item = Vec2>) {
        self.hidden_feet.clear();
        self.hidden_feet.extend(feet);
    }

    /// Points (robot frame) where something that covers a column's bottom
    /// pixel may stand, below the view, on the frame the next update sees.
    /// With `FreeSpaceConfig::covered_columns_reach_the_body` that update
    /// treats those in cells where no floor was seen within `memory_secs`
    /// as detected feet; without it, it ignores them. Then it forgets them.
    pub fn set_covered_bases(&mut self, points: impl IntoIterator<Item = Vec2>) {
        self.covered_bases.clear();
        self.covered_bases.extend(points);
    }

    /// Points (robot frame) where the segmented floor ends below something
    /// standing on it inside a detected floor obstacle's box (a chair leg's
    /// foot), on the frame the next update sees. With
    /// `FreeSpaceConfig::boxed_bases_clear_only_on_floor` and a segmentation,
    /// that update keeps their cells until the segmentation sees floor
    /// there; otherwise it treats them like its `extra_obstacles`. Then it
    /// forgets them.
    pub fn set_boxed_bases(&mut self, points: impl IntoIterator<Item = Vec2>) {
        self.boxed_bases.clear();
        self.boxed_bases.extend(points);
    }

    /// Points (robot frame) along the bottom edge of a detected box that
    /// stands on nothing the segmentation shows
    /// (`FreeSpaceConfig::baseless_boxes_block`), on the frame the next
    /// update sees: plain obstacles like its `extra_obstacles`. Then it
    /// forgets them.
    pub fn set_baseless_feet(&mut self, points: impl IntoIterator<Item = Vec2>) {
        self.baseless_feet.clear();
        self.baseless_feet.extend(points);
    }

    pub fn body_radius_m(&self) -> f32 {
        self.body_radius_m
    }

    /// This frame's obstacle points (depth, extra and detected ones; the
    /// nearest per memory cell), odometry frame.
    pub fn frame_obstacles_odom(&self) -> impl Iterator<Item = [f64; 2]> + '_ {
        self.scratch.iter().map(|e| e.2)
    }

    pub fn config(&self) -> &FreeSpaceConfig {
        &self.cfg
    }

    pub fn memory(&self) -> &ObstacleMemory {
        &self.memory
    }

    /// Obstacle points (robot frame) used by the last update.
    pub fn obstacle_points(&self) -> &[Vec2] {
        &self.points
    }

    pub fn profile(&self) -> &CorridorProfile {
        &self.profile
    }

    /// Floor points seen in the last frame (within 4 m), in the odometry frame.
    pub fn floor_points(&self) -> &[[f64; 2]] {
        &self.floor
    }

    /// Half the camera's horizontal field of view.
    pub fn fov_half_rad(&self) -> f32 {
        self.fov_half_rad
    }

    /// Folds one depth frame into the obstacle memory and recomputes the
    /// corridor profile across the camera's field of view.
    pub fn update(&mut self, depth: &DepthImage, camera: &CameraModel, odom_from_robot: &Pose2, stamp_secs: f64) {
        self.update_with(depth, camera, odom_from_robot, stamp_secs, &[], &[], None);
    }

    /// [`update`](Self::update) with extra obstacle points of this frame
    /// (robot frame, on the floor): `extra_obstacles` are treated like depth
    /// points (e.g. where the segmented floor ends), `detected` are the feet
    /// of detected furniture that the depth map may not show, kept for
    /// `detection_memory_secs` whatever the depth map says afterwards.
    /// `floor`, a wall/floor segmentation of the same frame, marks pixels
    /// whose depth is not used for obstacles: a pixel segmented as floor is
    /// floor, and its floor point comes from the ray's intersection with the
    /// floor plane. Monocular depth needs this: a floor pixel whose depth is
    /// underestimated by a tenth back-projects a few centimetres above the
    /// floor, a phantom obstacle in front of the robot. Likewise (with
    /// `wall_base_bound`) a pixel segmented as wall, above the floor that
    /// runs up its column from the image bottom, is moved out along its ray
    /// to no nearer than where that floor ends (less the rows floor may
    /// bleed up a wall's base): read short, it would be an obstacle standing
    /// on floor the same frame sees empty, and a map built from such frames
    /// draws every wall half a metre into the room.
    #[allow(clippy::too_many_arguments)]
    pub fn update_with(
        &mut self,
        depth: &DepthImage,
        camera: &CameraModel,
        odom_from_robot: &Pose2,
        stamp_secs: f64,
        extra_obstacles: &[Vec2],
        detected: &[Vec2],
        floor: Option<&SegMask>,
    ) {
        let cfg = self.cfg;
        let (w, h) = depth.dimensions();
        let floor_px = floor.filter(|m| m.dimensions() == (w, h)).map(SegMask::pixels);
        // About 80 samples across the image whatever its resolution, at most every `sample_step_px`.
        let step = cfg.sample_step_px.max(w / 80).max(1);
        let cell = cfg.cell_m;
        let robot_from_odom = odom_from_robot.inverse();
        let (to_odom, to_robot) = (odom_from_robot.point_map(), robot_from_odom.point_map());
        let key = |p: [f64; 2]| {
            (
                (p[0] / f64::from(cell)).floor() as i32,
                (p[1] / f64::from(cell)).floor() as i32,
            )
        };
        // This frame's obstacle points, the nearest one per cell, gathered in a
        // flat buffer (sorted by cell) before touching the memory map once per cell.
        self.scratch.clear();
        self.floor.clear();
        // Floor pixels give floor points only within the floor that runs up
        // each column from the bottom of the image (a pixel labelled floor
        // above a wall's base, segmentation noise, would put floor behind the wall)...
        self.run_top.clear();
        // ...nor within a few rows of where it ends: the segmentation's floor
        // bleeds a little way up a wall's base, and those rows lie behind it.
        let margin_rows = (h / 60).max(2);
        // Walls stand on the floor and do not overhang it: no wall pixel of a
        // column is nearer than where its floor run ends, less the same
        // margin (`wall_base_bound`, see the doc comment).
        self.wall_base_m.clear();
        let eye = camera.robot_from_camera.translation;
        if let Some(px) = floor_px {
            self.run_top
                .extend((0..w).step_by(step as usize).map(|u| floor_run_top(px, w, h, u)));
            for (i, &top) in self.run_top.iter().enumerate() {
                let u = i as u32 * step;
                let base = (top < h)
                    .then(|| camera.floor_point(u as f32 + 0.5, (top + margin_rows).min(h) as f32))
                    .flatten()
                    .map_or(0.0, |e| (e - Vec2::new(eye.x, eye.y)).length());
                self.wall_base_m.push(base);
            }
        }
        for v in (0..h).step_by(step as usize) {
            let row = depth.row(v);
            for u in (0..w).step_by(step as usize) {
                if let Some(px) = floor_px
                    && px[(v * w + u) as usize] == SegClass::Floor
                {
                    if v >= self.run_top[(u / step) as usize] + margin_rows
                        && let Some(p) = camera.floor_point(u as f32 + 0.5, v as f32 + 0.5)
                        && p.length_squared() < 16.0
                    {
                        let q = to_odom.apply([f64::from(p.x), f64::from(p.y)]);
                        self.floor.push(q);
                        if cfg.cut_off_feet_reach_the_body || cfg.covered_columns_reach_the_body {
                            // Only floor the segmentation labels: where monocular
                            // depth puts an object's pixel at floor height, that
                            // is no sign of free floor behind its face.
                            self.floor_seen.insert(key(q), stamp_secs);
                        }
                    }
                    continue;
                }
                let d = row[u as usize];
                if d.is_nan() || d <= 0.0 || d > cfg.max_range_m {
                    continue;
                }
                let label = floor_px.map(|px| px[(v * w + u) as usize]);
                let mut p = camera.point_in_robot(u as f32 + 0.5, v as f32 + 0.5, d);
                if cfg.litter_max_height_m > 0.0
                    && p.z > cfg.floor_tolerance_m
                    && p.z < cfg.litter_max_height_m
                    && in_boxes(&self.litter_boxes, u as f32 + 0.5, v as f32 + 0.5)
                {
                    continue;
                }
                if cfg.wall_base_bound && label == Some(SegClass::Wall) {
                    // Out along the ray from the eye to the wall's base.
                    let base_m = self.wall_base_m.get((u / step) as usize).copied().unwrap_or(0.0);
                    if let Some(f) = wall_base_factor(base_m, p, eye) {
                        if d * f > cfg.max_range_m {
                            continue;
                        }
                        p = glam::Vec3::from(eye) + (p - glam::Vec3::from(eye)) * f;
                    }
                }
                if p.z > cfg.floor_tolerance_m && p.z < cfg.obstacle_max_height_m {
                    let q = to_odom.apply([f64::from(p.x), f64::from(p.y)]);
                    self.scratch
                        .push((key(q), p.x * p.x + p.y * p.y, q, false, PointSource::Depth));
                } else if label == Some(SegClass::Other) && p.z <= cfg.floor_tolerance_m {
                    // A pixel the segmentation calls neither wall nor floor is
                    // furniture, or floor it did not recognise (another room's,
                    // through a doorway): at floor height, it is floor, where
                    // its ray meets the floor plane.
                    if let Some(f) = camera.floor_point(u as f32 + 0.5, v as f32 + 0.5)
                        && f.length_squared() < 16.0
                    {
                        self.floor.push(to_odom.apply([f64::from(f.x), f64::from(f.y)]));
                    }
                } else if label.is_none() && p.z.abs() <= cfg.floor_tolerance_m && p.x * p.x + p.y * p.y < 16.0 {
                    // Without a segmentation, depth at floor height is floor.
                    // (With one, a pixel it calls wall is not: at a wall's base,
                    // depth read long lands on the floor plane behind the wall.)
                    self.floor.push(to_odom.apply([f64::from(p.x), f64::from(p.y)]));
                }
            }
        }
        let remember_detections = cfg.detection_memory_secs > 0.0;
        let eye_xy = Vec2::new(eye.x, eye.y);
        let solid_feet = std::mem::take(&mut self.solid_feet);
        let mut hidden_feet = std::mem::take(&mut self.hidden_feet);
        let mut covered_bases = std::mem::take(&mut self.covered_bases);
        if cfg.cut_off_feet_reach_the_body || cfg.covered_columns_reach_the_body {
            self.floor_seen.retain(|_, t| stamp_secs - *t <= cfg.memory_secs);
        }
        let floor_seen = &self.floor_seen;
        let unseen_floor = |p: &Vec2| !floor_seen.contains_key(&key(to_odom.apply([f64::from(p.x), f64::from(p.y)])));
        if cfg.cut_off_feet_reach_the_body {
            hidden_feet.retain(unseen_floor);
        } else {
            hidden_feet.clear();
        }
        if cfg.covered_columns_reach_the_body {
            // Floor seen around the cell too: a wall's end seen from the side
            // shares its cell with the floor beside it, not with the floor
            // on all four sides.
            covered_bases.retain(|p| {
                let (i, j) = key(to_odom.apply([f64::from(p.x), f64::from(p.y)]));
                ![(i, j), (i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)]
                    .iter()
                    .all(|k| floor_seen.contains_key(k))
            });
        } else {
            covered_bases.clear();
        }
        let boxed_bases = std::mem::take(&mut self.boxed_bases);
        let baseless_feet = std::mem::take(&mut self.baseless_feet);
        // Without the setting (or a segmentation to clear them) boxed bases
        // are plain extra obstacles.
        let bases = cfg.boxed_bases_clear_only_on_floor && floor_px.is_some();
        let first_boxed = extra_obstacles.len() + baseless_feet.len();
        let plain = first_boxed + boxed_bases.len();
        let first_covered = plain + detected.len() + hidden_feet.len();
        let first_solid = first_covered + covered_bases.len();
        let source_of = |i: usize| {
            if i < extra_obstacles.len() {
                PointSource::FloorEdge
            } else if i < first_boxed {
                PointSource::BaselessBox
            } else if i < plain {
                PointSource::BoxedBase
            } else if i < plain + detected.len() {
                PointSource::BoxFeet
            } else if i < first_covered {
                PointSource::HiddenFeet
            } else if i < first_solid {
                PointSource::CoveredBase
            } else {
                PointSource::SolidFeet
            }
        };
        for (i, p) in extra_obstacles
            .iter()
            .chain(&baseless_feet)
            .chain(&boxed_bases)
            .chain(detected)
            .chain(&hidden_feet)
            .chain(&covered_bases)
            .chain(&solid_feet)
            .enumerate()
        {
            let q = to_odom.apply([f64::from(p.x), f64::from(p.y)]);
            let base = bases && i >= first_boxed && i < plain;
            self.scratch.push((key(q), p.length_squared(), q, base, source_of(i)));
            if remember_detections && i >= plain {
                let range_m = (*p - eye_xy).length();
                let solid = i >= first_solid;
                self.memory.detected.insert(key(q), (stamp_secs, range_m, solid));
            }
        }
        self.memory
            .detected
            .retain(|_, (t, _, _)| stamp_secs - *t <= cfg.detection_memory_secs);
        // Total order (cell, distance, point): the unstable sort gives one answer.
        self.scratch.sort_unstable_by(|a, b| {
            a.0.cmp(&b.0)
                .then(a.1.total_cmp(&b.1))
                .then(a.2[0].total_cmp(&b.2[0]))
                .then(a.2[1].total_cmp(&b.2[1]))
        });
        // A cell holds a base when any of its points is one.
        for i in (1..self.scratch.len()).rev() {
            if self.scratch[i].0 == self.scratch[i - 1].0 && self.scratch[i].3 {
                self.scratch[i - 1].3 = true;
            }
        }
        self.scratch.dedup_by_key(|e| e.0);
        self.memory
            .advance_clock(stamp_secs, odom_from_robot, cfg.memory_pauses_while_still);
        let now_clock_secs = self.memory.age_clock_secs;
        for &(k, _, q, base, source) in &self.scratch {
            // Keep the point nearest to the robot within a cell: it bounds the free space.
            self.memory.cells.insert(
                k,
                MemoryCell {
                    point_odom: q,
                    last_secs: stamp_secs,
                    seen_clock_secs: now_clock_secs,
                    base,
                    source,
                },
            );
        }
        if cfg.nearer_view_replaces_feet
            && remember_detections
            && !solid_feet.is_empty()
            && let Some(px) = floor_px
        {
            self.replace_feet_seen_nearer(&solid_feet, camera, &to_robot, stamp_secs, px);
        }
        // The buffers go back for the next frame's feet, emptied.
        self.solid_feet = solid_feet;
        self.solid_feet.clear();
        self.hidden_feet = hidden_feet;
        self.hidden_feet.clear();
        self.covered_bases = covered_bases;
        self.covered_bases.clear();
        self.boxed_bases = boxed_bases;
        self.boxed_bases.clear();
        self.baseless_feet = baseless_feet;
        self.baseless_feet.clear();
        // Clear remembered cells the camera now sees through; forget old or far ones.
        let k = camera.intrinsics;
        let camera_from_robot = camera.robot_from_camera.inverse();
        let radius2 = f64::from(cfg.memory_radius_m).powi(2);
        let detected_cells = &self.memory.detected;
        let litter_boxes: &[BoundingBox] = if cfg.litter_max_height_m > 0.0 {
            &self.litter_boxes
        } else {
            &[]
        };
        let bases_need_floor = cfg.boxed_bases_clear_only_on_floor;
        let other_keeps = cfg.segmented_objects_keep_cells;
        let band_keeps = cfg.band_keeps_cells;
        // With `clearing_trusts_segmentation`: whether a sample the
        // segmentation calls floor, within its column's floor run, shows the
        // floor beyond the cell's point (its horizontal range from the eye),
        // and the depth a sample it calls wall is believed at.
        let trusted = floor_px.filter(|_| cfg.clearing_trusts_segmentation && !self.run_top.is_empty());
        let (run_top, wall_base_m) = (&self.run_top, &self.wall_base_m);
        let label_at = |u: f32, v: f32| {
            let (ui, vi) = (u as u32, v as u32);
            let col = (ui / step) as usize;
            trusted.and_then(|px| px.get((vi * w + ui) as usize)).map(|&label| {
                let in_run = run_top.get(col).is_some_and(|&top| vi >= top + margin_rows);
                (label, in_run, col)
            })
        };
        let floor_beyond_cell = |u: f32, v: f32, cell_range_m: f32| {
            label_at(u, v).is_some_and(|(label, in_run, _)| {
                label == SegClass::Floor
                    && in_run
                    && camera
                        .floor_point(u, v)
                        .is_some_and(|f| (f - eye_xy).length() > cell_range_m)
            })
        };
        let believed_depth = |u: f32, v: f32, measured: f32| -> f32 {
            match label_at(u, v) {
                // Floor outside the floor run is the rows floor bleeds up a
                // wall's base: the wall's, bounded like it.
                Some((SegClass::Wall | SegClass::Floor, _, col)) if cfg.wall_base_bound && measured > 0.0 => {
                    let base_m = wall_base_m.get(col).copied().unwrap_or(0.0);
                    let p = camera.point_in_robot(u, v, measured);
                    wall_base_factor(base_m, p, eye).map_or(measured, |f| measured * f)
                }
                _ => measured,
            }
        };
        self.memory.cells.retain(|key, remembered| {
            let (c, base, source) = (remembered.point_odom, remembered.base, remembered.source);
            if remembered.last_secs == stamp_secs {
                return true;
            }
            if now_clock_secs - remembered.seen_clock_secs > cfg.memory_secs {
                return false;
            }
            let r = to_robot.apply(c);
            if r[0] * r[0] + r[1] * r[1] > radius2 {
                return false;
            }
            if detected_cells.contains_key(key) {
                return true;
            }
            if bases_need_floor
                && base
                && let Some(px) = floor_px
            {
                // Where the segmentation saw an object's base, only its seeing
                // floor there clears the cell: the projection of the cell just
                // above the floor, two cells wide, lies inside the image and is
                // floor throughout (the floor behind an empty cell). Depth seeing
                // past it does not: monocular depth misses thin legs.
                let base = glam::Vec3::new(r[0] as f32, r[1] as f32, cfg.floor_tolerance_m + 0.02);
                let Some(view) = CellView::of(&camera_from_robot, &k, cell, base).filter(|c| c.inside(w, h)) else {
                    return true;
                };
                let floor_throughout = view
                    .samples()
                    .all(|(u, v)| px[(v as u32 * w + u as u32) as usize] == SegClass::Floor);
                return !floor_throughout;
            }
            // The segmentation's word clears only what depth or the
            // segmentation itself put there, never what a detector saw where
            // the segmentation sees floor (a baseless box's feet: light chair
            // legs).
            let by_segmentation = matches!(source, PointSource::Depth | PointSource::FloorEdge);
            // A cell is cleared only when the camera sees past all of it: its
            // projection (two cells wide, at mid obstacle height and just above
            // the floor) lies inside the image and every depth sample there is
            // well beyond it. Edges and partial views keep the cell.
            let mut checked = 0;
            for z in [
                0.5 * (cfg.floor_tolerance_m + cfg.obstacle_max_height_m.min(0.4)),
                cfg.floor_tolerance_m + 0.02,
            ] {
                // `camera.project_robot_point`, with the inverse computed once.
                let Some(view) = CellView::of(
                    &camera_from_robot,
                    &k,
                    cell,
                    glam::Vec3::new(r[0] as f32, r[1] as f32, z),
                ) else {
                    continue;
                };
                let cam_depth = view.depth_m;
                let cell_range_m = (Vec2::new(r[0] as f32, r[1] as f32) - eye_xy).length();
                let base_level = z < cfg.floor_tolerance_m + 0.05;
                if !view.inside(k.width_px, k.height_px) {
                    // With `band_keeps_cells`, a cell whose base lies below the
                    // view is kept: its upper part alone proves nothing.
                    if band_keeps && base_level && view.below(k.height_px) {
                        return true;
                    }
                    continue;
                }
                let blocked = view.samples().any(|(u, v)| {
                    let raw = depth.get(u as u32, v as u32).copied().unwrap_or(0.0);
                    let measured = if by_segmentation {
                        believed_depth(u, v, raw)
                    } else {
                        raw
                    };
                    // Depth that lands on boxed litter (valid, and lower than
                    // `litter_max_height_m`) does not keep the cell.
                    let on_litter = || {
                        measured > 0.0
                            && in_boxes(litter_boxes, u, v)
                            && camera.point_in_robot(u, v, measured).z < cfg.litter_max_height_m
                    };
                    // With `segmented_objects_keep_cells`, a sample the segmentation
                    // calls neither floor nor wall is something standing there.
                    let object = || {
                        other_keeps
                            && floor_px.is_some_and(|px| {
                                px.get(v as usize * w as usize + u as usize) == Some(&SegClass::Other)
                            })
                    };
                    // With `band_keeps_cells`, the base's samples see past the cell
                    // where they land on the floor beyond its point: the floor just
                    // behind a cell is nearer than the margin.
                    let floor_beyond = || {
                        band_keeps && base_level && measured > 0.0 && {
                            let q = camera.point_in_robot(u, v, measured);
                            q.z.abs() <= cfg.floor_tolerance_m
                                && (Vec2::new(q.x, q.y) - eye_xy).length()
                                    > (Vec2::new(r[0] as f32, r[1] as f32) - eye_xy).length()
                        }
                    };
                    // With `clearing_trusts_segmentation`, a sample the
                    // segmentation calls floor shows the floor beyond the cell.
                    let floor_seen_beyond = || by_segmentation && floor_beyond_cell(u, v, cell_range_m);
                    (measured <= cam_depth + 0.15 && !on_litter() && !floor_beyond() && !floor_seen_beyond())
                        || object()
                });
                if blocked {
                    return true;
                }
                checked += 1;
            }
            checked == 0
        });
        self.points.clear();
        self.point_sources.clear();
        for cell in self.memory.cells.values() {
            let r = to_robot.apply(cell.point_odom);
            self.points.push(Vec2::new(r[0] as f32, r[1] as f32));
            self.point_sources.push(cell.source);
        }
        // Corridor profile over the field of view.
        self.fov_half_rad = 0.5 * k.hfov_rad();
        let axis = camera.robot_from_camera.transform_vector3(glam::Vec3::Z);
        self.mount_yaw_rad = axis.y.atan2(axis.x);
        let n = 41;
        self.profile.headings_rad.clear();
        self.profile.free_m.clear();
        for i in 0..n {
            let a = self.mount_yaw_rad - self.fov_half_rad + 2.0 * self.fov_half_rad * i as f32 / (n - 1) as f32;
            self.profile.headings_rad.push(a);
            self.profile.free_m.push(self.corridor_free_distance(a));
        }
        self.litter_boxes.clear();
    }

    /// Forgets remembered solid feet that this frame's solid feet
    /// (`detected`, robot frame) show too near (see
    /// `FreeSpaceConfig::nearer_view_replaces_feet`); `floor_px` is this
    /// frame's segmentation, of the camera's size.
    fn replace_feet_seen_nearer(
        &mut self,
        detected: &[Vec2],
        camera: &CameraModel,
        to_robot: &crate::geometry::PointMap2,
        stamp_secs: f64,
        floor_px: &[SegClass],
    ) {
        let cell = self.cfg.cell_m;
        let k = camera.intrinsics;
        let (w, h) = (k.width_px, k.height_px);
        let eye = camera.robot_from_camera.translation;
        let eye_xy = Vec2::new(eye.x, eye.y);
        self.feet_polar.clear();
        self.feet_polar.extend(detected.iter().map(|p| {
            let d = *p - eye_xy;
            (d.y.atan2(d.x), d.length())
        }));
        // A few rows above the old foot's pixel, and a pixel either side, must
        // all be floor: the camera sees the floor where it stood.
        let rise = i64::from((h / 30).max(2));
        let floor_at = |u: f32, v: f32| {
            let (u, v) = (u as i64, v as i64);
            if u < 1 || u + 1 >= i64::from(w) || v < rise || v >= i64::from(h) {
                return false;
            }
            ((v - rise)..=v)
                .all(|y| ((u - 1)..=(u + 1)).all(|x| floor_px[(y * i64::from(w) + x) as usize] == SegClass::Floor))
        };
        self.replaced.clear();
        for (key, &(seen_secs, seen_m, solid)) in &self.memory.detected {
            if !solid || seen_secs == stamp_secs {
                continue;
            }
            let Some(&MemoryCell {
                point_odom: c,
                last_secs: last,
                ..
            }) = self.memory.cells.get(key)
            else {
                continue;
            };
            if last == stamp_secs {
                // Something in this frame fell in the cell.
                continue;
            }
            let r = to_robot.apply(c);
            let old = Vec2::new(r[0] as f32, r[1] as f32);
            let d = old - eye_xy;
            let (bearing, range_m) = (d.y.atan2(d.x), d.length());
            if range_m < cell {
                continue;
            }
            let half_width_rad = 0.5 * cell / range_m;
            let behind = self.feet_polar.iter().any(|&(b, foot_m)| {
                crate::geometry::wrap_angle(f64::from(b - bearing)).abs() <= f64::from(half_width_rad)
                    && foot_m > range_m + cell
                    && foot_m < seen_m
            });
            if !behind {
                continue;
            }
            if let Some(p) = camera.project_robot_point(glam::Vec3::new(old.x, old.y, 0.0))
                && floor_at(p.x, p.y)
            {
                self.replaced.push(*key);
            }
        }
        for key in &self.replaced {
            self.memory.detected.remove(key);
            self.memory.cells.remove(key);
        }
    }

    /// Along-track distance to the first obstacle in the corridor the body
    /// sweeps along `heading_rad` (robot frame), capped at the sensing range.
    pub fn corridor_free_distance(&self, heading_rad: f32) -> f32 {
        self.corridor_blocker(heading_rad)
            .map_or(self.cfg.max_range_m, |(free, _, _)| free)
    }

    /// What ends the corridor along `heading_rad`: its free distance (as
    /// [`Self::corridor_free_distance`]), the obstacle point, robot frame,
    /// that bounds it, and what gave that point; `None` when no point does
    /// within the sensing range.
    pub fn corridor_blocker(&self, heading_rad: f32) -> Option<(f32, Vec2, PointSource)> {
        let dir = Vec2::from_angle(heading_rad);
        let half = self.body_radius_m + self.cfg.clearance_margin_m;
        let mut best = self.cfg.max_range_m;
        let mut blocker = None;
        for (p, source) in self.points.iter().zip(&self.point_sources) {
            let along = p.dot(dir);
            if along <= 0.0 {
                continue;
            }
            let cross = p.perp_dot(dir).abs();
            if cross < half {
                // Distance the centre can travel before the disc touches the point.
                let free = along - (half * half - cross * cross).sqrt();
                let free = free.max(0.0);
                if free < best {
                    best = free;
                    blocker = Some((*p, *source));
                }
            }
        }
        blocker.map(|(p, source)| (best, p, source))
    }

    /// Smallest distance from the body's edge to any obstacle point.
    pub fn nearest_obstacle_m(&self) -> f32 {
        self.points
            .iter()
            .map(|p| p.length() - self.body_radius_m)
            .fold(self.cfg.max_range_m, f32::min)
            .max(0.0)
    }

    /// Whether a heading lies inside the camera's current field of view.
    pub fn in_view(&self, heading_rad: f32) -> bool {
        (crate::geometry::wrap_angle(f64::from(heading_rad - self.mount_yaw_rad)) as f32).abs() <= self.fov_half_rad
    }

    /// The paper's choice, made robot-aware: the superpixel maximising
    /// `min(mean depth, corridor free distance) * novelty(bearing)`.
    pub fn choose(
        &self,
        sp: &Superpixels,
        camera: &CameraModel,
        novelty: &dyn Fn(f32) -> f32,
    ) -> Option<FreeDirection> {
        let total: u32 = sp.stats.iter().map(|s| s.pixel_count).sum();
        let min_px = (self.cfg.min_superpixel_share * total as f32).max(4.0) as u32;
        let mut best: Option<FreeDirection> = None;
        for (label, s) in sp.stats.iter().enumerate() {
            if s.pixel_count < min_px || s.valid_depth_count * 2 < s.pixel_count || s.mean_depth_m <= 0.0 {
                continue;
            }
            let ray = camera
                .robot_from_camera
                .transform_vector3(camera.intrinsics.ray(s.centroid_x_px, s.centroid_y_px));
            let bearing = ray.y.atan2(ray.x);
            let free = self.corridor_free_distance(bearing);
            let score = s.mean_depth_m.min(free) * novelty(bearing);
            if best.is_none_or(|b| score > b.score) {
                best = Some(FreeDirection {
                    bearing_rad: bearing,
                    free_distance_m: free,
                    superpixel: label as u32,
                    mean_depth_m: s.mean_depth_m,
                    score,
                });
            }
        }
        best
    }
}
