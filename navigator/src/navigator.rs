//! The navigator: one entry point that turns a camera frame and encoder
//! counts into wheel commands, for either mission.

use glam::Vec2;
use serde::{Deserialize, Serialize};

use crate::depth_repair::{self, DiffusionParams};
use crate::drive::{DriveModel, Odometry, OdometryIntegrator, WheelCommand};
use crate::frame::{Frame, SensorInput};
use crate::freespace::{Clearing, FreeDirection, FreeSpaceConfig, FreeSpacePlanner, Observations, ObstacleSource};
use crate::geometry::Pose2;
use crate::image::DepthImage;
use crate::perception::{
    BoundingBox, DepthEstimator, Detection, LitterClass, LitterDetector, PerceptionError, SegClass, SegMask,
    WallFloorSegmenter, WallObjectClass, WallObjectDetector,
};
use crate::slic::{Slic, SlicParams, Superpixels};
use crate::sweep::{SweepBehavior, SweepConfig, SweepDecision, SweepEvent, SweepInput};
use crate::wallfollow::{Alert, FollowDecision, FollowInput, WallFollowConfig, WallFollower};

/// What the navigator knows about its robot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotModel {
    pub drive: DriveModel,
    pub body_radius_m: f32,
    pub body_height_m: f32,
    /// Intake rectangle under the body (robot frame), for sweeping robots.
    pub intake: Option<[[f32; 2]; 2]>,
}

/// The mission and its parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "task", rename_all = "snake_case")]
// One per run, read once when the behaviour is built: its size costs nothing,
// and boxing the sweep's settings would only complicate every caller.
#[allow(clippy::large_enum_variant)]
pub enum Task {
    Sweep(SweepConfig),
    WallFollow(WallFollowConfig),
}

/// Tunables shared by both missions.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NavigatorConfig {
    /// The profile these settings started from ([`NavigatorConfig::for_profile`]).
    pub profile: crate::profile::Profile,
    pub slic: SlicParams,
    /// SLIC runs on the depth map box-filtered down to at most this width
    /// (planning needs regions, not pixels); centroids are reported in full-resolution pixels.
    pub slic_max_width_px: u32,
    pub free_space: FreeSpaceConfig,
    /// Hole repair of the depth map before planning; `None` keeps holes.
    pub depth_repair: Option<DiffusionParams>,
    /// Deceleration the safety filter assumes, as a share of the drive's limit.
    pub braking_share: f64,
    /// Run independent perception modules on a second thread: for a sweep
    /// the depth estimator and segmenter beside the detectors; for wall
    /// following the wall-object detector beside the segmenter, when it
    /// only filters by the mask afterwards. Results are the same either way.
    /// Worth it for networks, not for cheap modules. Off by default.
    pub parallel_perception: bool,
    /// The oldest frame the navigator drives on: a frame captured longer
    /// than this before the step (a frozen camera, a slow link), or not
    /// newer than the last frame it used, is refused and the robot is
    /// stopped ([`FrameRefusal`]).
    pub max_frame_age_secs: f64,
}

impl Default for NavigatorConfig {
    fn default() -> Self {
        Self {
            profile: crate::profile::Profile::Oracle,
            slic: SlicParams::default(),
            slic_max_width_px: 160,
            free_space: FreeSpaceConfig::default(),
            depth_repair: Some(DiffusionParams::default()),
            braking_share: 0.5,
            parallel_perception: false,
            max_frame_age_secs: 0.3,
        }
    }
}

/// The perception modules, each chosen by name in the scenario.
pub struct Perception {
    pub litter: Option<Box<dyn LitterDetector>>,
    pub wall_objects: Option<Box<dyn WallObjectDetector>>,
    pub segmenter: Option<Box<dyn WallFloorSegmenter>>,
    pub depth: Box<dyn DepthEstimator>,
}

impl std::fmt::Debug for Perception {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Perception")
            .field("litter", &self.litter.as_ref().map(|m| m.name().to_string()))
            .field(
                "wall_objects",
                &self.wall_objects.as_ref().map(|m| m.name().to_string()),
            )
            .field("segmenter", &self.segmenter.as_ref().map(|m| m.name().to_string()))
            .field("depth", &self.depth.name())
            .finish()
    }
}

#[derive(Debug, thiserror::Error)]
pub enum NavError {
    #[error("the {task} task needs a {module} perception module")]
    MissingModule { task: &'static str, module: &'static str },
    #[error("navigator setting {0}")]
    Config(crate::profile::ConfigError),
    #[error("frame {seq}: {reason}")]
    BadInput { seq: u64, reason: String },
    #[error(transparent)]
    Perception(#[from] PerceptionError),
    #[error("superpixels: {0}")]
    Slic(#[from] crate::slic::SlicError),
}

/// Why the navigator would not drive on a frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum FrameRefusal {
    /// Captured `age_secs` before the step, more than `max_frame_age_secs`.
    Stale { age_secs: f64 },
    /// Not newer than the last frame used (a repeated or reordered frame).
    NotNewer { last_stamp_secs: f64 },
}

/// What the navigator perceived and decided in its last step, for overlays and reports.
#[derive(Clone, Debug, Default)]
pub struct DebugRecord {
    /// Set when this step refused its frame and stopped the robot; the
    /// perception fields then still hold the last frame it used.
    pub refused: Option<FrameRefusal>,
    pub seq: u64,
    pub stamp_secs: f64,
    pub state: String,
    pub odometry: Odometry,
    pub depth: DepthImage,
    pub litter: Vec<Detection<LitterClass>>,
    pub wall_objects: Vec<Detection<WallObjectClass>>,
    pub segmentation: Option<SegMask>,
    /// Superpixels of the (possibly downsampled) depth map; label pixel `(u, v)`
    /// covers full-resolution pixels `[u, u+1) x [v, v+1)` times `superpixel_scale`.
    pub superpixels: Option<Superpixels>,
    pub superpixel_scale: u32,
    pub free_direction: Option<FreeDirection>,
    pub sweep: Option<SweepDecision>,
    pub sweep_events: Vec<SweepEvent>,
    pub follow: Option<FollowDecision>,
    /// Speed cap the safety filter imposed, when it did.
    pub safety_limited_mps: Option<f64>,
    pub front_clearance_m: f32,
}

/// The result of one step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepOutput {
    pub command: WheelCommand,
    pub state: String,
    /// The task has finished (wall following reached its distance).
    pub done: bool,
    /// Alerts raised in this step.
    pub alerts: Vec<Alert>,
}

