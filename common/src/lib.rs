//! The shared vocabulary of irle: what the simulator, the learner and the evaluator say to each other.
//!
//! This crate holds plain domain types ([`Weights`], [`FeatureExpectations`], [`Verdict`],
//! [`RobotId`], [`ObjectiveId`]), the typed [`Error`] for invalid values, and the seeded
//! random-number generator every crate uses so that runs are reproducible.
//! It knows nothing about buildings, solvers, polytopes or transports.
#![warn(missing_docs)]

mod error;
mod model;
mod rng;

pub use error::Error;
pub use model::{FeatureExpectations, ObjectiveId, Policy, RobotId, Verdict, Weights, dot};
pub use rng::SplitMix64;
