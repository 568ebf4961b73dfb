//! The lock of a run's folder, so that two runs never write one folder.
//!
//! A run takes the lock before it looks at the folder and gives it back when it ends: the lock
//! is a file, [`LOCK_FILE`], created with `create_new` (one creator wins, on every file
//! system) and holding the process id, host and start time of its holder, and removed when the
//! [`RunLock`] is dropped. A run that finds the file refuses, naming it and its holder. A lock
//! left by a run that was killed is stale: when its holder ran on this host and is no longer
//! running (Linux, where `/proc` tells), the lock is taken over ([`RunLock::replaced`] says
//! so); otherwise the message says to remove the file if its holder is gone.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::error::{Error, Result};

/// The lock's file name within a run's folder.
pub const LOCK_FILE: &str = "bench.lock";

/// Who holds a lock, as its file records it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LockHolder {
    pub pid: u32,
    /// Empty when the host's name was not known.
    pub host: String,
    /// Seconds since the Unix epoch.
    pub started: u64,
}

impl LockHolder {
    fn current() -> Self {
        let started = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
        Self { pid: std::process::id(), host: host_name().unwrap_or_default(), started }
    }

    fn to_text(&self) -> String {
        format!("vp2p bench lock\npid {}\nhost {}\nstarted {}\n", self.pid, self.host, self.started)
    }

    fn parse(text: &str) -> Option<Self> {
        let mut lines = text.lines();
        if lines.next()? != "vp2p bench lock" {
            return None;
        }
        let mut field =
            |name: &str| lines.next()?.strip_prefix(name)?.strip_prefix(' ').map(str::to_string);
        let pid = field("pid")?.parse().ok()?;
        let host = field("host")?;
        let started = field("started")?.parse().ok()?;
        Some(Self { pid, host, started })
    }

    /// Whether the holder is known to be gone: it ran on this host, and this host's `/proc`
    /// has no such process.
    fn is_gone(&self) -> bool {
        let here = host_name();
        let proc_fs = Path::new("/proc/self").exists();
        proc_fs
            && here.is_some_and(|h| !h.is_empty() && h == self.host)
            && !Path::new("/proc").join(self.pid.to_string()).exists()
    }

    fn describe(&self) -> String {
        let now = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
        let host =
            if self.host.is_empty() { "an unknown host".to_string() } else { self.host.clone() };
        format!(
            "process {} on {host}, started {} s ago",
            self.pid,
            now.saturating_sub(self.started)
        )
    }
}

/// This host's name, where the system tells it.
fn host_name() -> Option<String> {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
}

/// A held lock of a run's folder; dropping it removes the lock file.
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
    holder: LockHolder,
    replaced: Option<LockHolder>,
}

