//! Evaluators: given the feature expectations of two policies, say which one is preferred.
//!
//! [`LinearEvaluator`] is the paper's f_e = sign(<w_e, mu' - mu''>), with an indifference
//! tolerance; [`judge`] has the judge trait and the noisy judge, [`stream`] the stdin/stdout one, [`human`] and [`web`] the terminal and
//! browser front ends for a person (showing what [`scene`] knows of each robot), [`queue`] the fair order of waiting questions, and [`ipc`] serves any judge
//! as the `verdict` service; [`cli`] is the `irle-evaluator` command line. An evaluator sees only feature expectations, never a learner's polytope.

pub mod cli;
pub mod human;
pub mod ipc;
pub mod judge;
mod linear;
pub mod log;
pub mod queue;
pub mod scene;
pub mod stream;
pub mod web;

pub use judge::{Judge, NoisyEvaluator, Waiting};
pub use linear::{DEFAULT_INDIFFERENCE, LinearEvaluator};
pub use stream::StreamJudge;

/// Errors of an evaluator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The pair's length differs from the evaluator's number of features.
    #[error(
        "the evaluator has {} but was shown {actual}",
        irle_common::cli::count(*expected, "feature")
    )]
    FeatureCount {
        /// The evaluator's number of features.
        expected: usize,
        /// The number of features received.
        actual: usize,
    },
    /// An invalid indifference tolerance.
    #[error("indifference tolerance {0} must be finite and non-negative")]
    BadTolerance(f64),
    /// A judge could not decide (a closed terminal, a broken pipe).
    #[error("{0}")]
    Judge(String),
    /// The person asked to stop (a termination signal while a question was shown, or their
    /// input closed); the question stays unanswered.
    #[error("stopped before an answer")]
    Stopped,
    /// An invalid shared value.
    #[error(transparent)]
    Common(#[from] irle_common::Error),
}
