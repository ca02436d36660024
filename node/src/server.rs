//! The navigator node: one [`Navigator`] served over Zenoh.
//!
//! The node listens (on loopback unless told otherwise), declares its
//! liveliness token, answers `navigator/setup` by building a navigator for
//! the robot that asked, and steps it on each `joint_states` with the newest
//! frame whose parts have all arrived. Every message is checked first — the
//! key in its attachment, its size, its CDR, the frame's size against the
//! setup's camera — and a refused one is logged with its reason while the
//! node goes on serving. When several steps queue up (a slow network), only
//! the newest is run.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use navigator::frame::{SensorInput, stamp_secs};
use navigator::image::DepthImage;
use navigator::perception::{
    DepthEstimator, Detection, LitterClass, LitterDetector, PerceptionError, SegMask, SensorDepth, WallFloorSegmenter,
    WallObjectClass, WallObjectDetector,
};
use navigator::{Frame, Navigator, Perception};
use zenoh::Wait;
use zenoh::qos::CongestionControl;
use zenoh::query::Query;
use zenoh::sample::{Locality, Sample};

use crate::models::ModelSet;
use crate::protocol::{
    self, DepthSource, FramePart, Keys, ModuleSource, RobotDetections, Setup, SetupReply, StepReply, StepResult, Topic,
};
use crate::wire::{Message, StringMsg};

/// How the node is run.
#[derive(Clone, Debug)]
pub struct NodeConfig {
    /// Endpoints to listen on (`tcp/127.0.0.1:7447`).
    pub listen: Vec<String>,
    pub namespace: String,
    /// The key peers must present (in each message's attachment); `None`
    /// accepts any peer that can reach the endpoint.
    pub key: Option<String>,
    pub max_message_bytes: usize,
    /// The model folder for modules the node runs.
    pub models_dir: Option<PathBuf>,
}

impl Default for NodeConfig {
    fn default() -> Self {
        Self {
            listen: vec![protocol::DEFAULT_ENDPOINT.into()],
            namespace: protocol::DEFAULT_NAMESPACE.into(),
            key: None,
            max_message_bytes: protocol::DEFAULT_MAX_MESSAGE_BYTES,
            models_dir: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    #[error("{0}")]
    Config(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn zerr(e: impl std::fmt::Display) -> NodeError {
    NodeError::Zenoh(e.to_string())
}

/// A Zenoh configuration: peer mode, no multicast scouting, the given
/// endpoints, and retries with backoff (1 s doubling to 4 s) for both.
pub fn zenoh_config(listen: &[String], connect: &[String], max_message_bytes: usize) -> Result<zenoh::Config, String> {
    let mut c = zenoh::Config::default();
    let mut set = |key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| format!("zenoh setting {key} = {value}: {e}"))
    };
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    set("mode", "\"peer\"".into())?;
    set("scouting/multicast/enabled", "false".into())?;
    set("listen/endpoints", list(listen))?;
    set("connect/endpoints", list(connect))?;
    let retry = "{ period_init_ms: 250, period_max_ms: 4000, period_increase_factor: 2 }".to_string();
    set("listen/retry", retry.clone())?;
    set("connect/retry", retry)?;
    // Keep retrying a peer that is not up yet rather than failing the open.
    set("connect/timeout_ms", "-1".into())?;
    set("connect/exit_on_failure", "false".into())?;
    // The transport drops whatever exceeds four times the node's limit
    // before it is reassembled; the node refuses and logs the rest.
    set(
        "transport/link/rx/max_message_size",
        max_message_bytes.saturating_mul(4).to_string(),
    )?;
    Ok(c)
}

enum Event {
    Sample {
        key: String,
        payload: Vec<u8>,
        attachment: Option<Vec<u8>>,
    },
    Setup(Query),
    Summary(Query),
}

/// What robot-side perception delivered for the frame being stepped.
#[derive(Debug, Default)]
struct Delivered {
    stamp_nanos: i64,
    depth: Option<DepthImage>,
    segmentation: Option<SegMask>,
    detections: Option<RobotDetections>,
}

type Slot = Arc<Mutex<Delivered>>;

fn lock(slot: &Slot) -> std::sync::MutexGuard<'_, Delivered> {
    slot.lock().unwrap_or_else(PoisonError::into_inner)
}

fn delivered_for<'a>(d: &'a Delivered, frame: &Frame, module: &str) -> Result<&'a Delivered, PerceptionError> {
    if d.stamp_nanos != navigator::frame::stamp_nanos(frame.stamp_secs) {
        return Err(PerceptionError::Mismatch {
            module: module.into(),
            reason: "the robot side's results are for another frame".into(),
        });
    }
    Ok(d)
}

