//! What the robot and the navigator node say to each other, independent of
//! the transport: topics and their key expressions, the setup, one step's
//! messages, and the checks the node applies to what it receives.
//!
//! A step, robot to node (every message stamped, ROS 2 types in CDR):
//!
//! | topic | type | when |
//! |---|---|---|
//! | `camera/camera_info` | `sensor_msgs/CameraInfo` | each frame |
//! | `camera/depth/image` | `sensor_msgs/Image` `32FC1` | each frame, RGB-D robots |
//! | `perception/depth`, `perception/segmentation` | `sensor_msgs/Image` `32FC1` / `mono8` | modules run on the robot side |
//! | `perception/detections` | `std_msgs/String` (JSON) | the same, for detectors |
//! | `camera/image/compressed` | `sensor_msgs/CompressedImage` (PNG) | each frame |
//! | `joint_states` | `sensor_msgs/JointState` (encoder ticks) | each step: the node steps on it |
//!
//! and node to robot: `navigator/step` (`std_msgs/String`, a JSON
//! [`StepReply`], the command with what the step saw and decided),
//! `cmd_vel` (`geometry_msgs/TwistStamped`) and `wheel_command`
//! (`sensor_msgs/JointState`, wheel speeds) for ROS tools. `navigator/setup`
//! and `navigator/summary` are queries; `navigator/alive` is the node's
//! liveliness token.

use std::io::Cursor;

use glam::Affine3A;
use navigator::drive::{WheelCommand, WheelEncoders};
use navigator::image::{DepthImage, RgbImage};
use navigator::perception::{Detection, LitterClass, SegClass, SegMask, WallObjectClass};
use navigator::telemetry::StepReport;
use navigator::{CameraIntrinsics, Frame, NavigatorConfig, RobotModel, Task};
use serde::{Deserialize, Serialize};

use crate::wire::{
    self, CameraInfo, CompressedImage, Header, Image, JointState, Message, StringMsg, TwistStamped, Vector3, WireError,
};

/// The ROS 2 domain the key expressions start with.
pub const DOMAIN_ID: u32 = 0;
/// The namespace topics live under unless told otherwise.
pub const DEFAULT_NAMESPACE: &str = "cleanbot";
/// Where the node listens unless told otherwise: loopback only.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";
/// The largest message the node accepts by default: a 640x480 depth image
/// in `32FC1` is 1.2 MB.
pub const DEFAULT_MAX_MESSAGE_BYTES: usize = 4 << 20;
/// rmw_zenoh puts the type's RIHS01 hash last in a key expression; this
/// crate does not compute type description hashes and writes this instead
/// (its subscriptions accept any hash).
pub const TYPE_HASH: &str = "TypeHashNotSupported";

/// Joint names the encoder ticks and wheel speeds use.
pub const LEFT_WHEEL: &str = "wheel_left_joint";
pub const RIGHT_WHEEL: &str = "wheel_right_joint";

/// The key a node requires or a robot presents: the first line of `file`,
/// else `CLEANBOT_NODE_KEY`, else none.
pub fn read_key(file: Option<&std::path::Path>) -> Result<Option<String>, String> {
    match file {
        Some(f) => {
            let text = std::fs::read_to_string(f).map_err(|e| format!("key file {}: {e}", f.display()))?;
            let key = text.lines().next().unwrap_or_default().trim();
            if key.is_empty() {
                return Err(format!("key file {}: its first line is empty", f.display()));
            }
            Ok(Some(key.to_string()))
        }
        None => Ok(std::env::var("CLEANBOT_NODE_KEY").ok().filter(|k| !k.is_empty())),
    }
}

/// The topics of one robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Topic {
    Image,
    CameraInfo,
    Depth,
    PerceptionDepth,
    PerceptionSegmentation,
    PerceptionDetections,
    JointStates,
    Step,
    CmdVel,
    WheelCommand,
    Setup,
    Summary,
    Alive,
}

