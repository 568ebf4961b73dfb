//! What the fuzz targets share: a scratch folder to put the input where a reader expects a
//! file, and two small structured input forms, one for a folder of files (dataset layouts, a
//! KITTI raw date folder) and one for a model's signature and metadata (the contract check).
//! The seed generator (`examples/seeds.rs`) writes its seeds in the same forms.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use vp2p_core::network::contract::{DType, Dim, TensorInfo};

/// This process's scratch folder (in `/dev/shm` where there is one), made once.
pub fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let shm = Path::new("/dev/shm");
        let base = if shm.is_dir() { shm.to_path_buf() } else { std::env::temp_dir() };
        let dir = base.join(format!("vp2p-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a scratch folder");
        dir
    })
}

/// Writes `bytes` to the scratch file `name` and returns its path.
pub fn scratch_file(name: &str, bytes: &[u8]) -> PathBuf {
    let path = scratch().join(name);
    std::fs::write(&path, bytes).expect("a scratch file");
    path
}

/// Checks what every reader promises: an error names `path` (the file, or the folder it was
/// found in); a cloud holds points, each one finite, with an intensity each.
pub fn check<T>(path: &Path, result: vp2p_core::Result<T>) -> Option<T> {
    match result {
        Ok(v) => Some(v),
        Err(e) => {
            let message = e.to_string();
            assert!(
                message.contains(&*path.to_string_lossy()),
                "the error does not name {}: {message}",
                path.display()
            );
            assert!(!message.contains('\n'), "the error is not one line: {message}");
            None
        }
    }
}

/// [`check`] for a cloud, and the cloud's own promises.
pub fn check_cloud(path: &Path, result: vp2p_core::Result<vp2p_core::cloud::PointCloud>) {
    if let Some(cloud) = check(path, result) {
        assert!(!cloud.xyz.is_empty() && cloud.xyz.len() == cloud.intensity.len());
        assert!(cloud.xyz.iter().flatten().chain(&cloud.intensity).all(|v| v.is_finite()));
    }
}

/// A folder of files as bytes: entries of a path (one length byte, then the path, `/`
/// separated; a trailing `/` makes a folder) and a content (a little-endian u32 length, cut
/// to what remains, then the bytes).
pub mod tree {
    use super::*;

    /// Most entries one input makes.
    pub const MAX_ENTRIES: usize = 64;
    /// Deepest path one entry makes.
    pub const MAX_DEPTH: usize = 8;

    /// The bytes of `entries` (path, content).
    pub fn encode(entries: &[(&str, &[u8])]) -> Vec<u8> {
        let mut out = Vec::new();
        for (path, content) in entries {
            out.push(path.len() as u8);
            out.extend_from_slice(path.as_bytes());
            out.extend_from_slice(&(content.len() as u32).to_le_bytes());
            out.extend_from_slice(content);
        }
        out
    }

    /// The entries of `bytes`; paths are kept to plain names (no `..`, no root), and bytes that
    /// do not form a whole entry end the list.
    pub fn decode(mut bytes: &[u8]) -> Vec<(PathBuf, bool, &[u8])> {
        let mut entries = Vec::new();
        while entries.len() < MAX_ENTRIES {
            let Some((&n, rest)) = bytes.split_first() else { break };
            let n = (n as usize).min(rest.len());
            let (raw, rest) = rest.split_at(n);
            let Some((len, rest)) = rest.split_first_chunk::<4>() else { break };
            let len = (u32::from_le_bytes(*len) as usize).min(rest.len());
            let (content, rest) = rest.split_at(len);
            bytes = rest;
            let text = String::from_utf8_lossy(raw);
            let is_dir = text.ends_with('/');
            let parts: Vec<&str> =
                text.split('/').filter(|p| !p.is_empty() && *p != "." && *p != "..").collect();
            if parts.is_empty() || parts.len() > MAX_DEPTH || parts.iter().any(|p| p.contains('\0'))
            {
                continue;
            }
            entries.push((parts.iter().collect(), is_dir, content));
        }
        entries
    }

