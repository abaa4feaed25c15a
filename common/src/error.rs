//! Errors raised when a value of the shared vocabulary is invalid.

/// An invalid weight vector, feature-expectation vector, verdict or identifier.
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
    /// A verdict code outside {-1, 0, 1}.
    #[error("verdict {0} is not one of -1, 0, 1")]
    BadVerdict(i64),
    /// An identifier that is empty or has characters outside `[A-Za-z0-9_-]`.
    #[error("identifier {0:?} must be 1 to 64 characters of [A-Za-z0-9_-]")]
    BadIdentifier(String),
    /// A typed command line that cannot be written as flags (a non-UTF-8 path, an unknown shape).
    #[error("cannot write the command line: {0}")]
    CommandLine(String),
}
