//! Recordings: ROS 2 bags in MCAP (the `mcap` crate reads the container, chunks compressed
//! with zstd or lz4; [`cdr`] decodes the messages). [`Bag::open`] reads the file (at most
//! [`MAX_BAG_BYTES`]) and indexes its messages: topic, schema, encoding and time of each;
//! payloads are decoded on request ([`Bag::payloads`]), so memory holds the file and the
//! messages asked for, not every message decoded.
//!
//! A message's time is its header stamp (the sensor's clock), or the time it was logged when
//! the stamp is zero or the message has no header vp2p reads.

pub mod camera_info;
pub mod cdr;
pub mod container;
pub mod frames;
pub mod image_msg;
pub mod messages;
pub mod pairing;
pub mod pointcloud2;
pub mod tf;
pub mod write;

use std::collections::{BTreeMap, HashMap};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use serde::Serialize;

use self::container::for_each_message;
pub use self::container::MAX_CHUNK_BYTES;
use self::messages::MessageKind;
use crate::error::{Error, Result};

/// The largest recording [`Bag::open`] reads (8 GiB): the file is held in memory.
pub const MAX_BAG_BYTES: u64 = 8 << 30;

/// The magic bytes an MCAP file starts (and ends) with.
pub const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Whether `path` names an MCAP file: by its first bytes when it is a regular file (nothing else
/// is opened, so that a FIFO cannot block), else by its `.mcap` name.
pub fn is_mcap(path: &Path) -> bool {
    use std::io::Read;
    let named = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    if crate::io::file::check_regular(path).is_err() {
        return named;
    }
    let mut head = [0u8; 8];
    match std::fs::File::open(path).and_then(|mut f| f.read_exact(&mut head)) {
        Ok(()) => head == MCAP_MAGIC || named,
        Err(_) => named,
    }
}

/// One topic of a recording.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Topic {
    pub name: String,
    /// The schema's name (`sensor_msgs/msg/Image`), empty without one.
    pub schema: String,
    /// The messages' encoding (`cdr` for ROS 2).
    pub encoding: String,
    #[serde(skip)]
    pub kind: Option<MessageKind>,
    pub count: usize,
    /// Time of the first and last message, nanoseconds.
    pub first_ns: u64,
    pub last_ns: u64,
}

impl Topic {
    /// Messages per second over the topic's span (`None` below two messages).
    pub fn rate_hz(&self) -> Option<f64> {
        (self.count > 1 && self.last_ns > self.first_ns)
            .then(|| (self.count - 1) as f64 / ((self.last_ns - self.first_ns) as f64 * 1e-9))
    }
    /// Whether vp2p decodes its messages.
    pub fn readable(&self) -> bool {
        self.kind.is_some() && self.encoding == "cdr"
    }
}

/// One message in the index.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MessageRef {
    pub topic: usize,
    /// Its place among the topic's messages, in file order.
    pub ordinal: usize,
    /// Its place among all the recording's messages, in file order.
    pub index: usize,
    pub time_ns: u64,
    pub log_time_ns: u64,
}

/// A recording, read and indexed.
pub struct Bag {
    pub path: PathBuf,
    bytes: Vec<u8>,
    pub topics: Vec<Topic>,
    /// Every message, in file order.
    pub messages: Vec<MessageRef>,
}

impl Bag {
    /// Reads and indexes the recording at `path`.
    pub fn open(path: &Path) -> Result<Self> {
        let bytes = crate::io::file::read_file(path, MAX_BAG_BYTES, "a recording")?;
        Self::from_bytes(path, bytes)
    }

