//! The crate's one error type: invalid values and malformed messages.

use crate::wire::{ADVANTAGES_PER_PAGE, MAX_FEATURES, PROTOCOL_VERSION, status};

/// An invalid value (weights, feature expectations, verdict, identifier), or a received
/// message that is malformed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A vector has a component that is NaN or infinite.
    #[error("{what} has a non-finite component {value} at index {index}")]
    NonFinite {
        /// Which vector it was ("weights", "feature expectations").
        what: &'static str,
        /// The offending index.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A vector is empty.
    #[error("{what} is empty: at least one feature is needed")]
    Empty {
        /// Which vector it was.
        what: &'static str,
    },
    /// Two vectors that must have the same number of features do not.
    #[error("{what}: expected {expected} features, got {actual}")]
    LengthMismatch {
        /// What was being compared.
        what: &'static str,
        /// The expected length.
        expected: usize,
        /// The length received.
        actual: usize,
    },
    /// A response that does not answer the request it came for.
    #[error("the evaluator's response does not answer its question: {0}")]
    Mismatch(String),
    /// A verdict code outside {-1, 0, 1}.
    #[error("verdict {0} is not one of -1, 0, 1")]
    BadVerdict(i64),
    /// An identifier that is empty or has characters outside `[A-Za-z0-9_-]`.
    #[error("identifier {0:?} must be 1 to 64 characters of [A-Za-z0-9_-], not starting with -")]
    BadIdentifier(String),
    /// A typed command line that cannot be written as flags (a non-UTF-8 path, an unknown shape).
    #[error("cannot write the command line: {0}")]
    CommandLine(String),
    /// The sender speaks another protocol version.
    #[error("protocol version {received} received, this build speaks {PROTOCOL_VERSION}")]
    Version {
        /// The version in the message.
        received: u32,
    },
    /// A message's `n_features` is 0 or above [`MAX_FEATURES`].
    #[error("message carries {0} features; 1 to {MAX_FEATURES} are allowed")]
    FeatureCount(u32),
    /// A name field of a message is not UTF-8.
    #[error("a name field is not valid UTF-8")]
    NameNotUtf8,
    /// A progress state code outside {0, 1, 2}.
    #[error("progress state {0} is not one of 0 (running), 1 (done), 2 (failed)")]
    BadProgressState(u32),
    /// A page of advantage features that does not fit its own header.
    #[error(
        "advantage page of {count} from {first} does not fit {total} advantages (at most {ADVANTAGES_PER_PAGE} a page)"
    )]
    Page {
        /// The page's first index.
        first: u32,
        /// Advantages in the page.
        count: u32,
        /// Advantages in all.
        total: u32,
    },
    /// The peer answered with an error status.
    #[error("peer reported error {status}: {message}")]
    Remote {
        /// The status code.
        status: i32,
        /// The peer's message.
        message: String,
    },
}

impl Error {
    /// The response status that reports this error to the sender of a message.
    pub fn status(&self) -> i32 {
        match self {
            Error::Version { .. } => status::BAD_VERSION,
            Error::FeatureCount(_) | Error::Page { .. } | Error::LengthMismatch { .. } => {
                status::BAD_LENGTH
            }
            Error::NonFinite { .. } => status::NOT_FINITE,
            Error::NameNotUtf8 | Error::BadIdentifier(_) => status::BAD_NAME,
            _ => status::FAILED,
        }
    }
}
