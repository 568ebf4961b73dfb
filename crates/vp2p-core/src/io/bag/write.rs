//! A writer of ROS 2 recordings in MCAP, for the synthetic data and the tests: the messages of
//! [`super::messages`] encoded in CDR, chunks compressed with zstd (or lz4, or none), each
//! topic's schema the message definition ROS 2 records.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use super::messages::{
    encode, CameraInfoMsg, CompressedImageMsg, ImageMsg, PointCloud2Msg, TransformMsg,
};
use crate::error::{Error, Result};

const HEADER_DEF: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const TIME_DEF: &str = "int32 sec\nuint32 nanosec\n";
const SEP: &str =
    "================================================================================\n";

fn with_deps(main: &str, deps: &[(&str, &str)]) -> String {
    let mut s = main.to_string();
    for (name, def) in deps {
        s.push_str(SEP);
        s.push_str(&format!("MSG: {name}\n{def}"));
    }
    s
}

/// The ROS 2 message definition of each schema the writer writes.
pub fn message_definition(schema: &str) -> Option<String> {
    let header = [("std_msgs/Header", HEADER_DEF), ("builtin_interfaces/Time", TIME_DEF)];
    Some(match schema {
        "sensor_msgs/msg/Image" => with_deps(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
            &header,
        ),
        "sensor_msgs/msg/CompressedImage" => {
            with_deps("std_msgs/Header header\nstring format\nuint8[] data\n", &header)
        }
        "sensor_msgs/msg/PointCloud2" => with_deps(
            "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\nbool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n",
            &[header[0], ("sensor_msgs/PointField", "uint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\nuint8 INT32=5\nuint8 UINT32=6\nuint8 FLOAT32=7\nuint8 FLOAT64=8\nstring name\nuint32 offset\nuint8 datatype\nuint32 count\n"), header[1]],
        ),
        "sensor_msgs/msg/CameraInfo" => with_deps(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n",
            &[header[0], ("sensor_msgs/RegionOfInterest", "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"), header[1]],
        ),
        "tf2_msgs/msg/TFMessage" => with_deps(
            "geometry_msgs/TransformStamped[] transforms\n",
            &[
                ("geometry_msgs/TransformStamped", "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"),
                header[0],
                header[1],
                ("geometry_msgs/Transform", "Vector3 translation\nQuaternion rotation\n"),
                ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
                ("geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"),
            ],
        ),
        _ => return None,
    })
}

/// Chunk compression of a [`BagWriter`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChunkCompression {
    Zstd,
    Lz4,
    None,
}

/// An MCAP recording being written.
pub struct BagWriter<W: Write + Seek> {
    inner: mcap::Writer<W>,
    channels: BTreeMap<String, u16>,
    sequence: u32,
    little_endian: bool,
}

fn write_error(e: mcap::McapError) -> Error {
    Error::InvalidInput { what: format!("writing MCAP: {e}") }
}

impl<W: Write + Seek> BagWriter<W> {
    pub fn new(w: W, compression: ChunkCompression) -> Result<Self> {
        let c = match compression {
            ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
            ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
            ChunkCompression::None => None,
        };
        let inner = mcap::WriteOptions::new()
            .compression(c)
            .profile("ros2")
            .create(w)
            .map_err(write_error)?;
        Ok(Self { inner, channels: BTreeMap::new(), sequence: 0, little_endian: true })
    }

    /// Big-endian CDR for the messages written from now on (the tests' other byte order).
    pub fn big_endian(&mut self, big: bool) {
        self.little_endian = !big;
    }

    fn channel(&mut self, topic: &str, schema: &str) -> Result<u16> {
        if let Some(&c) = self.channels.get(topic) {
            return Ok(c);
        }
        let def = message_definition(schema).unwrap_or_default();
        let s = self.inner.add_schema(schema, "ros2msg", def.as_bytes()).map_err(write_error)?;
        let c = self.inner.add_channel(s, topic, "cdr", &BTreeMap::new()).map_err(write_error)?;
        self.channels.insert(topic.to_string(), c);
        Ok(c)
    }