fn missing(module: &str, frame: &Frame, what: &'static str) -> PerceptionError {
    PerceptionError::MissingInput {
        module: module.into(),
        seq: frame.seq,
        what,
    }
}

/// Perception modules whose results arrive with the frame.
struct RobotLitter(Slot);
struct RobotWallObjects(Slot);
struct RobotSegmenter(Slot);
struct RobotDepth(Slot);

impl LitterDetector for RobotLitter {
    fn name(&self) -> &str {
        "robot"
    }
    fn detect(&mut self, frame: &Frame) -> Result<Vec<Detection<LitterClass>>, PerceptionError> {
        let d = lock(&self.0);
        delivered_for(&d, frame, "robot-side litter detector")?
            .detections
            .as_ref()
            .and_then(|d| d.litter.clone())
            .ok_or_else(|| missing("robot-side litter detector", frame, "litter detections"))
    }
}

impl WallObjectDetector for RobotWallObjects {
    fn name(&self) -> &str {
        "robot"
    }
    fn detect(
        &mut self,
        frame: &Frame,
        _segmentation: Option<&SegMask>,
    ) -> Result<Vec<Detection<WallObjectClass>>, PerceptionError> {
        let d = lock(&self.0);
        delivered_for(&d, frame, "robot-side wall-object detector")?
            .detections
            .as_ref()
            .and_then(|d| d.wall_objects.clone())
            .ok_or_else(|| missing("robot-side wall-object detector", frame, "wall-object detections"))
    }
}

impl WallFloorSegmenter for RobotSegmenter {
    fn name(&self) -> &str {
        "robot"
    }
    fn segment(&mut self, frame: &Frame, out: &mut SegMask) -> Result<(), PerceptionError> {
        let d = lock(&self.0);
        let m = delivered_for(&d, frame, "robot-side segmenter")?
            .segmentation
            .as_ref()
            .ok_or_else(|| missing("robot-side segmenter", frame, "a segmentation mask"))?;
        out.clone_from(m);
        Ok(())
    }
}

impl DepthEstimator for RobotDepth {
    fn name(&self) -> &str {
        "robot"
    }
    fn estimate(
        &mut self,
        frame: &Frame,
        _previous: Option<&Frame>,
        out: &mut DepthImage,
    ) -> Result<(), PerceptionError> {
        let d = lock(&self.0);
        let m = delivered_for(&d, frame, "robot-side depth")?
            .depth
            .as_ref()
            .ok_or_else(|| missing("robot-side depth", frame, "a depth image"))?;
        out.clone_from(m);
        Ok(())
    }
}

