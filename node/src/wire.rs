//! ROS 2 messages in CDR, the encoding ROS 2 puts on the wire (and rmw_zenoh
//! puts in Zenoh payloads): a 4-byte encapsulation header, then the fields
//! little-endian, each aligned to its size from the start of the body.
//!
//! Only the messages the navigator node speaks are here, written by hand
//! from their `.msg` definitions (`sensor_msgs`, `geometry_msgs`,
//! `std_msgs`, `builtin_interfaces`). Decoding checks every length against
//! what is left of the buffer, so a truncated or hostile message is an
//! error, never a panic or a huge allocation.

use std::fmt;

/// CDR little-endian, the encapsulation ROS 2 publishers use.
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// CDR big-endian, which a decoder must at least recognise (and refuses here).
const CDR_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// Why a message could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("{what}: truncated (needs {needed} more bytes at offset {at}, {left} left)")]
    Truncated {
        what: &'static str,
        at: usize,
        needed: usize,
        left: usize,
    },
    #[error("not CDR: the encapsulation header is {0:02x?}")]
    Encapsulation([u8; 4]),
    #[error("big-endian CDR is not supported")]
    BigEndian,
    #[error("{what}: {reason}")]
    Invalid { what: &'static str, reason: String },
    #[error("{extra} bytes left after the message")]
    Trailing { extra: usize },
}