    /// [`Self::open`] on bytes already read; `path` names them in errors.
    pub fn from_bytes(path: &Path, bytes: Vec<u8>) -> Result<Self> {
        if !bytes.starts_with(MCAP_MAGIC) {
            return Err(Error::Unsupported {
                path: path.to_path_buf(),
                what: "not an MCAP recording (no MCAP magic at its start; ROS 1 .bag and ROS 2 .db3 are not read)".into(),
            });
        }
        if bytes.len() < 2 * MCAP_MAGIC.len() || !bytes.ends_with(MCAP_MAGIC) {
            return Err(Error::Truncated {
                path: path.to_path_buf(),
                offset: bytes.len() as u64,
                what: "the recording does not end with MCAP's closing magic bytes (cut short, or still being written)".into(),
            });
        }
        let mut topics: Vec<Topic> = Vec::new();
        let mut by_channel: HashMap<u16, usize> = HashMap::new();
        let mut messages = Vec::new();
        for_each_message(path, &bytes, |c, m| {
            let t = *by_channel.entry(m.channel_id).or_insert_with(|| {
                topics.push(Topic {
                    name: c.topic.clone(),
                    kind: MessageKind::from_schema(&c.schema),
                    schema: c.schema.clone(),
                    encoding: c.encoding.clone(),
                    count: 0,
                    first_ns: u64::MAX,
                    last_ns: 0,
                });
                topics.len() - 1
            });
            let topic = &mut topics[t];
            let stamp = match topic.kind {
                Some(k) if topic.readable() && k != MessageKind::TfMessage => {
                    let h = messages::read_header(m.data)
                        .map_err(|e| cdr_error(path, &topic.name, topic.count, e))?;
                    h.stamp_ns().filter(|&s| s != 0)
                }
                _ => None,
            };
            let time_ns = stamp.unwrap_or(m.log_time);
            messages.push(MessageRef {
                topic: t,
                ordinal: topic.count,
                index: messages.len(),
                time_ns,
                log_time_ns: m.log_time,
            });
            topic.count += 1;
            topic.first_ns = topic.first_ns.min(time_ns);
            topic.last_ns = topic.last_ns.max(time_ns);
            Ok(ControlFlow::Continue(()))
        })?;
        Ok(Self { path: path.to_path_buf(), bytes, topics, messages })
    }

    /// The topic called `name`, readable by vp2p; the error lists the topics there are.
    pub fn topic(&self, name: &str) -> Result<usize> {
        let Some(t) = self.topics.iter().position(|t| t.name == name) else {
            let names: Vec<&str> = self.topics.iter().map(|t| t.name.as_str()).collect();
            return Err(Error::layout(
                &self.path,
                format!("no topic '{name}' (topics: {})", names.join(", ")),
            ));
        };
        let topic = &self.topics[t];
        if topic.encoding != "cdr" {
            return Err(Error::Unsupported {
                path: self.path.clone(),
                what: format!(
                    "topic '{name}' is encoded as '{}'; vp2p decodes ROS 2 CDR messages only",
                    topic.encoding
                ),
            });
        }
        if topic.kind.is_none() {
            return Err(Error::Unsupported {
                path: self.path.clone(),
                what: format!(
                    "topic '{name}' carries '{}', not a message vp2p reads (sensor_msgs Image, CompressedImage, PointCloud2, CameraInfo; tf2_msgs TFMessage)",
                    topic.schema
                ),
            });
        }
        Ok(t)
    }

    /// The messages of topic `t`, in file order.
    pub fn messages_of(&self, t: usize) -> Vec<MessageRef> {
        self.messages.iter().filter(|m| m.topic == t).copied().collect()
    }

    /// The first and last message time of the recording, nanoseconds.
    pub fn span_ns(&self) -> Option<(u64, u64)> {
        let first = self.messages.iter().map(|m| m.time_ns).min()?;
        Some((first, self.messages.iter().map(|m| m.time_ns).max()?))
    }

    /// The payloads of the messages at `indices` (their [`MessageRef::index`]), in one pass.
    pub fn payloads(&self, indices: &[usize]) -> Result<BTreeMap<usize, Vec<u8>>> {
        let wanted: std::collections::BTreeSet<usize> = indices.iter().copied().collect();
        let mut out = BTreeMap::new();
        let Some(&last) = wanted.last() else { return Ok(out) };
        let mut index = 0;
        for_each_message(&self.path, &self.bytes, |_, m| {
            if wanted.contains(&index) {
                out.insert(index, m.data.to_vec());
            }
            index += 1;
            Ok(if index > last { ControlFlow::Break(()) } else { ControlFlow::Continue(()) })
        })?;
        Ok(out)
    }