enum Behavior {
    // Boxed: the two differ in size by hundreds of bytes (the sweep's map).
    Sweep(Box<SweepBehavior>),
    Follow(Box<WallFollower>),
}

/// What perception made of the current frame. The decisions read it; the
/// debug record copies it afterwards.
#[derive(Debug, Default)]
struct Percepts {
    depth: DepthImage,
    /// The wall/floor segmentation's buffer; this frame's for a sweep only
    /// when `segmented`, always for wall following.
    segmentation: Option<SegMask>,
    segmented: bool,
    litter: Vec<Detection<LitterClass>>,
    /// A sweep's floor-obstacle detections, when its sources read them.
    obstacle_boxes: Option<Vec<Detection<WallObjectClass>>>,
    /// Wall following's wall objects.
    wall_objects: Vec<Detection<WallObjectClass>>,
    superpixels: Superpixels,
    superpixel_scale: u32,
}

impl Percepts {
    /// This frame's segmentation, when a sweep's sources read it.
    fn floor(&self) -> Option<&SegMask> {
        self.segmentation.as_ref().filter(|_| self.segmented)
    }
}

/// A mission's decision on one frame, before the safety limit.
struct Decision {
    v_mps: f64,
    w_radps: f64,
    stop_margin_m: f64,
    done: bool,
    alerts: Vec<Alert>,
    record: Decided,
}

/// What a mission's decision leaves for the debug record.
enum Decided {
    Sweep {
        state: String,
        events: Vec<SweepEvent>,
        decision: SweepDecision,
    },
    Follow {
        state: String,
        decision: FollowDecision,
    },
}

pub struct Navigator {
    robot: RobotModel,
    cfg: NavigatorConfig,
    perception: Perception,
    odometry: OdometryIntegrator,
    behavior: Behavior,
    free: FreeSpacePlanner,
    slic: Slic,
    previous: Option<Frame>,
    small_depth: DepthImage,
    small_rgb: crate::image::RgbImage,
    /// This frame's obstacle points from the sources beside depth.
    observations: Observations,
    /// This frame's floor obstacle boxes (furniture, dustbins, plant pots).
    floor_obstacle_boxes: Vec<BoundingBox>,
    percepts: Percepts,
    debug: DebugRecord,
    last_stamp: Option<f64>,
    last_now: Option<f64>,
    frame_period_secs: f64,
}

impl std::fmt::Debug for Navigator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Navigator")
            .field("perception", &self.perception)
            .field("state", &self.debug.state)
            .finish()
    }
}

impl Navigator {
    /// A navigator for `robot` on `task`. The settings are checked first
    /// ([`NavigatorConfig::validate`], [`Task::validate`]), then that
    /// `perception` has every module the task and the declared obstacle
    /// sources read.
    pub fn new(robot: RobotModel, task: Task, cfg: NavigatorConfig, perception: Perception) -> Result<Self, NavError> {
        cfg.validate().map_err(NavError::Config)?;
        task.validate(robot.drive.max_speed_mps)
            .map_err(|e| NavError::Config(e.within("task")))?;
        cfg.check_modules(&task, perception.segmenter.is_some(), perception.wall_objects.is_some())
            .map_err(NavError::Config)?;
        let behavior = match task {
            Task::Sweep(c) => {
                if perception.litter.is_none() {
                    return Err(NavError::MissingModule {
                        task: "sweep",
                        module: "litter detector",
                    });
                }
                if robot.intake.is_none() {
                    return Err(NavError::MissingModule {
                        task: "sweep",
                        module: "intake (robot has no intake geometry)",
                    });
                }
                Behavior::Sweep(Box::new(SweepBehavior::new(c)))
            }
            Task::WallFollow(c) => {
                if perception.segmenter.is_none() {
                    return Err(NavError::MissingModule {
                        task: "wall following",
                        module: "wall/floor segmenter",
                    });
                }
                Behavior::Follow(Box::new(WallFollower::new(c)))
            }
        };
        let mut fs = cfg.free_space;
        fs.obstacle_max_height_m = fs.obstacle_max_height_m.max(robot.body_height_m + 0.05);
        Ok(Self {
            free: FreeSpacePlanner::new(fs, robot.body_radius_m),
            slic: Slic::new(cfg.slic),
            odometry: OdometryIntegrator::new(robot.drive),
            robot,
            cfg,
            perception,
            behavior,
            previous: None,
            small_depth: DepthImage::default(),
            small_rgb: Default::default(),
            observations: Observations::default(),
            floor_obstacle_boxes: Vec::new(),
            percepts: Percepts::default(),
            debug: DebugRecord::default(),
            last_stamp: None,
            last_now: None,
            frame_period_secs: 0.1,
        })
    }

    pub fn debug(&self) -> &DebugRecord {
        &self.debug
    }

    pub fn odometry(&self) -> Odometry {
        self.odometry.odometry()
    }

    /// Encoder readings the odometry refused as implausible so far.
    pub fn odometry_rejected_readings(&self) -> u64 {
        self.odometry.rejected_readings()
    }

    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    pub fn free_space(&self) -> &FreeSpacePlanner {
        &self.free
    }

    pub fn sweep(&self) -> Option<&SweepBehavior> {
        match &self.behavior {
            Behavior::Sweep(s) => Some(s),
            Behavior::Follow(_) => None,
        }
    }

    pub fn wall_follower(&self) -> Option<&WallFollower> {
        match &self.behavior {
            Behavior::Follow(f) => Some(f),
            Behavior::Sweep(_) => None,
        }
    }

    /// What the last step (whose output is `output`) saw and decided, as
    /// plain data for the robot side.
    pub fn step_report(&self, output: &StepOutput) -> crate::telemetry::StepReport {
        use crate::telemetry::{FollowOffsets, StepReport, TrackPosition};
        let d = &self.debug;
        StepReport {
            seq: d.seq,
            output: output.clone(),
            odom_from_robot: self.odometry().odom_from_robot,
            refused: d.refused,
            litter: d.litter.clone(),
            tracks: self
                .sweep()
                .map(|s| {
                    s.tracker()
                        .tracks()
                        .iter()
                        .map(|t| TrackPosition {
                            id: t.id,
                            position_odom: t.position(),
                        })
                        .collect()
                })
                .unwrap_or_default(),
            sweep_events: d.sweep_events.clone(),
            follow: d.follow.as_ref().map(|f| FollowOffsets {
                desired_m: f.desired_offset_m,
                measured_m: f.measured_offset_m,
            }),
        }
    }

