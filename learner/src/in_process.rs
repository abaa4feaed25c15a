//! The learner's ports implemented in one process: the simulator's exact solver and the
//! linear evaluator called directly (the `--in-process` mode and most tests).

use crate::ports::{Evaluator, PolicySolution, PortError, RlSolver};
use irle_common::wire::policy_id;
use irle_common::{Verdict, Weights};
use irle_evaluator::LinearEvaluator;
use irle_simulator::ExactSolver;

/// The exact RL-solver of one robot, as a port.
pub struct LocalSolver<'m>(pub ExactSolver<'m>);

impl RlSolver for LocalSolver<'_> {
    fn solve(&mut self, weights: &Weights) -> Result<PolicySolution, PortError> {
        let solution = self.0.solve(weights)?;
        Ok(PolicySolution {
            policy_id: policy_id(&solution.policy.0),
            mu: solution.mu,
            eval: solution.eval,
        })
    }
}

/// The linear evaluator, as a port.
pub struct LocalEvaluator(pub LinearEvaluator);

impl Evaluator for LocalEvaluator {
    fn compare(
        &mut self,
        first: &PolicySolution,
        second: &PolicySolution,
    ) -> Result<Verdict, PortError> {
        Ok(self.0.verdict(&first.mu, &second.mu)?)
    }
}
