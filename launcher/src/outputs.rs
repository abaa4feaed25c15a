//! The files a run writes when it ends (`--json`, `--trace`, `--report`, `--plots`), checked
//! before it starts: a person's answers are never spent on results that cannot be kept.

use crate::Error;
use std::fs::OpenOptions;
use std::io::ErrorKind;
use std::path::Path;

/// Refuses the first of `files` (written whole at the end) or `dirs` (written into; made then
/// if missing) that could not be written, naming it. Nothing is made or changed, so a run that
/// fails later leaves no empty directory behind.
pub fn check(files: &[Option<&Path>], dirs: &[Option<&Path>]) -> Result<(), Error> {
    let refused = |path: &Path| {
        let path = path.to_path_buf();
        move |source| Error::Output { path, source }
    };
    for file in files.iter().flatten() {
        check_file(file).map_err(refused(file))?;
    }
    for dir in dirs.iter().flatten() {
        check_dir(dir).map_err(refused(dir))?;
    }
    Ok(())
}

/// Whether files could be made in the directory `dir`, or `dir` made where it is missing: its
/// nearest existing ancestor is a directory that takes new entries.
fn check_dir(dir: &Path) -> std::io::Result<()> {
    match std::fs::metadata(dir) {
        Ok(meta) if meta.is_dir() => probe(&dir.join(probe_name())),
        Ok(_) => Err(std::io::Error::new(
            ErrorKind::NotADirectory,
            "it is a file, not a directory",
        )),
        Err(e) if e.kind() == ErrorKind::NotFound => match dir.parent() {
            Some(parent) if parent.as_os_str().is_empty() => check_dir(Path::new(".")),
            Some(parent) => check_dir(parent),
            None => Err(e),
        },
        Err(e) => Err(e),
    }
}

/// Whether the file at `path` could be written, without changing it if it is there.
fn check_file(path: &Path) -> std::io::Result<()> {
    match std::fs::metadata(path) {
        Ok(meta) if meta.is_dir() => Err(std::io::Error::new(
            ErrorKind::IsADirectory,
            "it is a directory, not a file",
        )),
        Ok(_) => OpenOptions::new().append(true).open(path).map(drop),
        Err(e) if e.kind() == ErrorKind::NotFound => {
            probe(&irle_common::files::sibling(path, &probe_name()))
        }
        Err(e) => Err(e),
    }
}

/// A file name no other file has: this process's.
fn probe_name() -> String {
    format!("irle-check-{}", std::process::id())
}

/// Creates a new file at `path` and removes it.
fn probe(path: &Path) -> std::io::Result<()> {
    OpenOptions::new().write(true).create_new(true).open(path)?;
    std::fs::remove_file(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Outputs that cannot be written are refused, naming them; those that can are left as
    /// they were (a missing file stays missing, a file keeps its bytes), and nothing else is
    /// left behind.
    #[test]
    fn outputs_are_checked_without_being_written() {
        let dir = std::env::temp_dir().join(format!("irle-outputs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (json, kept, report) = (dir.join("a.json"), dir.join("b.json"), dir.join("r/s"));
        std::fs::write(&kept, b"earlier").unwrap();
        let files = [Some(json.as_path()), Some(kept.as_path()), None];
        check(&files, &[Some(report.as_path()), Some(dir.as_path())]).unwrap();
        assert!(!json.exists() && !report.exists(), "nothing is made");
        assert_eq!(std::fs::read(&kept).unwrap(), b"earlier");
        let names = std::fs::read_dir(&dir).unwrap().count();
        assert_eq!(names, 1, "no probe left behind");
        for (files, dirs) in [
            (vec![Some(Path::new("/proc/nope/x.json"))], vec![]),
            (vec![Some(dir.as_path())], vec![]),
            (vec![], vec![Some(kept.as_path())]),
            (vec![], vec![Some(kept.join("r").as_path())]),
            (vec![], vec![Some(Path::new("/proc/nope/report"))]),
        ] {
            let error = check(&files, &dirs).unwrap_err().to_string();
            let named = files.iter().chain(&dirs).flatten().next().unwrap();
            assert!(
                error.starts_with(&format!("cannot write {}: ", named.display())),
                "{error}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