    /// The run so far: refused encoder readings, distance along the wall,
    /// the sweep's map and path.
    pub fn summary(&self) -> crate::telemetry::RunSummary {
        crate::telemetry::RunSummary {
            odometry_rejected_readings: self.odometry_rejected_readings(),
            travelled_along_wall_m: self.wall_follower().map(WallFollower::travelled_m),
            map: self.sweep().map(|s| crate::telemetry::MapSnapshot::of(s.map())),
            path_odom: self.sweep().map(|s| s.path().to_vec()).unwrap_or_default(),
            frontier_odom: self.sweep().and_then(SweepBehavior::frontier),
        }
    }

    /// Folds in encoder counts between frames (a real base reports them at
    /// ~50 Hz); frames carry their own reading too.
    pub fn update_odometry(&mut self, stamp_secs: f64, encoders: crate::drive::WheelEncoders) -> Odometry {
        self.odometry.update(stamp_secs, encoders)
    }

    /// Why `frame` must not be driven on at `now_secs`, if it must not.
    fn refusal(&self, frame: &Frame, now_secs: f64) -> Option<FrameRefusal> {
        let age_secs = now_secs - frame.stamp_secs;
        if age_secs > self.cfg.max_frame_age_secs {
            return Some(FrameRefusal::Stale { age_secs });
        }
        match self.last_stamp {
            Some(last) if frame.stamp_secs <= last => Some(FrameRefusal::NotNewer { last_stamp_secs: last }),
            _ => None,
        }
    }

    /// The step for a refused frame: the robot stops, the behaviour and the
    /// maps are left as they were, and the debug record says why.
    fn refuse(&mut self, frame: &Frame, odometry: Odometry, refusal: FrameRefusal) -> StepOutput {
        let d = &mut self.debug;
        d.refused = Some(refusal);
        d.seq = frame.seq;
        d.stamp_secs = frame.stamp_secs;
        d.odometry = odometry;
        d.litter.clear();
        d.wall_objects.clear();
        d.sweep_events.clear();
        d.safety_limited_mps = Some(0.0);
        StepOutput {
            command: WheelCommand::STOP,
            state: d.state.clone(),
            done: false,
            alerts: Vec::new(),
        }
    }

    /// One control step, as a pipeline: check the input, integrate the
    /// encoders, perceive, fuse into the obstacle memory, decide, limit for
    /// safety; the debug record is filled last, from what the stages made.
    /// A frame too old or not newer than the last one is refused: the robot
    /// stops ([`FrameRefusal`], in the debug record).
    pub fn step(&mut self, input: SensorInput<'_>) -> Result<StepOutput, NavError> {
        let frame = input.frame;
        self.check_input(&input)?;
        let now = input.now_secs;
        self.last_now = Some(now);
        // The wheels turned whatever the camera did.
        let odom = self.odometry.update(now, input.encoders);
        if let Some(refusal) = self.refusal(frame, now) {
            return Ok(self.refuse(frame, odom, refusal));
        }
        if let Some(t) = self.last_stamp {
            self.frame_period_secs = 0.8 * self.frame_period_secs + 0.2 * (frame.stamp_secs - t);
        }
        self.last_stamp = Some(frame.stamp_secs);
        let pose = odom.odom_from_robot;
        let camera = frame.camera();
        self.perceive(frame)?;
        self.fuse(frame, &camera, &pose);
        let front = self.free.corridor_free_distance(0.0);
        let decision = self.decide(frame, camera, pose)?;
        // Safety: never drive into what depth shows inside the stopping distance.
        let (v, limited) = self.safety_limit(decision.v_mps, decision.w_radps, decision.stop_margin_m, front);
        let command = self.robot.drive.limit(v, decision.w_radps);
        self.record(frame, odom, decision.record, limited, front);
        if self.perception.depth.uses_previous_frame() {
            match &mut self.previous {
                Some(p) => p.clone_from(frame),
                None => self.previous = Some(frame.clone()),
            }
        }
        Ok(StepOutput {
            command,
            state: self.debug.state.clone(),
            done: decision.done,
            alerts: decision.alerts,
        })
    }

    /// A frame whose image disagrees with its intrinsics, a clock that runs
    /// backwards, or a frame from the future is an error.
    fn check_input(&self, input: &SensorInput<'_>) -> Result<(), NavError> {
        let frame = input.frame;
        let (w, h) = frame.rgb.dimensions();
        if w == 0 || h == 0 || w != frame.intrinsics.width_px || h != frame.intrinsics.height_px {
            return Err(NavError::BadInput {
                seq: frame.seq,
                reason: format!(
                    "image is {w}x{h} but the intrinsics say {}x{}",
                    frame.intrinsics.width_px, frame.intrinsics.height_px
                ),
            });
        }
        let now = input.now_secs;
        if !now.is_finite() || self.last_now.is_some_and(|t| now < t) {
            return Err(NavError::BadInput {
                seq: frame.seq,
                reason: format!("the clock went backwards or is not finite ({now})"),
            });
        }
        if !frame.stamp_secs.is_finite() || frame.stamp_secs > now + 1e-6 {
            return Err(NavError::BadInput {
                seq: frame.seq,
                reason: format!(
                    "capture time {} is not finite or after the step's time {now}",
                    frame.stamp_secs
                ),
            });
        }
        Ok(())
    }

