//! The crate's one error type: what can go wrong in the transport.

use std::time::Duration;

/// A failure of the iceoryx2 transport: an operation iceoryx2 refused, a bounded wait that
/// ran out, a termination signal during a wait, or a name another process holds.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// iceoryx2 refused an operation; its error is the source.
    #[error("iceoryx2: {operation} failed: {source}{cause}")]
    Transport {
        /// What was being done.
        operation: String,
        /// iceoryx2's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
        /// What irle found to be the cause, in parentheses after a space, or nothing.
        cause: String,
    },
    /// A peer broke the request-response contract (too few responses, none at all).
    #[error("{operation}: {detail}")]
    Contract {
        /// What was being done.
        operation: String,
        /// What was wrong.
        detail: String,
    },
    /// A bounded wait ran out.
    #[error(
        "no answer or sign of life for {:.1} s while waiting for {what} (the whole call waited {:.1} s; --wait-timeout sets the limit)",
        waited.as_secs_f64(),
        total.as_secs_f64()
    )]
    Timeout {
        /// What was awaited, in words.
        what: String,
        /// How long since the last answer or sign of life.
        waited: Duration,
        /// How long the whole call waited.
        total: Duration,
    },
    /// SIGINT or SIGTERM arrived while waiting.
    #[error("interrupted by a termination signal while waiting for {0}")]
    Interrupted(String),
    /// Another live process already serves (or publishes) this service.
    #[error(
        "{0} is already in use by another running process (another experiment of this name, or a second process with this name?)"
    )]
    InUse(String),
    /// iceoryx2's directory belongs to another user, and iceoryx2 lets only its owner in.
    #[error(
        "iceoryx2's directory {} belongs to another user (uid {owner}), and iceoryx2 lets one user a machine use it; give yourself your own: put `[global]`, `root-path = \"/tmp/iceoryx2-{uid}/\"` and `prefix = \"iox2_{uid}_\"` on three lines in ~/.config/iceoryx2/iceoryx2.toml (iceoryx2 reads that file in every language, so your own evaluators find the same services)",
        root.display()
    )]
    OtherUsersDirectory {
        /// iceoryx2's root directory (its `global.root-path`).
        root: std::path::PathBuf,
        /// The uid that owns it.
        owner: u32,
        /// This process's uid.
        uid: u32,
    },
}

/// The error of `operation` that iceoryx2 refused with `source`, with the cause irle finds
/// (no files left to open, no room in iceoryx2's directory).
pub(crate) fn transport<E: std::error::Error + Send + Sync + 'static>(
    operation: impl Into<String>,
) -> impl FnOnce(E) -> Error {
    let operation = operation.into();
    move |source| Error::Transport {
        operation,
        source: Box::new(source),
        cause: crate::causes::of_failure(),
    }
}

/// `$expr`, or the [`Error::Transport`] of the operation the format arguments name (put into
/// words only on failure: these wrap every send and receive of the hot path).
macro_rules! try_ipc {
    ($expr:expr, $($what:tt)+) => {
        $expr.map_err(|source| $crate::error::transport(format!($($what)+))(source))?
    };
}
pub(crate) use try_ipc;
