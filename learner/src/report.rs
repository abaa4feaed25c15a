//! What a learning run tells: how it ended ([`Outcome`], research outcomes included, never an
//! error), what it learned and asked ([`LearnerReport`]), and where it is ([`Snapshot`]).

use crate::constraint::Constraint;
use crate::contradiction::Contradiction;
use crate::problem::Query;
use crate::settings::Backend;
use irle_common::Weights;
use serde::Serialize;

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The regret certificate holds: the current policy is optimal for every weight vector
    /// still consistent with the answers, the evaluator's own included.
    Certified,
    /// Table I's stop: no vertex pair yields a new constraint (the paper's strategy).
    Converged,
    /// The vertex-free learner's stop without advantage features: no policy found in many
    /// samples and at LP vertices of W beats the current one anywhere in W.
    SampledStop,
    /// The answers admit no linear evaluator with the run's signs.
    Inconsistent(Contradiction),
    /// The run used up its budget before it could stop.
    GaveUp(Budget),
    /// The caller asked the run to stop (a termination signal) before it ended.
    Stopped,
}

/// The budget a run used up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Budget {
    /// Iterations of the vertex learner.
    Iterations(u32),
    /// Questions of the vertex-free learner.
    Questions(usize),
}

impl Outcome {
    /// Whether the run found what it was after (a stop the strategy stands behind).
    pub fn is_success(&self) -> bool {
        matches!(
            self,
            Outcome::Certified | Outcome::Converged | Outcome::SampledStop
        )
    }

    /// The outcome's name in output: certified, converged, sampled-stop, inconsistent,
    /// gave-up or stopped.
    pub fn name(&self) -> &'static str {
        match self {
            Outcome::Certified => "certified",
            Outcome::Converged => "converged",
            Outcome::SampledStop => "sampled-stop",
            Outcome::Inconsistent(_) => "inconsistent",
            Outcome::GaveUp(_) => "gave-up",
            Outcome::Stopped => "stopped",
        }
    }
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Outcome::Certified => {
                f.write_str("certified: the current policy is optimal throughout W")
            }
            Outcome::Converged => f.write_str("converged: no vertex pair yields a new constraint"),
            Outcome::SampledStop => {
                f.write_str("stopped: no sampled policy beats the current one in W")
            }
            Outcome::Inconsistent(contradiction) => {
                write!(
                    f,
                    "the evaluator's answers are inconsistent with any linear evaluator: {contradiction}"
                )
            }
            Outcome::GaveUp(Budget::Iterations(n)) => {
                write!(f, "no convergence after {n} iterations")
            }
            Outcome::GaveUp(Budget::Questions(n)) => write!(f, "no stop within {n} questions"),
            Outcome::Stopped => f.write_str("stopped by a termination signal before the end"),
        }
    }
}

/// The state at the start of one iteration (a round of the vertex-free learner), for plots
/// and benchmarks.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IterationRecord {
    /// Distinct questions asked before this iteration.
    pub questions: usize,
    /// The regret bound of the current policy over W (the vertex learner's, exact), or the
    /// largest gain over it found at W's samples (the vertex-free learner's, a lower bound;
    /// 0 at a certified stop).
    pub regret_bound: f64,
    /// The current policy's feature expectations.
    pub current_mu: Vec<f64>,
    /// The vertices of P_W (u space) at this iteration; empty without a vertex list.
    pub vertices: Vec<Vec<f64>>,
}

/// What a run learned and asked.
#[derive(Debug, Clone)]
pub struct LearnerReport {
    /// How the run ended; `None` while it goes on.
    pub outcome: Option<Outcome>,
    /// Which learner ran: the vertex list or samples.
    pub backend: Backend,
    /// The learned weights (the vertex average, or W's Chebyshev centre), in w space; before
    /// the first iteration, the centre of the initial weight set.
    pub weights: Weights,
    /// The final vertices of P_W, in w space (none without a vertex list).
    pub vertices: Vec<Weights>,
    /// Every distinct question asked, in order.
    pub queries: Vec<Query>,
    /// Iterations (LIS-solver calls, or rounds) performed.
    pub iterations: u32,
    /// Vertex pairs visited over all iterations, cached answers included.
    pub pair_visits: usize,
    /// Pairs not asked because both policies had the same feature expectations.
    pub identical_pairs: usize,
    /// Questions not asked because W already implied their answers (`implied`).
    pub implied_skips: usize,
    /// Where each iteration started.
    pub history: Vec<IterationRecord>,
    /// Answers overruled in tolerant mode.
    pub overruled: usize,
    /// The constraints on u at the end.
    pub constraints: Vec<Constraint>,
    /// Every asking of the evaluator, repetitions of majority voting included.
    pub askings: usize,
    /// Questions whose first answer was outvoted.
    pub outvoted: usize,
}

impl LearnerReport {
    /// Whether the run stopped on the regret certificate.
    pub fn certified(&self) -> bool {
        self.outcome == Some(Outcome::Certified)
    }

    /// The regret bound (or largest gain found) at the start of each iteration.
    pub fn regret_bounds(&self) -> Vec<f64> {
        self.history.iter().map(|h| h.regret_bound).collect()
    }

    /// The one JSON line an `irle-learner` prints when it ends.
    pub fn summary(&self, learner: &str) -> serde_json::Value {
        let done = self.outcome.as_ref().is_some_and(Outcome::is_success);
        serde_json::json!({
            "learner": learner,
            "state": if done { "done" } else { "failed" },
            "outcome": self.outcome.as_ref().map(Outcome::name),
            "weights": (self.iterations > 0).then(|| self.weights.as_slice()),
            "queries": self.queries.len(),
            "iterations": self.iterations,
            "askings": self.askings,
            "outvoted": self.outvoted,
            "overruled": self.overruled,
            "vertex_free": self.backend == Backend::Samples,
            "certified": self.certified(),
        })
    }
}

/// Where a run is, after each step: what its progress reports carry.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Iterations done.
    pub iteration: u32,
    /// Vertices of P_W now (0 without a vertex list).
    pub vertices: usize,
    /// Distinct questions asked so far.
    pub questions: usize,
    /// Vertex pairs visited so far.
    pub pair_visits: usize,
    /// The current estimate of the weights.
    pub weights: Weights,
}

/// The JSON line of a learner whose run failed (a port, not an outcome), from where it last
/// was: `weights` null if it had no estimate yet.
pub fn failure_summary(learner: &str, last: Option<&Snapshot>) -> serde_json::Value {
    serde_json::json!({
        "learner": learner,
        "state": "failed",
        "outcome": null,
        "weights": last.map(|s| s.weights.as_slice()),
        "queries": last.map_or(0, |s| s.questions),
        "iterations": last.map_or(0, |s| s.iteration),
    })
}
