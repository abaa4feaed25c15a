//! Services left half-created by a process that died while creating them.
//!
//! iceoryx2 0.10 creates a service's static config file in a locked state (mode 0600), writes
//! it, then unlocks it (mode 0400). A process killed between the two leaves the file locked for
//! ever: every later open of the service waits for the creation to finish and fails with
//! `HangsInCreation`, and iceoryx2's dead-node cleanup skips the file (it reads a locked file
//! as "not yet there"). Only the creator ever writes a locked file, and it unlocks it within
//! microseconds; so a file that has stayed locked for [`STALE_AFTER`] has lost its creator.
//! [`repair`] removes such a file, under a lock that irle's processes share, so that two of
//! them never remove a file the other has just created in its place.
//!
//! A creator killed between creating a shared-memory segment and giving it its size leaves it
//! empty; iceoryx2 0.10's dead-node cleanup (which irle runs when a node's monitor says dead,
//! see `monitors`) then waits on that segment for ever (an empty mapping has no timeout).
//! [`sweep_empty_segments`] removes segments that have stayed empty for [`STALE_AFTER`], before
//! each cleanup, and [`sweep_on_start`] as processes start.
//!
//! A node killed while iceoryx2 removed it (or while it removed a dead one) can leave its
//! directory holding only service and port tags: with no details, iceoryx2 no longer sees a
//! node there and never removes it, nor the monitor files beside it, but every later node
//! creation and dead-node cleanup reads them again (44 of them took `irle reproduce` from 0.4 s
//! to 1.2 s; 38 took an iceoryx2 client's start-up from 11 to 38 ms of CPU and the evaluator's
//! cleanup from 1.3 to 13.5 ms). A live node always has its details, from its creation until
//! its own clean-up ends; so a directory of tags only, untouched for [`ORPHAN_AFTER`], whose
//! monitor is absent or dead (its process ended and nobody is cleaning up after it), is
//! removed by the same sweep, with that monitor's files. So is the node of a process killed
//! while it created itself: its details left locked, or its monitor never set up (iceoryx2
//! reads such a monitor as "starting" for ever and never removes it).

use iceoryx2::config::Config;
use iceoryx2::prelude::MessagingPattern;
use iceoryx2::service::Service;
use iceoryx2::service::service_hash::ServiceHash;
use iceoryx2::service::service_name::ServiceName;
use std::fs::{File, OpenOptions};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant, SystemTime};

/// How long a static config may stay locked before its creator counts as gone: iceoryx2's
/// own creation timeout (1 s) and a margin.
pub const STALE_AFTER: Duration = Duration::from_secs(2);

/// The mode iceoryx2 0.10 gives a static config file while it is being created.
const LOCKED_MODE: u32 = 0o600;

/// The name of irle's repair lock in iceoryx2's root directory (not one of iceoryx2's files:
/// those start with its prefix).
const REPAIR_LOCK: &str = "irle-repair.lock";

/// Where iceoryx2 keeps the static config of the service `name` of `pattern`.
pub fn static_config_path<S: Service>(name: &ServiceName, pattern: MessagingPattern) -> PathBuf {
    let config = Config::global_config();
    let hash = ServiceHash::new::<S::ServiceNameHasher>(name, pattern);
    let file = format!(
        "{}{}{}",
        config.global.prefix,
        hash.as_str(),
        config.global.service.static_config_storage_suffix
    );
    PathBuf::from(config.global.service_dir().to_string()).join(file)
}

/// How long the file at `path` has been locked, or `None` if it is not a locked static config.
fn locked_for(path: &Path) -> Option<Duration> {
    age_if_locked(&std::fs::symlink_metadata(path).ok()?)
}

/// How long a file has been locked (since it was last written), if it is a locked static config.
fn age_if_locked(metadata: &std::fs::Metadata) -> Option<Duration> {
    let locked = metadata.is_file() && metadata.permissions().mode() & 0o777 == LOCKED_MODE;
    locked.then(|| age(metadata).unwrap_or(Duration::ZERO))
}