    /// The name a message goes by in errors and reports: `FILE:TOPIC#ORDINAL`.
    pub fn message_name(&self, m: &MessageRef) -> PathBuf {
        message_path(&self.path, &self.topics[m.topic].name, m.ordinal)
    }
}

/// `FILE:TOPIC#ORDINAL`, the name of one message of a recording.
pub fn message_path(path: &Path, topic: &str, ordinal: usize) -> PathBuf {
    let mut name = path.as_os_str().to_os_string();
    name.push(format!(":{topic}#{ordinal}"));
    PathBuf::from(name)
}

/// A message that does not decode: the byte of the message where it failed.
pub fn cdr_error(path: &Path, topic: &str, ordinal: usize, e: cdr::CdrError) -> Error {
    Error::Corrupt {
        path: message_path(path, topic, ordinal),
        offset: e.offset as u64,
        what: e.what,
    }
}

/// A message that decodes but cannot be used (`what`: why).
pub fn message_error(path: &Path, topic: &str, ordinal: usize, what: impl Into<String>) -> Error {
    Error::layout(message_path(path, topic, ordinal), what)
}

#[cfg(test)]
mod tests {
    use super::messages::*;
    use super::write::ChunkCompression;
    use super::*;
    use crate::io::file::Limits;

    use super::write::sample_recording as small_bag;

    const S: u64 = 1_000_000_000;

    #[test]
    fn indexes_topics_and_times_in_every_compression() {
        for c in [ChunkCompression::Zstd, ChunkCompression::Lz4, ChunkCompression::None] {
            let bag = Bag::from_bytes(Path::new("t.mcap"), small_bag(c)).unwrap();
            let names: Vec<&str> = bag.topics.iter().map(|t| t.name.as_str()).collect();
            assert_eq!(names, ["/cam/camera_info", "/tf_static", "/cam/image_raw", "/velo"]);
            let img = &bag.topics[bag.topic("/cam/image_raw").unwrap()];
            assert_eq!((img.count, img.kind), (4, Some(MessageKind::Image)));
            assert!((img.rate_hz().unwrap() - 10.0).abs() < 1e-9);
            // Times are the header stamps, not the log times.
            assert_eq!(img.first_ns, 1_317_000_000 * S);
            let velo = bag.topic("/velo").unwrap();
            assert_eq!(bag.topics[velo].first_ns, 1_317_000_000 * S + 3_000_000);
            let e = bag.topic("/nothing").unwrap_err().to_string();
            assert!(e.contains("no topic '/nothing' (topics: /cam/camera_info, /tf_static"), "{e}");
        }
    }

    #[test]
    fn frames_pair_decode_and_carry_the_static_transform() {
        let bag = Bag::from_bytes(Path::new("t.mcap"), small_bag(ChunkCompression::Zstd)).unwrap();
        let pairs = frames::BagPairs::new(&bag, "/cam/image_raw", "/velo", 50_000_000).unwrap();
        assert_eq!(pairs.pairs.len(), 4);
        assert!(pairs.pairs.iter().all(|p| p.skew_ns == 3_000_000));
        assert_eq!(
            frames::default_camera_info_topic(&bag, "/cam/image_raw").as_deref(),
            Some("/cam/camera_info")
        );
        let cam = frames::camera_from_topic(&bag, "/cam/camera_info").unwrap();
        let loaded =
            frames::load_pairs(&bag, &pairs.pairs, &cam, "camera", &Limits::DEFAULT).unwrap();
        assert_eq!(loaded.len(), 4);
        let f = &loaded[2].frame;
        assert_eq!(f.image.get_pixel(1, 0).0, [3 * 3 + 2, 3 * 4 + 2, 3 * 5 + 2]);
        // The NaN point dropped, the big-endian message read as the others.
        assert_eq!(f.cloud.xyz, vec![[1.0, 2.0, 2.0], [3.0, 4.0, 5.0]]);
        assert_eq!(f.cloud.intensity, vec![0.5, 0.25]);
        assert_eq!(loaded[2].dropped_points, 1);
        assert_eq!(f.intrinsics.fx(), 5.0);
        assert!(f.image_path.to_string_lossy().ends_with("t.mcap:/cam/image_raw#2"));
        let tf = frames::tf_cam_from_lidar(&bag, &loaded[0]).unwrap().unwrap();
        assert!((tf.translation.vector - nalgebra::Vector3::new(0.1, 0.2, 0.3)).norm() < 1e-12);
        // No pair within 1 ms: a clear error.
        let none = frames::BagPairs::new(&bag, "/cam/image_raw", "/velo", 1_000_000).unwrap();
        let e = none.require_some(&bag).unwrap_err().to_string();
        assert!(
            e.contains("no image of '/cam/image_raw' has a scan of '/velo' within 1.0 ms"),
            "{e}"
        );
        assert!(e.contains("the nearest is 3.0 ms apart"), "{e}");
        assert!(frames::BagPairs::new(&bag, "/velo", "/velo", 1).is_err());
    }

