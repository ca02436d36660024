//! The obstacle memory around the robot and the superpixel free-direction
//! planner that reads it.
//!
//! The sweeping paper picks, every frame, the SLIC superpixel of the depth
//! map with the largest mean depth and heads for it. A real robot needs more
//! than that, and this module adds it:
//! - **Height bands.** Every depth pixel is back-projected with the camera
//!   mount into the robot frame: points on the floor are free, points between
//!   the floor tolerance and the robot's height (plus a margin) are
//!   obstacles, points above the robot are ignored (a table top the robot
//!   fits under, the ceiling). Flat litter lies below the floor tolerance,
//!   so the robot drives over it.
//! - **Declared sources.** Beside depth, a frame may carry obstacle points
//!   from other perception ([`Observations`]): where the segmented floor
//!   ends, the feet of detected floor obstacles. Each source is declared in
//!   [`Sources`] with a [`SourceRule`]: how long its cells hold whatever the
//!   depth map sees, and what may clear them. A source not declared gives no
//!   points.
//! - **Memory.** The camera cannot see the floor right in front of the
//!   bumper, so obstacle points are kept in the odometry frame, one per
//!   cell, and cleared when the camera sees through their cell again, or
//!   forgotten by age and distance.
//! - **The robot's width.** A direction is only as free as the corridor the
//!   body sweeps along it: the free distance of heading `theta` is the
//!   along-track distance to the first obstacle point within the body radius
//!   plus a margin of the ray. A far wall seen *above* a near box gets the
//!   box's distance, not the wall's.
//! - **Score.** A superpixel scores `min(mean depth, corridor free distance
//!   along its centroid bearing)`, times a novelty factor supplied by the
//!   caller (exploration coverage); the best one gives the heading.

use std::collections::BTreeMap;

use glam::Vec2;
use serde::{Deserialize, Serialize};

use crate::geometry::{CameraIntrinsics, CameraModel, Pose2};
use crate::image::DepthImage;
use crate::perception::{SegClass, SegMask};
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
    /// False: the lifetime is the frames' time.
    pub memory_pauses_while_still: bool,
    /// What marks the memory beside depth, and how each source's cells clear.
    pub sources: Sources,
    /// Superpixels smaller than this share of the image are not candidates.
    pub min_superpixel_share: f32,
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
            sources: Sources::default(),
            min_superpixel_share: 0.002,
        }
    }
}

/// What gave an obstacle point. Its [`SourceRule`] (in [`Sources`]) decides
/// how long the point's cell holds and what clears it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleSource {
    /// Depth above the floor tolerance.
    #[default]
    Depth,
    /// Where the segmented floor ends below something standing on it.
    FloorEdge,
    /// The bottom edge of a detected floor obstacle's box standing on
    /// nothing the segmentation shows (light chair legs on a light floor).
    BaselessBox,
    /// Where the segmented floor ends inside a detected floor obstacle's box.
    BoxedBase,
    /// The feet of a detected floor obstacle's box (furniture).
    BoxFeet,
    /// The feet of a detected object that stands on a solid base the camera
    /// sees (a dustbin, a plant pot).
    SolidFeet,
}

impl ObstacleSource {
    /// Every source, in the order a frame's points are fused.
    pub const ALL: [ObstacleSource; 6] = [
        Self::Depth,
        Self::FloorEdge,
        Self::BaselessBox,
        Self::BoxedBase,
        Self::BoxFeet,
        Self::SolidFeet,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Depth => "depth",
            Self::FloorEdge => "floor_edge",
            Self::BaselessBox => "baseless_box",
            Self::BoxedBase => "boxed_base",
            Self::BoxFeet => "box_feet",
            Self::SolidFeet => "solid_feet",
        }
    }

    /// Whether the source reads the wall/floor segmentation.
    pub fn needs_segmentation(self) -> bool {
        matches!(self, Self::FloorEdge | Self::BaselessBox | Self::BoxedBase)
    }

    /// Whether the source reads the floor-obstacle detector.
    pub fn needs_obstacle_detector(self) -> bool {
        matches!(
            self,
            Self::BaselessBox | Self::BoxedBase | Self::BoxFeet | Self::SolidFeet
        )
    }
}