/// Builds the perception a setup asks for.
fn build_perception(setup: &Setup, models_dir: Option<&PathBuf>, slot: &Slot) -> Result<Perception, String> {
    let p = &setup.perception;
    let models = || -> Result<ModelSet, String> {
        let dir = models_dir.ok_or("the setup asks the node to run networks, but it was started without --models")?;
        ModelSet::open(dir, p.threads.max(1), || {
            format!("the node's --models is {}", dir.display())
        })
        .map_err(|e| e.to_string())
    };
    let litter: Option<Box<dyn LitterDetector>> = match &p.litter {
        ModuleSource::None => None,
        ModuleSource::Robot => Some(Box::new(RobotLitter(slot.clone()))),
        ModuleSource::Node { model } => Some(Box::new(models()?.litter_named(model).map_err(|e| e.to_string())?)),
    };
    let wall_objects: Option<Box<dyn WallObjectDetector>> = match &p.wall_objects {
        ModuleSource::None => None,
        ModuleSource::Robot => Some(Box::new(RobotWallObjects(slot.clone()))),
        ModuleSource::Node { model } => Some(Box::new(
            models()?.wall_objects_named(model).map_err(|e| e.to_string())?,
        )),
    };
    let segmenter: Option<Box<dyn WallFloorSegmenter>> = match &p.segmenter {
        ModuleSource::None => None,
        ModuleSource::Robot => Some(Box::new(RobotSegmenter(slot.clone()))),
        ModuleSource::Node { model } => Some(Box::new(models()?.segmenter(model).map_err(|e| e.to_string())?)),
    };
    let depth: Box<dyn DepthEstimator> = match &p.depth {
        DepthSource::Sensor => Box::new(SensorDepth {
            repair: setup.navigator.depth_repair,
        }),
        DepthSource::Robot => Box::new(RobotDepth(slot.clone())),
        DepthSource::Node { model } => Box::new(models()?.depth(model).map_err(|e| e.to_string())?),
    };
    Ok(Perception {
        litter,
        wall_objects,
        segmenter,
        depth,
    })
}

/// A robot's run on the node.
struct Run {
    setup: Setup,
    nav: Navigator,
    slot: Slot,
    /// Parts of recent frames, newest last.
    parts: VecDeque<FramePart>,
    seq: u64,
}

/// How many parts of recent frames are kept while a frame assembles.
const KEPT_PARTS: usize = 32;