impl Topic {
    /// What the robot sends for a step (the node subscribes to these).
    pub const INPUTS: [Topic; 7] = [
        Topic::Image,
        Topic::CameraInfo,
        Topic::Depth,
        Topic::PerceptionDepth,
        Topic::PerceptionSegmentation,
        Topic::PerceptionDetections,
        Topic::JointStates,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Topic::Image => "camera/image/compressed",
            Topic::CameraInfo => "camera/camera_info",
            Topic::Depth => "camera/depth/image",
            Topic::PerceptionDepth => "perception/depth",
            Topic::PerceptionSegmentation => "perception/segmentation",
            Topic::PerceptionDetections => "perception/detections",
            Topic::JointStates => "joint_states",
            Topic::Step => "navigator/step",
            Topic::CmdVel => "cmd_vel",
            Topic::WheelCommand => "wheel_command",
            Topic::Setup => "navigator/setup",
            Topic::Summary => "navigator/summary",
            Topic::Alive => "navigator/alive",
        }
    }

    pub fn ros_type(self) -> &'static str {
        match self {
            Topic::Image => CompressedImage::TYPE,
            Topic::CameraInfo => CameraInfo::TYPE,
            Topic::Depth | Topic::PerceptionDepth | Topic::PerceptionSegmentation => Image::TYPE,
            Topic::JointStates | Topic::WheelCommand => JointState::TYPE,
            Topic::CmdVel => TwistStamped::TYPE,
            Topic::PerceptionDetections | Topic::Step | Topic::Setup | Topic::Summary | Topic::Alive => StringMsg::TYPE,
        }
    }

    pub fn from_name(name: &str) -> Option<Topic> {
        Topic::INPUTS
            .into_iter()
            .chain([
                Topic::Step,
                Topic::CmdVel,
                Topic::WheelCommand,
                Topic::Setup,
                Topic::Summary,
                Topic::Alive,
            ])
            .find(|t| t.name() == name)
    }
}

/// Key expressions in rmw_zenoh's layout:
/// `<domain>/<namespace>/<topic>/<dds type name>/<type hash>`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Keys {
    pub namespace: String,
}

impl Keys {
    /// Checks a namespace: ROS 2 name characters, not empty.
    pub fn new(namespace: &str) -> Result<Self, String> {
        let ok = !namespace.is_empty()
            && namespace.split('/').all(|part| {
                !part.is_empty()
                    && part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                    && !part.starts_with(|c: char| c.is_ascii_digit())
            });
        if !ok {
            return Err(format!(
                "namespace `{namespace}`: use ROS 2 name parts (letters, digits, `_`, not starting with a digit) separated by `/`"
            ));
        }
        Ok(Self {
            namespace: namespace.to_string(),
        })
    }

    pub fn key(&self, topic: Topic) -> String {
        format!(
            "{DOMAIN_ID}/{}/{}/{}/{TYPE_HASH}",
            self.namespace,
            topic.name(),
            wire::dds_type_name(topic.ros_type())
        )
    }

    /// Everything under the namespace, any type hash (the node's subscription).
    pub fn all(&self) -> String {
        format!("{DOMAIN_ID}/{}/**", self.namespace)
    }

    /// The topic a key expression names, whatever its type hash.
    pub fn topic_of(&self, key: &str) -> Option<Topic> {
        let rest = key.strip_prefix(&format!("{DOMAIN_ID}/{}/", self.namespace))?;
        // <topic...>/<type>/<hash>: the topic is all but the last two parts.
        let mut parts: Vec<&str> = rest.split('/').collect();
        if parts.len() < 3 {
            return None;
        }
        let _hash = parts.pop();
        let dds = parts.pop()?;
        let topic = Topic::from_name(&parts.join("/"))?;
        (wire::dds_type_name(topic.ros_type()) == dds).then_some(topic)
    }
}

/// Where a perception module runs.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "runs", rename_all = "snake_case")]
pub enum ModuleSource {
    /// No such module.
    None,
    /// On the robot side: its results arrive with each frame (the
    /// simulator's oracle, or a robot with its own perception).
    Robot,
    /// On the node, from its model folder.
    Node { model: String },
}

