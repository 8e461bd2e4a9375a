//! `miac view`: the files the Rerun viewer is given for recordings, folders of them and blueprint
//! files (each recording's cell's `<name>.rbl` once, after the recordings, so that they open on
//! their layout), and the viewer on `PATH`.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

use thiserror::Error;

use super::{VIEWER_VERSION, is_complete};

/// Why the viewer could not be given the files, or did not run.
#[derive(Debug, Error)]
pub enum ViewError {
    #[error("{0}: no such file or folder")]
    Missing(PathBuf),
    #[error("{0}: not a recording; give .rrd files, .rbl files or folders of recordings")]
    NotARecording(PathBuf),
    #[error("{0}: no recordings (.rrd) in this folder")]
    EmptyFolder(PathBuf),
    #[error("{0}: cannot list the folder: {1}")]
    Unreadable(PathBuf, String),
    #[error(
        "the Rerun viewer (`rerun`) is not on PATH; install it with `pip install \
         rerun-sdk=={VIEWER_VERSION}`"
    )]
    NoViewer,
    #[error("cannot start the viewer {0}: {1}")]
    Start(PathBuf, String),
    #[error("the viewer {0} exited with {1}")]
    Failed(PathBuf, String),
}

/// The blueprint file of experiment `name`'s recordings.
pub(super) fn blueprint_name(name: &str) -> String {
    format!("{name}.rbl")
}

/// The blueprint file of the cell of `recording` (`<name>-seed-<k>.rrd`), beside it.
fn blueprint_of(recording: &Path) -> Option<PathBuf> {
    let stem = recording.file_stem()?.to_str()?;
    let (name, seed) = stem.rsplit_once("-seed-")?;
    seed.parse::<u32>().ok()?;
    Some(recording.with_file_name(blueprint_name(name)))
}

fn has_extension(path: &Path, extension: &str) -> bool {
    path.extension() == Some(OsStr::new(extension))
}

/// The recordings of a folder, in name order (a cell's seeds together).
fn recordings_in(folder: &Path) -> Result<Vec<PathBuf>, ViewError> {
    let unreadable = |e: std::io::Error| ViewError::Unreadable(folder.to_owned(), e.to_string());
    let mut recordings = Vec::new();
    for entry in std::fs::read_dir(folder).map_err(unreadable)? {
        let path = entry.map_err(unreadable)?.path();
        if path.is_file() && has_extension(&path, "rrd") {
            recordings.push(path);
        }
    }
    if recordings.is_empty() {
        return Err(ViewError::EmptyFolder(folder.to_owned()));
    }
    recordings.sort();
    Ok(recordings)
}

/// What the viewer opens for `paths` (recordings, blueprint files and folders of recordings):
/// the recordings in the order given, then every blueprint file once. `warn` hears of a
/// recording that is not whole or has no blueprint file.
pub fn viewer_files(paths: &[PathBuf], warn: &dyn Fn(&str)) -> Result<Vec<PathBuf>, ViewError> {
    let mut recordings = Vec::new();
    let mut blueprints = Vec::new();
    for path in paths {
        if path.is_dir() {
            recordings.extend(recordings_in(path)?);
        } else if !path.is_file() {
            return Err(ViewError::Missing(path.clone()));
        } else if has_extension(path, "rrd") {
            recordings.push(path.clone());
        } else if has_extension(path, "rbl") {
            blueprints.push(path.clone());
        } else {
            return Err(ViewError::NotARecording(path.clone()));
        }
    }
    for recording in &recordings {
        if let Err(problem) = is_complete(recording) {
            warn(&format!("{}: {problem}", recording.display()));
        }
        match blueprint_of(recording) {
            Some(blueprint) if blueprint.is_file() => blueprints.push(blueprint),
            _ => warn(&format!(
                "{}: no blueprint file beside it, so it opens on the viewer's own layout",
                recording.display()
            )),
        }
    }
    let mut files = recordings;
    for blueprint in blueprints {
        if !files.contains(&blueprint) {
            files.push(blueprint);
        }
    }
    Ok(files)
}

/// The `rerun` executable on `PATH`, if there is one.
pub fn find_viewer() -> Option<PathBuf> {
    let name = format!("rerun{}", std::env::consts::EXE_SUFFIX);
    let paths = std::env::var_os("PATH")?;
    std::env::split_paths(&paths)
        .map(|dir| dir.join(&name))
        .find(|path| path.is_file())
}

/// `rerun FILE…`, each file quoted for a POSIX shell where it needs to be.
pub fn shell_command(files: &[PathBuf]) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "/._-+,:=@".contains(c);
    let quoted = files.iter().map(|file| {
        let path = file.display().to_string();
        if !path.is_empty() && path.chars().all(plain) {
            path
        } else {
            format!("'{}'", path.replace('\'', r"'\''"))
        }
    });
    std::iter::once("rerun".to_owned())
        .chain(quoted)
        .collect::<Vec<_>>()
        .join(" ")
}

/// Runs `viewer` on `files` until it is closed.
pub fn open_in_viewer(viewer: &Path, files: &[PathBuf]) -> Result<(), ViewError> {
    let status = Command::new(viewer)
        .args(files)
        .status()
        .map_err(|e| ViewError::Start(viewer.to_owned(), e.to_string()))?;
    if status.success() {
        Ok(())
    } else {
        Err(ViewError::Failed(viewer.to_owned(), status.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recording_names_the_blueprint_file_of_its_cell() {
        let of = |name: &str| blueprint_of(Path::new(name));
        assert_eq!(
            of("out/table1-cartpole-full-seed-12.rrd"),
            Some(PathBuf::from("out/table1-cartpole-full.rbl"))
        );
        assert_eq!(
            of("a-seed-b-seed-3.rrd"),
            Some(PathBuf::from("a-seed-b.rbl"))
        );
        assert_eq!(of("renamed.rrd"), None);
        assert_eq!(of("cell-seed-x.rrd"), None);
    }

    #[test]
    fn the_printed_command_quotes_what_a_shell_would_split() {
        let files = [
            PathBuf::from("results/a-seed-0.rrd"),
            PathBuf::from("my runs/it's.rbl"),
        ];
        assert_eq!(
            shell_command(&files),
            r"rerun results/a-seed-0.rrd 'my runs/it'\''s.rbl'"
        );
    }
}
