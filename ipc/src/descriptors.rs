//! File descriptors: each process may open as many as the system lets it, and a failure that
//! comes of their running out says so.
//!
//! iceoryx2 holds a few descriptors per port and per peer (event sockets, port tags, monitor
//! locks), so the launcher following 400 learners, or an evaluator serving them, outgrows the
//! soft limit many systems start a shell with (1024). iceoryx2 then reports only
//! `InternalFailure` or `UnableToCreatePortTag`.

use std::sync::Once;

/// Descriptors so close to the limit that a failure is taken to be their running out.
const NEAR_THE_LIMIT: u64 = 16;

/// Raises this process's soft limit of open files to its hard limit, once per process.
pub(crate) fn raise_limit() {
    static RAISED: Once = Once::new();
    RAISED.call_once(|| {
        let Some(mut limit) = limit() else { return };
        if limit.rlim_cur >= limit.rlim_max {
            return;
        }
        let soft = limit.rlim_cur;
        limit.rlim_cur = limit.rlim_max;
        // SAFETY: setrlimit(2) with a struct we own; only raises the soft limit to the hard.
        if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &limit) } == 0 {
            tracing::debug!(
                "open files: soft limit raised from {soft} to {}",
                limit.rlim_max
            );
        } else {
            tracing::debug!("open files: cannot raise the soft limit {soft}");
        }
    });
}

/// This process's limit of open files.
fn limit() -> Option<libc::rlimit> {
    // SAFETY: getrlimit(2) into a zeroed struct it fills.
    unsafe {
        let mut limit: libc::rlimit = std::mem::zeroed();
        (libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) == 0).then_some(limit)
    }
}

/// What to add to the message of a failure if this process has (nearly) all the descriptors it
/// may open: how many, and what to do.
pub(crate) fn exhaustion_note() -> Option<String> {
    let limit = limit()?.rlim_cur;
    // Listing them takes a descriptor too: if none is left, that is the answer.
    let open = match std::fs::read_dir("/proc/self/fd") {
        Ok(entries) => entries.count() as u64,
        Err(e) if e.raw_os_error() == Some(libc::EMFILE) => limit,
        Err(_) => return None,
    };
    exhausted(open, limit).then(|| {
        format!(
            " (this process has {open} files open, its limit: raise it with `ulimit -n`, or the \
             hard limit in /etc/security/limits.conf, or run fewer processes)"
        )
    })
}

/// Whether `open` descriptors of `limit` leave too few to open another port.
fn exhausted(open: u64, limit: u64) -> bool {
    open.saturating_add(NEAR_THE_LIMIT) >= limit
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn descriptors_near_the_limit_are_named_as_the_cause() {
        assert!(exhausted(1020, 1024));
        assert!(exhausted(1024, 1024));
        assert!(!exhausted(40, 1024));
        assert!(!exhausted(3, u64::MAX));
    }

    #[test]
    fn the_soft_limit_is_raised_to_the_hard_one() {
        raise_limit();
        let limit = limit().unwrap();
        assert_eq!(limit.rlim_cur, limit.rlim_max);
        assert!(
            exhaustion_note().is_none(),
            "a test process has few files open"
        );
    }
}