    /// Depth, from the sensor or estimated from the image(s), and for a
    /// sweep the litter and what the declared obstacle sources read (the
    /// floor-obstacle detector, the segmentation): independent of each
    /// other, so optionally on two threads.
    fn perceive(&mut self, frame: &Frame) -> Result<(), NavError> {
        let sweeping = matches!(self.behavior, Behavior::Sweep(_));
        let sources = self.cfg.free_space.sources;
        let want_objects = sweeping && sources.declared().any(|(s, _)| s.needs_obstacle_detector());
        let want_seg = sweeping
            && sources
                .declared()
                .any(|(s, r)| s.needs_segmentation() || r.clearing == Clearing::DepthAndSegmentation);
        let Perception {
            litter: litter_detector,
            wall_objects,
            segmenter,
            depth,
        } = &mut self.perception;
        let prev = if depth.uses_previous_frame() {
            self.previous.as_ref()
        } else {
            None
        };
        let Percepts {
            depth: depth_out,
            segmentation: seg_out,
            ..
        } = &mut self.percepts;
        let seg_job = segmenter.as_mut().filter(|_| want_seg);
        // Two independent halves of about equal cost on the shipped networks:
        // depth and litter, segmentation and obstacle boxes.
        let mut worker = move || -> Result<_, PerceptionError> {
            depth.estimate(frame, prev, depth_out)?;
            let litter = match litter_detector.as_mut() {
                Some(d) if sweeping => d.detect(frame)?,
                _ => Vec::new(),
            };
            Ok(litter)
        };
        let floor_and_obstacles = move || -> Result<_, PerceptionError> {
            let segmented = match seg_job {
                Some(s) => {
                    s.segment(frame, seg_out.get_or_insert_with(SegMask::default))?;
                    true
                }
                None => false,
            };
            let objects = match wall_objects.as_mut() {
                Some(d) if want_objects => Some(d.detect(frame, None)?),
                _ => None,
            };
            Ok((segmented, objects))
        };
        let (litter, rest) = if self.cfg.parallel_perception && sweeping {
            std::thread::scope(|scope| {
                let handle = scope.spawn(worker);
                let rest = floor_and_obstacles();
                let litter = handle.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
                (litter, rest)
            })
        } else {
            (worker(), floor_and_obstacles())
        };
        let percepts = &mut self.percepts;
        percepts.litter = litter?;
        let (segmented, objects) = rest?;
        percepts.segmented = segmented;
        percepts.obstacle_boxes = objects;
        if !percepts.depth.same_size(&frame.rgb) {
            return Err(NavError::BadInput {
                seq: frame.seq,
                reason: format!(
                    "depth estimator `{}` returned the wrong size",
                    self.perception.depth.name()
                ),
            });
        }
        if let Some(p) = &self.cfg.depth_repair {
            depth_repair::fill_holes(&mut percepts.depth, p);
        }
        Ok(())
    }

    /// The declared obstacle sources' points of this frame
    /// ([`Observations`]), then the obstacle memory's update with them.
    fn fuse(&mut self, frame: &Frame, camera: &crate::geometry::CameraModel, pose: &Pose2) {
        let sources = self.cfg.free_space.sources;
        let percepts = &self.percepts;
        let floor = percepts.floor();
        let width_px = frame.intrinsics.width_px;
        self.observations.clear();
        self.floor_obstacle_boxes.clear();
        if let Some(objects) = &percepts.obstacle_boxes {
            // Dustbins and plant pots stand on a solid base the camera sees;
            // furniture may stand on thin legs.
            let solid = |o: &&Detection<WallObjectClass>| o.class == WallObjectClass::DustbinPlantPot;
            for (is_solid, feet) in [(false, ObstacleSource::BoxFeet), (true, ObstacleSource::SolidFeet)] {
                let mut points = std::mem::take(self.observations.points_mut(feet));
                let mut baseless = std::mem::take(self.observations.points_mut(ObstacleSource::BaselessBox));
                obstacle_feet(
                    objects.iter().filter(|o| solid(o) == is_solid),
                    camera,
                    width_px,
                    floor,
                    &mut points,
                    sources.baseless_box.is_some().then_some(&mut baseless),
                );
                *self.observations.points_mut(feet) = points;
                *self.observations.points_mut(ObstacleSource::BaselessBox) = baseless;
            }
            self.floor_obstacle_boxes
                .extend(objects.iter().filter(|o| o.class.is_floor_obstacle()).map(|o| o.bbox));
        }
        if let Some(seg) = floor {
            let mut edge = std::mem::take(self.observations.points_mut(ObstacleSource::FloorEdge));
            let mut bases = std::mem::take(self.observations.points_mut(ObstacleSource::BoxedBase));
            floor_edge_points(
                seg,
                &percepts.litter,
                camera,
                &mut edge,
                &self.floor_obstacle_boxes,
                &mut bases,
            );
            *self.observations.points_mut(ObstacleSource::FloorEdge) = edge;
            *self.observations.points_mut(ObstacleSource::BoxedBase) = bases;
        }
        self.free.update_with(
            &percepts.depth,
            camera,
            pose,
            frame.stamp_secs,
            &self.observations,
            floor,
        );
    }

    /// The mission's decision on this frame: the sweep on the depth map's
    /// superpixels, or wall following on the segmentation and the wall
    /// objects (perceived here, after the obstacle memory's update).
    fn decide(
        &mut self,
        frame: &Frame,
        camera: crate::geometry::CameraModel,
        pose: Pose2,
    ) -> Result<Decision, NavError> {
        match &mut self.behavior {
            Behavior::Sweep(sweep) => {
                let percepts = &mut self.percepts;
                let w = frame.intrinsics.width_px;
                let sp = &mut percepts.superpixels;
                let scale = w.div_ceil(self.cfg.slic_max_width_px.max(8)).max(1);
                percepts.superpixel_scale = scale;
                if scale == 1 {
                    let rgb = (self.cfg.slic.color_weight > 0.0).then_some(&frame.rgb);
                    self.slic.segment(&percepts.depth, rgb, sp)?;
                } else {
                    downsample_depth(&percepts.depth, scale, &mut self.small_depth);
                    let rgb = if self.cfg.slic.color_weight > 0.0 {
                        downsample_rgb(&frame.rgb, scale, &mut self.small_rgb);
                        Some(&self.small_rgb)
                    } else {
                        None
                    };
                    self.slic.segment(&self.small_depth, rgb, sp)?;
                    let f = scale as f32;
                    for st in &mut sp.stats {
                        st.centroid_x_px *= f;
                        st.centroid_y_px *= f;
                        st.x_min *= scale;
                        st.y_min *= scale;
                        st.x_max = st.x_max * scale + scale - 1;
                        st.y_max = st.y_max * scale + scale - 1;
                    }
                }
                let (imin, imax) = match self.robot.intake {
                    Some([a, b]) => (Vec2::from(a), Vec2::from(b)),
                    None => (Vec2::ZERO, Vec2::ZERO),
                };
                let d = sweep.step(&SweepInput {
                    stamp_secs: frame.stamp_secs,
                    odom_from_robot: pose,
                    camera,
                    detections: &percepts.litter,
                    depth: Some(&percepts.depth),
                    superpixels: sp,
                    free: &self.free,
                    intake_min: imin,
                    intake_max: imax,
                });
                Ok(Decision {
                    v_mps: d.v_mps,
                    w_radps: d.w_radps,
                    stop_margin_m: d.stop_margin_m,
                    done: false,
                    alerts: Vec::new(),
                    record: Decided::Sweep {
                        state: sweep.state().name().to_string(),
                        events: sweep.events().to_vec(),
                        decision: d,
                    },
                })
            }
            Behavior::Follow(follower) => {
                let percepts = &mut self.percepts;
                let seg = percepts.segmentation.get_or_insert_with(SegMask::default);
                let segmenter = self.perception.segmenter.as_mut();
                let objects = match self.perception.wall_objects.as_mut() {
                    // The detector only filters by the mask afterwards: run it
                    // beside the segmenter, then filter.
                    Some(d) if self.cfg.parallel_perception && segmenter.is_some() && d.filters_after_detection() => {
                        let (segmented, detected) = std::thread::scope(|scope| {
                            let handle = scope.spawn(|| d.detect(frame, None));
                            let segmented = segmenter.map_or(Ok(()), |s| s.segment(frame, seg));
                            let detected = handle.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
                            (segmented, detected)
                        });
                        segmented?;
                        let mut objects = detected?;
                        if seg.same_size(&frame.rgb) {
                            d.filter_by_segmentation(&mut objects, seg);
                        }
                        objects
                    }
                    d => {
                        if let Some(s) = segmenter {
                            s.segment(frame, seg)?;
                        }
                        match d {
                            Some(d) => d.detect(frame, Some(seg))?,
                            None => Vec::new(),
                        }
                    }
                };
                let d = follower.step(&FollowInput {
                    stamp_secs: frame.stamp_secs,
                    odom_from_robot: pose,
                    camera,
                    segmentation: seg,
                    depth: &percepts.depth,
                    detections: &objects,
                    free: &self.free,
                    body_radius_m: f64::from(self.robot.body_radius_m),
                });
                percepts.wall_objects = objects;
                Ok(Decision {
                    v_mps: d.v_mps,
                    w_radps: d.w_radps,
                    stop_margin_m: 0.05,
                    done: matches!(follower.state(), crate::wallfollow::FollowState::Done),
                    alerts: d.new_alerts.clone(),
                    record: Decided::Follow {
                        state: follower.state().name().to_string(),
                        decision: d,
                    },
                })
            }
        }
    }