/// Where depth comes from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "runs", rename_all = "snake_case")]
pub enum DepthSource {
    /// The robot's RGB-D sensor (`camera/depth/image`).
    Sensor,
    Robot,
    Node {
        model: String,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerceptionSetup {
    pub litter: ModuleSource,
    pub wall_objects: ModuleSource,
    pub segmenter: ModuleSource,
    pub depth: DepthSource,
    /// Intra-op threads per network on the node.
    pub threads: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSetup {
    pub width_px: u32,
    pub height_px: u32,
    /// The camera's mount (a static transform, as a URDF gives it).
    pub robot_from_camera: Affine3A,
    /// Frames carry `camera/depth/image`.
    pub has_depth: bool,
}

/// What the robot tells the node before its first frame (and again after
/// the node restarts): the robot, the mission, the navigator's settings and
/// where each perception module runs. A new setup starts a new navigator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Setup {
    /// The robot side's name for this run; replies carry it.
    pub run: String,
    pub robot: RobotModel,
    pub task: Task,
    pub navigator: NavigatorConfig,
    pub camera: CameraSetup,
    pub perception: PerceptionSetup,
}

impl Setup {
    /// The perception topics this setup's frames carry.
    pub fn frame_topics(&self) -> Vec<Topic> {
        let p = &self.perception;
        let mut t = vec![Topic::CameraInfo, Topic::Image];
        if self.camera.has_depth {
            t.push(Topic::Depth);
        }
        if p.depth == DepthSource::Robot {
            t.push(Topic::PerceptionDepth);
        }
        if p.segmenter == ModuleSource::Robot {
            t.push(Topic::PerceptionSegmentation);
        }
        if p.litter == ModuleSource::Robot || p.wall_objects == ModuleSource::Robot {
            t.push(Topic::PerceptionDetections);
        }
        t
    }
}

/// The node's answer to a setup.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "result", rename_all = "snake_case")]
pub enum SetupReply {
    Ready { run: String },
    Refused { reason: String },
}

/// The detections of modules that run on the robot side, for one frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RobotDetections {
    pub stamp_nanos: i64,
    pub litter: Option<Vec<Detection<LitterClass>>>,
    pub wall_objects: Option<Vec<Detection<WallObjectClass>>>,
}

/// One step's answer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepReply {
    pub run: String,
    /// The `joint_states` stamp the step answered (the robot's clock at the step).
    pub answers_nanos: i64,
    pub result: StepResult,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "result", rename_all = "snake_case")]
pub enum StepResult {
    /// The navigator stepped: the command and what it saw and decided.
    Stepped(Box<StepReport>),
    /// The node could not assemble the frame (a part missing or refused);
    /// no command.
    Refused { reason: String },
    /// The navigator failed on the frame, as it would in process (a
    /// perception module's error): the run cannot go on.
    Failed { error: String },
}

/// Everything the robot side publishes for one step, encoded.
#[derive(Clone, Debug, Default)]
pub struct StepMessages {
    /// In publishing order; `joint_states` last.
    pub messages: Vec<(Topic, Vec<u8>)>,
    /// Bytes of the camera image message.
    pub image_bytes: usize,
}

/// What runs on the robot side and goes with a frame.
#[derive(Clone, Debug, Default)]
pub struct RobotPerception {
    pub depth: Option<DepthImage>,
    pub segmentation: Option<SegMask>,
    pub detections: Option<RobotDetections>,
}

