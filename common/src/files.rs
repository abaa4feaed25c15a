//! Reading input files with a size limit, so a wrong path (`/dev/zero`, a disk image) is refused
//! with a message instead of filling memory; writing durable files owner-only and in one step.

use std::io::{Read, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

/// Size limits of irle's input files, in bytes.
pub mod limits {
    /// A building file.
    pub const BUILDING: u64 = 16 << 20;
    /// An experiment file.
    pub const EXPERIMENT: u64 = 4 << 20;
    /// An MDP file (a 100,489-state gridworld with 4 features is about 91 MB as TOML).
    pub const MDP: u64 = 2 << 30;
    /// A learner's state file.
    pub const LEARNER_STATE: u64 = 1 << 30;
}

/// The bytes of `path`, refused with an `InvalidData` error that names the limit if the file
/// holds more than `limit` bytes (`what` names the kind of file in that message).
pub fn read_limited(path: &Path, limit: u64, what: &str) -> std::io::Result<Vec<u8>> {
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::new();
    file.take(limit.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "larger than {} MiB, the limit for {what}",
                limit as f64 / (1u64 << 20) as f64
            ),
        ));
    }
    Ok(bytes)
}

/// The text of `path`, as [`read_limited`], refused if it is not UTF-8.
pub fn read_text_limited(path: &Path, limit: u64, what: &str) -> std::io::Result<String> {
    String::from_utf8(read_limited(path, limit, what)?)
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidData, "not UTF-8 text"))
}

/// `path` with `.suffix` added to its file name (`a.log` → `a.log.damaged`).
pub fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".{suffix}"));
    path.with_file_name(name)
}

/// The file at `path` created (or emptied) for writing, readable by its owner only.
pub fn create_owner_only(path: &Path) -> std::io::Result<std::fs::File> {
    std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)
}

/// The file [`write_in_one_step`] writes `path`'s new bytes to before it renames it over `path`.
pub fn temporary(path: &Path) -> PathBuf {
    sibling(path, "new")
}

/// Writes `parts` as the file at `path`, owner-only, in one step: into [`temporary`], synced,
/// renamed over `path`, and the directory synced, so `path` is always whole, old or new.
pub fn write_in_one_step(path: &Path, parts: &[&[u8]]) -> std::io::Result<()> {
    let temporary = temporary(path);
    let mut file = create_owner_only(&temporary)?;
    for part in parts {
        file.write_all(part)?;
    }
    file.sync_all()?;
    std::fs::rename(&temporary, path)?;
    match path.parent().filter(|p| !p.as_os_str().is_empty()) {
        // The rename is durable only once the directory is.
        Some(directory) => std::fs::File::open(directory)?.sync_all(),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_over_the_limit_is_refused_with_the_limit_named() {
        let error = read_limited(Path::new("/dev/zero"), 1 << 20, "a test file").unwrap_err();
        assert_eq!(error.kind(), std::io::ErrorKind::InvalidData);
        assert!(
            error
                .to_string()
                .contains("1 MiB, the limit for a test file"),
            "{error}"
        );
        let path = std::env::temp_dir().join(format!("irle-files-{}", std::process::id()));
        std::fs::write(&path, b"exactly").unwrap();
        assert_eq!(read_limited(&path, 7, "x").unwrap(), b"exactly");
        assert!(read_limited(&path, 6, "x").is_err());
        let _ = std::fs::remove_file(&path);
    }

    /// A file written in one step is its owner's alone, whatever it replaced, and leaves no
    /// temporary file behind.
    #[test]
    fn a_file_written_in_one_step_is_whole_and_owner_only() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("irle-one-step-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("answers.log");
        std::fs::write(&path, b"old").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        write_in_one_step(&path, &[b"new ", b"bytes"]).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new bytes");
        let mode = std::fs::metadata(&path).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
        assert!(!temporary(&path).exists());
        assert_eq!(sibling(&path, "damaged"), dir.join("answers.log.damaged"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