/// A CDR body being written.
#[derive(Debug, Default)]
pub struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    pub fn new() -> Self {
        let mut buf = Vec::with_capacity(256);
        buf.extend_from_slice(&CDR_LE);
        Self { buf }
    }

    fn align(&mut self, n: usize) {
        let body = self.buf.len() - CDR_LE.len();
        let pad = (n - body % n) % n;
        self.buf.extend(std::iter::repeat_n(0u8, pad));
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A sequence's or string's length.
    fn len(&mut self, n: usize) {
        // Lengths beyond u32 cannot be encoded; every caller bounds its input
        // far below that (images, names).
        self.u32(u32::try_from(n).unwrap_or(u32::MAX));
    }

    pub fn string(&mut self, s: &str) {
        self.len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    pub fn bytes(&mut self, b: &[u8]) {
        self.len(b.len());
        self.buf.extend_from_slice(b);
    }

    pub fn f64_seq(&mut self, v: &[f64]) {
        self.len(v.len());
        for x in v {
            self.f64(*x);
        }
    }

    pub fn f64_array(&mut self, v: &[f64]) {
        for x in v {
            self.f64(*x);
        }
    }

    pub fn string_seq(&mut self, v: &[String]) {
        self.len(v.len());
        for s in v {
            self.string(s);
        }
    }

    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// A CDR body being read.
#[derive(Debug)]
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub fn new(bytes: &'a [u8]) -> Result<Self, WireError> {
        let head: [u8; 4] = bytes
            .get(..4)
            .and_then(|h| h.try_into().ok())
            .ok_or(WireError::Truncated {
                what: "encapsulation header",
                at: 0,
                needed: 4,
                left: bytes.len(),
            })?;
        match head {
            CDR_LE => Ok(Self {
                buf: &bytes[4..],
                pos: 0,
            }),
            CDR_BE => Err(WireError::BigEndian),
            other => Err(WireError::Encapsulation(other)),
        }
    }

    fn take(&mut self, what: &'static str, n: usize) -> Result<&'a [u8], WireError> {
        let left = self.buf.len() - self.pos;
        if n > left {
            return Err(WireError::Truncated {
                what,
                at: self.pos + 4,
                needed: n,
                left,
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn align(&mut self, what: &'static str, n: usize) -> Result<(), WireError> {
        let pad = (n - self.pos % n) % n;
        self.take(what, pad).map(|_| ())
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], WireError> {
        self.align(what, N)?;
        let s = self.take(what, N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub fn u8(&mut self, what: &'static str) -> Result<u8, WireError> {
        Ok(self.take(what, 1)?[0])
    }

    pub fn bool(&mut self, what: &'static str) -> Result<bool, WireError> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(WireError::Invalid {
                what,
                reason: format!("a bool must be 0 or 1, not {v}"),
            }),
        }
    }

    pub fn u32(&mut self, what: &'static str) -> Result<u32, WireError> {
        self.array::<4>(what).map(u32::from_le_bytes)
    }

    pub fn i32(&mut self, what: &'static str) -> Result<i32, WireError> {
        self.array::<4>(what).map(i32::from_le_bytes)
    }

    pub fn f64(&mut self, what: &'static str) -> Result<f64, WireError> {
        self.array::<8>(what).map(f64::from_le_bytes)
    }

    /// A length, checked against what is left (each element takes at least
    /// `min_element_bytes`), so a forged length cannot allocate.
    fn len(&mut self, what: &'static str, min_element_bytes: usize) -> Result<usize, WireError> {
        let n = self.u32(what)? as usize;
        let left = self.buf.len() - self.pos;
        if n.saturating_mul(min_element_bytes.max(1)) > left {
            return Err(WireError::Truncated {
                what,
                at: self.pos + 4,
                needed: n.saturating_mul(min_element_bytes.max(1)),
                left,
            });
        }
        Ok(n)
    }

    pub fn string(&mut self, what: &'static str) -> Result<String, WireError> {
        let n = self.len(what, 1)?;
        if n == 0 {
            return Err(WireError::Invalid {
                what,
                reason: "a string's length counts its terminating NUL, so it is never 0".into(),
            });
        }
        let s = self.take(what, n)?;
        if s[n - 1] != 0 {
            return Err(WireError::Invalid {
                what,
                reason: "the string does not end in NUL".into(),
            });
        }
        String::from_utf8(s[..n - 1].to_vec()).map_err(|_| WireError::Invalid {
            what,
            reason: "not UTF-8".into(),
        })
    }

    pub fn bytes(&mut self, what: &'static str) -> Result<Vec<u8>, WireError> {
        let n = self.len(what, 1)?;
        Ok(self.take(what, n)?.to_vec())
    }

    pub fn f64_seq(&mut self, what: &'static str) -> Result<Vec<f64>, WireError> {
        let n = self.len(what, 8)?;
        (0..n).map(|_| self.f64(what)).collect()
    }

    pub fn f64_array<const N: usize>(&mut self, what: &'static str) -> Result<[f64; N], WireError> {
        let mut a = [0.0; N];
        for x in &mut a {
            *x = self.f64(what)?;
        }
        Ok(a)
    }

    pub fn string_seq(&mut self, what: &'static str) -> Result<Vec<String>, WireError> {
        let n = self.len(what, 5)?;
        (0..n).map(|_| self.string(what)).collect()
    }

    /// Ends the message; up to 3 bytes of padding may follow.
    pub fn finish(self) -> Result<(), WireError> {
        let extra = self.buf.len() - self.pos;
        if extra > 3 {
            return Err(WireError::Trailing { extra });
        }
        Ok(())
    }
}

/// A ROS 2 message this crate encodes and decodes.
pub trait Message: Sized {
    /// The type's name as in `.msg` files, e.g. `sensor_msgs/msg/CompressedImage`.
    const TYPE: &'static str;
    fn write(&self, w: &mut Writer);
    fn read(r: &mut Reader<'_>) -> Result<Self, WireError>;

    fn encode(&self) -> Vec<u8> {
        let mut w = Writer::new();
        self.write(&mut w);
        w.finish()
    }

    fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        let mut r = Reader::new(bytes)?;
        let m = Self::read(&mut r)?;
        r.finish()?;
        Ok(m)
    }
}

/// The name rmw_zenoh gives a type in key expressions:
/// `sensor_msgs/msg/Image` becomes `sensor_msgs::msg::dds_::Image_`.
pub fn dds_type_name(ros_type: &str) -> String {
    let mut parts: Vec<&str> = ros_type.split('/').collect();
    let name = parts.pop().unwrap_or_default();
    format!("{}::dds_::{name}_", parts.join("::"))
}

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    pub fn from_nanos(ns: i64) -> Self {
        Self {
            sec: ns.div_euclid(1_000_000_000) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }

    pub fn nanos(&self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    fn write(&self, w: &mut Writer) {
        w.i32(self.sec);
        w.u32(self.nanosec);
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        let sec = r.i32("stamp.sec")?;
        let nanosec = r.u32("stamp.nanosec")?;
        if nanosec >= 1_000_000_000 {
            return Err(WireError::Invalid {
                what: "stamp.nanosec",
                reason: format!("{nanosec} is not below 10^9"),
            });
        }
        Ok(Self { sec, nanosec })
    }
}

impl fmt::Display for Time {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{:09}", self.sec, self.nanosec)
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    pub fn new(stamp_nanos: i64, frame_id: &str) -> Self {
        Self {
            stamp: Time::from_nanos(stamp_nanos),
            frame_id: frame_id.to_string(),
        }
    }

    fn write(&self, w: &mut Writer) {
        self.stamp.write(w);
        w.string(&self.frame_id);
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        Ok(Self {
            stamp: Time::read(r)?,
            frame_id: r.string("header.frame_id")?,
        })
    }
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CompressedImage {
    pub header: Header,
    /// `png` or `jpeg` (image_transport's names).
    pub format: String,
    pub data: Vec<u8>,
}

impl Message for CompressedImage {
    const TYPE: &'static str = "sensor_msgs/msg/CompressedImage";

    fn write(&self, w: &mut Writer) {
        self.header.write(w);
        w.string(&self.format);
        w.bytes(&self.data);
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        Ok(Self {
            header: Header::read(r)?,
            format: r.string("format")?,
            data: r.bytes("data")?,
        })
    }
}

/// `sensor_msgs/msg/Image`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    /// `32FC1` (depth in metres), `mono8`, `rgb8`...
    pub encoding: String,
    pub is_bigendian: bool,
    /// Bytes per row.
    pub step: u32,
    pub data: Vec<u8>,
}

impl Message for Image {
    const TYPE: &'static str = "sensor_msgs/msg/Image";

    fn write(&self, w: &mut Writer) {
        self.header.write(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(u8::from(self.is_bigendian));
        w.u32(self.step);
        w.bytes(&self.data);
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        Ok(Self {
            header: Header::read(r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            encoding: r.string("encoding")?,
            is_bigendian: r.u8("is_bigendian")? != 0,
            step: r.u32("step")?,
            data: r.bytes("data")?,
        })
    }
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    /// Row-major 3x3 intrinsics `[fx 0 cx; 0 fy cy; 0 0 1]`.
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

impl CameraInfo {
    /// A distortion-free pinhole camera.
    pub fn pinhole(header: Header, width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            header,
            height,
            width,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest::default(),
        }
    }
}

impl Message for CameraInfo {
    const TYPE: &'static str = "sensor_msgs/msg/CameraInfo";

    fn write(&self, w: &mut Writer) {
        self.header.write(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64_seq(&self.d);
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        w.u32(self.binning_x);
        w.u32(self.binning_y);
        w.u32(self.roi.x_offset);
        w.u32(self.roi.y_offset);
        w.u32(self.roi.height);
        w.u32(self.roi.width);
        w.bool(self.roi.do_rectify);
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        Ok(Self {
            header: Header::read(r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            distortion_model: r.string("distortion_model")?,
            d: r.f64_seq("d")?,
            k: r.f64_array("k")?,
            r: r.f64_array("r")?,
            p: r.f64_array("p")?,
            binning_x: r.u32("binning_x")?,
            binning_y: r.u32("binning_y")?,
            roi: RegionOfInterest {
                x_offset: r.u32("roi.x_offset")?,
                y_offset: r.u32("roi.y_offset")?,
                height: r.u32("roi.height")?,
                width: r.u32("roi.width")?,
                do_rectify: r.bool("roi.do_rectify")?,
            },
        })
    }
}

/// `sensor_msgs/msg/JointState`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

impl Message for JointState {
    const TYPE: &'static str = "sensor_msgs/msg/JointState";

    fn write(&self, w: &mut Writer) {
        self.header.write(w);
        w.string_seq(&self.name);
        w.f64_seq(&self.position);
        w.f64_seq(&self.velocity);
        w.f64_seq(&self.effort);
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        Ok(Self {
            header: Header::read(r)?,
            name: r.string_seq("name")?,
            position: r.f64_seq("position")?,
            velocity: r.f64_seq("velocity")?,
            effort: r.f64_seq("effort")?,
        })
    }
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TwistStamped {
    pub header: Header,
    pub linear: Vector3,
    pub angular: Vector3,
}

impl Message for TwistStamped {
    const TYPE: &'static str = "geometry_msgs/msg/TwistStamped";

    fn write(&self, w: &mut Writer) {
        self.header.write(w);
        for v in [self.linear, self.angular] {
            w.f64(v.x);
            w.f64(v.y);
            w.f64(v.z);
        }
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        let header = Header::read(r)?;
        let mut v = [Vector3::default(); 2];
        for x in &mut v {
            *x = Vector3 {
                x: r.f64("twist")?,
                y: r.f64("twist")?,
                z: r.f64("twist")?,
            };
        }
        Ok(Self {
            header,
            linear: v[0],
            angular: v[1],
        })
    }
}

/// `std_msgs/msg/String`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct StringMsg {
    pub data: String,
}

impl Message for StringMsg {
    const TYPE: &'static str = "std_msgs/msg/String";

    fn write(&self, w: &mut Writer) {
        w.string(&self.data);
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        Ok(Self {
            data: r.string("data")?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image() -> CompressedImage {
        CompressedImage {
            header: Header::new(12_345_000_001, "camera"),
            format: "png".into(),
            data: vec![1, 2, 3, 4, 5],
        }
    }

    #[test]
    fn messages_round_trip() {
        let m = image();
        assert_eq!(CompressedImage::decode(&m.encode()).expect("decodes"), m);
        let info = CameraInfo::pinhole(Header::new(7, "camera"), 320, 240, 277.1, 277.1, 160.0, 120.0);
        assert_eq!(CameraInfo::decode(&info.encode()).expect("decodes"), info);
        let js = JointState {
            header: Header::new(-1, "base_link"),
            name: vec!["wheel_left_joint".into(), "wheel_right_joint".into()],
            position: vec![65535.0, 3.0],
            velocity: vec![],
            effort: vec![],
        };
        assert_eq!(JointState::decode(&js.encode()).expect("decodes"), js);
        let tw = TwistStamped {
            header: Header::new(5, "base_link"),
            linear: Vector3 {
                x: 0.25,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: -0.5,
            },
        };
        assert_eq!(TwistStamped::decode(&tw.encode()).expect("decodes"), tw);
        let depth = Image {
            header: Header::new(9, "camera"),
            height: 2,
            width: 3,
            encoding: "32FC1".into(),
            is_bigendian: false,
            step: 12,
            data: (0..24).collect(),
        };
        assert_eq!(Image::decode(&depth.encode()).expect("decodes"), depth);
    }

    /// The bytes of `std_msgs/String("hi")` and a CompressedImage header as
    /// ROS 2's Fast CDR writes them.
    #[test]
    fn layout_matches_ros_cdr() {
        let s = StringMsg { data: "hi".into() }.encode();
        assert_eq!(s, [0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0]);
        let m = CompressedImage {
            header: Header::new(1_000_000_002, "c"),
            format: "png".into(),
            data: vec![9],
        }
        .encode();
        let expected: Vec<u8> = [
            &[0u8, 1, 0, 0][..],
            &[1, 0, 0, 0, 2, 0, 0, 0],          // stamp
            &[2, 0, 0, 0, b'c', 0],             // frame_id
            &[0, 0],                            // align to 4
            &[4, 0, 0, 0, b'p', b'n', b'g', 0], // format
            &[1, 0, 0, 0, 9],                   // data
        ]
        .concat();
        assert_eq!(m, expected);
    }

    #[test]
    fn every_truncation_is_an_error() {
        let bytes = image().encode();
        for n in 0..bytes.len() {
            assert!(CompressedImage::decode(&bytes[..n]).is_err(), "{n} bytes decoded");
        }
    }

    #[test]
    fn forged_lengths_are_refused_before_allocating() {
        let mut w = Writer::new();
        Header::new(0, "c").write(&mut w);
        w.string("png");
        w.u32(u32::MAX);
        let err = CompressedImage::decode(&w.finish()).expect_err("a 4 GB sequence in a few bytes");
        assert!(matches!(err, WireError::Truncated { what: "data", .. }), "{err}");
    }

    #[test]
    fn foreign_encapsulations_are_named() {
        assert_eq!(
            StringMsg::decode(&[0, 0, 0, 0, 1, 0, 0, 0, 0]),
            Err(WireError::BigEndian)
        );
        assert!(matches!(
            StringMsg::decode(&[9, 9, 0, 0]),
            Err(WireError::Encapsulation(_))
        ));
        let mut bytes = StringMsg { data: "x".into() }.encode();
        bytes.extend([0; 8]);
        assert_eq!(StringMsg::decode(&bytes), Err(WireError::Trailing { extra: 8 }));
    }

    #[test]
    fn times_split_into_seconds_and_nanoseconds() {
        for ns in [0, 1, 999_999_999, 1_000_000_000, 123_456_789_012, -1, -1_000_000_001] {
            let t = Time::from_nanos(ns);
            assert!(t.nanosec < 1_000_000_000);
            assert_eq!(t.nanos(), ns);
        }
        assert_eq!(
            Time::from_nanos(-1),
            Time {
                sec: -1,
                nanosec: 999_999_999
            }
        );
    }

    #[test]
    fn dds_names_follow_rmw_zenoh() {
        assert_eq!(
            dds_type_name("sensor_msgs/msg/CompressedImage"),
            "sensor_msgs::msg::dds_::CompressedImage_"
        );
    }
}
