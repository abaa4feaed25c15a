//! The learner: one learning engine ([`Learner`]) over two ports, and [`run`], a whole
//! learning run as the `irle-learner` process and the launcher's in-process mode drive it.
//!
//! It knows the simulator and the evaluator only through [`ports`]; [`ipc`] implements them
//! over iceoryx2 for the `irle-learner` process, and the launcher implements them in one
//! process. Durability ([`replay`]) and majority voting ([`voting`]) are port decorators.
//!
//! - [`problem`]: what a run starts from (features, sign, shared answers), and [`Query`];
//! - [`sign`]: which way each feature counts, and the map between the learner's space and w;
//! - [`settings`]: [`LearnerSettings`], with the one [`Strategy`] and the [`settings::Backend`];
//! - [`strategy`]: the strategies and their choice of question;
//! - [`engine`]: [`Learner`], which runs a strategy on W's vertices or on samples of W;
//! - [`vertices`]: the Incremental Feasibility Algorithm of Table I over the vertex list;
//! - [`samples`]: the vertex-free learner for many features (LPs and samples of W);
//! - [`report`]: [`Outcome`] (research outcomes are outcomes, not errors) and [`LearnerReport`];
//! - [`run`](mod@run): a whole run with voting, durability and progress, [`run()`];
//! - [`polytope`]: the LIS-solver (exact vertex enumeration), over [`constraint`]s;
//! - [`lp`]: the linear programs (Clarabel); [`split`]: the split rule;
//! - [`contradiction`]: the answers no linear evaluator gives together, named;
//! - [`voting`], [`replay`]: majority voting and durable answers, as evaluator ports;
//! - [`state`]: the durable state file of a learner (its questions and answers);
//! - [`ipc`]: the ports and the progress publisher over iceoryx2;
//! - [`plots`]: SVG pictures of runs (`--plots DIR`); [`cli`]: the `irle-learner` command line.
#![warn(missing_docs)]

pub mod cli;
pub mod constraint;
pub mod contradiction;
pub mod engine;
pub mod ipc;
pub mod lp;
pub mod plots;
pub mod polytope;
pub mod ports;
pub mod problem;
pub mod replay;
pub mod report;
pub mod rollout;
pub mod run;
pub mod samples;
pub mod settings;
pub mod sign;
pub mod split;
pub mod state;
pub mod strategy;
mod vertices;
pub mod voting;

pub use engine::{Learner, Step};
pub use problem::{Problem, Query, answer_constraints};
pub use report::{IterationRecord, LearnerReport, Outcome, Snapshot};
pub use run::{Ports, RunSettings, run};
pub use settings::{Backend, LearnerSettings};
pub use sign::{FeatureSign, Signs, WeightSign};
pub use strategy::Strategy;

