//! The learner: the Incremental Feasibility Algorithm and the LIS-solver, over two ports.
//!
//! It knows the simulator and the evaluator only through [`ports`]; [`ipc`] implements them over
//! iceoryx2 for the `irle-learner` process, and the launcher implements them in one process.
//!
//! - [`ports`]: the two oracles the algorithm talks to (RL-solver, evaluator);
//! - [`feasibility`]: the algorithm of Table I, generic over the ports and a [`strategy`];
//! - [`polytope`]: the LIS-solver (exact vertex enumeration), over [`constraint`]s;
//! - [`lp`]: the linear programs (Clarabel);
//! - [`voting`]: majority voting over repeated questions, against a noisy evaluator;
//! - [`split`]: the split rule (the candidate pair whose worse answer leaves fewest live);
//! - [`sampled`]: the vertex-free learner for many features (LPs and samples of W);
//! - [`replay`]: answers recorded questions in order (resuming the vertex-free learner);
//! - [`state`]: the durable state file of a learner (its questions and answers);
//! - [`ipc`]: the ports and the progress publisher over iceoryx2;
//! - [`plots`]: SVG pictures of runs (`--plots DIR`);
//! - [`cli`]: the `irle-learner` command line.
#![warn(missing_docs)]

pub mod cli;
pub mod constraint;
pub mod feasibility;
pub mod ipc;
pub mod lp;
pub mod plots;
pub mod polytope;
pub mod ports;
pub mod replay;
pub mod sampled;
pub mod split;
pub mod state;
pub mod strategy;
pub mod voting;

pub use feasibility::{
    FeasibilityReport, FeasibilitySettings, IncrementalFeasibility, Query, StepOutcome, WeightSign,
};

/// Everything that can stop a learning run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The RL-solver port failed.
    #[error("RL-solver failed: {0}")]
    Solver(ports::PortError),
    /// The evaluator port failed.
    #[error("evaluator failed: {0}")]
    Evaluator(ports::PortError),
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
    #[error("{path}: cannot write the picture: {source}")]
    PictureIo {
        /// The picture's file or directory.
        path: std::path::PathBuf,
        /// The system's reason.
        source: std::io::Error,
    },
    /// A state file could not be read or written.
    #[error("{path}: {source}")]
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
    /// The evaluator's answers admit no linear evaluator.
    #[error("the evaluator's answers are inconsistent with any linear evaluator: {0}")]
    Inconsistent(String),
    /// The run reached its iteration limit without converging.
    #[error("no convergence after {0} iterations")]
    NotConverged(u32),
    /// The durable state could not be written.
    #[error("cannot save the learner's state: {0}")]
    Journal(String),
    /// A report was asked for before the first iteration.
    #[error("the run has not started")]
    NotStarted,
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
