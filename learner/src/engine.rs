//! [`Learner`]: the one learning engine. It runs the settings' strategy on the vertex list of
//! W (the Incremental Feasibility Algorithm, [`crate::vertices`]) or, for many features, on
//! samples of W ([`crate::samples`]), one [`Learner::step`] at a time.

use crate::Error;
use crate::polytope::Polytope;
use crate::ports::{Evaluator, RlSolver};
use crate::problem::Problem;
use crate::report::{LearnerReport, Outcome, Snapshot};
use crate::samples::SampleLearner;
use crate::settings::{Backend, LearnerSettings};
use crate::split::Split;
use crate::vertices::VertexLearner;

/// What one step did.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// The run goes on: another step is needed.
    Continue,
    /// The run has ended, as the outcome says.
    Done(Outcome),
}

/// A learning run in progress, over an RL-solver port `S` and an evaluator port `E`.
pub struct Learner<S, E> {
    backend: Engine<S, E>,
}

/// The learner that runs the strategy.
enum Engine<S, E> {
    Vertices(Box<VertexLearner<S, E>>),
    Samples(Box<SampleLearner<S, E>>),
}

impl<S: RlSolver, E: Evaluator> Learner<S, E> {
    /// A learner of `problem` asking `evaluator` as `settings` say, solving with `solver`;
    /// an error if the settings cannot run on this problem.
    pub fn new(
        problem: Problem,
        settings: &LearnerSettings,
        solver: S,
        evaluator: E,
    ) -> Result<Self, Error> {
        let k = problem.n_features;
        if k == 0 {
            return Err(Error::Unsupported(
                "a learner needs at least one feature".into(),
            ));
        }
        let signs = problem.sign.of(k).map_err(Error::Unsupported)?;
        let m = signs.dimension();
        if let Some(wrong) = problem.prior.iter().find(|c| c.normal.len() != m) {
            return Err(Error::Dimension {
                expected: m,
                actual: wrong.normal.len(),
            });
        }
        let backend = match settings.resolve(&signs)? {
            Backend::Samples => Engine::Samples(Box::new(SampleLearner::new(
                problem, signs, settings, solver, evaluator,
            ))),
            Backend::Vertices | Backend::Auto => Engine::Vertices(Box::new(VertexLearner::new(
                problem, signs, settings, solver, evaluator,
            ))),
        };
        Ok(Self { backend })
    }

    /// One iteration (a round, without vertices); after the end, the outcome again.
    pub fn step(&mut self) -> Result<Step, Error> {
        match &mut self.backend {
            Engine::Vertices(learner) => learner.step(),
            Engine::Samples(learner) => learner.step(),
        }
    }

    /// Steps until the run ends and reports.
    pub fn run(mut self) -> Result<LearnerReport, Error> {
        while self.step()? == Step::Continue {}
        self.report()
    }

    /// The report of the run so far.
    pub fn report(&self) -> Result<LearnerReport, Error> {
        match &self.backend {
            Engine::Vertices(learner) => learner.report(),
            Engine::Samples(learner) => learner.report(),
        }
    }

    /// Where the run is now.
    pub fn snapshot(&self) -> Result<Snapshot, Error> {
        match &self.backend {
            Engine::Vertices(learner) => learner.snapshot(),
            Engine::Samples(learner) => learner.snapshot(),
        }
    }

    /// The evaluator port (e.g. to read a voting wrapper's counts).
    pub fn evaluator(&self) -> &E {
        match &self.backend {
            Engine::Vertices(learner) => learner.evaluator(),
            Engine::Samples(learner) => learner.evaluator(),
        }
    }

    /// The current polytope P_W, for the vertex learner after its first iteration.
    pub fn polytope(&self) -> Option<&Polytope> {
        match &self.backend {
            Engine::Vertices(learner) => learner.polytope(),
            Engine::Samples(_) => None,
        }
    }

    /// The last question the vertex learner's split rule chose, with its bound on the
    /// questions to come.
    pub fn last_split(&self) -> Option<Split> {
        match &self.backend {
            Engine::Vertices(learner) => learner.last_split(),
            Engine::Samples(_) => None,
        }
    }
}