impl Run {
    fn part<'a>(&'a self, stamp: i64, pick: impl Fn(&'a FramePart) -> bool) -> Option<&'a FramePart> {
        self.parts.iter().rev().find(|p| p.stamp_nanos() == stamp && pick(p))
    }

    /// Steps on the newest complete frame at `now_nanos`.
    fn step(&mut self, now_nanos: i64, encoders: navigator::WheelEncoders) -> StepResult {
        let Some(FramePart::Image { stamp_nanos, rgb }) = self
            .parts
            .iter()
            .rev()
            .find(|p| matches!(p, FramePart::Image { .. }))
            .cloned()
        else {
            return StepResult::Refused {
                reason: "joint_states before any camera image".into(),
            };
        };
        let Some(FramePart::Info { intrinsics, .. }) =
            self.part(stamp_nanos, |p| matches!(p, FramePart::Info { .. })).cloned()
        else {
            return StepResult::Refused {
                reason: format!("the image stamped {stamp_nanos} ns came without camera_info"),
            };
        };
        let depth = match self.part(stamp_nanos, |p| matches!(p, FramePart::Depth { .. })) {
            Some(FramePart::Depth { depth, .. }) => Some(depth.clone()),
            _ if self.setup.camera.has_depth => {
                return StepResult::Refused {
                    reason: format!("the image stamped {stamp_nanos} ns came without its depth image"),
                };
            }
            _ => None,
        };
        {
            let mut d = lock(&self.slot);
            *d = Delivered {
                stamp_nanos,
                ..Delivered::default()
            };
            for p in self.parts.iter().filter(|p| p.stamp_nanos() == stamp_nanos) {
                match p {
                    FramePart::PerceptionDepth { depth, .. } => d.depth = Some(depth.clone()),
                    FramePart::Segmentation { mask, .. } => d.segmentation = Some(mask.clone()),
                    FramePart::Detections(x) => d.detections = Some(x.clone()),
                    _ => {}
                }
            }
        }
        let frame = Frame {
            seq: self.seq,
            stamp_secs: stamp_secs(stamp_nanos),
            rgb,
            depth,
            intrinsics,
            robot_from_camera: self.setup.camera.robot_from_camera,
        };
        self.seq += 1;
        match self.nav.step(SensorInput {
            frame: &frame,
            encoders,
            now_secs: stamp_secs(now_nanos),
        }) {
            Ok(out) => StepResult::Stepped(Box::new(self.nav.step_report(&out))),
            Err(e) => StepResult::Failed { error: e.to_string() },
        }
    }
}

/// Serves until `stop` is set.
pub fn serve(cfg: &NodeConfig, stop: &AtomicBool) -> Result<(), NodeError> {
    let keys = Keys::new(&cfg.namespace).map_err(NodeError::Config)?;
    let zcfg = zenoh_config(&cfg.listen, &[], cfg.max_message_bytes).map_err(NodeError::Config)?;
    let session = zenoh::open(zcfg).wait().map_err(zerr)?;
    let (tx, rx) = mpsc::channel::<Event>();
    let inputs = {
        let tx = tx.clone();
        session
            .declare_subscriber(keys.all())
            .allowed_origin(Locality::Remote)
            .callback(move |s: Sample| {
                let _ = tx.send(Event::Sample {
                    key: s.key_expr().as_str().to_string(),
                    payload: s.payload().to_bytes().into_owned(),
                    attachment: s.attachment().map(|a| a.to_bytes().into_owned()),
                });
            })
            .wait()
            .map_err(zerr)?
    };
    let setup_q = {
        let tx = tx.clone();
        session
            .declare_queryable(keys.key(Topic::Setup))
            .callback(move |q: Query| {
                let _ = tx.send(Event::Setup(q));
            })
            .wait()
            .map_err(zerr)?
    };
    let summary_q = {
        let tx = tx.clone();
        session
            .declare_queryable(keys.key(Topic::Summary))
            .callback(move |q: Query| {
                let _ = tx.send(Event::Summary(q));
            })
            .wait()
            .map_err(zerr)?
    };
    let publisher = |topic: Topic| {
        session
            .declare_publisher(keys.key(topic))
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(zerr)
    };
    let step_pub = publisher(Topic::Step)?;
    let cmd_pub = publisher(Topic::CmdVel)?;
    let wheel_pub = publisher(Topic::WheelCommand)?;
    let _alive = session
        .liveliness()
        .declare_token(keys.key(Topic::Alive))
        .wait()
        .map_err(zerr)?;
    log::info!(
        "serving namespace `{}` on {} (key {}, messages up to {} bytes)",
        cfg.namespace,
        cfg.listen.join(", "),
        if cfg.key.is_some() { "required" } else { "not required" },
        cfg.max_message_bytes
    );

    let key_ok = |attachment: Option<&[u8]>| match &cfg.key {
        None => true,
        Some(k) => attachment.is_some_and(|a| constant_time_eq(a, k.as_bytes())),
    };
    let mut run: Option<Run> = None;
    let mut backlog: Vec<Event> = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(e) => backlog.push(e),
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break,
        }
        backlog.extend(rx.try_iter());
        // Of several queued steps only the newest valid one runs, after
        // every part that came before it.
        let mut step: Option<(i64, navigator::WheelEncoders)> = None;
        for event in backlog.drain(..) {
            match event {
                Event::Setup(q) => {
                    let reply = if !key_ok(q.attachment().map(|a| a.to_bytes()).as_deref()) {
                        log::warn!("refused a setup: the peer did not present the configured key");
                        SetupReply::Refused {
                            reason: "unknown key".into(),
                        }
                    } else {
                        match start_run(&q, cfg) {
                            Ok(r) => {
                                log::info!(
                                    "run `{}`: {} task, perception {:?}",
                                    r.setup.run,
                                    match r.setup.task {
                                        navigator::Task::Sweep(_) => "sweep",
                                        navigator::Task::WallFollow(_) => "wall-following",
                                    },
                                    r.setup.perception
                                );
                                let reply = SetupReply::Ready {
                                    run: r.setup.run.clone(),
                                };
                                run = Some(r);
                                reply
                            }
                            Err(reason) => {
                                log::warn!("refused a setup: {reason}");
                                SetupReply::Refused { reason }
                            }
                        }
                    };
                    reply_json(&q, &reply);
                }
                Event::Summary(q) => {
                    if !key_ok(q.attachment().map(|a| a.to_bytes()).as_deref()) {
                        log::warn!("refused a summary query: the peer did not present the configured key");
                        continue;
                    }
                    let asked = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                    let asked = StringMsg::decode(&asked).map(|m| m.data).unwrap_or_default();
                    match &run {
                        Some(r) if r.setup.run == asked => reply_json(&q, &r.nav.summary()),
                        _ => log::warn!("summary query for run `{asked}`, which is not the node's run"),
                    }
                }
                Event::Sample {
                    key,
                    payload,
                    attachment,
                } => {
                    let Some(topic) = keys.topic_of(&key) else {
                        continue;
                    };
                    if !Topic::INPUTS.contains(&topic) {
                        continue;
                    }
                    if !key_ok(attachment.as_deref()) {
                        log::warn!("refused {}: the peer did not present the configured key", topic.name());
                        continue;
                    }
                    if let Err(e) = protocol::check_size(topic, payload.len(), cfg.max_message_bytes) {
                        log::warn!("refused {e}");
                        continue;
                    }
                    let Some(r) = run.as_mut() else {
                        log::warn!("refused {}: no setup yet", topic.name());
                        continue;
                    };
                    let part = match protocol::decode_part(topic, &payload, &r.setup.camera) {
                        Ok(p) => p,
                        Err(e) => {
                            log::warn!("refused {e}");
                            continue;
                        }
                    };
                    if let FramePart::Encoders { now_nanos, encoders } = part {
                        step = Some((now_nanos, encoders));
                    } else {
                        r.parts.push_back(part);
                        while r.parts.len() > KEPT_PARTS {
                            r.parts.pop_front();
                        }
                    }
                }
            }
        }
        if let (Some((now_nanos, encoders)), Some(r)) = (step, run.as_mut()) {
            let result = r.step(now_nanos, encoders);
            if let StepResult::Stepped(rep) = &result {
                let (tw, js) = protocol::command_messages(&rep.output.command, now_nanos);
                let _ = cmd_pub.put(tw.encode()).wait();
                let _ = wheel_pub.put(js.encode()).wait();
            } else {
                log::warn!("step at {now_nanos} ns: {result:?}");
            }
            let reply = StepReply {
                run: r.setup.run.clone(),
                answers_nanos: now_nanos,
                result,
            };
            match serde_json::to_string(&reply) {
                Ok(data) => {
                    if let Err(e) = step_pub.put(StringMsg { data }.encode()).wait() {
                        log::warn!("cannot publish the step: {e}");
                    }
                }
                Err(e) => log::warn!("cannot encode the step: {e}"),
            }
        }
    }
    drop((inputs, setup_q, summary_q));
    session.close().wait().map_err(zerr)?;
    Ok(())
}