    /// An uncompressed chunk whose first record claims more bytes than the chunk holds (the
    /// `mcap` crate's reader underflows on it; fuzzing found it) is refused as corrupt.
    #[test]
    fn refuses_an_uncompressed_chunk_whose_record_runs_past_it() {
        let mut b = small_bag(ChunkCompression::None);
        let at = (8..b.len()).find(|&i| b[i] == 0x06).expect("a chunk record");
        // Chunk body: start, end, uncompressed size (u64 each), CRC (u32), compression (u32
        // length 0), records length (u64), then the records.
        let body = at + 9;
        assert_eq!(&b[body + 28..body + 32], &[0, 0, 0, 0], "compression ''");
        b[body + 24..body + 28].fill(0); // no CRC
        let first = body + 40;
        b[first + 1..first + 9].copy_from_slice(&(1u64 << 20).to_le_bytes());
        let e = Bag::from_bytes(Path::new("t.mcap"), b).err().expect("refused");
        assert!(e.to_string().contains("or not its size"), "{e}");
    }

    /// An attachment record shorter than its own header says (`mcap::parse_record` panics on
    /// it; fuzzing found it) is skipped unparsed: vp2p reads no attachment.
    #[test]
    fn a_short_attachment_record_is_skipped_not_a_panic() {
        let b = small_bag(ChunkCompression::Zstd);
        let header_end = 8 + 9 + u64::from_le_bytes(b[9..17].try_into().unwrap()) as usize;
        // log and create times, empty name and media type, data length 0, no CRC.
        let body = [0u8; 32];
        let mut spoilt = b[..header_end].to_vec();
        spoilt.push(0x09);
        spoilt.extend_from_slice(&(body.len() as u64).to_le_bytes());
        spoilt.extend_from_slice(&body);
        spoilt.extend_from_slice(&b[header_end..]);
        let bag = Bag::from_bytes(Path::new("t.mcap"), spoilt).unwrap();
        assert_eq!(bag.messages.len(), 10);
    }

    #[test]
    fn refuses_truncated_corrupt_and_foreign_files() {
        let full = small_bag(ChunkCompression::Zstd);
        let p = Path::new("t.mcap");
        for cut in [9, 100, full.len() / 2, full.len() - 3] {
            let e = Bag::from_bytes(p, full[..cut].to_vec()).err().expect("refused");
            let text = e.to_string();
            assert!(text.starts_with("t.mcap: "), "{text}");
        }
        let e = Bag::from_bytes(p, full[..full.len() / 2].to_vec()).err().unwrap();
        assert!(matches!(e, Error::Truncated { .. } | Error::Corrupt { .. }), "{e}");
        let e = Bag::from_bytes(p, b"#ROSBAG V2.0\n".to_vec()).err().unwrap();
        assert!(e.to_string().contains("not an MCAP recording"), "{e}");
        // Every single-byte change of the data is either read or refused, never a panic.
        for i in 8..full.len() {
            let mut b = full.clone();
            b[i] ^= 0x5a;
            if let Ok(bag) = Bag::from_bytes(p, b) {
                let all: Vec<usize> = (0..bag.messages.len()).collect();
                let _ = bag.payloads(&all);
            }
        }
    }
}
