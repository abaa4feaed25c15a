//! The `irle` launcher: plans an experiment, starts the processes it needs (reusing services
//! already served), follows the learners, and assembles the paper's tables.
//!
//! - [`commands`]: what each subcommand of `irle` does;
//! - [`launcher`]: the plan, the children, the lock and the state directory;
//! - [`reproduce`]: the paper's experiment across processes, and the live progress view;
//! - [`experiment_file`]: user-defined experiments from TOML files;
//! - [`experiment`]: Tables II-IV in one process, and their report;
//! - [`in_process`]: the learner's ports implemented by the simulator and evaluator libraries;
//! - [`paper`]: the published tables, printed beside ours;
//! - [`heat_map`]: the Table IV picture;
//! - [`report`]: the HTML report of a run (`--report DIR`);
//! - [`cli`]: the `irle` command line.
#![warn(missing_docs)]

pub mod cli;
pub mod commands;
pub mod error;
pub mod experiment;
pub mod experiment_file;
pub mod heat_map;
pub mod in_process;
pub mod launcher;
pub mod outputs;
pub mod paper;
pub mod report;
pub mod reproduce;

pub use error::Error;
