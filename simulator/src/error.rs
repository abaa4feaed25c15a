//! The simulator's typed errors: bad building or MDP files, bad weights, unknown robots.

use std::path::PathBuf;

/// Everything that can go wrong when loading a model or solving it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A model file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// A model file is malformed or inconsistent; `line` is 1-based when known.
    #[error("{}{message}", location(file, *line))]
    Invalid {
        /// The file (or "<embedded default>").
        file: String,
        /// The line the problem is on, when it can be pointed at.
        line: Option<usize>,
        /// What is wrong, naming the offending value.
        message: String,
    },
    /// A robot name the building does not define.
    #[error("unknown robot {name:?}; this building has {known}")]
    UnknownRobot {
        /// The name asked for.
        name: String,
        /// The robots the building has, comma-separated.
        known: String,
    },
    /// Weights whose length differs from the model's number of features.
    #[error(
        "weights have {} but the model has {}",
        irle_common::cli::count(*actual, "component"),
        irle_common::cli::count(*expected, "feature")
    )]
    WeightsLength {
        /// The model's number of features.
        expected: usize,
        /// The number of weights given.
        actual: usize,
    },
    /// A policy-evaluation system could not be solved to the required accuracy.
    #[error("policy evaluation failed: {0}")]
    Numerical(String),
    /// An invalid shared value (weights, identifiers).
    #[error(transparent)]
    Common(#[from] irle_common::Error),
}

fn location(file: &str, line: Option<usize>) -> String {
    match line {
        Some(line) => format!("{file}:{line}: "),
        None => format!("{file}: "),
    }
}

/// The 1-based line of byte offset `offset` in `text`.
pub(crate) fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|b| **b == b'\n')
        .count()
        + 1
}

/// An [`Error::Invalid`] for a TOML deserialisation failure, pointing at its line.
pub(crate) fn from_toml(file: &str, text: &str, error: toml::de::Error) -> Error {
    Error::Invalid {
        file: file.to_string(),
        line: error.span().map(|span| line_of(text, span.start)),
        message: error.message().to_string(),
    }
}
