//! Reading input files with a size limit, so a wrong path (`/dev/zero`, a disk image) is refused
//! with a message instead of filling memory.

use std::io::Read;
use std::path::Path;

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
}