/// Encodes one step: the frame, what robot-side perception made of it, and
/// the encoder reading at `now_nanos`.
pub fn encode_step(
    frame: &Frame,
    perception: &RobotPerception,
    encoders: WheelEncoders,
    now_nanos: i64,
) -> Result<StepMessages, ProtocolError> {
    let stamp = navigator::frame::stamp_nanos(frame.stamp_secs);
    let header = Header::new(stamp, "camera");
    let mut out = StepMessages::default();
    let k = frame.intrinsics;
    let info = CameraInfo::pinhole(
        header.clone(),
        k.width_px,
        k.height_px,
        f64::from(k.fx_px),
        f64::from(k.fy_px),
        f64::from(k.cx_px),
        f64::from(k.cy_px),
    );
    out.messages.push((Topic::CameraInfo, info.encode()));
    if let Some(d) = &frame.depth {
        out.messages
            .push((Topic::Depth, depth_message(header.clone(), d).encode()));
    }
    if let Some(d) = &perception.depth {
        out.messages
            .push((Topic::PerceptionDepth, depth_message(header.clone(), d).encode()));
    }
    if let Some(s) = &perception.segmentation {
        let (w, h) = s.dimensions();
        let m = Image {
            header: header.clone(),
            height: h,
            width: w,
            encoding: "mono8".into(),
            is_bigendian: false,
            step: w,
            data: s.pixels().iter().map(|c| *c as u8).collect(),
        };
        out.messages.push((Topic::PerceptionSegmentation, m.encode()));
    }
    if let Some(d) = &perception.detections {
        let data = serde_json::to_string(d).map_err(|e| ProtocolError::Encode(e.to_string()))?;
        out.messages
            .push((Topic::PerceptionDetections, StringMsg { data }.encode()));
    }
    let image = CompressedImage {
        header,
        format: "png".into(),
        data: encode_png(&frame.rgb)?,
    }
    .encode();
    out.image_bytes = image.len();
    out.messages.push((Topic::Image, image));
    out.messages
        .push((Topic::JointStates, encoder_message(encoders, now_nanos).encode()));
    Ok(out)
}

