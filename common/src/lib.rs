//! The shared vocabulary of irle: what the simulator, the learner and the evaluator say to each other.
//!
//! This crate holds plain domain types ([`Weights`], [`FeatureExpectations`], [`Verdict`],
//! [`RobotId`], [`ObjectiveId`]), the typed [`Error`] for invalid values, and the seeded
//! random-number generator every crate uses so that runs are reproducible.
//! [`wire`] holds the `#[repr(C)]` messages that cross processes and [`services`] their names;
//! the transport that carries them is `irle-ipc`'s. It knows nothing about buildings, solvers
//! or polytopes.
#![warn(missing_docs)]

pub mod cli;
mod error;
pub mod files;
mod model;
mod rng;
pub mod services;
pub mod telemetry;
pub mod wire;

pub use error::Error;
pub use model::{
    FeatureExpectations, ObjectiveId, Policy, RobotId, Verdict, Weights, alignment, dot,
};
pub use rng::SplitMix64;
