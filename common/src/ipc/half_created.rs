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

use iceoryx2::config::Config;
use iceoryx2::prelude::MessagingPattern;
use iceoryx2::service::Service;
use iceoryx2::service::service_hash::ServiceHash;
use iceoryx2::service::service_name::ServiceName;
use std::fs::{File, OpenOptions};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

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
    let metadata = std::fs::symlink_metadata(path).ok()?;
    let locked = metadata.is_file() && metadata.permissions().mode() & 0o777 == LOCKED_MODE;
    if !locked {
        return None;
    }
    let written = metadata.modified().ok()?;
    Some(
        SystemTime::now()
            .duration_since(written)
            .unwrap_or(Duration::ZERO),
    )
}

/// Opens (creating if need be) and takes irle's repair lock; `None` if it cannot be had, in
/// which case nothing is removed.
fn repair_lock(root: &Path) -> Option<File> {
    let file = OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(root.join(REPAIR_LOCK))
        .ok()?;
    file.lock().ok()?;
    Some(file)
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
    loop {
        let Some(age) = locked_for(&path) else {
            return false;
        };
        if age >= STALE_AFTER {
            break;
        }
        if !keep_waiting((STALE_AFTER - age).min(Duration::from_millis(100))) {
            return false;
        }
    }
    let root = PathBuf::from(Config::global_config().global.root_path().to_string());
    let Some(_lock) = repair_lock(&root) else {
        tracing::warn!(
            "{} was left half-created, but irle's repair lock in {} cannot be taken",
            name.as_str(),
            root.display()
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
    use crate::ipc::{Ipc, open_event, open_node};
    use crate::services::Limits;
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

    #[test]
    fn a_finished_service_is_not_touched() {
        let name = unique("finished");
        let node = open_node(&format!("finished-{}", std::process::id())).unwrap();
        let _factory = open_event(&node, &name, Limits::default()).unwrap();
        let service = ServiceName::new(&name).unwrap();
        assert!(!repair::<Ipc>(&service, MessagingPattern::Event, |_| true));
        assert!(static_config_path::<Ipc>(&service, MessagingPattern::Event).exists());
    }
}