impl RunLock {
    /// Takes the lock of the folder `dir` (module header); the folder must exist. A lock held
    /// by another run is [`Error::Locked`], naming the lock file.
    pub fn acquire(dir: &Path) -> Result<Self> {
        let path = dir.join(LOCK_FILE);
        let holder = LockHolder::current();
        if create(&path, &holder)? {
            return Ok(Self { path, holder, replaced: None });
        }
        let text = crate::io::file::read_text(&path, 4096, "a lock file").unwrap_or_default();
        let locked = |what: String| Err(Error::Locked { path: path.clone(), what });
        let Some(recorded) = LockHolder::parse(&text) else {
            return locked(
                "another vp2p bench holds this folder (its lock file names no process); if none is running, remove this file".into(),
            );
        };
        if !recorded.is_gone() {
            return locked(format!(
                "another vp2p bench is writing this folder ({}); if it is not running any more, the lock is stale: remove this file",
                recorded.describe()
            ));
        }
        // Stale: moved aside (only one taker can move it), checked to be the very lock that was
        // judged, then replaced by ours.
        let aside = dir.join(format!("{LOCK_FILE}.stale-{}", holder.pid));
        if std::fs::rename(&path, &aside).is_err() {
            return locked("another vp2p bench took this folder's stale lock just now".into());
        }
        let moved = std::fs::read_to_string(&aside).unwrap_or_default();
        if moved != text {
            // Not the lock that was judged stale: give it back.
            let _ = std::fs::hard_link(&aside, &path);
            let _ = std::fs::remove_file(&aside);
            return locked("another vp2p bench took this folder's stale lock just now".into());
        }
        let _ = std::fs::remove_file(&aside);
        if !create(&path, &holder)? {
            return locked("another vp2p bench took this folder's stale lock just now".into());
        }
        Ok(Self { path, holder, replaced: Some(recorded) })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The holder of the stale lock this one replaced, if it replaced one.
    pub fn replaced(&self) -> Option<&LockHolder> {
        self.replaced.as_ref()
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Only our own lock (should another run have taken the file over meanwhile).
        if std::fs::read_to_string(&self.path).is_ok_and(|t| t == self.holder.to_text()) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Creates the lock file holding `holder`; `false` when the file exists already.
fn create(path: &Path, holder: &LockHolder) -> Result<bool> {
    let file = OpenOptions::new().write(true).create_new(true).open(path);
    let mut file = match file {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => return Ok(false),
        Err(e) => return Err(Error::Write { path: path.to_path_buf(), source: e }),
    };
    file.write_all(holder.to_text().as_bytes()).and_then(|_| file.sync_all()).map_err(|e| {
        let _ = std::fs::remove_file(path);
        Error::Write { path: path.to_path_buf(), source: e }
    })?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp_dir(name: &str) -> PathBuf {
        crate::io::file::test_dir("lock", name)
    }

    #[test]
    fn one_holder_at_a_time_and_released_on_drop() {
        let d = tmp_dir("one");
        let lock = RunLock::acquire(&d).unwrap();
        assert!(lock.replaced().is_none());
        assert_eq!(lock.path(), d.join(LOCK_FILE));
        let e = RunLock::acquire(&d).unwrap_err();
        assert!(matches!(e, Error::Locked { .. }), "{e}");
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!(
                "{}: another vp2p bench is writing this folder (process {}",
                d.join(LOCK_FILE).display(),
                std::process::id()
            )),
            "{msg}"
        );
        drop(lock);
        assert!(!d.join(LOCK_FILE).exists());
        let again = RunLock::acquire(&d).unwrap();
        drop(again);
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn stale_locks_of_this_host_are_taken_over_others_named() {
        let d = tmp_dir("stale");
        let path = d.join(LOCK_FILE);
        let gone =
            LockHolder { pid: 2_147_483_646, host: host_name().unwrap_or_default(), started: 1 };
        std::fs::write(&path, gone.to_text()).unwrap();
        if gone.is_gone() {
            let lock = RunLock::acquire(&d).unwrap();
            assert_eq!(lock.replaced(), Some(&gone));
            assert_eq!(
                std::fs::read_to_string(&path).unwrap(),
                LockHolder { started: lock.holder.started, ..LockHolder::current() }.to_text()
            );
            drop(lock);
            assert!(!path.exists());
            let names: Vec<_> = std::fs::read_dir(&d).unwrap().collect();
            assert!(names.is_empty(), "nothing left aside");
        }
        // Another host's lock, and a file that is no lock: refused, the file named and kept.
        std::fs::write(&path, LockHolder { host: "elsewhere".into(), ..gone.clone() }.to_text())
            .unwrap();
        let e = RunLock::acquire(&d).unwrap_err().to_string();
        assert!(
            e.contains("process 2147483646 on elsewhere") && e.contains("remove this file"),
            "{e}"
        );
        std::fs::write(&path, "garbage").unwrap();
        let e = RunLock::acquire(&d).unwrap_err().to_string();
        assert!(
            e.starts_with(&path.display().to_string()) && e.contains("names no process"),
            "{e}"
        );
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "garbage");
        std::fs::remove_dir_all(&d).ok();
    }
}
