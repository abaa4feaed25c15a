//! The launcher's one error type.

use std::path::PathBuf;
use std::time::Duration;

/// Everything that can stop the launcher: a bad plan, a child that fails, a failed computation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A binary could not be started.
    #[error(
        "cannot start {binary}: {source} (the irle binaries are built together by `cargo build --release --workspace`)"
    )]
    Spawn {
        /// The binary's path.
        binary: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// A learner reported failure or died without a result.
    #[error("learner {learner} failed: {message}")]
    Learner {
        /// The learner's name.
        learner: String,
        /// What it said, or how it ended.
        message: String,
    },
    /// A process the experiment needs exited early.
    #[error("{role} {name} exited early ({status}); see its messages above")]
    Exited {
        /// simulator or evaluator.
        role: String,
        /// Its name.
        name: String,
        /// Its exit status.
        status: String,
    },
    /// The whole experiment took longer than allowed.
    #[error("the experiment did not finish within {0:?}")]
    Timeout(Duration),
    /// SIGINT or SIGTERM.
    #[error("interrupted by a termination signal")]
    Interrupted,
    /// The run was interrupted or ran out of time (`reason`) with answers saved in `dir`.
    #[error(
        "{reason}; the answers so far are kept in {}: the same command with --resume continues without asking them again",
        dir.display()
    )]
    Resumable {
        /// Why the run stopped.
        reason: Box<Error>,
        /// The state directory that holds the answers.
        dir: PathBuf,
    },
    /// Another launcher runs an experiment of this name.
    #[error(
        "experiment {experiment:?} is already running (another irle holds {lock}); pick another --experiment or wait for it"
    )]
    InUse {
        /// The experiment name.
        experiment: String,
        /// The lock file.
        lock: PathBuf,
    },
    /// --resume was given, and the state directory holds nothing to resume.
    #[error(
        "--resume: {dir} holds no saved run of this experiment ({why}); nothing was started, so no question is asked again. Check --experiment and --state-dir, or drop --resume to start a new run"
    )]
    NothingToResume {
        /// The state directory.
        dir: PathBuf,
        /// What is there instead: no directory, or no state file and no answer log.
        why: &'static str,
    },
    /// --resume of a learner whose saved state is of other settings than the plan's.
    #[error(
        "--resume: {state} was saved for {saved}, but this run's is {current}; nothing was started. Resume with the settings of the run that saved it, or remove the state directory to start over"
    )]
    ResumeMismatch {
        /// The learner's state file.
        state: PathBuf,
        /// The setup it records.
        saved: String,
        /// The setup this plan gives the learner.
        current: String,
    },
    /// The state directory holds an unfinished run and --resume was not given.
    #[error(
        "{dir} holds the saved state of an unfinished run of this experiment; pass --resume to continue it, or remove the directory to start over"
    )]
    Unfinished {
        /// The state directory.
        dir: PathBuf,
    },
    /// An evaluator's answer log is missing though a learner's state says it answered.
    #[error(
        "{log} is missing, but {state} holds {held} of that evaluator: without the log a person would be asked again; restore the log, or remove the state directory to start over"
    )]
    MissingLog {
        /// The answer log that should be there.
        log: PathBuf,
        /// The learner state that holds answers.
        state: PathBuf,
        /// How many answers, in words.
        held: String,
    },
    /// A learner waits for one the plan does not have, or sharing without a state directory.
    #[error("bad launch plan: {0}")]
    Plan(String),
    /// The state directory or lock could not be used.
    #[error("cannot use the state directory or lock {path}: {source}")]
    State {
        /// The file or directory.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// An experiment file cannot be run.
    #[error("{file}: {message}")]
    ExperimentFile {
        /// The file.
        file: String,
        /// What is wrong.
        message: String,
    },
    /// The report could not be written.
    #[error("cannot write the report {path}: {source}")]
    Report {
        /// The report's file.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// Learning in this process failed.
    #[error(transparent)]
    Learn(#[from] irle_learner::Error),
    /// The simulator library failed (loading a building, solving for a table).
    #[error(transparent)]
    Simulator(#[from] irle_simulator::Error),
    /// The transport failed.
    #[error(transparent)]
    Transport(#[from] irle_ipc::Error),
    /// Flags the subcommand does not offer together (or lacks one it needs).
    #[error("{0}")]
    Usage(String),
    /// A trace file or its directory could not be written or read.
    #[error("cannot trace the run: {0}")]
    Trace(std::io::Error),
    /// An output file (JSON, a model, a picture directory) could not be written.
    #[error("cannot write {path}: {source}")]
    Output {
        /// The file or directory.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// The results could not be written to standard output.
    #[error("cannot write the results: {0}")]
    Write(std::io::Error),
    /// A JSON document could not be made.
    #[error("cannot write JSON: {0}")]
    Json(serde_json::Error),
    /// A shared value is invalid.
    #[error(transparent)]
    Common(#[from] irle_common::Error),
}