/// How long ago a file or directory last changed; `None` if unknown or in the future.
fn age(metadata: &std::fs::Metadata) -> Option<Duration> {
    let at = metadata.modified().ok()?;
    SystemTime::now().duration_since(at).ok()
}

/// Opens (creating if need be) and takes irle's repair lock, trying for up to `patience`;
/// `None` if it cannot be had (another process holds it, or the file cannot be made), in
/// which case nothing is removed.
fn repair_lock(patience: Duration) -> Option<File> {
    let root = crate::node::iceoryx2_root();
    let file = OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(root.join(REPAIR_LOCK))
        .ok()?;
    let started = Instant::now();
    loop {
        match file.try_lock() {
            Ok(()) => return Some(file),
            Err(std::fs::TryLockError::WouldBlock) if started.elapsed() < patience => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(_) => return None,
        }
    }
}

/// Where POSIX shared memory lives on this host.
const SHARED_MEMORY: &str = "/dev/shm";

/// How long a node directory of tags only must have been untouched before it is removed (a
/// node that is removing itself takes milliseconds).
pub const ORPHAN_AFTER: Duration = Duration::from_secs(60);

/// How often a process looks for empty segments at most (each cleanup of dead nodes asks).
const SWEEP_EVERY: Duration = Duration::from_millis(500);

/// Removes iceoryx2's shared-memory segments that have stayed empty for [`STALE_AFTER`] (see
/// the module's documentation); at most once per [`SWEEP_EVERY`] in a process.
pub fn sweep_empty_segments() {
    static LAST: Mutex<Option<Instant>> = Mutex::new(None);
    {
        let Ok(mut last) = LAST.lock() else { return };
        if last.is_some_and(|at| at.elapsed() < SWEEP_EVERY) {
            return;
        }
        *last = Some(Instant::now());
    }
    sweep_now();
}

/// How often, at most, a process of this host sweeps when it starts (see [`sweep_on_start`]).
const SWEEP_ON_START_EVERY: Duration = Duration::from_secs(5);

/// The file in iceoryx2's root whose time says when a process last swept on starting.
const SWEPT_STAMP: &str = "irle-swept-on-start";

/// [`sweep_empty_segments`], unless a process of this host did so on starting less than
/// [`SWEEP_ON_START_EVERY`] ago: a sweep reads every segment and node of the host, so n
/// processes starting at once would read n times theirs. What a sweep removes is litter until
/// a dead node is cleaned up, and every cleanup sweeps first (`node::cleanup_dead_nodes`).
pub fn sweep_on_start() {
    let root = crate::node::iceoryx2_root();
    let stamp = root.join(SWEPT_STAMP);
    let recent = std::fs::metadata(&stamp)
        .ok()
        .and_then(|m| age(&m))
        .is_some_and(|age| age < SWEEP_ON_START_EVERY);
    if recent {
        return;
    }
    // Stamped first, so that the processes starting beside this one skip; one that cannot
    // stamp (no root yet) sweeps all the same.
    let _ = std::fs::write(&stamp, b"");
    sweep_empty_segments();
}

/// One sweep of [`sweep_empty_segments`].
fn sweep_now() {
    let config = Config::global_config();
    let services = PathBuf::from(config.global.service_dir().to_string());
    let stale = |dir: &Path, is_stale: fn(&std::fs::Metadata) -> bool| -> Vec<PathBuf> {
        let prefix = config.global.prefix.to_string();
        let Ok(entries) = std::fs::read_dir(dir) else {
            return Vec::new();
        };
        entries
            .flatten()
            .filter(|entry| entry.file_name().to_string_lossy().starts_with(&prefix))
            .filter(|entry| entry.metadata().is_ok_and(|m| is_stale(&m)))
            .map(|entry| entry.path())
            .collect()
    };
    let segments = stale(Path::new(SHARED_MEMORY), is_stale_and_empty);
    // Static configs left locked whose services nobody opens again: litter, not a hang.
    let configs = stale(&services, |m| {
        age_if_locked(m).is_some_and(|a| a >= STALE_AFTER)
    });
    let orphans = orphaned_node_dirs();
    if segments.is_empty() && configs.is_empty() && orphans.is_empty() {
        return;
    }
    let Some(_lock) = repair_lock(Duration::ZERO) else {
        return; // another process is repairing; a later sweep looks again
    };
    remove_still(
        segments,
        is_stale_and_empty,
        "an iceoryx2 segment left empty",
    );
    remove_still(
        configs,
        |m| age_if_locked(m).is_some_and(|a| a >= STALE_AFTER),
        "an iceoryx2 service config left locked",
    );
    remove_orphaned(orphans);
}