    /// Fills the debug record from what the stages perceived and decided:
    /// a snapshot for pictures and logs, never read by a decision.
    fn record(&mut self, frame: &Frame, odometry: Odometry, decided: Decided, limited: Option<f64>, front_m: f32) {
        let p = &self.percepts;
        let d = &mut self.debug;
        d.depth.clone_from(&p.depth);
        d.segmentation.clone_from(&p.segmentation);
        match decided {
            Decided::Sweep {
                state,
                events,
                decision,
            } => {
                d.litter.clone_from(&p.litter);
                if let Some(objects) = &p.obstacle_boxes {
                    d.wall_objects.clone_from(objects);
                }
                match &mut d.superpixels {
                    Some(sp) => sp.clone_from(&p.superpixels),
                    None => d.superpixels = Some(p.superpixels.clone()),
                }
                d.superpixel_scale = p.superpixel_scale;
                d.sweep_events = events;
                d.free_direction = decision.free_direction;
                d.state = state;
                d.sweep = Some(decision);
            }
            Decided::Follow { state, decision } => {
                d.wall_objects.clone_from(&p.wall_objects);
                d.state = state;
                d.follow = Some(decision);
            }
        }
        d.refused = None;
        d.seq = frame.seq;
        d.stamp_secs = frame.stamp_secs;
        d.odometry = odometry;
        d.safety_limited_mps = limited;
        d.front_clearance_m = front_m;
    }

    /// Caps forward speed so the robot can stop (at the braking share of its
    /// deceleration limit, allowing for the time until the next command) before
    /// the first obstacle in the corridor it is about to sweep. Reversing is
    /// not allowed: the camera cannot see behind. `front_m` is this frame's
    /// free distance straight ahead.
    fn safety_limit(&self, v: f64, w: f64, margin_m: f64, front_m: f32) -> (f64, Option<f64>) {
        let decel_mps2 =
            self.robot.drive.max_wheel_accel_radps2 * self.robot.drive.wheel_radius_m * self.cfg.braking_share;
        safe_forward_speed(
            |heading_rad| self.free.corridor_free_distance(heading_rad),
            v,
            w,
            margin_m,
            front_m,
            decel_mps2,
            2.0 * self.frame_period_secs,
        )
    }
}

/// [`Navigator::safety_limit`] over any corridor: `corridor_free_m(heading_rad)`
/// is the free distance of the corridor the body sweeps along that heading
/// (robot frame), `front_m` this frame's straight ahead, `decel_mps2` the
/// braking deceleration and `horizon_secs` the time until the next command
/// can act. Returns the speed and, when it had to cap it, the cap.
///
/// A turning robot is checked along two corridors: its current heading and
/// the heading it turns to in `max(horizon, 0.5 s)` / 2 (something beside
/// the body on the outside of the turn lies in the first only). For a round
/// body at the speeds and turn rates the sweep commands, that catches every
/// point the body would touch on its arc before it stops; the unit test
/// `the_safety_limit_stops_short_of_any_point_the_turning_body_would_meet`
/// checks it against the true arcs. Faster and tighter (0.7 m/s at 0.4
/// rad/s and more) it does not, and an arc-swept check would be needed.
fn safe_forward_speed(
    corridor_free_m: impl Fn(f32) -> f32,
    v: f64,
    w: f64,
    margin_m: f64,
    front_m: f32,
    decel_mps2: f64,
    horizon_secs: f64,
) -> (f64, Option<f64>) {
    if v <= 0.0 {
        return (0.0, (v < 0.0).then_some(0.0));
    }
    let heading = (0.5 * w * horizon_secs.max(0.5)) as f32;
    let clearance = f64::from(corridor_free_m(heading).min(front_m));
    let (a, horizon) = (decel_mps2, horizon_secs);
    let room = (clearance - margin_m).max(0.0);
    // v^2 / 2a + v * horizon <= room
    let v_max = (-a * horizon + ((a * horizon).powi(2) + 2.0 * a * room).sqrt()).max(0.0);
    if v > v_max { (v_max, Some(v_max)) } else { (v, None) }
}

