//! The learner's two oracles, the paper's RL-solver and evaluator, as traits.
//!
//! The Incremental Feasibility loop sees only these; `in_process` implements them by calling
//! the simulator and evaluator libraries directly (the launcher's `in_process`), and `ipc`
//! implements them over iceoryx2.

use irle_common::wire::AskProgress;
use irle_common::{Verdict, Weights};

/// A boxed error from whatever stands behind a port.
pub type PortError = Box<dyn std::error::Error + Send + Sync + 'static>;

pub use irle_common::wire::PolicySolution;

/// (pi, mu) = RL-solver(w): the preferred optimal policy for w and its feature expectations.
pub trait RlSolver {
    /// Solves the MDP with reward <w, phi>.
    fn solve(&mut self, weights: &Weights) -> Result<PolicySolution, PortError>;

    /// Solves for several weight vectors; transports send them as one batch.
    fn solve_many(&mut self, weights: &[Weights]) -> Result<Vec<PolicySolution>, PortError> {
        weights.iter().map(|w| self.solve(w)).collect()
    }

    /// The preferred optimal policy for `weights` with its advantage features, if this port can
    /// compute them (the simulator's `advantages` service gives them across processes; a
    /// bridge to another host does not carry it, and such a port returns `None`).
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

/// The verdict of a one-pair batch, or an error if the port did not return exactly one.
pub fn single_verdict(mut verdicts: Vec<Verdict>) -> Result<Verdict, PortError> {
    match (verdicts.pop(), verdicts.is_empty()) {
        (Some(verdict), true) => Ok(verdict),
        _ => Err("the evaluator did not return one verdict for one question".into()),
    }
}

/// f_e(mu', mu''): which of two policies, by their feature expectations, the evaluator prefers.
///
/// A port gives [`Evaluator::compare_attempt`], the general form (a batch, and which asking
/// it is); one pair and a first asking are its special cases.
pub trait Evaluator {
    /// The verdict on each of `pairs` (mu', mu''), asked as repetition number `attempt` of
    /// these questions (majority voting; 0 is the first asking). Transports send the pairs as
    /// one batch and pass the number on, so answer logs and seeded noise keep repetitions apart.
    fn compare_attempt(
        &mut self,
        pairs: &[(&PolicySolution, &PolicySolution)],
        attempt: u32,
    ) -> Result<Vec<Verdict>, PortError>;

    /// Tells the evaluator how far the learner is, for the questions that follow (a person
    /// sees it); transports that cannot carry it ignore it.
    fn set_progress(&mut self, _progress: AskProgress) {}

    /// The identity of the judge that has answered so far, if the evaluator declares one.
    fn judge(&self) -> Option<u64> {
        None
    }

    /// Compares several pairs, asked for the first time.
    fn compare_many(
        &mut self,
        pairs: &[(&PolicySolution, &PolicySolution)],
    ) -> Result<Vec<Verdict>, PortError> {
        self.compare_attempt(pairs, 0)
    }

    /// Compares `first` (mu') with `second` (mu'').
    fn compare(
        &mut self,
        first: &PolicySolution,
        second: &PolicySolution,
    ) -> Result<Verdict, PortError> {
        single_verdict(self.compare_many(&[(first, second)])?)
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
    fn compare_attempt(
        &mut self,
        pairs: &[(&PolicySolution, &PolicySolution)],
        attempt: u32,
    ) -> Result<Vec<Verdict>, PortError> {
        (**self).compare_attempt(pairs, attempt)
    }
    fn set_progress(&mut self, progress: AskProgress) {
        (**self).set_progress(progress)
    }
    fn judge(&self) -> Option<u64> {
        (**self).judge()
    }
}

/// The error of an answer from another judge than the one that gave the answers so far
/// (`before`): it is not entered, and the run stops rather than mix two judges' answers. A
/// restart cannot change that, so it is permanent.
pub fn judge_changed(evaluator: &str, before: u64, now: u64) -> PortError {
    Box::new(irle_common::cli::permanent(format!(
        "{evaluator} is now another judge: the answers so far came from judge {before:016x}, \
         this answer from judge {now:016x}. Answers of two judges are never mixed, and this one \
         is not recorded. Bring back the judge that answered before (the same weights, noise \
         and seed, or the same answer log) and run again (with --resume), or remove this \
         learner's saved state to start over with the new judge"
    )))
}

/// A solver port that withholds advantage features, as a simulator reached through a bridge
/// does: runs in process then take the same path (a sampled stop).
pub struct WithoutCertificate<S>(pub S);

impl<S: RlSolver> RlSolver for WithoutCertificate<S> {
    fn solve(&mut self, weights: &Weights) -> Result<PolicySolution, PortError> {
        self.0.solve(weights)
    }

    fn solve_many(&mut self, weights: &[Weights]) -> Result<Vec<PolicySolution>, PortError> {
        self.0.solve_many(weights)
    }
}