/// What may clear a remembered cell: the camera sees past all of it (its
/// projection two cells wide, at mid obstacle height and just above the
/// floor, lies inside the image and every sample there is well beyond it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Clearing {
    /// The raw depth map's samples lie beyond the cell.
    #[default]
    Depth,
    /// The depth this frame's own obstacle points believe: a sample the
    /// segmentation calls floor, within the floor that runs up its column
    /// from the image bottom, sees past the cell where its ray meets the
    /// floor plane beyond the cell's point (the frame draws no obstacle on
    /// segmented floor), and a sample it calls wall lies no nearer than that
    /// floor's end. Monocular depth read short once must not keep a cell
    /// every later frame shows as floor. Without a segmentation, as `Depth`.
    DepthAndSegmentation,
}

/// How one source marks and clears the obstacle memory.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SourceRule {
    /// A cell this source marked holds for this long whatever the camera
    /// sees through it (a detector finds thin chair legs that monocular
    /// depth misses); 0 clears it like any other.
    pub hold_secs: f64,
    /// What clears the cell afterwards.
    pub clearing: Clearing,
}

/// The obstacle sources a navigator fuses, as in navigation2's
/// `observation_sources`: depth always, each other one when declared. In
/// TOML, `floor_edge = {}` declares a source with the default rule, a table
/// sets its rule, and `false` leaves it out (to undo a profile's choice).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sources {
    pub depth: SourceRule,
    #[serde(with = "declared")]
    pub floor_edge: Option<SourceRule>,
    #[serde(with = "declared")]
    pub baseless_box: Option<SourceRule>,
    #[serde(with = "declared")]
    pub boxed_base: Option<SourceRule>,
    #[serde(with = "declared")]
    pub box_feet: Option<SourceRule>,
    #[serde(with = "declared")]
    pub solid_feet: Option<SourceRule>,
}

impl Default for Sources {
    /// Depth alone.
    fn default() -> Self {
        Self {
            depth: SourceRule::default(),
            floor_edge: None,
            baseless_box: None,
            boxed_base: None,
            box_feet: None,
            solid_feet: None,
        }
    }
}

impl Sources {
    /// The rule of `source`, `None` when it is not declared.
    pub fn rule(&self, source: ObstacleSource) -> Option<SourceRule> {
        match source {
            ObstacleSource::Depth => Some(self.depth),
            ObstacleSource::FloorEdge => self.floor_edge,
            ObstacleSource::BaselessBox => self.baseless_box,
            ObstacleSource::BoxedBase => self.boxed_base,
            ObstacleSource::BoxFeet => self.box_feet,
            ObstacleSource::SolidFeet => self.solid_feet,
        }
    }

    /// Declares `source` with `rule`, or leaves it out (`None`). Depth is
    /// always declared: `None` leaves its rule as it is.
    pub fn set(&mut self, source: ObstacleSource, rule: Option<SourceRule>) {
        match source {
            ObstacleSource::Depth => {
                if let Some(r) = rule {
                    self.depth = r;
                }
            }
            ObstacleSource::FloorEdge => self.floor_edge = rule,
            ObstacleSource::BaselessBox => self.baseless_box = rule,
            ObstacleSource::BoxedBase => self.boxed_base = rule,
            ObstacleSource::BoxFeet => self.box_feet = rule,
            ObstacleSource::SolidFeet => self.solid_feet = rule,
        }
    }

    /// The declared sources, in fusion order.
    pub fn declared(&self) -> impl Iterator<Item = (ObstacleSource, SourceRule)> + '_ {
        ObstacleSource::ALL
            .into_iter()
            .filter_map(|s| self.rule(s).map(|r| (s, r)))
    }
}

