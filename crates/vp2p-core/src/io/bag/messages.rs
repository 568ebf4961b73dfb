//! The ROS 2 messages vp2p reads from a recording, decoded from CDR: `sensor_msgs/Image`,
//! `sensor_msgs/CompressedImage`, `sensor_msgs/PointCloud2`, `sensor_msgs/CameraInfo` and
//! `tf2_msgs/TFMessage`. Each decoder reads the fields in the order of the message definition
//! and borrows the payloads (`data`), copying nothing large.

use super::cdr::{CdrReader, CdrResult};

/// `std_msgs/Header`.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    pub sec: i32,
    pub nanosec: u32,
    pub frame_id: String,
}

impl Header {
    fn read(r: &mut CdrReader) -> CdrResult<Self> {
        let sec = r.i32("header.stamp.sec")?;
        let nanosec = r.u32("header.stamp.nanosec")?;
        let frame_id = r.string("header.frame_id")?;
        Ok(Self { sec, nanosec, frame_id })
    }

    /// The stamp in nanoseconds since the epoch; `None` before it (a negative second).
    pub fn stamp_ns(&self) -> Option<u64> {
        (self.sec >= 0).then(|| self.sec as u64 * 1_000_000_000 + self.nanosec as u64)
    }
}

/// The schema names vp2p decodes, as a recording names them (ROS 2 writes `pkg/msg/Type`;
/// `pkg/Type` is accepted too).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MessageKind {
    Image,
    CompressedImage,
    PointCloud2,
    CameraInfo,
    TfMessage,
}

impl MessageKind {
    pub fn from_schema(name: &str) -> Option<Self> {
        let short = name.replace("/msg/", "/");
        Some(match short.as_str() {
            "sensor_msgs/Image" => Self::Image,
            "sensor_msgs/CompressedImage" => Self::CompressedImage,
            "sensor_msgs/PointCloud2" => Self::PointCloud2,
            "sensor_msgs/CameraInfo" => Self::CameraInfo,
            "tf2_msgs/TFMessage" => Self::TfMessage,
            _ => return None,
        })
    }
    pub fn is_image(self) -> bool {
        matches!(self, Self::Image | Self::CompressedImage)
    }
}

/// Only the header of a message of any kind vp2p reads (each starts with one), for timing.
pub fn read_header(data: &[u8]) -> CdrResult<Header> {
    Header::read(&mut CdrReader::new(data)?)
}

/// `sensor_msgs/Image`.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageMsg<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: bool,
    pub step: u32,
    pub data: &'a [u8],
}

pub fn read_image(data: &[u8]) -> CdrResult<ImageMsg<'_>> {
    let mut r = CdrReader::new(data)?;
    Ok(ImageMsg {
        header: Header::read(&mut r)?,
        height: r.u32("height")?,
        width: r.u32("width")?,
        encoding: r.string("encoding")?,
        is_bigendian: r.u8("is_bigendian")? != 0,
        step: r.u32("step")?,
        data: r.bytes("data")?,
    })
}

/// `sensor_msgs/CompressedImage`.
#[derive(Clone, Debug, PartialEq)]
pub struct CompressedImageMsg<'a> {
    pub header: Header,
    pub format: String,
    pub data: &'a [u8],
}

pub fn read_compressed_image(data: &[u8]) -> CdrResult<CompressedImageMsg<'_>> {
    let mut r = CdrReader::new(data)?;
    Ok(CompressedImageMsg {
        header: Header::read(&mut r)?,
        format: r.string("format")?,
        data: r.bytes("data")?,
    })
}

/// `sensor_msgs/PointField`.
#[derive(Clone, Debug, PartialEq)]
pub struct PointField {
    pub name: String,
    pub offset: u32,
    /// 1 INT8, 2 UINT8, 3 INT16, 4 UINT16, 5 INT32, 6 UINT32, 7 FLOAT32, 8 FLOAT64.
    pub datatype: u8,
    pub count: u32,
}

/// `sensor_msgs/PointCloud2`, its points still packed.
#[derive(Clone, Debug, PartialEq)]
pub struct PointCloud2Msg<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub fields: Vec<PointField>,
    pub is_bigendian: bool,
    pub point_step: u32,
    pub row_step: u32,
    pub data: &'a [u8],
    pub is_dense: bool,
}