/// Everything that can stop a learning run short of an outcome: a port that failed, settings
/// that cannot run, a state file that cannot be used, a picture that cannot be drawn.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The RL-solver port failed.
    #[error("RL-solver failed: {0}")]
    Solver(ports::PortError),
    /// The evaluator port failed.
    #[error("evaluator failed: {0}")]
    Evaluator(ports::PortError),
    /// Settings this learner cannot run (a strategy without vertices, a flag it lacks).
    #[error("{0}")]
    Unsupported(String),
    /// The LIS-solver's constraints leave no point at all, not even on the boundary.
    #[error("LIS-solver: the constraints are infeasible: no weights satisfy all of them")]
    Infeasible,
    /// The LIS-solver's feasible set is not bounded, so it has no finite vertex list.
    #[error(
        "LIS-solver: the feasible set is unbounded; add bounds such as the simplex constraints"
    )]
    Unbounded,
    /// A constraint of the wrong dimension for the LIS-solver's polytope.
    #[error("LIS-solver: constraint has {actual} coefficients for {expected} weights")]
    ConstraintDimension {
        /// The polytope's dimension.
        expected: usize,
        /// The constraint's length.
        actual: usize,
    },
    /// A picture could not be drawn.
    #[error("{path}: cannot draw the picture: {reason}")]
    Picture {
        /// The picture's file.
        path: std::path::PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A picture could not be written.
    #[error("{path}: cannot write the pictures: {source}")]
    PictureIo {
        /// The picture's file or directory.
        path: std::path::PathBuf,
        /// The system's reason.
        source: std::io::Error,
    },
    /// A state file could not be read or written.
    #[error("the learner's state {path}: {source}")]
    StateIo {
        /// The file.
        path: std::path::PathBuf,
        /// The system's reason.
        source: std::io::Error,
    },
    /// A learner state file is damaged: its header, length or checksum is wrong.
    #[error("{path}: the learner state is damaged: {reason}")]
    StateDamaged {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A file is not a learner state file of this format.
    #[error(
        "{path}: not a learner state file of version {}: {reason}",
        state::STATE_VERSION
    )]
    StateFormat {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A state file belongs to another learner setup.
    #[error("{path}: saved for {saved}, but this learner is {current}")]
    StateMismatch {
        /// The file.
        path: std::path::PathBuf,
        /// The setup in the file.
        saved: String,
        /// This learner's setup.
        current: String,
    },
    /// A fresh run would overwrite a saved state.
    #[error("{0} already holds a learner's state; pass --resume to continue it, or remove it")]
    StateExists(std::path::PathBuf),
    /// Shared answers of another evaluator or feature count.
    #[error(
        "{path} holds answers of evaluator {:?} with {}; this learner asks {:?} with {}",
        saved.0, irle_common::cli::count(saved.1, "feature"), wanted.0, wanted.1
    )]
    SharedMismatch {
        /// The state file of the shared answers.
        path: std::path::PathBuf,
        /// Its evaluator and number of features.
        saved: (String, usize),
        /// This learner's.
        wanted: (String, usize),
    },
    /// Shared answers, or shared and saved ones, from two judges.
    #[error(
        "the answers in {path} came from judge {theirs:016x}, the others from judge {ours:016x}: answers of two judges are never mixed; start the learners of this evaluator over"
    )]
    SharedJudges {
        /// The state file whose judge differs.
        path: std::path::PathBuf,
        /// Its judge.
        theirs: u64,
        /// The judge of the answers before it.
        ours: u64,
    },
    /// A port returned vectors of the wrong length.
    #[error("expected {expected} features, the RL-solver returned {actual}")]
    Dimension {
        /// The learner's number of features.
        expected: usize,
        /// The length received.
        actual: usize,
    },
    /// An invalid shared value.
    #[error(transparent)]
    Common(#[from] irle_common::Error),
}

impl Error {
    /// Whether a restart cannot change this error: a port said so (another judge answers), or
    /// the peer refused the message itself (its version, a length, a number, a name, a robot),
    /// as it would the same message again.
    pub fn is_permanent(&self) -> bool {
        use irle_common::wire::status;
        let refused = [
            status::BAD_VERSION,
            status::BAD_LENGTH,
            status::NOT_FINITE,
            status::UNKNOWN_ROBOT,
            status::BAD_NAME,
        ];
        match self {
            Error::Solver(e) | Error::Evaluator(e) => {
                e.is::<irle_common::cli::Permanent>()
                    || matches!(e.downcast_ref(), Some(irle_common::Error::Remote { status, .. })
                        if refused.contains(status))
            }
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A peer's refusal of the message itself is permanent; its failure to serve, or a lost
    /// peer, is not.
    #[test]
    fn a_refused_message_is_permanent_and_a_failed_serve_is_not() {
        let remote = |status| {
            let message = "the question has 3 features, this evaluator takes 2".into();
            Error::Evaluator(Box::new(irle_common::Error::Remote { status, message }))
        };
        use irle_common::wire::status;
        assert!(remote(status::BAD_LENGTH).is_permanent());
        assert!(remote(status::UNKNOWN_ROBOT).is_permanent());
        assert!(!remote(status::FAILED).is_permanent());
        assert!(!Error::Solver("the simulator went away".into()).is_permanent());
    }
}