/// Removes each of `dirs` that is still an orphaned node directory, with the files of its dead
/// monitor if it has one; how many it removed.
fn remove_orphaned(dirs: Vec<PathBuf>) -> usize {
    let removed = dirs
        .into_iter()
        .filter(|dir| is_orphaned_node_dir(dir) && remove_node_dir(dir))
        .count();
    if removed > 0 {
        tracing::debug!("removed {removed} iceoryx2 node directories holding only tags");
    }
    removed
}

/// The node directories that look orphaned now (see [`is_orphaned_node_dir`]).
fn orphaned_node_dirs() -> Vec<PathBuf> {
    let nodes = PathBuf::from(Config::global_config().global.node_dir().to_string());
    let Ok(entries) = std::fs::read_dir(&nodes) else {
        return Vec::new();
    };
    entries
        .flatten()
        .map(|entry| entry.path())
        .filter(|dir| is_orphaned_node_dir(dir))
        .collect()
}

/// Whether `dir` is a node's directory (named by its id), unchanged for [`ORPHAN_AFTER`], of a
/// process that died: one whose monitor never finished starting, or one holding nothing but
/// tags and details still locked, with no monitor beside it but a dead one.
fn is_orphaned_node_dir(dir: &Path) -> bool {
    let config = Config::global_config();
    let node = &config.global.node;
    let Some(id) = dir.file_name().and_then(|n| n.to_str()) else {
        return false;
    };
    let untouched = std::fs::symlink_metadata(dir)
        .is_ok_and(|m| m.is_dir() && age(&m).is_some_and(|age| age >= ORPHAN_AFTER));
    if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) || !untouched {
        return false;
    }
    let monitor = monitor_of(dir, id);
    // A process that died creating its monitor leaves it starting for ever, whatever its
    // directory holds, and iceoryx2 never removes it.
    if monitor.as_deref().is_some_and(starting_for_ever) {
        return true;
    }
    let tags = [
        node.service_tag_suffix.to_string(),
        node.port_tag_suffix.to_string(),
    ];
    // Tags, and details still locked (their writer died writing them), are what a dead
    // node leaves; a live node's details are unlocked from its creation on.
    let tags_only = std::fs::read_dir(dir).is_ok_and(|entries| {
        entries.flatten().all(|entry| {
            let name = entry.file_name().to_string_lossy().into_owned();
            tags.iter().any(|suffix| name.ends_with(suffix.as_str()))
                || entry.metadata().is_ok_and(|m| age_if_locked(&m).is_some())
        })
    });
    // Asked last: a live node's directory has its details, and asking a monitor costs more.
    tags_only && monitor.is_none_or(|monitor| is_dead(&monitor))
}

/// The file beside a monitor that says whose it is; iceoryx2 0.10 creates it write-only
/// (mode 0200) and makes it readable once the monitor is set up.
fn monitor_context(monitor: &Path) -> PathBuf {
    PathBuf::from(format!("{}_context", monitor.display()))
}

/// Whether the monitor at `monitor` has been starting (not yet set up) for [`ORPHAN_AFTER`]:
/// its process died while creating it, which takes a live one microseconds.
fn starting_for_ever(monitor: &Path) -> bool {
    std::fs::symlink_metadata(monitor_context(monitor)).is_ok_and(|m| {
        m.is_file()
            && m.permissions().mode() & 0o777 == 0o200
            && age(&m).is_some_and(|age| age >= ORPHAN_AFTER)
    })
}

