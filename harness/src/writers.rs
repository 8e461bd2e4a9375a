//! Who writes a results folder. Every run that writes one registers in `<folder>/.writers/` with
//! a file of its own, `<host>.<pid>.json`, that it holds an exclusive lock on while it lives; the
//! operating system releases the lock when the process ends, however it ends. A run refuses to
//! start, with one error that names the other writer, while a writer it is not compatible with
//! holds its registration; a registration whose lock is free belonged to a run that died, and is
//! taken over with a warning. Only shards of the same run are compatible: they write disjoint
//! per-seed files, or, two copies of one shard (a requeued task whose first copy still runs), the
//! same files with the same bytes, which is said with a warning; and the merge of a run may run
//! beside its shards, whose files it only reads. Registering and checking happen under a short lock on `.writers/.lock`, so two
//! runs that start at once cannot both miss each other.
//!
//! The locks are advisory `flock` locks (`std::fs::File::lock`). On a local file system they are
//! exact. On NFS, Linux maps them onto NFS byte-range locks, which hold across hosts with NFSv4
//! or a running lock manager (NLM) for NFSv3; where the file system has no locks at all, the run
//! stops with the file system's error rather than run unguarded.

use std::collections::BTreeSet;
use std::fs::{self, File, TryLockError};
use std::io::{self, Write as _};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::fs::{host_name, writer_tag};
use crate::shards::Shard;

/// A writer as its registration describes it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Writer {
    pub host: String,
    pub pid: u32,
    /// The command line, for the error a colliding run gives.
    pub command: String,
    /// What the writer computes; shards of one run share it.
    pub run: String,
    pub shard: Option<Shard>,
    /// A merge of the run's shards: it reads their per-seed files and writes the result files.
    #[serde(default)]
    pub merge: bool,
}

impl Writer {
    /// This process, running `run` (e.g. a fingerprint of the program and its arguments), as
    /// `shard` of it if it is one.
    pub fn this_process(run: String, shard: Option<Shard>) -> Self {
        Self {
            host: host_name(),
            pid: std::process::id(),
            command: std::env::args().collect::<Vec<_>>().join(" "),
            run,
            shard,
            merge: false,
        }
    }

    /// This writer as the merge of its run's shards.
    pub fn merging(self) -> Self {
        Self {
            merge: true,
            ..self
        }
    }

    fn tag(&self) -> String {
        format!("{}.{}", self.host, self.pid)
    }

    /// Shards of the same run may write one folder together, the same shard twice included (a
    /// task Slurm requeued while its first copy still runs): both write the same per-seed files,
    /// byte for byte, each through a temporary file of its own renamed over the target.
    /// A merge may run beside shards of its run, whose files it only reads: a shard that still
    /// runs once the merge has found every file present (a requeued task's first copy) writes
    /// them again with the same bytes.
    fn compatible_with(&self, other: &Writer) -> bool {
        self.run == other.run
            && match (self.shard, other.shard) {
                (Some(mine), Some(theirs)) => mine.count == theirs.count,
                (Some(_), None) => other.merge,
                (None, Some(_)) => self.merge,
                (None, None) => false,
            }
    }

    /// Whether `other` is this very shard of this run, running in another process.
    fn twin_of(&self, other: &Writer) -> bool {
        self.compatible_with(other) && self.shard == other.shard
    }
}

#[derive(Debug, Error)]
pub enum WritersError {
    #[error(
        "{dir} is being written by another run, `{}` (pid {} on host {}); wait for it to end, or \
         write elsewhere with --out",
        other.command,
        other.pid,
        other.host
    )]
    Busy { dir: PathBuf, other: Writer },
    #[error("cannot register as a writer of {dir}: {source}")]
    Io { dir: PathBuf, source: io::Error },
}

/// This run's registration in a results folder; dropping it ends the registration.
#[derive(Debug)]
pub struct Registration {
    folder: PathBuf,
    path: PathBuf,
    _file: File,
}