/// Block mean of the valid depth pixels (`0.0` when a block has none).
fn downsample_depth(src: &DepthImage, f: u32, out: &mut DepthImage) {
    let (w, h) = src.dimensions();
    let (sw, sh) = (w.div_ceil(f), h.div_ceil(f));
    out.reset(sw, sh, 0.0);
    let f = f as usize;
    let mut sums = vec![0.0f32; sw as usize];
    let mut counts = vec![0u32; sw as usize];
    for (by, dst) in out.pixels_mut().chunks_exact_mut(sw as usize).enumerate() {
        sums.fill(0.0);
        counts.fill(0);
        // Row by row, each block's valid samples are added in the same order
        // (rows, then columns) as a per-block loop would; invalid ones add 0.
        for y in by * f..((by + 1) * f).min(h as usize) {
            for ((chunk, sum), n) in src.row(y as u32).chunks(f).zip(&mut sums).zip(&mut counts) {
                for &d in chunk {
                    let valid = d > 0.0;
                    *sum += if valid { d } else { 0.0 };
                    *n += u32::from(valid);
                }
            }
        }
        for ((o, sum), n) in dst.iter_mut().zip(&sums).zip(&counts) {
            *o = if *n > 0 { sum / *n as f32 } else { 0.0 };
        }
    }
}

fn downsample_rgb(src: &crate::image::RgbImage, f: u32, out: &mut crate::image::RgbImage) {
    let (w, h) = src.dimensions();
    let (sw, sh) = (w.div_ceil(f), h.div_ceil(f));
    let mut acc = vec![[0u32; 4]; (sw * sh) as usize];
    for y in 0..h {
        let base = (y / f) as usize * sw as usize;
        for (x, p) in src.row(y).iter().enumerate() {
            let a = &mut acc[base + x / f as usize];
            a[0] += u32::from(p[0]);
            a[1] += u32::from(p[1]);
            a[2] += u32::from(p[2]);
            a[3] += 1;
        }
    }
    out.reset(sw, sh, [0, 0, 0]);
    for (o, a) in out.pixels_mut().iter_mut().zip(acc) {
        let n = a[3].max(1);
        *o = [(a[0] / n) as u8, (a[1] / n) as u8, (a[2] / n) as u8];
    }
}

/// Floor points along the bottom edges of detected floor obstacles (robot
/// frame), about one per 2 % of the image width, within 4 m. With a floor
/// segmentation of the frame, a point is kept only where something other
/// than floor stands at the box's bottom edge (within half a step either
/// side and a few rows up): a box whose bottom edge is all floor (a doorway
/// the detector took for furniture, or light legs on a light floor) stands
/// on nothing there, and gives its whole bottom edge to `baseless` when
/// that is asked for, nothing otherwise.
fn obstacle_feet<'a>(
    objects: impl IntoIterator<Item = &'a Detection<WallObjectClass>>,
    camera: &crate::geometry::CameraModel,
    width_px: u32,
    floor: Option<&SegMask>,
    out: &mut Vec<Vec2>,
    mut baseless: Option<&mut Vec<Vec2>>,
) {
    let step = (width_px / 50).max(1);
    let height_px = camera.intrinsics.height_px as f32;
    let floor = floor.filter(|m| m.dimensions() == (camera.intrinsics.width_px, camera.intrinsics.height_px));
    let stands = |u: f32, v: f32| {
        let Some(m) = floor else {
            return true;
        };
        let (w, h) = m.dimensions();
        let (u, v) = (u as i64, (v as i64).min(i64::from(h) - 1));
        let half = i64::from(step.div_ceil(2));
        let rise = i64::from((h / 30).max(2));
        let px = m.pixels();
        ((v - rise).max(0)..=v).any(|y| {
            ((u - half).max(0)..=(u + half).min(i64::from(w) - 1))
                .any(|x| px[(y * i64::from(w) + x) as usize] != SegClass::Floor)
        })
    };
    for o in objects {
        if !o.class.is_floor_obstacle() {
            continue;
        }
        let b = o.bbox;
        let v = b.y_max.min(height_px - 0.5);
        if let Some(plain) = baseless.as_mut()
            && floor.is_some()
        {
            // Nothing but floor under the whole bottom edge: legs the
            // segmentation does not see, or no object at all.
            let mut u = b.x_min.max(0.0);
            let mut any = false;
            while u <= b.x_max && !any {
                any = stands(u, v);
                u += step as f32;
            }
            if !any {
                let mut u = b.x_min.max(0.0);
                while u <= b.x_max {
                    if let Some(p) = camera.floor_point(u, v)
                        && p.length_squared() < 16.0
                    {
                        plain.push(p);
                    }
                    u += step as f32;
                }
                continue;
            }
        }
        let mut u = b.x_min.max(0.0);
        while u <= b.x_max {
            if stands(u, v)
                && let Some(p) = camera.floor_point(u, v)
                && p.length_squared() < 16.0
            {
                out.push(p);
            }
            u += step as f32;
        }
    }
}