/// The path of the monitor file beside node directory `dir` (of node `id`), if there is one.
fn monitor_of(dir: &Path, id: &str) -> Option<PathBuf> {
    let config = Config::global_config();
    let name = format!(
        "{}{id}{}",
        config.global.prefix, config.global.node.monitor_suffix
    );
    Some(dir.with_file_name(name)).filter(|monitor| monitor.exists())
}

/// Whether iceoryx2's file-lock monitor at `monitor` says its process is dead (it ended
/// without removing it, and nobody is cleaning up after it). A monitor that cannot be read, or
/// whose process is starting, alive or being cleaned up after, is not dead.
fn is_dead(monitor: &Path) -> bool {
    use iceoryx2_bb_posix::process_state::{ProcessMonitor, ProcessState};
    let Some(path) = file_path(monitor) else {
        return false;
    };
    ProcessMonitor::new(&path)
        .map(|m| m.state())
        .is_ok_and(|state| matches!(state, Ok(ProcessState::Dead)))
}

/// `path` as iceoryx2's path type; `None` if it cannot be one (too long, say).
fn file_path(path: &Path) -> Option<iceoryx2_bb_posix::process_state::FilePath> {
    use iceoryx2_bb_posix::process_state::{FilePath, SemanticString};
    FilePath::new(path.as_os_str().as_encoded_bytes()).ok()
}

/// Removes the orphaned node directory `dir`. A dead monitor beside it is removed too, under
/// iceoryx2's own claim on a dead process's remains (so no other cleaner is at it), and one
/// that never started as it is; whether the directory was removed.
fn remove_node_dir(dir: &Path) -> bool {
    use iceoryx2_bb_posix::process_state::ProcessCleaner;
    let id = dir.file_name().and_then(|n| n.to_str()).unwrap_or_default();
    let Some(monitor) = monitor_of(dir, id) else {
        return std::fs::remove_dir_all(dir).is_ok();
    };
    if starting_for_ever(&monitor) {
        // No claim can be had on a monitor that never started (iceoryx2 refuses one), and no
        // process will: its files go as they are, under the repair lock the sweep holds.
        for file in [monitor.clone(), monitor_context(&monitor)] {
            let _ = std::fs::remove_file(file);
        }
        return std::fs::remove_dir_all(dir).is_ok();
    }
    let Some(path) = file_path(&monitor) else {
        return false;
    };
    // Dropping the claim removes the monitor's files.
    let Ok(_claim) = ProcessCleaner::new(&path) else {
        return false;
    };
    std::fs::remove_dir_all(dir).is_ok()
}

/// Removes each of `paths` that is still `stale` (looked at again under the lock: it may have
/// been removed and made anew since), with a warning naming it as `what`.
fn remove_still(paths: Vec<PathBuf>, stale: fn(&std::fs::Metadata) -> bool, what: &str) {
    for path in paths {
        if std::fs::symlink_metadata(&path).is_ok_and(|m| stale(&m))
            && std::fs::remove_file(&path).is_ok()
        {
            tracing::warn!(
                "removed {}: {what} by a process that ended while creating it",
                path.display()
            );
        }
    }
}

/// Whether a file is empty and was made at least [`STALE_AFTER`] ago.
fn is_stale_and_empty(metadata: &std::fs::Metadata) -> bool {
    metadata.is_file() && metadata.len() == 0 && age(metadata).is_some_and(|age| age >= STALE_AFTER)
}