fn depth_message(header: Header, d: &DepthImage) -> Image {
    let (w, h) = d.dimensions();
    Image {
        header,
        height: h,
        width: w,
        encoding: "32FC1".into(),
        is_bigendian: false,
        step: w * 4,
        data: d.pixels().iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

/// The encoder reading as a `JointState`: raw 16-bit ticks in `position`.
pub fn encoder_message(encoders: WheelEncoders, now_nanos: i64) -> JointState {
    JointState {
        header: Header::new(now_nanos, "base_link"),
        name: vec![LEFT_WHEEL.into(), RIGHT_WHEEL.into()],
        position: vec![f64::from(encoders.left_ticks), f64::from(encoders.right_ticks)],
        velocity: Vec::new(),
        effort: Vec::new(),
    }
}

/// The command for ROS tools: body twist and wheel speeds.
pub fn command_messages(command: &WheelCommand, answers_nanos: i64) -> (TwistStamped, JointState) {
    let header = Header::new(answers_nanos, "base_link");
    (
        TwistStamped {
            header: header.clone(),
            linear: Vector3 {
                x: command.v_mps,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: command.w_radps,
            },
        },
        JointState {
            header,
            name: vec![LEFT_WHEEL.into(), RIGHT_WHEEL.into()],
            position: Vec::new(),
            velocity: vec![command.left_wheel_radps, command.right_wheel_radps],
            effort: Vec::new(),
        },
    )
}

fn encode_png(rgb: &RgbImage) -> Result<Vec<u8>, ProtocolError> {
    let (w, h) = rgb.dimensions();
    let raw: Vec<u8> = rgb.pixels().iter().flatten().copied().collect();
    let mut out = Vec::with_capacity(raw.len() / 2);
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new_with_quality(
            &mut out,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Sub,
        ),
        &raw,
        w,
        h,
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| ProtocolError::Encode(format!("PNG: {e}")))?;
    Ok(out)
}

/// Why the node refused a message.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    #[error("{topic}: {bytes} bytes, above the limit of {limit}")]
    TooLarge {
        topic: &'static str,
        bytes: usize,
        limit: usize,
    },
    #[error("{topic}: {source}")]
    Wire {
        topic: &'static str,
        #[source]
        source: WireError,
    },
    #[error("{topic}: {reason}")]
    Invalid { topic: &'static str, reason: String },
    #[error("cannot encode: {0}")]
    Encode(String),
}

fn invalid(topic: Topic, reason: impl Into<String>) -> ProtocolError {
    ProtocolError::Invalid {
        topic: topic.name(),
        reason: reason.into(),
    }
}

fn decode<M: Message>(topic: Topic, bytes: &[u8]) -> Result<M, ProtocolError> {
    M::decode(bytes).map_err(|source| ProtocolError::Wire {
        topic: topic.name(),
        source,
    })
}

/// Checks a message's size against the limit.
pub fn check_size(topic: Topic, bytes: usize, limit: usize) -> Result<(), ProtocolError> {
    if bytes > limit {
        return Err(ProtocolError::TooLarge {
            topic: topic.name(),
            bytes,
            limit,
        });
    }
    Ok(())
}

/// The parts of one frame as the node decodes them, each checked against the setup.
#[derive(Clone, Debug, PartialEq)]
pub enum FramePart {
    Info {
        stamp_nanos: i64,
        intrinsics: CameraIntrinsics,
    },
    Image {
        stamp_nanos: i64,
        rgb: RgbImage,
    },
    Depth {
        stamp_nanos: i64,
        depth: DepthImage,
    },
    PerceptionDepth {
        stamp_nanos: i64,
        depth: DepthImage,
    },
    Segmentation {
        stamp_nanos: i64,
        mask: SegMask,
    },
    Detections(RobotDetections),
    Encoders {
        now_nanos: i64,
        encoders: WheelEncoders,
    },
}

impl FramePart {
    pub fn stamp_nanos(&self) -> i64 {
        match self {
            FramePart::Info { stamp_nanos, .. }
            | FramePart::Image { stamp_nanos, .. }
            | FramePart::Depth { stamp_nanos, .. }
            | FramePart::PerceptionDepth { stamp_nanos, .. }
            | FramePart::Segmentation { stamp_nanos, .. } => *stamp_nanos,
            FramePart::Detections(d) => d.stamp_nanos,
            FramePart::Encoders { now_nanos, .. } => *now_nanos,
        }
    }
}

/// Decodes one input message and checks it against the setup's camera.
pub fn decode_part(topic: Topic, bytes: &[u8], camera: &CameraSetup) -> Result<FramePart, ProtocolError> {
    let (w, h) = (camera.width_px, camera.height_px);
    let size_check = |got_w: u32, got_h: u32| {
        if (got_w, got_h) != (w, h) {
            Err(invalid(
                topic,
                format!("{got_w}x{got_h} pixels, but the setup's camera is {w}x{h}"),
            ))
        } else {
            Ok(())
        }
    };
    match topic {
        Topic::CameraInfo => {
            let m: CameraInfo = decode(topic, bytes)?;
            size_check(m.width, m.height)?;
            let k = m.k;
            if !k.iter().all(|v| v.is_finite()) || k[0] <= 0.0 || k[4] <= 0.0 {
                return Err(invalid(topic, "K must hold finite, positive focal lengths"));
            }
            Ok(FramePart::Info {
                stamp_nanos: m.header.stamp.nanos(),
                intrinsics: CameraIntrinsics {
                    width_px: m.width,
                    height_px: m.height,
                    fx_px: k[0] as f32,
                    fy_px: k[4] as f32,
                    cx_px: k[2] as f32,
                    cy_px: k[5] as f32,
                },
            })
        }
        Topic::Image => {
            let m: CompressedImage = decode(topic, bytes)?;
            let format = m
                .format
                .split(';')
                .next()
                .unwrap_or_default()
                .trim()
                .to_ascii_lowercase();
            let fmt = match format.as_str() {
                "png" | "rgb8" | "bgr8" => image::ImageFormat::Png,
                other => return Err(invalid(topic, format!("format `{other}`: the node reads png"))),
            };
            let reader = image::ImageReader::with_format(Cursor::new(&m.data), fmt);
            let (iw, ih) = reader
                .into_dimensions()
                .map_err(|e| invalid(topic, format!("not a PNG: {e}")))?;
            // The header is checked before any pixel is decoded.
            size_check(iw, ih)?;
            let img = image::ImageReader::with_format(Cursor::new(&m.data), fmt)
                .decode()
                .map_err(|e| invalid(topic, format!("PNG: {e}")))?
                .into_rgb8();
            let pixels: Vec<[u8; 3]> = img.pixels().map(|p| p.0).collect();
            let rgb = RgbImage::from_vec(iw, ih, pixels).map_err(|e| invalid(topic, e.to_string()))?;
            Ok(FramePart::Image {
                stamp_nanos: m.header.stamp.nanos(),
                rgb,
            })
        }
        Topic::Depth | Topic::PerceptionDepth => {
            let m: Image = decode(topic, bytes)?;
            size_check(m.width, m.height)?;
            if m.encoding != "32FC1" || m.is_bigendian || m.step != m.width * 4 {
                return Err(invalid(
                    topic,
                    format!(
                        "encoding `{}` (big-endian {}, step {}): depth must be little-endian 32FC1 rows",
                        m.encoding, m.is_bigendian, m.step
                    ),
                ));
            }
            if m.data.len() != (m.width * m.height * 4) as usize {
                return Err(invalid(
                    topic,
                    format!("{} data bytes for {}x{}", m.data.len(), m.width, m.height),
                ));
            }
            let px: Vec<f32> = m
                .data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            let depth = DepthImage::from_vec(m.width, m.height, px).map_err(|e| invalid(topic, e.to_string()))?;
            let stamp_nanos = m.header.stamp.nanos();
            Ok(if topic == Topic::Depth {
                FramePart::Depth { stamp_nanos, depth }
            } else {
                FramePart::PerceptionDepth { stamp_nanos, depth }
            })
        }
        Topic::PerceptionSegmentation => {
            let m: Image = decode(topic, bytes)?;
            size_check(m.width, m.height)?;
            if m.encoding != "mono8" || m.step != m.width || m.data.len() != (m.width * m.height) as usize {
                return Err(invalid(topic, "the mask must be mono8 rows of class indices"));
            }
            let classes = m
                .data
                .iter()
                .map(|v| SegClass::from_index(*v))
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| invalid(topic, "a class index above 2 (other, wall, floor)"))?;
            let mask = SegMask::from_vec(m.width, m.height, classes).map_err(|e| invalid(topic, e.to_string()))?;
            Ok(FramePart::Segmentation {
                stamp_nanos: m.header.stamp.nanos(),
                mask,
            })
        }
        Topic::PerceptionDetections => {
            let m: StringMsg = decode(topic, bytes)?;
            let d: RobotDetections =
                serde_json::from_str(&m.data).map_err(|e| invalid(topic, format!("detections: {e}")))?;
            Ok(FramePart::Detections(d))
        }
        Topic::JointStates => {
            let m: JointState = decode(topic, bytes)?;
            let tick = |name: &str| -> Result<u16, ProtocolError> {
                let i = m
                    .name
                    .iter()
                    .position(|n| n == name)
                    .ok_or_else(|| invalid(topic, format!("no joint `{name}`")))?;
                let v = *m
                    .position
                    .get(i)
                    .ok_or_else(|| invalid(topic, format!("no position for `{name}`")))?;
                if v.fract() != 0.0 || !(0.0..=65535.0).contains(&v) {
                    return Err(invalid(
                        topic,
                        format!("`{name}` position {v}: encoder ticks are whole numbers 0..=65535"),
                    ));
                }
                Ok(v as u16)
            };
            Ok(FramePart::Encoders {
                now_nanos: m.header.stamp.nanos(),
                encoders: WheelEncoders {
                    left_ticks: tick(LEFT_WHEEL)?,
                    right_ticks: tick(RIGHT_WHEEL)?,
                },
            })
        }
        other => Err(invalid(other, "the node does not take this topic as input")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> CameraSetup {
        CameraSetup {
            width_px: 8,
            height_px: 6,
            robot_from_camera: Affine3A::IDENTITY,
            has_depth: true,
        }
    }

    fn frame() -> Frame {
        let mut rgb = RgbImage::filled(8, 6, [10, 20, 30]);
        rgb.pixels_mut()[5] = [255, 0, 7];
        Frame {
            seq: 3,
            stamp_secs: 1.25,
            rgb,
            depth: Some(DepthImage::filled(8, 6, 1.5)),
            intrinsics: CameraIntrinsics {
                width_px: 8,
                height_px: 6,
                fx_px: 5.3,
                fy_px: 5.3,
                cx_px: 4.0,
                cy_px: 3.0,
            },
            robot_from_camera: Affine3A::IDENTITY,
        }
    }

    #[test]
    fn a_step_decodes_to_what_was_encoded() {
        let f = frame();
        let mut seg = SegMask::filled(8, 6, SegClass::Floor);
        seg.pixels_mut()[0] = SegClass::Wall;
        let p = RobotPerception {
            depth: Some(DepthImage::filled(8, 6, 0.3)),
            segmentation: Some(seg.clone()),
            detections: Some(RobotDetections {
                stamp_nanos: 1_250_000_000,
                litter: Some(Vec::new()),
                wall_objects: None,
            }),
        };
        let enc = WheelEncoders {
            left_ticks: 65535,
            right_ticks: 12,
        };
        let msgs = encode_step(&f, &p, enc, 1_300_000_000).expect("encodes");
        assert_eq!(msgs.messages.last().map(|m| m.0), Some(Topic::JointStates));
        let mut got = Vec::new();
        for (topic, bytes) in &msgs.messages {
            got.push(decode_part(*topic, bytes, &camera()).expect("decodes"));
        }
        assert!(got.contains(&FramePart::Image {
            stamp_nanos: 1_250_000_000,
            rgb: f.rgb.clone()
        }));
        assert!(got.contains(&FramePart::Info {
            stamp_nanos: 1_250_000_000,
            intrinsics: f.intrinsics
        }));
        assert!(got.contains(&FramePart::Segmentation {
            stamp_nanos: 1_250_000_000,
            mask: seg
        }));
        assert!(got.contains(&FramePart::Encoders {
            now_nanos: 1_300_000_000,
            encoders: enc
        }));
    }

    #[test]
    fn a_frame_of_another_size_is_refused_by_its_header() {
        let msgs = encode_step(&frame(), &RobotPerception::default(), WheelEncoders::default(), 0).expect("encodes");
        let small = CameraSetup {
            width_px: 4,
            ..camera()
        };
        for (topic, bytes) in &msgs.messages {
            let r = decode_part(*topic, bytes, &small);
            if matches!(topic, Topic::Image | Topic::CameraInfo | Topic::Depth) {
                let e = r.expect_err("wrong size").to_string();
                assert!(e.contains("8x6 pixels, but the setup's camera is 4x6"), "{e}");
            }
        }
    }

    #[test]
    fn bad_joint_states_name_what_is_wrong() {
        let mut m = encoder_message(WheelEncoders::default(), 0);
        m.position[1] = 0.5;
        let e = decode_part(Topic::JointStates, &m.encode(), &camera()).expect_err("half a tick");
        assert!(e.to_string().contains("wheel_right_joint"), "{e}");
        m.name.pop();
        let e = decode_part(Topic::JointStates, &m.encode(), &camera()).expect_err("one wheel");
        assert!(e.to_string().contains("no joint `wheel_right_joint`"), "{e}");
    }

    #[test]
    fn keys_follow_rmw_zenoh_and_map_back() {
        let k = Keys::new("cleanbot").expect("valid");
        assert_eq!(
            k.key(Topic::Image),
            "0/cleanbot/camera/image/compressed/sensor_msgs::msg::dds_::CompressedImage_/TypeHashNotSupported"
        );
        for t in Topic::INPUTS {
            assert_eq!(k.topic_of(&k.key(t)), Some(t));
        }
        // Any type hash, as a ROS 2 publisher computes it.
        assert_eq!(
            k.topic_of("0/cleanbot/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_abc"),
            Some(Topic::JointStates)
        );
        // The right topic with the wrong type is not that topic.
        assert_eq!(
            k.topic_of("0/cleanbot/joint_states/std_msgs::msg::dds_::String_/x"),
            None
        );
        assert!(Keys::new("bad name").is_err());
        assert!(Keys::new("").is_err());
        assert!(Keys::new("robots/tb2_1").is_ok());
    }

    #[test]
    fn json_carries_floats_exactly() {
        // Setups and step replies travel as JSON: every f32 and f64 must come back bit for bit.
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for _ in 0..200_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let d = f64::from_bits(x);
            let f = f32::from_bits(x as u32);
            if d.is_finite() {
                let back: f64 = serde_json::from_str(&serde_json::to_string(&d).expect("writes")).expect("reads");
                assert_eq!(back.to_bits(), d.to_bits(), "{d:e}");
            }
            if f.is_finite() {
                let back: f32 = serde_json::from_str(&serde_json::to_string(&f).expect("writes")).expect("reads");
                assert_eq!(back.to_bits(), f.to_bits(), "{f:e}");
            }
        }
    }
}