pub fn read_point_cloud2(data: &[u8]) -> CdrResult<PointCloud2Msg<'_>> {
    let mut r = CdrReader::new(data)?;
    let header = Header::read(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    // A field takes at least 4 (name length) + 4 + 1 + 4 bytes.
    let n = r.seq_len("fields", 13)?;
    let mut fields = Vec::with_capacity(n);
    for _ in 0..n {
        fields.push(PointField {
            name: r.string("fields.name")?,
            offset: r.u32("fields.offset")?,
            datatype: r.u8("fields.datatype")?,
            count: r.u32("fields.count")?,
        });
    }
    Ok(PointCloud2Msg {
        header,
        height,
        width,
        fields,
        is_bigendian: r.u8("is_bigendian")? != 0,
        point_step: r.u32("point_step")?,
        row_step: r.u32("row_step")?,
        data: r.bytes("data")?,
        is_dense: r.u8("is_dense")? != 0,
    })
}

/// `sensor_msgs/CameraInfo` (binning and region of interest read, not kept).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraInfoMsg {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    /// Row-major 3x3.
    pub k: [f64; 9],
    pub r: [f64; 9],
    /// Row-major 3x4.
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
}

pub fn read_camera_info(data: &[u8]) -> CdrResult<CameraInfoMsg> {
    let mut r = CdrReader::new(data)?;
    let header = Header::read(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let distortion_model = r.string("distortion_model")?;
    let d = r.f64_seq("d")?;
    let k = r.f64_array::<9>("k")?;
    let rr = r.f64_array::<9>("r")?;
    let p = r.f64_array::<12>("p")?;
    let binning_x = r.u32("binning_x")?;
    let binning_y = r.u32("binning_y")?;
    for what in ["roi.x_offset", "roi.y_offset", "roi.height", "roi.width"] {
        r.u32(what)?;
    }
    r.u8("roi.do_rectify")?;
    Ok(CameraInfoMsg {
        header,
        height,
        width,
        distortion_model,
        d,
        k,
        r: rr,
        p,
        binning_x,
        binning_y,
    })
}

/// One `geometry_msgs/TransformStamped`: `parent_from_child` as a translation and a unit
/// quaternion `(x, y, z, w)`.
#[derive(Clone, Debug, PartialEq)]
pub struct TransformMsg {
    pub header: Header,
    pub child_frame_id: String,
    pub translation: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

/// `tf2_msgs/TFMessage`.
pub fn read_tf_message(data: &[u8]) -> CdrResult<Vec<TransformMsg>> {
    let mut r = CdrReader::new(data)?;
    // A transform takes at least 4 + 4 + 4 (header) + 4 (child) + 56 bytes.
    let n = r.seq_len("transforms", 72)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let header = Header::read(&mut r)?;
        let child_frame_id = r.string("child_frame_id")?;
        let translation = r.f64_array::<3>("transform.translation")?;
        let rotation_xyzw = r.f64_array::<4>("transform.rotation")?;
        out.push(TransformMsg { header, child_frame_id, translation, rotation_xyzw });
    }
    Ok(out)
}

/// Encoders of the same messages (little- or big-endian), for the tests and the fuzz seeds.
pub mod encode {
    use super::super::cdr::CdrWriter;
    use super::*;

    fn header(w: &mut CdrWriter, h: &Header) {
        w.i32(h.sec).u32(h.nanosec).string(&h.frame_id);
    }

    pub fn image(m: &ImageMsg, le: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(le);
        header(&mut w, &m.header);
        w.u32(m.height).u32(m.width).string(&m.encoding).u8(m.is_bigendian as u8).u32(m.step);
        w.bytes(m.data);
        w.buf
    }

    pub fn compressed_image(m: &CompressedImageMsg, le: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(le);
        header(&mut w, &m.header);
        w.string(&m.format).bytes(m.data);
        w.buf
    }

    pub fn point_cloud2(m: &PointCloud2Msg, le: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(le);
        header(&mut w, &m.header);
        w.u32(m.height).u32(m.width).u32(m.fields.len() as u32);
        for f in &m.fields {
            w.string(&f.name).u32(f.offset).u8(f.datatype).u32(f.count);
        }
        w.u8(m.is_bigendian as u8).u32(m.point_step).u32(m.row_step).bytes(m.data);
        w.u8(m.is_dense as u8);
        w.buf
    }

    pub fn camera_info(m: &CameraInfoMsg, le: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(le);
        header(&mut w, &m.header);
        w.u32(m.height).u32(m.width).string(&m.distortion_model).u32(m.d.len() as u32);
        w.f64s(&m.d).f64s(&m.k).f64s(&m.r).f64s(&m.p).u32(m.binning_x).u32(m.binning_y);
        w.u32(0).u32(0).u32(0).u32(0).u8(0);
        w.buf
    }

    pub fn tf_message(ts: &[TransformMsg], le: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(le);
        w.u32(ts.len() as u32);
        for t in ts {
            header(&mut w, &t.header);
            w.string(&t.child_frame_id).f64s(&t.translation).f64s(&t.rotation_xyzw);
        }
        w.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hdr() -> Header {
        Header { sec: 1_317_000_000, nanosec: 123_456_789, frame_id: "camera".into() }
    }

    #[test]
    fn every_message_reads_back_as_written_in_both_byte_orders() {
        for le in [true, false] {
            let pixels = [1u8, 2, 3, 4, 5, 6];
            let m = ImageMsg {
                header: hdr(),
                height: 1,
                width: 2,
                encoding: "rgb8".into(),
                is_bigendian: false,
                step: 6,
                data: &pixels,
            };
            assert_eq!(read_image(&encode::image(&m, le)).unwrap(), m);
            let m = CompressedImageMsg { header: hdr(), format: "png".into(), data: &pixels };
            assert_eq!(read_compressed_image(&encode::compressed_image(&m, le)).unwrap(), m);
            let m = PointCloud2Msg {
                header: hdr(),
                height: 1,
                width: 1,
                fields: vec![PointField { name: "x".into(), offset: 0, datatype: 7, count: 1 }],
                is_bigendian: !le,
                point_step: 6,
                row_step: 6,
                data: &pixels,
                is_dense: true,
            };
            assert_eq!(read_point_cloud2(&encode::point_cloud2(&m, le)).unwrap(), m);
            let m = CameraInfoMsg {
                header: hdr(),
                height: 375,
                width: 1242,
                distortion_model: "plumb_bob".into(),
                d: vec![-0.3, 0.1, 0.001, -0.002, 0.0],
                k: [700.0, 0.0, 600.0, 0.0, 700.0, 180.0, 0.0, 0.0, 1.0],
                r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: [700.0, 0.0, 600.0, 0.0, 0.0, 700.0, 180.0, 0.0, 0.0, 0.0, 1.0, 0.0],
                binning_x: 0,
                binning_y: 0,
            };
            assert_eq!(read_camera_info(&encode::camera_info(&m, le)).unwrap(), m);
            let ts = vec![TransformMsg {
                header: Header { sec: 0, nanosec: 0, frame_id: "velo_link".into() },
                child_frame_id: "camera".into(),
                translation: [0.1, -0.2, 0.3],
                rotation_xyzw: [0.5, -0.5, 0.5, -0.5],
            }];
            assert_eq!(read_tf_message(&encode::tf_message(&ts, le)).unwrap(), ts);
        }
    }

    /// The bytes of a `sensor_msgs/Image` as ROS 2's Fast CDR lays them out, written out by
    /// hand from the message definition (not by this module's encoder).
    #[test]
    fn reads_an_image_laid_out_by_hand() {
        let mut b = vec![0u8, 1, 0, 0];
        b.extend_from_slice(&5i32.to_le_bytes());
        b.extend_from_slice(&6u32.to_le_bytes());
        b.extend_from_slice(&2u32.to_le_bytes());
        b.extend_from_slice(b"c\0");
        b.extend_from_slice(&[0, 0]); // pad to 4
        b.extend_from_slice(&1u32.to_le_bytes()); // height
        b.extend_from_slice(&1u32.to_le_bytes()); // width
        b.extend_from_slice(&6u32.to_le_bytes());
        b.extend_from_slice(b"mono8\0");
        b.push(0); // is_bigendian
        b.push(0); // pad to 4
        b.extend_from_slice(&1u32.to_le_bytes()); // step
        b.extend_from_slice(&1u32.to_le_bytes()); // data length
        b.push(200);
        let m = read_image(&b).unwrap();
        assert_eq!((m.header.sec, m.header.nanosec, m.header.frame_id.as_str()), (5, 6, "c"));
        assert_eq!((m.height, m.width, m.encoding.as_str(), m.step), (1, 1, "mono8", 1));
        assert_eq!(m.data, &[200]);
        assert_eq!(m.header.stamp_ns(), Some(5_000_000_006));
    }

    #[test]
    fn a_cut_message_is_an_error_at_every_length() {
        let pixels = [9u8; 12];
        let m = ImageMsg {
            header: hdr(),
            height: 2,
            width: 2,
            encoding: "bgr8".into(),
            is_bigendian: false,
            step: 6,
            data: &pixels,
        };
        let full = encode::image(&m, true);
        for n in 0..full.len() {
            assert!(read_image(&full[..n]).is_err(), "cut at {n}");
        }
    }
}
