//! The crate's one error type.

/// What can stop a bridge.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Flags the bridge cannot run with (an endpoint, `--tls`, `--lease`, a name).
    #[error("{0}")]
    Usage(String),
    /// zenoh refused a setting, the session or a query.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The local iceoryx2 transport failed.
    #[error(transparent)]
    Transport(#[from] irle_ipc::Error),
}
