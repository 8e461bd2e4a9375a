//! The floor of every result folder: atomic file writes (a temporary file in the same folder,
//! renamed over the target, so a reader never sees half a file) and the clean-up of the temporary
//! files a killed run left behind. A temporary file is named after its writer (host and process),
//! so a clean-up never deletes one that a live writer is still writing.

use std::fs;
use std::io::{self, Write as _};
use std::path::{Path, PathBuf};

use thiserror::Error;

#[derive(Debug, Error)]
#[error("cannot write {path}: {source}")]
pub struct WriteError {
    pub path: PathBuf,
    pub source: io::Error,
}

/// Writes `bytes` to `path` through a temporary file beside it, synced before the rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("out");
    let temporary = path.with_file_name(format!(".{name}.{}{TEMPORARY}", writer_tag()));
    let written = fs::File::create(&temporary).and_then(|mut file| {
        file.write_all(bytes)?;
        file.sync_all()
    });
    match written.and_then(|()| fs::rename(&temporary, path)) {
        Ok(()) => Ok(()),
        Err(e) => {
            // Best effort: the error that matters is the write's.
            let _ = fs::remove_file(&temporary);
            Err(e)
        }
    }
}

const TEMPORARY: &str = ".tmp";

/// This process as a writer of result folders: `<host>.<pid>`, the host name reduced to letters,
/// digits, '-' and '_'.
pub fn writer_tag() -> String {
    static TAG: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    TAG.get_or_init(|| format!("{}.{}", host_name(), std::process::id()))
        .clone()
}

/// The name of this host, for telling writers apart; `unknown-host` if it has none.
pub fn host_name() -> String {
    let name = gethostname::gethostname().to_string_lossy().into_owned();
    let name: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if name.is_empty() {
        "unknown-host".to_owned()
    } else {
        name
    }
}

/// The writer tag of a temporary file of [`write_atomic`], if `name` is one.
fn temporary_owner(name: &str) -> Option<&str> {
    let stem = name.strip_prefix('.')?.strip_suffix(TEMPORARY)?;
    // `<file name>.<host>.<pid>`: the last two parts.
    let pid_at = stem.rfind('.')?;
    let host_at = stem[..pid_at].rfind('.')?;
    Some(&stem[host_at + 1..])
}

/// Deletes the temporary files of [`write_atomic`] in `dir` (not below it) whose writer is not
/// `live`: those a killed run left behind. A missing `dir` has none.
pub fn remove_stale_temporaries(dir: &Path, live: &dyn Fn(&str) -> bool) -> Result<(), WriteError> {
    let Ok(entries) = fs::read_dir(dir) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let is_temporary = name.starts_with('.') && name.ends_with(TEMPORARY);
        if is_temporary && !temporary_owner(&name).is_some_and(live) {
            let path = entry.path();
            match fs::remove_file(&path) {
                // Its writer renamed it in the meantime.
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                other => other.map_err(|source| WriteError { path, source })?,
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_temporary_file_names_its_writer() {
        assert_eq!(
            temporary_owner(".4.json.node-1.4242.tmp"),
            Some("node-1.4242")
        );
        assert_eq!(temporary_owner(".seeds.json.h.1.tmp"), Some("h.1"));
        assert_eq!(temporary_owner("4.json"), None);
        let tag = writer_tag();
        assert_eq!(tag.matches('.').count(), 1, "{tag}");
    }

    #[test]
    fn clean_up_keeps_the_temporary_files_of_live_writers() {
        let dir = std::env::temp_dir().join(format!("miac-fs-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        for name in [
            ".a.json.live-host.1.tmp",
            ".b.json.dead-host.2.tmp",
            "c.json",
        ] {
            fs::write(dir.join(name), "x").unwrap();
        }
        remove_stale_temporaries(&dir, &|tag| tag == "live-host.1").unwrap();
        let mut left: Vec<String> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        fs::remove_dir_all(&dir).unwrap();
        assert_eq!(left, [".a.json.live-host.1.tmp", "c.json"]);
    }
}