/// For each sampled column, the first pixel above the floor region seen
/// from the bottom of the image, when what stands there rises (little floor
/// in the rows above it) and is not inside a litter box: its floor point, in
/// the robot frame, within 4 m. A column whose bottom pixel is not floor
/// gives the image's nearest floor point (the obstacle is at least that near).
/// A foot (floor seen below it) inside one of `boxes`, or a few rows below
/// one, goes to `bases` instead of `out`.
fn floor_edge_points(
    seg: &SegMask,
    litter: &[Detection<LitterClass>],
    camera: &crate::geometry::CameraModel,
    out: &mut Vec<Vec2>,
    boxes: &[BoundingBox],
    bases: &mut Vec<Vec2>,
) {
    let (w, h) = seg.dimensions();
    if w == 0 || h < 8 {
        return;
    }
    // A learned box's bottom edge may sit a few rows above the foot.
    let below_box_px = (h / 30).max(2) as f32;
    let step = (w / 80).max(1);
    let rise = (h / 12).max(3) as i64;
    let px = seg.pixels();
    let floor = |u: u32, v: i64| px[v as usize * w as usize + u as usize] == SegClass::Floor;
    for u in (0..w).step_by(step as usize) {
        let mut v = h as i64 - 1;
        while v >= 0 && floor(u, v) {
            v -= 1;
        }
        if v < 0 {
            continue;
        }
        // Something that rises: at most a third of the next rows up are floor.
        let above = (v - rise + 1).max(0);
        let floor_above = (above..=v).filter(|&y| floor(u, y)).count() as i64;
        if floor_above * 3 > v - above + 1 {
            continue;
        }
        let (uf, vf) = (u as f32 + 0.5, v as f32 + 1.0);
        let in_litter = litter
            .iter()
            .any(|d| uf >= d.bbox.x_min && uf <= d.bbox.x_max && vf >= d.bbox.y_min - 2.0 && vf <= d.bbox.y_max + 2.0);
        if in_litter {
            continue;
        }
        // Floor seen below it: a foot, not only the nearest floor in view.
        let foot_in_view = vf < h as f32;
        let vf = vf.min(h as f32 - 0.5);
        if let Some(p) = camera.floor_point(uf, vf)
            && p.length_squared() < 16.0
        {
            let in_box = boxes
                .iter()
                .any(|b| uf >= b.x_min && uf <= b.x_max && vf >= b.y_min && vf <= b.y_max + below_box_px);
            if foot_in_view && in_box {
                bases.push(p);
            } else {
                out.push(p);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CameraIntrinsics, CameraModel, robot_from_camera_pan_tilt};
    use crate::perception::BoundingBox;
    use glam::Vec3;

    #[test]
    fn the_safety_limit_stops_short_of_any_point_the_turning_body_would_meet() {
        // TurtleBot2 (assets/robots/turtlebot2.toml): body radius, wheel
        // radius and wheel acceleration; the navigator's braking share and
        // the corridor's margin; commands up to the sweep's fastest.
        let body_m = 0.176f32;
        let half = body_m + FreeSpaceConfig::default().clearance_margin_m;
        let decel = 28.6 * 0.035 * NavigatorConfig::default().braking_share;
        let horizon = 0.2;
        let sweep = SweepConfig::default();
        let v_top = sweep.cruise_speed_mps.max(sweep.approach_speed_mps);
        let w_top = sweep.turn_rate_radps.max(sweep.inspect_turn_rate_radps).max(1.5);
        // One obstacle point: the free distance of the corridor along a heading,
        // as the planner measures it.
        let corridor = |p: Vec2, heading: f32| {
            let dir = Vec2::from_angle(heading);
            let (along, cross) = (p.dot(dir), p.perp_dot(dir).abs());
            if along <= 0.0 || cross >= half {
                4.0
            } else {
                (along - (half * half - cross * cross).sqrt()).max(0.0)
            }
        };
        let mut checked = 0;
        for margin in [sweep.stop_margin_m, sweep.creep_margin_m, 0.0] {
            for iv in 1..=6 {
                let v = v_top * f64::from(iv) / 6.0;
                for iw in -10..=10 {
                    let w = w_top * f64::from(iw) / 10.0;
                    for ix in -32..=32 {
                        for iy in -32..=32 {
                            let p = Vec2::new(ix as f32 * 0.025, iy as f32 * 0.025);
                            if p.length() <= body_m + 0.005 {
                                continue;
                            }
                            let (v_safe, _) =
                                safe_forward_speed(|h| corridor(p, h), v, w, margin, corridor(p, 0.0), decel, horizon);
                            // The arc the body then drives before it can stop.
                            let travel = v_safe * v_safe / (2.0 * decel) + v_safe * horizon;
                            for k in 0..=40 {
                                let s = travel * f64::from(k) / 40.0;
                                let centre = if w.abs() < 1e-9 || v_safe <= 0.0 {
                                    Vec2::new(s as f32, 0.0)
                                } else {
                                    let r = v_safe / w;
                                    let th = s / r;
                                    Vec2::new((r * th.sin()) as f32, (r * (1.0 - th.cos())) as f32)
                                };
                                assert!(
                                    centre.distance(p) >= body_m,
                                    "v {v:.3} -> {v_safe:.3} m/s at w {w:+.2} rad/s (stop margin {margin} m): \
                                     the body meets {p:?} after {s:.3} m"
                                );
                            }
                            checked += 1;
                        }
                    }
                }
            }
        }
        assert!(checked > 100_000, "{checked}");
    }

    #[test]
    fn depth_downsampling_matches_the_per_block_mean_bit_for_bit() {
        for (w, h, f) in [
            (320u32, 240u32, 2u32),
            (161, 121, 2),
            (100, 37, 3),
            (9, 5, 4),
            (7, 7, 1),
        ] {
            let px: Vec<f32> = (0..w * h)
                .map(|i| {
                    let x = (i.wrapping_mul(2654435761) >> 8) as f32 / 16_777_216.0;
                    if x < 0.15 { 0.0 } else { 0.3 + 7.0 * x }
                })
                .collect();
            let src = DepthImage::from_vec(w, h, px).expect("size");
            let mut out = DepthImage::default();
            downsample_depth(&src, f, &mut out);
            let (sw, sh) = (w.div_ceil(f), h.div_ceil(f));
            assert_eq!(out.dimensions(), (sw, sh));
            for by in 0..sh {
                for bx in 0..sw {
                    let (mut sum, mut n) = (0.0f32, 0u32);
                    for y in by * f..((by + 1) * f).min(h) {
                        for x in bx * f..((bx + 1) * f).min(w) {
                            let d = *src.get(x, y).expect("px");
                            if d > 0.0 {
                                sum += d;
                                n += 1;
                            }
                        }
                    }
                    let want = if n > 0 { sum / n as f32 } else { 0.0 };
                    assert_eq!(
                        out.get(bx, by).expect("px").to_bits(),
                        want.to_bits(),
                        "{w}x{h}/{f} at {bx},{by}"
                    );
                }
            }
        }
    }

    fn camera() -> CameraModel {
        CameraModel {
            intrinsics: CameraIntrinsics::from_hfov(160, 120, 60f32.to_radians()),
            robot_from_camera: robot_from_camera_pan_tilt(Vec3::new(0.1, 0.0, 0.3), 0.0, -0.3),
        }
    }

    /// Floor below row `floor_from`, wall above it.
    fn wall_at_row(floor_from: u32) -> SegMask {
        let mut m = SegMask::filled(160, 120, SegClass::Wall);
        for (i, p) in m.pixels_mut().iter_mut().enumerate() {
            if i as u32 / 160 >= floor_from {
                *p = SegClass::Floor;
            }
        }
        m
    }

    #[test]
    fn floor_edge_points_lie_on_the_wall_base() {
        let cam = camera();
        let mut out = Vec::new();
        floor_edge_points(&wall_at_row(70), &[], &cam, &mut out, &[], &mut Vec::new());
        assert_eq!(out.len(), 80, "one point per sampled column");
        let expect = cam.floor_point(80.5, 70.0).expect("floor");
        for p in &out {
            assert!((p.x - expect.x).abs() < 1e-3, "{p:?} vs {expect:?}");
        }
        // A litter box over the edge hides those columns.
        let litter = [Detection {
            bbox: BoundingBox {
                x_min: 40.0,
                y_min: 60.0,
                x_max: 80.0,
                y_max: 75.0,
            },
            class: LitterClass::Paper,
            score: 0.9,
        }];
        out.clear();
        floor_edge_points(&wall_at_row(70), &litter, &cam, &mut out, &[], &mut Vec::new());
        assert_eq!(out.len(), 60);
    }

    #[test]
    fn floor_edges_inside_a_floor_obstacle_box_are_its_bases() {
        let cam = camera();
        let edges = |mask: &SegMask, b: BoundingBox| {
            let (mut out, mut bases) = (Vec::new(), Vec::new());
            floor_edge_points(mask, &[], &cam, &mut out, &[b], &mut bases);
            let mut plain = Vec::new();
            floor_edge_points(mask, &[], &cam, &mut plain, &[], &mut Vec::new());
            assert_eq!(out.len() + bases.len(), plain.len(), "each point goes one way");
            (out.len(), bases.len())
        };
        let bbox = |y_max: f32| BoundingBox {
            x_min: 40.0,
            y_min: 30.0,
            x_max: 80.0,
            y_max,
        };
        // The floor ends at row 70: columns 40 to 80 (every other one).
        assert_eq!(edges(&wall_at_row(70), bbox(70.0)), (60, 20));
        // A box whose bottom edge sits four rows (a thirtieth) above the foot still holds it...
        assert_eq!(edges(&wall_at_row(70), bbox(66.0)), (60, 20));
        // ...one that ends higher does not.
        assert_eq!(edges(&wall_at_row(70), bbox(65.0)), (80, 0));
        // No floor below it in view: the nearest floor in view is no foot.
        let all_other = SegMask::filled(160, 120, SegClass::Other);
        assert_eq!(edges(&all_other, bbox(119.0)), (80, 0));
    }

    #[test]
    fn flat_blobs_on_the_floor_and_floor_to_the_horizon_give_no_points() {
        let cam = camera();
        let mut out = Vec::new();
        // All floor: nothing stands anywhere.
        floor_edge_points(
            &SegMask::filled(160, 120, SegClass::Floor),
            &[],
            &cam,
            &mut out,
            &[],
            &mut Vec::new(),
        );
        assert!(out.is_empty());
        // A two-row stripe of "other" inside the floor (a rug edge, a stain)
        // does not rise: floor continues right above it.
        let mut m = wall_at_row(20);
        for (i, p) in m.pixels_mut().iter_mut().enumerate() {
            if (90..92).contains(&(i as u32 / 160)) {
                *p = SegClass::Other;
            }
        }
        floor_edge_points(&m, &[], &cam, &mut out, &[], &mut Vec::new());
        let near = cam.floor_point(80.5, 92.0).expect("floor");
        assert!(
            out.iter().all(|p| p.x > near.x + 0.2),
            "stripe taken for an obstacle: {out:?}"
        );
    }

    #[test]
    fn obstacle_feet_follow_the_bottom_edge_of_floor_obstacles_only() {
        let cam = camera();
        let bbox = BoundingBox {
            x_min: 50.0,
            y_min: 40.0,
            x_max: 110.0,
            y_max: 90.0,
        };
        let objects = [
            Detection {
                bbox,
                class: WallObjectClass::Furniture,
                score: 0.8,
            },
            Detection {
                bbox,
                class: WallObjectClass::FireExtinguisher,
                score: 0.8,
            },
        ];
        let mut out = Vec::new();
        obstacle_feet(&objects, &cam, 160, None, &mut out, None);
        assert!(!out.is_empty());
        let foot = cam.floor_point(80.0, 90.0).expect("floor");
        for p in &out {
            assert!((p.x - foot.x).abs() < 1e-3);
            assert!(p.y.abs() <= cam.floor_point(50.0, 90.0).expect("floor").y.abs() + 1e-3);
        }
        // Only the furniture box: 60 px at one point per 3 px.
        assert_eq!(out.len(), 21);
    }

    #[test]
    fn obstacle_feet_need_something_standing_on_the_segmented_floor() {
        let cam = camera();
        let doorway = [Detection {
            bbox: BoundingBox {
                x_min: 50.0,
                y_min: 10.0,
                x_max: 110.0,
                y_max: 90.0,
            },
            class: WallObjectClass::Furniture,
            score: 0.8,
        }];
        // Floor from row 40 down: the box's bottom edge is all floor (a
        // doorway taken for furniture), so it stands on nothing.
        let mut mask = wall_at_row(40);
        let mut out = Vec::new();
        obstacle_feet(&doorway, &cam, 160, Some(&mask), &mut out, None);
        assert!(out.is_empty(), "{out:?}");
        // Asked for them (the `baseless_box` source), its whole bottom edge gives plain points instead.
        let mut plain = Vec::new();
        obstacle_feet(&doorway, &cam, 160, Some(&mask), &mut out, Some(&mut plain));
        assert!(out.is_empty(), "{out:?}");
        assert_eq!(plain.len(), 21);
        let edge = cam.floor_point(80.0, 90.0).expect("floor");
        assert!(plain.iter().all(|p| (p.x - edge.x).abs() < 1e-3), "{plain:?}");
        // One leg, two pixels wide at columns 80-81, reaching the edge: feet
        // only beside it.
        for y in 40..=90 {
            for x in 80..=81 {
                mask.pixels_mut()[y * 160 + x] = SegClass::Other;
            }
        }
        let mut plain = Vec::new();
        obstacle_feet(&doorway, &cam, 160, Some(&mask), &mut out, Some(&mut plain));
        assert!(!out.is_empty());
        assert!(plain.is_empty(), "it stands on something: {plain:?}");
        let (left, right) = (
            cam.floor_point(77.0, 90.0).expect("floor"),
            cam.floor_point(85.0, 90.0).expect("floor"),
        );
        for p in &out {
            assert!(p.y <= left.y + 1e-3 && p.y >= right.y - 1e-3, "{p:?} beside the leg");
        }
        // Without a mask (or one of another size) every column counts.
        let mut all = Vec::new();
        obstacle_feet(&doorway, &cam, 160, None, &mut all, None);
        let mut other_size = Vec::new();
        obstacle_feet(
            &doorway,
            &cam,
            160,
            Some(&SegMask::filled(80, 60, SegClass::Floor)),
            &mut other_size,
            None,
        );
        assert_eq!(all.len(), 21);
        assert_eq!(other_size, all);
    }
}
