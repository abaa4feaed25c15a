//! The simulator: what a robot can do in a building, and the RL-solvers that find its
//! preferred optimal policy and exact feature expectations for a weight vector.
//!
//! - [`building`] reads building files (and the embedded default) and compiles them to MDPs;
//! - [`mdp`] holds the general finite MDP and its TOML file format, [`npz`] its NumPy one;
//! - [`solver`] is the exact RL-solver (policy iteration plus one linear solve for mu), on the
//!   sparse systems and BiCGSTAB of `sparse`;
//! - [`qlearning`] is the model-free RL-solver for black-box simulators, and Monte-Carlo rollouts;
//! - [`render`] shows a building robot's policy to a person, as text and as SVG;
//! - [`ipc`] serves the solvers as the `solve` and `advantages` services;
//! - [`cli`] is the `irle-simulator` command line.
//!
//! This crate knows nothing of evaluators or polytopes.

pub mod building;
pub mod cli;
mod error;
pub mod gridworld;
pub mod ipc;
pub mod mdp;
pub mod npz;
pub mod qlearning;
pub mod render;
pub mod solver;
mod sparse;

pub use building::Building;
pub use error::Error;
pub use mdp::{Mdp, MdpBuilder};
pub use solver::{ExactSolver, Solution, SolveStats, SolverSettings};