impl Registration {
    /// Registers this process as `me` in `folder` (created if missing), after taking over the
    /// registrations of writers that died (each with one line to `warn`).
    pub fn acquire(folder: &Path, me: &Writer, warn: &dyn Fn(&str)) -> Result<Self, WritersError> {
        let io = |source| WritersError::Io {
            dir: folder.to_owned(),
            source,
        };
        let dir = folder.join(".writers");
        fs::create_dir_all(&dir).map_err(io)?;
        let guard = File::create(dir.join(".lock")).map_err(io)?;
        guard.lock().map_err(io)?;
        for (path, other, alive) in registrations(&dir).map_err(io)? {
            if alive {
                if !me.compatible_with(&other) {
                    return Err(WritersError::Busy {
                        dir: folder.to_owned(),
                        other,
                    });
                }
                if me.twin_of(&other) {
                    warn(&format!(
                        "{}: shard {} of this run is running twice, here and as pid {} on host \
                         {} (a requeued task whose first copy still runs?); both write the same \
                         per-seed files, byte for byte",
                        folder.display(),
                        other.shard.map(|s| s.to_string()).unwrap_or_default(),
                        other.pid,
                        other.host
                    ));
                } else if me.merge {
                    warn(&format!(
                        "{}: shard {} of this run still runs as pid {} on host {}; the merge \
                         reads what the shards have written and lists what is missing",
                        folder.display(),
                        other.shard.map(|s| s.to_string()).unwrap_or_default(),
                        other.pid,
                        other.host
                    ));
                }
            } else {
                warn(&format!(
                    "{}: taking over from `{}` (pid {} on host {}), which ended without \
                     releasing it",
                    folder.display(),
                    other.command,
                    other.pid,
                    other.host
                ));
                match fs::remove_file(&path) {
                    Err(e) if e.kind() != io::ErrorKind::NotFound => return Err(io(e)),
                    _ => {}
                }
            }
        }
        let path = dir.join(format!("{}.json", me.tag()));
        let mut file = File::create(&path).map_err(io)?;
        file.lock().map_err(io)?;
        let text = serde_json::to_string(me)
            .map_err(io::Error::other)
            .map_err(io)?;
        file.write_all(text.as_bytes())
            .and_then(|()| file.sync_all())
            .map_err(io)?;
        drop(guard);
        Ok(Self {
            folder: folder.to_owned(),
            path,
            _file: file,
        })
    }

    /// The writer tags (`<host>.<pid>`) of the folder's live writers, this one included: whose
    /// temporary files a clean-up must leave alone.
    pub fn live_writers(&self) -> BTreeSet<String> {
        let mut live = BTreeSet::from([writer_tag()]);
        if let Ok(found) = registrations(&self.folder.join(".writers")) {
            live.extend(
                found
                    .into_iter()
                    .filter(|(_, _, alive)| *alive)
                    .map(|(_, writer, _)| writer.tag()),
            );
        }
        live
    }
}

impl Drop for Registration {
    fn drop(&mut self) {
        // The lock goes with the file handle; a registration left behind is taken over later.
        let _ = fs::remove_file(&self.path);
    }
}

/// Every registration in `dir` but this process's own: its path, its writer, and whether the
/// writer is alive (holds its lock). A registration that does not parse is treated as a dead
/// writer's.
fn registrations(dir: &Path) -> io::Result<Vec<(PathBuf, Writer, bool)>> {
    let mine = format!("{}.json", writer_tag());
    let mut found = Vec::new();
    for entry in fs::read_dir(dir)?.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if !name.ends_with(".json") || name == mine {
            continue;
        }
        let path = entry.path();
        let file = match File::open(&path) {
            Ok(file) => file,
            Err(e) if e.kind() == io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e),
        };
        let alive = match file.try_lock() {
            Ok(()) => false,
            Err(TryLockError::WouldBlock) => true,
            Err(TryLockError::Error(e)) => return Err(e),
        };
        let text = fs::read_to_string(&path).unwrap_or_default();
        let writer = serde_json::from_str(&text).unwrap_or_else(|_| Writer {
            host: "?".into(),
            pid: 0,
            command: format!("unreadable registration {name}"),
            run: String::new(),
            shard: None,
            merge: false,
        });
        found.push((path, writer, alive));
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn writer(pid: u32, run: &str, shard: Option<(u32, u32)>) -> Writer {
        Writer {
            host: "h".into(),
            pid,
            command: "miac".into(),
            run: run.into(),
            shard: shard.map(|(index, count)| Shard { index, count }),
            merge: false,
        }
    }

    #[test]
    fn only_shards_of_the_same_run_are_compatible() {
        let whole = writer(1, "a", None);
        assert!(!whole.compatible_with(&writer(2, "a", None)));
        assert!(!whole.compatible_with(&writer(2, "a", Some((1, 2)))));
        let first = writer(1, "a", Some((1, 2)));
        assert!(first.compatible_with(&writer(2, "a", Some((2, 2)))));
        assert!(!first.twin_of(&writer(2, "a", Some((2, 2)))));
        // The same shard twice: compatible, and a twin.
        assert!(first.compatible_with(&writer(2, "a", Some((1, 2)))));
        assert!(first.twin_of(&writer(2, "a", Some((1, 2)))));
        // A merge beside shards of its run, not of another, and not beside another merge.
        let merge = writer(3, "a", None).merging();
        assert!(merge.compatible_with(&first) && first.compatible_with(&merge));
        assert!(!merge.compatible_with(&writer(2, "b", Some((1, 2)))));
        assert!(!merge.compatible_with(&writer(4, "a", None).merging()));
        assert!(!merge.compatible_with(&whole) && !whole.compatible_with(&merge));
        assert!(!first.compatible_with(&writer(2, "b", Some((2, 2)))));
        assert!(!first.compatible_with(&writer(2, "a", Some((2, 3)))));
    }
}