/// `Option<SourceRule>` as `false` (not declared) or a rule table (`true`
/// declares the default rule).
mod declared {
    use super::SourceRule;
    use serde::de::{self, MapAccess, Visitor};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(rule: &Option<SourceRule>, s: S) -> Result<S::Ok, S::Error> {
        match rule {
            Some(r) => r.serialize(s),
            None => s.serialize_bool(false),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<SourceRule>, D::Error> {
        struct Declared;
        impl<'de> Visitor<'de> for Declared {
            type Value = Option<SourceRule>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(
                    "a source rule table (`{}` for the default rule), `true`, or `false` to leave the source out",
                )
            }
            fn visit_bool<E: de::Error>(self, v: bool) -> Result<Self::Value, E> {
                Ok(v.then(SourceRule::default))
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Self::Value, A::Error> {
                SourceRule::deserialize(de::value::MapAccessDeserializer::new(map)).map(Some)
            }
        }
        d.deserialize_any(Declared)
    }
}

/// A frame's obstacle points from the sources beside depth (robot frame, on
/// the floor), filled by the navigator's perception stage and read once by
/// [`FreeSpacePlanner::update_with`].
#[derive(Clone, Debug, Default)]
pub struct Observations {
    /// Per source in [`ObstacleSource::ALL`]'s order, its points.
    points: [Vec<Vec2>; 6],
}

impl Observations {
    fn index(source: ObstacleSource) -> usize {
        ObstacleSource::ALL.iter().position(|&s| s == source).unwrap_or(0)
    }

    /// Empties every source, keeping the buffers.
    pub fn clear(&mut self) {
        self.points.iter_mut().for_each(Vec::clear);
    }

    /// The buffer of `source`'s points.
    pub fn points_mut(&mut self, source: ObstacleSource) -> &mut Vec<Vec2> {
        &mut self.points[Self::index(source)]
    }

    pub fn points(&self, source: ObstacleSource) -> &[Vec2] {
        &self.points[Self::index(source)]
    }

    /// Every point with its source, in fusion order.
    pub fn iter(&self) -> impl Iterator<Item = (ObstacleSource, Vec2)> + '_ {
        ObstacleSource::ALL
            .into_iter()
            .zip(&self.points)
            .flat_map(|(s, ps)| ps.iter().map(move |p| (s, *p)))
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
/// it.
fn wall_base_factor(base_m: f32, p_robot: glam::Vec3, eye_robot: glam::Vec3A) -> Option<f32> {
    let across_m = (p_robot - glam::Vec3::from(eye_robot)).truncate().length();
    (base_m > 0.0 && across_m > 0.0 && across_m < base_m).then(|| base_m / across_m)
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
/// and what put it there.
#[derive(Clone, Debug, Default)]
pub struct ObstacleMemory {
    cells: BTreeMap<(i32, i32), MemoryCell>,
    /// The clock cells age by: the frames' stamps, or with
    /// `memory_pauses_while_still` only the time the robot moved.
    age_clock_secs: f64,
    /// The previous frame's stamp and odometry pose, to advance the clock.
    last_frame: Option<(f64, Pose2)>,
    /// Cells a source with a hold marked: when, and for how long they hold.
    held: BTreeMap<(i32, i32), (f64, f64)>,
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
        self.held.clear();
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
            held: self.held.contains_key(key),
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
    /// A source's hold keeps it whatever the depth map sees
    /// ([`SourceRule::hold_secs`]).
    pub held: bool,
    /// What put its point there last.
    pub source: ObstacleSource,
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
    /// What gave the point.
    source: ObstacleSource,
}

/// One obstacle point of a frame: its memory cell, squared range from the
/// robot, odometry position and source.
type FramePoint = ((i32, i32), f32, [f64; 2], ObstacleSource);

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

/// What one update knows of the frame it fuses: its size, sampling, the
/// camera and the robot's pose.
struct FrameView<'a> {
    camera: &'a CameraModel,
    width_px: u32,
    height_px: u32,
    /// Sampled every this many pixels, rows and columns.
    step_px: u32,
    /// Floor rows a few rows below where a column's floor run ends: the
    /// segmentation's floor bleeds a little way up a wall's base.
    margin_rows: u32,
    to_odom: crate::geometry::PointMap2,
    to_robot: crate::geometry::PointMap2,
    /// The camera's foot, robot frame.
    eye_xy: Vec2,
    stamp_secs: f64,
}

impl FrameView<'_> {
    /// The point's sampled column.
    fn column(&self, u_px: u32) -> usize {
        (u_px / self.step_px) as usize
    }
}

/// The memory cell of an odometry-frame point.
fn cell_key(cell_m: f32, p: [f64; 2]) -> (i32, i32) {
    (
        (p[0] / f64::from(cell_m)).floor() as i32,
        (p[1] / f64::from(cell_m)).floor() as i32,
    )
}

/// The obstacle memory and the corridor checks and direction choice over it.
#[derive(Clone, Debug)]
pub struct FreeSpacePlanner {
    cfg: FreeSpaceConfig,
    body_radius_m: f32,
    memory: ObstacleMemory,
    /// Obstacle points of the memory, in the robot frame, and what gave each.
    points: Vec<Vec2>,
    point_sources: Vec<ObstacleSource>,
    profile: CorridorProfile,
    /// This frame's obstacle points, the nearest one per memory cell.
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
}

impl FreeSpacePlanner {
    pub fn new(cfg: FreeSpaceConfig, body_radius_m: f32) -> Self {
        Self {
            cfg,
            body_radius_m,
            memory: ObstacleMemory::default(),
            points: Vec::new(),
            point_sources: Vec::new(),
            profile: CorridorProfile::default(),
            scratch: Vec::new(),
            floor: Vec::new(),
            run_top: Vec::new(),
            wall_base_m: Vec::new(),
            fov_half_rad: 0.5,
            mount_yaw_rad: 0.0,
        }
    }

    pub fn body_radius_m(&self) -> f32 {
        self.body_radius_m
    }

    /// This frame's obstacle points (depth and every declared source; the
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
        self.update_with(
            depth,
            camera,
            odom_from_robot,
            stamp_secs,
            &Observations::default(),
            None,
        );
    }

    /// [`update`](Self::update) with the frame's points from the other
    /// sources (`observations`; those of sources [`Sources`] does not
    /// declare are ignored) and its wall/floor segmentation.
    ///
    /// The segmentation marks pixels whose depth is not used for obstacles:
    /// a pixel segmented as floor is floor, and its floor point comes from
    /// the ray's intersection with the floor plane. Monocular depth needs
    /// this: a floor pixel whose depth is underestimated by a tenth
    /// back-projects a few centimetres above the floor, a phantom obstacle
    /// in front of the robot. Likewise a pixel segmented as wall, above the
    /// floor that runs up its column from the image bottom, is moved out
    /// along its ray to no nearer than where that floor ends (less the rows
    /// floor may bleed up a wall's base): walls stand on the floor, and read
    /// short, a wall would be an obstacle standing on floor the same frame
    /// sees empty.
    ///
    /// Stages: the floor runs of the segmentation, depth back-projected into
    /// obstacle and floor points, the other sources' points, marking (the
    /// nearest point per cell), clearing what the camera sees through, and
    /// the corridor profile.
    pub fn update_with(
        &mut self,
        depth: &DepthImage,
        camera: &CameraModel,
        odom_from_robot: &Pose2,
        stamp_secs: f64,
        observations: &Observations,
        floor: Option<&SegMask>,
    ) {
        let (w, h) = depth.dimensions();
        let floor_px = floor.filter(|m| m.dimensions() == (w, h)).map(SegMask::pixels);
        let eye = camera.robot_from_camera.translation;
        let frame = FrameView {
            camera,
            width_px: w,
            height_px: h,
            // About 80 samples across the image whatever its resolution, at
            // most every `sample_step_px`.
            step_px: self.cfg.sample_step_px.max(w / 80).max(1),
            margin_rows: (h / 60).max(2),
            to_odom: odom_from_robot.point_map(),
            to_robot: odom_from_robot.inverse().point_map(),
            eye_xy: Vec2::new(eye.x, eye.y),
            stamp_secs,
        };
        self.scratch.clear();
        self.floor.clear();
        self.read_floor_runs(&frame, floor_px);
        self.back_project(&frame, depth, floor_px);
        self.add_observations(&frame, observations);
        self.mark(&frame, odom_from_robot);
        self.clear_seen_through(&frame, depth, floor_px);
        self.refresh_profile(&frame);
    }

    /// Per sampled column, where the segmented floor that runs up from the
    /// image bottom ends (`run_top`) and how far from the eye that is on the
    /// floor (`wall_base_m`).
    fn read_floor_runs(&mut self, f: &FrameView, floor_px: Option<&[SegClass]>) {
        self.run_top.clear();
        self.wall_base_m.clear();
        let Some(px) = floor_px else {
            return;
        };
        let (w, h) = (f.width_px, f.height_px);
        self.run_top
            .extend((0..w).step_by(f.step_px as usize).map(|u| floor_run_top(px, w, h, u)));
        for (i, &top) in self.run_top.iter().enumerate() {
            let u = i as u32 * f.step_px;
            let base = (top < h)
                .then(|| {
                    f.camera
                        .floor_point(u as f32 + 0.5, (top + f.margin_rows).min(h) as f32)
                })
                .flatten()
                .map_or(0.0, |e| (e - f.eye_xy).length());
            self.wall_base_m.push(base);
        }
    }

    /// Depth samples as this frame's obstacle points (between the floor
    /// tolerance and the obstacle height) and floor points. Floor pixels
    /// give floor points only within the floor that runs up each column
    /// from the bottom of the image (a pixel labelled floor above a wall's
    /// base, segmentation noise, would put floor behind the wall), less a
    /// few rows where it ends.
    fn back_project(&mut self, f: &FrameView, depth: &DepthImage, floor_px: Option<&[SegClass]>) {
        let cfg = self.cfg;
        let (w, h) = (f.width_px, f.height_px);
        let camera = f.camera;
        let eye = camera.robot_from_camera.translation;
        for v in (0..h).step_by(f.step_px as usize) {
            let row = depth.row(v);
            for u in (0..w).step_by(f.step_px as usize) {
                let label = floor_px.map(|px| px[(v * w + u) as usize]);
                if label == Some(SegClass::Floor) {
                    if v >= self.run_top[f.column(u)] + f.margin_rows
                        && let Some(p) = camera.floor_point(u as f32 + 0.5, v as f32 + 0.5)
                        && p.length_squared() < 16.0
                    {
                        self.floor.push(f.to_odom.apply([f64::from(p.x), f64::from(p.y)]));
                    }
                    continue;
                }
                let d = row[u as usize];
                if d.is_nan() || d <= 0.0 || d > cfg.max_range_m {
                    continue;
                }
                let mut p = camera.point_in_robot(u as f32 + 0.5, v as f32 + 0.5, d);
                if label == Some(SegClass::Wall) {
                    // Out along the ray from the eye to the wall's base.
                    let base_m = self.wall_base_m.get(f.column(u)).copied().unwrap_or(0.0);
                    if let Some(k) = wall_base_factor(base_m, p, eye) {
                        if d * k > cfg.max_range_m {
                            continue;
                        }
                        p = glam::Vec3::from(eye) + (p - glam::Vec3::from(eye)) * k;
                    }
                }
                if p.z > cfg.floor_tolerance_m && p.z < cfg.obstacle_max_height_m {
                    let q = f.to_odom.apply([f64::from(p.x), f64::from(p.y)]);
                    self.scratch
                        .push((cell_key(cfg.cell_m, q), p.x * p.x + p.y * p.y, q, ObstacleSource::Depth));
                } else if label == Some(SegClass::Other) && p.z <= cfg.floor_tolerance_m {
                    // A pixel the segmentation calls neither wall nor floor is
                    // furniture, or floor it did not recognise (another room's,
                    // through a doorway): at floor height, it is floor, where
                    // its ray meets the floor plane.
                    if let Some(g) = camera.floor_point(u as f32 + 0.5, v as f32 + 0.5)
                        && g.length_squared() < 16.0
                    {
                        self.floor.push(f.to_odom.apply([f64::from(g.x), f64::from(g.y)]));
                    }
                } else if label.is_none() && p.z.abs() <= cfg.floor_tolerance_m && p.x * p.x + p.y * p.y < 16.0 {
                    // Without a segmentation, depth at floor height is floor.
                    // (With one, a pixel it calls wall is not: at a wall's base,
                    // depth read long lands on the floor plane behind the wall.)
                    self.floor.push(f.to_odom.apply([f64::from(p.x), f64::from(p.y)]));
                }
            }
        }
    }

    /// The declared sources' points of this frame, and the holds they put
    /// on their cells.
    fn add_observations(&mut self, f: &FrameView, observations: &Observations) {
        let cell_m = self.cfg.cell_m;
        for (source, p) in observations.iter() {
            let Some(rule) = self.cfg.sources.rule(source) else {
                continue;
            };
            let q = f.to_odom.apply([f64::from(p.x), f64::from(p.y)]);
            self.scratch.push((cell_key(cell_m, q), p.length_squared(), q, source));
            if rule.hold_secs > 0.0 {
                self.memory
                    .held
                    .insert(cell_key(cell_m, q), (f.stamp_secs, rule.hold_secs));
            }
        }
        self.memory
            .held
            .retain(|_, (t, hold_secs)| f.stamp_secs - *t <= *hold_secs);
    }

    /// This frame's points into the memory: the nearest one per cell, which
    /// bounds the free space, replaces what the cell held.
    fn mark(&mut self, f: &FrameView, odom_from_robot: &Pose2) {
        // Total order (cell, distance, point): the unstable sort gives one answer.
        self.scratch.sort_unstable_by(|a, b| {
            a.0.cmp(&b.0)
                .then(a.1.total_cmp(&b.1))
                .then(a.2[0].total_cmp(&b.2[0]))
                .then(a.2[1].total_cmp(&b.2[1]))
        });
        self.scratch.dedup_by_key(|e| e.0);
        self.memory
            .advance_clock(f.stamp_secs, odom_from_robot, self.cfg.memory_pauses_while_still);
        let now_clock_secs = self.memory.age_clock_secs;
        for &(k, _, q, source) in &self.scratch {
            self.memory.cells.insert(
                k,
                MemoryCell {
                    point_odom: q,
                    last_secs: f.stamp_secs,
                    seen_clock_secs: now_clock_secs,
                    source,
                },
            );
        }
    }

    /// Forgets remembered cells the camera now sees through (by their
    /// source's [`Clearing`]), those older than `memory_secs` and those
    /// farther than `memory_radius_m`. A held cell stays; a cell this frame
    /// marked stays.
    fn clear_seen_through(&mut self, f: &FrameView, depth: &DepthImage, floor_px: Option<&[SegClass]>) {
        let cfg = self.cfg;
        let camera = f.camera;
        let k = camera.intrinsics;
        let camera_from_robot = camera.robot_from_camera.inverse();
        let eye = camera.robot_from_camera.translation;
        let eye_xy = f.eye_xy;
        let radius2 = f64::from(cfg.memory_radius_m).powi(2);
        let now_clock_secs = self.memory.age_clock_secs;
        let held = &self.memory.held;
        let sources = cfg.sources;
        // The segmentation, where it has floor runs, for sources cleared by it.
        let segmented = floor_px.filter(|_| !self.run_top.is_empty());
        let (run_top, wall_base_m) = (&self.run_top, &self.wall_base_m);
        let label_at = |u: f32, v: f32| {
            let (ui, vi) = (u as u32, v as u32);
            let col = f.column(ui);
            segmented
                .and_then(|px| px.get((vi * f.width_px + ui) as usize))
                .map(|&label| {
                    let in_run = run_top.get(col).is_some_and(|&top| vi >= top + f.margin_rows);
                    (label, in_run, col)
                })
        };
        // Whether a sample the segmentation calls floor, within its column's
        // floor run, shows the floor beyond the cell's point (its horizontal
        // range from the eye).
        let floor_beyond_cell = |u: f32, v: f32, cell_range_m: f32| {
            label_at(u, v).is_some_and(|(label, in_run, _)| {
                label == SegClass::Floor
                    && in_run
                    && camera
                        .floor_point(u, v)
                        .is_some_and(|g| (g - eye_xy).length() > cell_range_m)
            })
        };
        // The depth this frame's own points believe a sample at: no wall
        // pixel nearer than its column's floor end. Floor outside the floor
        // run is the rows floor bleeds up a wall's base: the wall's.
        let believed_depth = |u: f32, v: f32, measured: f32| -> f32 {
            match label_at(u, v) {
                Some((SegClass::Wall | SegClass::Floor, _, col)) if measured > 0.0 => {
                    let base_m = wall_base_m.get(col).copied().unwrap_or(0.0);
                    let p = camera.point_in_robot(u, v, measured);
                    wall_base_factor(base_m, p, eye).map_or(measured, |f| measured * f)
                }
                _ => measured,
            }
        };
        self.memory.cells.retain(|key, remembered| {
            if remembered.last_secs == f.stamp_secs {
                return true;
            }
            if now_clock_secs - remembered.seen_clock_secs > cfg.memory_secs {
                return false;
            }
            let r = f.to_robot.apply(remembered.point_odom);
            if r[0] * r[0] + r[1] * r[1] > radius2 {
                return false;
            }
            if held.contains_key(key) {
                return true;
            }
            let by_segmentation = sources
                .rule(remembered.source)
                .is_some_and(|rule| rule.clearing == Clearing::DepthAndSegmentation);
            let r_xy = Vec2::new(r[0] as f32, r[1] as f32);
            let cell_range_m = (r_xy - eye_xy).length();
            // Cleared only when the camera sees past all of it, at mid
            // obstacle height and just above the floor: edges and partial
            // views keep the cell.
            let mut checked = 0;
            for z in [
                0.5 * (cfg.floor_tolerance_m + cfg.obstacle_max_height_m.min(0.4)),
                cfg.floor_tolerance_m + 0.02,
            ] {
                let Some(view) = CellView::of(&camera_from_robot, &k, cfg.cell_m, r_xy.extend(z)) else {
                    continue;
                };
                if !view.inside(k.width_px, k.height_px) {
                    continue;
                }
                let blocked = view.samples().any(|(u, v)| {
                    let raw = depth.get(u as u32, v as u32).copied().unwrap_or(0.0);
                    if by_segmentation {
                        believed_depth(u, v, raw) <= view.depth_m + 0.15 && !floor_beyond_cell(u, v, cell_range_m)
                    } else {
                        raw <= view.depth_m + 0.15
                    }
                });
                if blocked {
                    return true;
                }
                checked += 1;
            }
            checked == 0
        });
    }

    /// The memory's points in the robot frame, and the corridor profile
    /// over the field of view.
    fn refresh_profile(&mut self, f: &FrameView) {
        self.points.clear();
        self.point_sources.clear();
        for cell in self.memory.cells.values() {
            let r = f.to_robot.apply(cell.point_odom);
            self.points.push(Vec2::new(r[0] as f32, r[1] as f32));
            self.point_sources.push(cell.source);
        }
        let camera = f.camera;
        self.fov_half_rad = 0.5 * camera.intrinsics.hfov_rad();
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
    pub fn corridor_blocker(&self, heading_rad: f32) -> Option<(f32, Vec2, ObstacleSource)> {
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