/// Removes the static config of `name` if its creator died while creating it, waiting up to
/// [`STALE_AFTER`] for a file that is locked but young; true if a file was removed, so that
/// opening the service again can succeed. `keep_waiting` is asked between looks (false on a
/// termination signal ends the wait).
pub fn repair<S: Service>(
    name: &ServiceName,
    pattern: MessagingPattern,
    mut keep_waiting: impl FnMut(Duration) -> bool,
) -> bool {
    let path = static_config_path::<S>(name, pattern);
    let mut seen_locked = false;
    loop {
        let Some(age) = locked_for(&path) else {
            // Gone while waited for: another process removed (or finished) it; open again.
            return seen_locked;
        };
        seen_locked = true;
        if age >= STALE_AFTER {
            break;
        }
        if !keep_waiting((STALE_AFTER - age).min(Duration::from_millis(100))) {
            return false;
        }
    }
    let Some(_lock) = repair_lock(STALE_AFTER) else {
        tracing::warn!(
            "{} was left half-created, but irle's repair lock ({REPAIR_LOCK} in iceoryx2's \
             directory) cannot be taken",
            name.as_str()
        );
        return false;
    };
    // Looked at again under the lock: another process may have removed it, and created the
    // service anew, since.
    match locked_for(&path) {
        Some(age) if age >= STALE_AFTER => match std::fs::remove_file(&path) {
            Ok(()) => {
                tracing::warn!(
                    "{} was left half-created by a process that ended while creating it \
                     (its static config {} stayed locked for {:.1} s); removed it, to create it anew",
                    name.as_str(),
                    path.display(),
                    age.as_secs_f64()
                );
                true
            }
            Err(error) => {
                tracing::warn!("could not remove {}: {error}", path.display());
                false
            }
        },
        _ => true,
    }
}

#[cfg(test)]
mod tests {
    //! The state a creator killed mid-creation leaves, made from a real service's static config.
    use super::*;
    use crate::Ipc;
    use crate::node::{open_event, open_node};
    use irle_common::services::Limits;
    use std::time::Instant;