fn start_run(q: &Query, cfg: &NodeConfig) -> Result<Run, String> {
    let bytes = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
    protocol::check_size(Topic::Setup, bytes.len(), cfg.max_message_bytes).map_err(|e| e.to_string())?;
    let msg = StringMsg::decode(&bytes).map_err(|e| format!("setup: {e}"))?;
    let setup: Setup = serde_json::from_str(&msg.data).map_err(|e| format!("setup: {e}"))?;
    let (w, h) = (setup.camera.width_px, setup.camera.height_px);
    if w == 0 || h == 0 || u64::from(w) * u64::from(h) * 4 > cfg.max_message_bytes as u64 {
        return Err(format!(
            "setup: a {w}x{h} camera does not fit the node's message limit of {} bytes",
            cfg.max_message_bytes
        ));
    }
    let slot = Slot::default();
    let perception = build_perception(&setup, cfg.models_dir.as_ref(), &slot)?;
    let nav = Navigator::new(setup.robot, setup.task.clone(), setup.navigator, perception)
        .map_err(|e| format!("setup: {e}"))?;
    Ok(Run {
        setup,
        nav,
        slot,
        parts: VecDeque::new(),
        seq: 0,
    })
}

fn reply_json<T: serde::Serialize>(q: &Query, value: &T) {
    match serde_json::to_string(value) {
        Ok(data) => {
            if let Err(e) = q.reply(q.key_expr().clone(), StringMsg { data }.encode()).wait() {
                log::warn!("cannot reply to {}: {e}", q.key_expr());
            }
        }
        Err(e) => log::warn!("cannot encode a reply: {e}"),
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}