    /// Makes a fresh folder `name` in the scratch folder holding the entries of `bytes`; an
    /// entry that cannot be made (a file where a folder is wanted) is left out.
    pub fn materialize(name: &str, bytes: &[u8]) -> PathBuf {
        let root = scratch().join(name);
        if root.exists() {
            std::fs::remove_dir_all(&root).expect("the previous input's folder removed");
        }
        std::fs::create_dir_all(&root).expect("an input folder");
        for (path, is_dir, content) in decode(bytes) {
            let full = root.join(&path);
            if is_dir {
                std::fs::create_dir_all(&full).ok();
            } else if full.parent().is_none_or(|p| std::fs::create_dir_all(p).is_ok()) {
                std::fs::write(&full, content).ok();
            }
        }
        root
    }
}

/// A model's signature and metadata as text lines: `input NAME DTYPE DIMS`, `output NAME DTYPE
/// DIMS` (DTYPE `float32`, `int64` or another name; DIMS comma separated, a number fixed,
/// anything else symbolic, `?` unnamed) and `meta KEY VALUE` (the value runs to the line's end).
pub mod signature {
    use super::*;

    /// A model's inputs, outputs and metadata.
    pub type Signature = (Vec<TensorInfo>, Vec<TensorInfo>, BTreeMap<String, String>);

    fn dims_text(dims: &[Dim]) -> String {
        let text: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
        text.join(",")
    }

    /// The text of a signature.
    pub fn encode((inputs, outputs, metadata): &Signature) -> String {
        let mut out = String::new();
        for (kind, list) in [("input", inputs), ("output", outputs)] {
            for t in list {
                out.push_str(&format!("{kind} {} {} {}\n", t.name, t.dtype, dims_text(&t.shape)));
            }
        }
        for (k, v) in metadata {
            out.push_str(&format!("meta {k} {v}\n"));
        }
        out
    }

    fn tensor(name: &str, dtype: &str, dims: &str) -> TensorInfo {
        let dtype = match dtype {
            "float32" => DType::F32,
            "int64" => DType::I64,
            other => DType::Other(other.to_string()),
        };
        let shape = dims
            .split(',')
            .filter(|d| !d.is_empty())
            .map(|d| match d.parse::<u64>() {
                Ok(n) => Dim::Fixed(n),
                Err(_) if d == "?" => Dim::Symbolic(String::new()),
                Err(_) => Dim::Symbolic(d.to_string()),
            })
            .collect();
        TensorInfo { name: name.to_string(), dtype, shape }
    }

    /// The signature of any text; lines of another form are skipped.
    pub fn decode(text: &str) -> Signature {
        let (mut inputs, mut outputs, mut metadata) = (Vec::new(), Vec::new(), BTreeMap::new());
        for line in text.lines() {
            let mut parts = line.splitn(3, ' ');
            match (parts.next(), parts.next(), parts.next()) {
                (Some("meta"), Some(key), value) => {
                    metadata.insert(key.to_string(), value.unwrap_or("").to_string());
                }
                (Some(kind @ ("input" | "output")), Some(name), Some(rest)) => {
                    let (dtype, dims) = rest.split_once(' ').unwrap_or((rest, ""));
                    let list = if kind == "input" { &mut inputs } else { &mut outputs };
                    list.push(tensor(name, dtype, dims));
                }
                _ => {}
            }
        }
        (inputs, outputs, metadata)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trees_round_trip_and_stay_inside() {
        let bytes = tree::encode(&[("a/b.txt", b"hello"), ("c/", b""), ("../../etc/x", b"no")]);
        let entries = tree::decode(&bytes);
        assert_eq!(entries[0], (PathBuf::from("a/b.txt"), false, &b"hello"[..]));
        assert_eq!(entries[1], (PathBuf::from("c"), true, &b""[..]));
        assert_eq!(entries[2].0, PathBuf::from("etc/x"));
        let root = tree::materialize("t", &bytes);
        assert_eq!(std::fs::read(root.join("a/b.txt")).unwrap(), b"hello");
        assert!(tree::decode(&[200, 1, 2]).is_empty());
    }

    #[test]
    fn signatures_round_trip() {
        let t = |n: &str, d: DType, s: Vec<Dim>| TensorInfo { name: n.into(), dtype: d, shape: s };
        let sig = (
            vec![t("image", DType::F32, vec![Dim::Fixed(1), Dim::Symbolic("n".into())])],
            vec![t("scores", DType::Other("double".into()), vec![Dim::Symbolic(String::new())])],
            BTreeMap::from([("vp2p.plan_options".to_string(), "{\"a\": 1}".to_string())]),
        );
        assert_eq!(signature::decode(&signature::encode(&sig)), sig);
    }
}