    /// Creates the event service `name`, keeps its static config, ends the service and puts
    /// the config back locked, as if written `age` ago by a creator that then died.
    fn leave_half_created(name: &str, age: Duration) -> PathBuf {
        let node = open_node(&format!("half-created-{}", std::process::id())).unwrap();
        let service = ServiceName::new(name).unwrap();
        let path = static_config_path::<Ipc>(&service, MessagingPattern::Event);
        let factory = open_event(&node, name, Limits::default()).unwrap();
        let contents = std::fs::read(&path).unwrap();
        drop(factory);
        drop(node);
        assert!(!path.exists(), "the service ends with its last node");
        std::fs::write(&path, contents).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(LOCKED_MODE)).unwrap();
        let file = File::options().write(true).open(&path).unwrap();
        file.set_modified(SystemTime::now() - age).unwrap();
        path
    }

    fn unique(label: &str) -> String {
        format!("irle/unit-{}-{label}/half", std::process::id())
    }

    #[test]
    fn a_service_left_locked_by_a_dead_creator_is_created_anew() {
        let name = unique("old");
        let path = leave_half_created(&name, Duration::from_secs(60));
        let node = open_node(&format!("reopen-{}", std::process::id())).unwrap();
        let factory = open_event(&node, &name, Limits::default());
        assert!(factory.is_ok(), "{:?}", factory.err());
        assert_eq!(locked_for(&path), None, "the new static config is unlocked");
    }

    #[test]
    fn a_young_locked_service_is_given_time_before_it_is_removed() {
        let name = unique("young");
        let path = leave_half_created(&name, Duration::ZERO);
        let started = Instant::now();
        let repaired = repair::<Ipc>(
            &ServiceName::new(&name).unwrap(),
            MessagingPattern::Event,
            |wait| {
                std::thread::sleep(wait);
                true
            },
        );
        assert!(repaired);
        assert!(started.elapsed() >= STALE_AFTER - Duration::from_millis(50));
        assert!(!path.exists());
    }

    #[test]
    fn a_wait_that_is_called_off_removes_nothing() {
        let name = unique("called-off");
        let path = leave_half_created(&name, Duration::ZERO);
        let service = ServiceName::new(&name).unwrap();
        assert!(!repair::<Ipc>(&service, MessagingPattern::Event, |_| false));
        assert!(path.exists());
        std::fs::remove_file(path).unwrap();
    }

    /// An empty file named as iceoryx2 names its segments, made `age` ago.
    fn empty_segment(label: &str, age: Duration) -> PathBuf {
        let prefix = Config::global_config().global.prefix.to_string();
        let path = Path::new(SHARED_MEMORY).join(format!(
            "{prefix}irle-unit-{}-{label}.dynamic",
            std::process::id()
        ));
        let file = File::create(&path).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o200)).unwrap();
        file.set_modified(SystemTime::now() - age).unwrap();
        path
    }

    #[test]
    fn segments_left_empty_are_removed_once_stale() {
        let old = empty_segment("old", Duration::from_secs(60));
        let young = empty_segment("young", Duration::ZERO);
        sweep_now();
        assert!(!old.exists(), "an empty segment left 60 s ago is removed");
        assert!(
            young.exists(),
            "one made a moment ago may still be sized by its creator"
        );
        std::fs::remove_file(young).unwrap();
    }

    #[test]
    fn a_finished_service_is_not_touched() {
        let name = unique("finished");
        let node = open_node(&format!("finished-{}", std::process::id())).unwrap();
        let _factory = open_event(&node, &name, Limits::default()).unwrap();
        let service = ServiceName::new(&name).unwrap();
        assert!(!repair::<Ipc>(&service, MessagingPattern::Event, |_| true));
        assert!(static_config_path::<Ipc>(&service, MessagingPattern::Event).exists());
    }

    /// Makes a node directory (named by a number, unique in this process) holding `files`,
    /// last changed `age` ago. It lies in a directory of this process's own, not iceoryx2's:
    /// the sweeps of tests running beside it would remove it there.
    fn node_dir_with(files: &[&str], age: Duration) -> PathBuf {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static MADE: AtomicUsize = AtomicUsize::new(0);
        let nodes = std::env::temp_dir().join(format!("irle-test-nodes-{}", std::process::id()));
        let made = MADE.fetch_add(1, Ordering::Relaxed);
        let dir = nodes.join(format!("9{made}"));
        std::fs::create_dir_all(&dir).unwrap();
        for file in files {
            File::create(dir.join(file)).unwrap();
        }
        File::open(&dir)
            .unwrap()
            .set_modified(SystemTime::now() - age)
            .unwrap();
        dir
    }

    /// Writes the file at `path` with `mode`, last changed `age` ago.
    fn file_with(path: &Path, mode: u32, age: Duration) {
        let file = File::create(path).unwrap();
        file.set_modified(SystemTime::now() - age).unwrap();
        file.set_permissions(std::fs::Permissions::from_mode(mode))
            .unwrap();
    }

    #[test]
    fn nodes_of_processes_killed_while_creating_themselves_are_orphaned() {
        let old = ORPHAN_AFTER + Duration::from_secs(5);
        // Killed writing its details: they stay locked (0600), and no monitor was made.
        let locked = node_dir_with(&["iox2_1.port_tag"], Duration::ZERO);
        file_with(&locked.join("iox2_node.details"), 0o600, old);
        File::open(&locked)
            .unwrap()
            .set_modified(SystemTime::now() - old)
            .unwrap();
        assert!(is_orphaned_node_dir(&locked), "details left locked");
        // Its details written (0400), a live node's, is not orphaned.
        std::fs::set_permissions(
            locked.join("iox2_node.details"),
            std::fs::Permissions::from_mode(0o400),
        )
        .unwrap();
        assert!(!is_orphaned_node_dir(&locked), "details unlocked");
        // Killed creating its monitor: the monitor's context stays write-only (0200).
        let id = locked.file_name().unwrap().to_string_lossy().into_owned();
        let monitor = locked.with_file_name(format!("iox2_{id}.node_monitor"));
        file_with(&monitor, 0o200, old);
        file_with(&monitor_context(&monitor), 0o200, Duration::ZERO);
        assert!(
            !is_orphaned_node_dir(&locked),
            "a monitor starting just now"
        );
        file_with(&monitor_context(&monitor), 0o200, old);
        assert!(
            is_orphaned_node_dir(&locked),
            "a monitor starting for a minute"
        );
        assert_eq!(remove_orphaned(vec![locked.clone()]), 1);
        assert!(!locked.exists() && !monitor.exists());
        assert!(!monitor_context(&monitor).exists());
        let _ = std::fs::remove_dir(locked.parent().unwrap());
    }

    #[test]
    fn only_old_node_directories_of_tags_alone_count_as_orphaned() {
        let old = ORPHAN_AFTER + Duration::from_secs(5);
        let tags = node_dir_with(&["iox2_1.service_tag", "iox2_2.port_tag"], old);
        let young = node_dir_with(&["iox2_1.service_tag"], Duration::ZERO);
        let live = node_dir_with(
            &["iox2_1.service_tag", "iox2_2.port_tag", "node.details"],
            old,
        );
        assert!(is_orphaned_node_dir(&tags));
        assert!(!is_orphaned_node_dir(&young));
        assert!(!is_orphaned_node_dir(&live));
        // A monitor beside it says the node may live.
        let monitor = tags.with_file_name(format!(
            "iox2_{}.node_monitor",
            tags.file_name().unwrap().to_string_lossy()
        ));
        File::create(&monitor).unwrap();
        assert!(!is_orphaned_node_dir(&tags));
        std::fs::remove_file(&monitor).unwrap();
        assert_eq!(
            remove_orphaned(vec![tags.clone(), young.clone(), live.clone()]),
            1
        );
        assert!(!tags.exists(), "the orphaned directory is removed");
        assert!(young.exists() && live.exists());
        for dir in [young, live] {
            std::fs::remove_dir_all(&dir).unwrap();
            // The tests' own directory goes with the last of them (this fails while not empty).
            let _ = std::fs::remove_dir(dir.parent().unwrap());
        }
    }

    /// Set in the child process of the test below, which holds a monitor until killed.
    const MONITOR_CHILD: &str = "IRLE_DEAD_MONITOR_CHILD";

    /// Creates iceoryx2's file-lock monitor at the path in [`MONITOR_CHILD`], says so on
    /// stdout, and waits to be killed. Run only as the child of the test below.
    #[test]
    #[ignore = "run as a child process by a_node_directory_whose_monitor_died_is_orphaned"]
    fn hold_a_monitor_until_killed() {
        use iceoryx2_bb_posix::process_state::ProcessGuardBuilder;
        let Some(at) = std::env::var_os(MONITOR_CHILD) else {
            return;
        };
        let path = file_path(Path::new(&at)).unwrap();
        let _guard = ProcessGuardBuilder::new().create(&path).unwrap();
        println!("holding");
        std::thread::sleep(Duration::from_secs(60));
    }

    #[test]
    fn a_node_directory_whose_monitor_died_is_orphaned() {
        let old = ORPHAN_AFTER + Duration::from_secs(5);
        let dir = node_dir_with(&["iox2_1.port_tag", "iox2_2.port_tag"], old);
        let id = dir.file_name().unwrap().to_string_lossy().into_owned();
        let monitor = dir.with_file_name(format!("iox2_{id}.node_monitor"));
        let test = "half_created::tests::hold_a_monitor_until_killed";
        let mut child = crate::tests::holding_child(test, MONITOR_CHILD, monitor.as_os_str())
            .expect("the child holds its monitor");
        // While its process lives, the monitor keeps the directory.
        let alive = is_orphaned_node_dir(&dir);
        child.kill().unwrap();
        child.wait().unwrap();
        assert!(!alive, "a live monitor's directory counted as orphaned");
        assert!(monitor.exists(), "a killed process leaves its monitor");
        assert!(
            is_orphaned_node_dir(&dir),
            "a dead monitor keeps its directory"
        );
        assert_eq!(remove_orphaned(vec![dir.clone()]), 1);
        assert!(!dir.exists(), "the orphaned directory is removed");
        assert!(!monitor.exists(), "the dead monitor is removed with it");
        let _ = std::fs::remove_dir(dir.parent().unwrap());
    }
}
