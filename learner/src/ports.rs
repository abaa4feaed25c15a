//! The learner's two oracles, the paper's RL-solver and evaluator, as traits.
//!
//! The Incremental Feasibility loop sees only these; `in_process` implements them by calling
//! the simulator and evaluator libraries directly, and transports implement them over IPC.

use irle_common::{FeatureExpectations, Verdict, Weights};

/// A boxed error from whatever stands behind a port.
pub type PortError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// What the RL-solver returns for a weight vector.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicySolution {
    /// A stable fingerprint of the preferred optimal policy (see `irle_common::wire::policy_id`).
    pub policy_id: u64,
    /// Its exact feature expectations.
    pub mu: FeatureExpectations,
    /// <w, mu> for the weights asked about.
    pub eval: f64,
    /// The policy's action per state, for evaluators that show behaviour; empty if unknown or
    /// too large to send (see `irle_common::wire::MAX_SHOWN_STATES`).
    pub actions: Vec<u16>,
}

/// (pi, mu) = RL-solver(w): the preferred optimal policy for w and its feature expectations.
pub trait RlSolver {
    /// Solves the MDP with reward <w, phi>.
    fn solve(&mut self, weights: &Weights) -> Result<PolicySolution, PortError>;

    /// Solves for several weight vectors; transports send them as one batch.
    fn solve_many(&mut self, weights: &[Weights]) -> Result<Vec<PolicySolution>, PortError> {
        weights.iter().map(|w| self.solve(w)).collect()
    }

    /// The preferred optimal policy for `weights` with its advantage features, if this port can
    /// compute them (ports over IPC do not carry them and return `None`).
    fn optimality_check(
        &mut self,
        _weights: &Weights,
    ) -> Result<Option<OptimalityCheck>, PortError> {
        Ok(None)
    }
}

/// A policy with what certifies it optimal: it is optimal for w iff no <w, g> of its
/// `advantages` is positive (g per state and other action; see
/// `irle_simulator::ExactSolver::advantage_features`).
#[derive(Debug, Clone, PartialEq)]
pub struct OptimalityCheck {
    /// The policy.
    pub solution: PolicySolution,
    /// Its advantage features.
    pub advantages: Vec<Vec<f64>>,
}

/// The verdict of a one-pair batch: what a port whose `compare` is its `compare_many` returns.
pub fn single_verdict(mut verdicts: Vec<Verdict>) -> Result<Verdict, PortError> {
    match (verdicts.pop(), verdicts.is_empty()) {
        (Some(verdict), true) => Ok(verdict),
        _ => Err("the evaluator did not return one verdict for one question".into()),
    }
}

/// f_e(mu', mu''): which of two policies, by their feature expectations, the evaluator prefers.
pub trait Evaluator {
    /// Compares `first` (mu') with `second` (mu'').
    fn compare(
        &mut self,
        first: &PolicySolution,
        second: &PolicySolution,
    ) -> Result<Verdict, PortError>;

    /// Compares several pairs; transports send them as one batch.
    fn compare_many(
        &mut self,
        pairs: &[(&PolicySolution, &PolicySolution)],
    ) -> Result<Vec<Verdict>, PortError> {
        pairs
            .iter()
            .map(|(first, second)| self.compare(first, second))
            .collect()
    }

    /// Asks `pairs` again as repetition number `attempt` (majority voting; 0 is the first
    /// asking). Transports pass the number on, so answer logs and seeded noise keep the
    /// repetitions apart; the default just asks again.
    fn compare_attempt(
        &mut self,
        pairs: &[(&PolicySolution, &PolicySolution)],
        attempt: u32,
    ) -> Result<Vec<Verdict>, PortError> {
        let _ = attempt;
        self.compare_many(pairs)
    }
}

impl<T: RlSolver + ?Sized> RlSolver for &mut T {
    fn solve(&mut self, weights: &Weights) -> Result<PolicySolution, PortError> {
        (**self).solve(weights)
    }

    fn solve_many(&mut self, weights: &[Weights]) -> Result<Vec<PolicySolution>, PortError> {
        (**self).solve_many(weights)
    }

    fn optimality_check(
        &mut self,
        weights: &Weights,
    ) -> Result<Option<OptimalityCheck>, PortError> {
        (**self).optimality_check(weights)
    }
}

impl<T: Evaluator + ?Sized> Evaluator for &mut T {
    fn compare(
        &mut self,
        first: &PolicySolution,
        second: &PolicySolution,
    ) -> Result<Verdict, PortError> {
        (**self).compare(first, second)
    }

    fn compare_many(
        &mut self,
        pairs: &[(&PolicySolution, &PolicySolution)],
    ) -> Result<Vec<Verdict>, PortError> {
        (**self).compare_many(pairs)
    }

    fn compare_attempt(
        &mut self,
        pairs: &[(&PolicySolution, &PolicySolution)],
        attempt: u32,
    ) -> Result<Vec<Verdict>, PortError> {
        (**self).compare_attempt(pairs, attempt)
    }
}

/// A solver port that withholds advantage features, as ports over IPC do: runs in process
/// then take the same path (a sampled stop) as across processes.
pub struct WithoutCertificate<S>(pub S);

impl<S: RlSolver> RlSolver for WithoutCertificate<S> {
    fn solve(&mut self, weights: &Weights) -> Result<PolicySolution, PortError> {
        self.0.solve(weights)
    }

    fn solve_many(&mut self, weights: &[Weights]) -> Result<Vec<PolicySolution>, PortError> {
        self.0.solve_many(weights)
    }
}
