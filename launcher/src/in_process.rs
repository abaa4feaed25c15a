//! The learner's ports implemented in one process: the simulator's exact solver and the
//! linear evaluator called directly (the `--in-process` mode and most tests).

use irle_common::wire::VerdictQuestion;
use irle_common::wire::policy_id;
use irle_common::{Verdict, Weights};
use irle_evaluator::{Judge, LinearEvaluator};
use irle_learner::ports::{Evaluator, OptimalityCheck, PolicySolution, PortError, RlSolver};
use irle_simulator::ExactSolver;

/// The exact RL-solver of one robot, as a port.
pub struct LocalSolver<'m>(pub ExactSolver<'m>);

impl RlSolver for LocalSolver<'_> {
    fn solve(&mut self, weights: &Weights) -> Result<PolicySolution, PortError> {
        Ok(self.solve_full(weights)?.0)
    }

    fn optimality_check(
        &mut self,
        weights: &Weights,
    ) -> Result<Option<OptimalityCheck>, PortError> {
        let (solution, policy) = self.solve_full(weights)?;
        let advantages = self.0.advantage_features(&policy)?;
        Ok(Some(OptimalityCheck {
            solution,
            advantages,
        }))
    }
}

impl LocalSolver<'_> {
    /// The port's answer for `weights` and the whole policy behind it.
    fn solve_full(
        &mut self,
        weights: &Weights,
    ) -> Result<(PolicySolution, Vec<u32>), irle_simulator::Error> {
        let solution = self.0.solve(weights)?;
        let shown = solution.policy.0.len() <= irle_common::wire::MAX_SHOWN_STATES;
        let port = PolicySolution {
            policy_id: policy_id(&solution.policy.0),
            actions: if shown {
                solution.policy.0.iter().map(|a| *a as u16).collect()
            } else {
                Vec::new()
            },
            mu: solution.mu,
            eval: solution.eval,
        };
        Ok((port, solution.policy.0))
    }
}

/// The linear evaluator, as a port.
pub struct LocalEvaluator(pub LinearEvaluator);

impl Evaluator for LocalEvaluator {
    /// The linear evaluator answers every asking alike.
    fn compare_attempt(
        &mut self,
        pairs: &[(&PolicySolution, &PolicySolution)],
        _attempt: u32,
    ) -> Result<Vec<Verdict>, PortError> {
        pairs
            .iter()
            .map(|(first, second)| Ok(self.0.verdict(&first.mu, &second.mu)?))
            .collect()
    }
}

/// Any evaluator judge (noisy, logged, scripted), as a port; questions carry its name.
pub struct JudgeEvaluator<J: Judge> {
    /// The judge asked.
    pub judge: J,
    /// The learner name put in each question.
    pub learner: String,
    next_query: u64,
}

impl<J: Judge> JudgeEvaluator<J> {
    /// `judge`, asked on behalf of learner `learner`.
    pub fn new(judge: J, learner: &str) -> Self {
        Self {
            judge,
            learner: learner.to_string(),
            next_query: 1,
        }
    }
}

impl<J: Judge> Evaluator for JudgeEvaluator<J> {
    fn compare_attempt(
        &mut self,
        pairs: &[(&PolicySolution, &PolicySolution)],
        attempt: u32,
    ) -> Result<Vec<Verdict>, PortError> {
        let mut verdicts = Vec::with_capacity(pairs.len());
        for (first, second) in pairs {
            let question = VerdictQuestion {
                learner: self.learner.clone(),
                robot: String::new(),
                query_id: self.next_query,
                first: first.mu.clone(),
                second: second.mu.clone(),
                policy_ids: (first.policy_id, second.policy_id),
                attempt,
                actions: (first.actions.clone(), second.actions.clone()),
                progress: irle_common::wire::AskProgress::default(),
            };
            self.next_query += 1;
            verdicts.push(self.judge.judge(&question)?);
        }
        self.judge.commit()?;
        Ok(verdicts)
    }
}