    /// Writes an already-encoded message on `topic` (schema `schema`), logged at `log_time_ns`.
    pub fn write_raw(
        &mut self,
        topic: &str,
        schema: &str,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<()> {
        let channel_id = self.channel(topic, schema)?;
        self.sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.inner.write_to_known_channel(&header, data).map_err(write_error)
    }

    pub fn image(&mut self, topic: &str, t: u64, m: &ImageMsg) -> Result<()> {
        let d = encode::image(m, self.little_endian);
        self.write_raw(topic, "sensor_msgs/msg/Image", t, &d)
    }
    pub fn compressed_image(&mut self, topic: &str, t: u64, m: &CompressedImageMsg) -> Result<()> {
        let d = encode::compressed_image(m, self.little_endian);
        self.write_raw(topic, "sensor_msgs/msg/CompressedImage", t, &d)
    }
    pub fn point_cloud2(&mut self, topic: &str, t: u64, m: &PointCloud2Msg) -> Result<()> {
        let d = encode::point_cloud2(m, self.little_endian);
        self.write_raw(topic, "sensor_msgs/msg/PointCloud2", t, &d)
    }
    pub fn camera_info(&mut self, topic: &str, t: u64, m: &CameraInfoMsg) -> Result<()> {
        let d = encode::camera_info(m, self.little_endian);
        self.write_raw(topic, "sensor_msgs/msg/CameraInfo", t, &d)
    }
    pub fn tf_message(&mut self, topic: &str, t: u64, m: &[TransformMsg]) -> Result<()> {
        let d = encode::tf_message(m, self.little_endian);
        self.write_raw(topic, "tf2_msgs/msg/TFMessage", t, &d)
    }

    /// Writes the summary and the end; the writer's output back.
    pub fn finish(mut self) -> Result<W> {
        self.inner.finish().map_err(write_error)?;
        Ok(self.inner.into_inner())
    }
}

/// A float32 `x y z intensity` PointCloud2 of `points` (KITTI's layout: 16 bytes a point).
pub fn xyzi_fields() -> Vec<super::messages::PointField> {
    ["x", "y", "z", "intensity"]
        .iter()
        .enumerate()
        .map(|(i, n)| super::messages::PointField {
            name: n.to_string(),
            offset: 4 * i as u32,
            datatype: 7,
            count: 1,
        })
        .collect()
}

/// The bytes of `xyz` and `intensity` as float32 `x y z intensity` records, little-endian.
pub fn xyzi_bytes(xyz: &[[f32; 3]], intensity: &[f32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(xyz.len() * 16);
    for (p, i) in xyz.iter().zip(intensity) {
        for v in [p[0], p[1], p[2], *i] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

const S: u64 = 1_000_000_000;

fn header(t: u64, frame: &str) -> super::messages::Header {
    super::messages::Header { sec: (t / S) as i32, nanosec: (t % S) as u32, frame_id: frame.into() }
}

/// A small recording (the tests' and the fuzz seeds'): 4 images at 10 Hz (rgb8), 4 scans 3 ms after each (one scan's
/// message big-endian), a camera info, a static transform.
pub fn sample_recording(c: ChunkCompression) -> Vec<u8> {
    let mut w = BagWriter::new(std::io::Cursor::new(Vec::new()), c).expect("a recording in memory");
    let t0 = 1_317_000_000 * S;
    let info = CameraInfoMsg {
        header: header(t0, "cam"),
        height: 4,
        width: 6,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [5.0, 0.0, 3.0, 0.0, 5.0, 2.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [5.0, 0.0, 3.0, 0.0, 0.0, 5.0, 2.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
    };
    w.camera_info("/cam/camera_info", t0, &info).expect("a recording in memory");
    let tf = TransformMsg {
        header: header(0, "cam"),
        child_frame_id: "velo".into(),
        translation: [0.1, 0.2, 0.3],
        rotation_xyzw: [0.5, -0.5, 0.5, -0.5],
    };
    w.tf_message("/tf_static", t0, &[tf]).expect("a recording in memory");
    for k in 0..4u64 {
        let t = t0 + k * S / 10;
        let pixels: Vec<u8> = (0..72).map(|i| (i as u64 * 3 + k) as u8).collect();
        let m = ImageMsg {
            header: header(t, "cam"),
            height: 4,
            width: 6,
            encoding: "rgb8".into(),
            is_bigendian: false,
            step: 18,
            data: &pixels,
        };
        w.image("/cam/image_raw", t + 1000, &m).expect("a recording in memory");
        let xyz = [[1.0, 2.0, k as f32], [f32::NAN, 0.0, 0.0], [3.0, 4.0, 5.0]];
        let bytes = xyzi_bytes(&xyz, &[0.5, 0.0, 0.25]);
        let m = PointCloud2Msg {
            header: header(t + 3_000_000, "velo"),
            height: 1,
            width: 3,
            fields: xyzi_fields(),
            is_bigendian: false,
            point_step: 16,
            row_step: 48,
            data: &bytes,
            is_dense: false,
        };
        w.big_endian(k == 2);
        w.point_cloud2("/velo", t + 5_000_000, &m).expect("a recording in memory");
        w.big_endian(false);
    }
    w.finish().expect("a recording in memory").into_inner()
}
