//! The exact RL-solver: for weights w, the preferred optimal policy of the MDP with reward
//! r(s, a) = <w, phi(s, a)>, and its exact feature expectations mu.
//!
//! Policy iteration evaluates each policy exactly by solving (I - gamma T_pi) V = r_pi. Once it
//! has converged, every state takes the first action, in the MDP's preferred order, whose Q is
//! within `tie_tolerance * max(1, max |Q|)` of the state's best: any policy greedy for V* has
//! value V*, so this changes no value and makes the answer unique (Definition 1 of the paper).
//! The feature expectations then come from one more linear solve,
//! mu = Phi_pi^T d with (I - gamma T_pi)^T d = p0, and Eval = <w, mu> = p0 . V.
//!
//! Small models are solved with a dense LU decomposition; larger ones with BiCGSTAB on the
//! sparse rows, so memory stays proportional to the number of transitions.

use crate::error::Error;
use crate::mdp::Mdp;
use crate::sparse::{self, System, Workspace};
use irle_common::{FeatureExpectations, Policy, Weights, dot};
use nalgebra::DMatrix;
use std::sync::{Mutex, PoisonError};

/// Knobs of the exact solver; the defaults reproduce the paper.
#[derive(Debug, Clone)]
pub struct SolverSettings {
    /// Actions whose Q is within this fraction of max(1, max |Q|) of the best are tied.
    pub tie_tolerance: f64,
    /// Policy-iteration rounds before giving up.
    pub max_iterations: usize,
    /// Models with at most this many states are solved densely (LU); above it sparse iteration
    /// is faster (about 2x at 100 states, 12x at 289, on 4-successor gridworlds).
    pub dense_limit: usize,
    /// Relative residual at which the iterative linear solver stops (exact evaluations).
    pub linear_tolerance: f64,
    /// Relative residual of the inexact evaluations large models improve on first; they start
    /// at `rough_start` and tighten a hundredfold whenever the policy holds, down to this.
    pub rough_tolerance: f64,
    /// The first and loosest inexact evaluations' relative residual.
    pub rough_start: f64,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            tie_tolerance: 1e-9,
            max_iterations: 1000,
            dense_limit: 64,
            linear_tolerance: 1e-13,
            rough_tolerance: 1e-6,
            rough_start: 1e-2,
        }
    }
}

/// Work done by one solve, for profiling and reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SolveStats {
    /// Policy evaluations performed.
    pub policy_evaluations: u32,
    /// Whether the solve started from the previous call's policy.
    pub warm_started: bool,
}

/// The preferred optimal policy for some weights, with its exact feature expectations.
#[derive(Debug, Clone)]
pub struct Solution {
    /// The action index taken in each state.
    pub policy: Policy,
    /// The feature expectations mu(pi) under the initial distribution.
    pub mu: FeatureExpectations,
    /// <w, mu> for the weights that were solved for.
    pub eval: f64,
    /// The optimal state values V*.
    pub values: Vec<f64>,
    /// What the solve cost.
    pub stats: SolveStats,
}

/// The exact RL-solver for one MDP; it remembers its last policy to warm-start the next solve.
#[derive(Debug)]
pub struct ExactSolver<'m> {
    mdp: &'m Mdp,
    settings: SolverSettings,
    /// The previous solve, to warm-start the next one.
    last: Option<LastSolve>,
    /// Memory the linear solves reuse.
    workspace: Mutex<Workspace>,
}

/// What a solve leaves for the next one.
#[derive(Debug, Clone)]
struct LastSolve {
    policy: Vec<u32>,
    values: Vec<f64>,
    mu: FeatureExpectations,
}

impl<'m> ExactSolver<'m> {
    /// A solver for `mdp` with default settings.
    pub fn new(mdp: &'m Mdp) -> Self {
        Self::with_settings(mdp, SolverSettings::default())
    }

    /// A solver for `mdp` with the given settings.
    pub fn with_settings(mdp: &'m Mdp, settings: SolverSettings) -> Self {
        Self {
            mdp,
            settings,
            last: None,
            workspace: Mutex::default(),
        }
    }

    /// The MDP this solver solves.
    pub fn mdp(&self) -> &'m Mdp {
        self.mdp
    }

    /// The preferred optimal policy for `weights`, its feature expectations and its Eval.
    pub fn solve(&mut self, weights: &Weights) -> Result<Solution, Error> {
        let mdp = self.mdp;
        if weights.len() != mdp.n_features() {
            return Err(Error::WeightsLength {
                expected: mdp.n_features(),
                actual: weights.len(),
            });
        }
        let (n, m) = (mdp.n_states(), mdp.n_actions());
        let rewards: Vec<f64> = (0..n * m)
            .map(|row| dot(weights.as_slice(), mdp.features(row / m, row % m)))
            .collect();
        let mut stats = SolveStats::default();
        let (mut policy, mut values) = self.start(&rewards, &mut stats);
        let mut q = vec![0.0; n * m];
        // Large models first improve on inexact (warm-started) evaluations; every answer is
        // then confirmed on exact ones, so the result does not depend on the shortcut.
        let mut prefer_rounds = 0;
        let (mut rough, mut rough_rounds) = (self.settings.rough_start, 0);
        let mut phase = if n > self.settings.dense_limit {
            Phase::Rough
        } else {
            Phase::Improve
        };
        loop {
            if stats.policy_evaluations as usize >= self.settings.max_iterations {
                return Err(Error::Numerical(format!(
                    "policy iteration did not converge in {} rounds",
                    self.settings.max_iterations
                )));
            }
            let accuracy = if phase == Phase::Rough {
                rough
            } else {
                self.settings.linear_tolerance
            };
            let started = std::time::Instant::now();
            let reached;
            (values, reached) = self.evaluate(&policy, &rewards, &values, accuracy)?;
            stats.policy_evaluations += 1;
            tracing::debug!(
                "evaluation {} ({phase:?}, tolerance {accuracy:e}): {:.3} s",
                stats.policy_evaluations,
                started.elapsed().as_secs_f64()
            );
            let scale = self.q_values(&rewards, &values, &mut q);
            let tolerance = self.settings.tie_tolerance * scale;
            if phase == Phase::Prefer {
                prefer_rounds += 1;
                // Tied actions keep V within the tolerance, but near-ties can move in and out
                // of it; a few rounds settle every real tie, so stop there rather than cycle.
                if prefer_rounds > MAX_PREFER_ROUNDS {
                    break;
                }
            }
            let changed = update_policy(&mut policy, &q, m, tolerance, phase);
            if phase == Phase::Rough {
                rough_rounds += 1;
                // Tighter once the policy holds (or rounds on inexact values stop paying).
                // Values already more accurate than asked (a warm start) skip levels.
                if !changed || rough_rounds >= MAX_ROUGH_ROUNDS {
                    if rough <= self.settings.rough_tolerance
                        || (!changed && reached <= self.settings.rough_tolerance)
                    {
                        phase = Phase::Improve;
                    }
                    rough = (rough * 1e-2)
                        .min(reached)
                        .max(self.settings.rough_tolerance);
                    rough_rounds = 0;
                }
                continue;
            }
            if changed {
                continue;
            }
            match phase {
                // Converged: now move every state to its preferred tied action, then re-check.
                Phase::Improve => {
                    phase = Phase::Prefer;
                    if !update_policy(&mut policy, &q, m, tolerance, phase) {
                        break;
                    }
                }
                Phase::Prefer | Phase::Rough => break,
            }
        }

        self.finish(weights, policy, values, stats)
    }

    /// The policy and values policy iteration starts from: the last solve's (a warm start),
    /// else the preferred action with the best immediate reward.
    fn start(&self, rewards: &[f64], stats: &mut SolveStats) -> (Vec<u32>, Vec<f64>) {
        let (n, m) = (self.mdp.n_states(), self.mdp.n_actions());
        match &self.last {
            Some(last) if last.policy.len() == n => {
                stats.warm_started = true;
                (last.policy.clone(), last.values.clone())
            }
            _ => {
                let policy = (0..n)
                    .map(|s| {
                        preferred_best(&rewards[s * m..(s + 1) * m], self.settings.tie_tolerance)
                            as u32
                    })
                    .collect();
                (policy, vec![0.0; n])
            }
        }
    }

    /// The solution for the optimal `policy`: its mu (an unchanged policy keeps its mu) and
    /// Eval; remembered for the next solve.
    fn finish(
        &mut self,
        weights: &Weights,
        policy: Vec<u32>,
        values: Vec<f64>,
        stats: SolveStats,
    ) -> Result<Solution, Error> {
        let mu = match &self.last {
            Some(last) if last.policy == policy => last.mu.clone(),
            _ => self.feature_expectations(&policy)?,
        };
        let eval = weights.evaluate(&mu);
        self.last = Some(LastSolve {
            policy: policy.clone(),
            values: values.clone(),
            mu: mu.clone(),
        });
        Ok(Solution {
            policy: Policy(policy),
            mu,
            eval,
            values,
            stats,
        })
    }

    /// Exact feature expectations of any policy: mu = Phi_pi^T d, (I - gamma T_pi)^T d = p0.
    pub fn feature_expectations(&self, policy: &[u32]) -> Result<FeatureExpectations, Error> {
        let mdp = self.mdp;
        let mut mu = vec![0.0; mdp.n_features()];
        for (s, d) in self.occupancy(policy)?.iter().enumerate() {
            for (total, phi) in mu.iter_mut().zip(mdp.features(s, policy[s] as usize)) {
                *total += d * phi;
            }
        }
        Ok(FeatureExpectations::new(mu)?)
    }

    /// The policy's discounted state occupancy d from the start distribution p0:
    /// (I - gamma T_pi)^T d = p0.
    fn occupancy(&self, policy: &[u32]) -> Result<Vec<f64>, Error> {
        let mdp = self.mdp;
        if mdp.n_states() <= self.settings.dense_limit {
            let matrix = self.dense_system(policy).transpose();
            let rhs = nalgebra::DVector::from_column_slice(mdp.initial());
            let solution = matrix
                .lu()
                .solve(&rhs)
                .ok_or_else(|| Error::Numerical("singular system (I - gamma T)^T".into()))?;
            Ok(solution.as_slice().to_vec())
        } else {
            // The occupancy's total is exactly 1 / (1 - gamma): p0 scaled to it is a better
            // start than p0.
            let guess: Vec<f64> = mdp
                .initial()
                .iter()
                .map(|p| p / (1.0 - mdp.gamma()))
                .collect();
            let tolerance = self.settings.linear_tolerance;
            let (system, model) = (System::Transposed, (mdp, policy));
            Ok(self
                .workspace()
                .solve(system, model, mdp.initial(), &guess, tolerance)?
                .0)
        }
    }

    /// For every state s and every action a other than `policy`'s, a vector g with <w, g> > 0
    /// iff `policy` gains from taking a at s under reward <w, phi>: so `policy` is optimal for
    /// w iff no <w, g> is positive. g is the advantage Q(s, a) - V(s) in feature terms, scaled
    /// by the policy's occupancy of s (the rate at which the start value grows as the policy
    /// shifts to a at s, comparable with differences of mu) where s is reached, unscaled where not.
    pub fn advantage_features(&self, policy: &[u32]) -> Result<Vec<Vec<f64>>, Error> {
        let mdp = self.mdp;
        let (n, m, k, gamma) = (
            mdp.n_states(),
            mdp.n_actions(),
            mdp.n_features(),
            mdp.gamma(),
        );
        if policy.len() != n || policy.iter().any(|a| *a as usize >= m) {
            return Err(Error::Numerical(format!(
                "a policy of {} actions below {m} was expected, for {n} states",
                policy.len()
            )));
        }
        // psi[j][s]: the expected discounted sum of feature j from state s under the policy.
        let mut psi = Vec::with_capacity(k);
        for j in 0..k {
            let column: Vec<f64> = (0..n * m)
                .map(|row| mdp.features(row / m, row % m)[j])
                .collect();
            let guess = vec![0.0; n];
            psi.push(
                self.evaluate(policy, &column, &guess, self.settings.linear_tolerance)?
                    .0,
            );
        }
        let occupancy = self.occupancy(policy)?;
        let mut advantages = Vec::with_capacity(n * (m - 1));
        for (s, own) in policy.iter().enumerate() {
            let scale = if occupancy[s] > 0.0 {
                occupancy[s]
            } else {
                1.0
            };
            for a in (0..m).filter(|a| *a != *own as usize) {
                let (next, p) = mdp.successors(s, a);
                let g = (0..k)
                    .map(|j| {
                        let ahead: f64 = next
                            .iter()
                            .zip(p)
                            .map(|(t, p)| p * psi[j][*t as usize])
                            .sum();
                        scale * (mdp.features(s, a)[j] + gamma * ahead - psi[j][s])
                    })
                    .collect();
                advantages.push(g);
            }
        }
        Ok(advantages)
    }

    /// V_pi: solves (I - gamma T_pi) V = r_pi; with the relative residual reached.
    fn evaluate(
        &self,
        policy: &[u32],
        rewards: &[f64],
        guess: &[f64],
        tolerance: f64,
    ) -> Result<(Vec<f64>, f64), Error> {
        let (n, m) = (self.mdp.n_states(), self.mdp.n_actions());
        let r_pi: Vec<f64> = (0..n)
            .map(|s| rewards[s * m + policy[s] as usize])
            .collect();
        if n <= self.settings.dense_limit {
            let rhs = nalgebra::DVector::from_vec(r_pi);
            let solution = self
                .dense_system(policy)
                .lu()
                .solve(&rhs)
                .ok_or_else(|| Error::Numerical("singular system I - gamma T".into()))?;
            Ok((solution.as_slice().to_vec(), 0.0))
        } else {
            self.workspace()
                .solve(System::Forward, (self.mdp, policy), &r_pi, guess, tolerance)
        }
    }

    /// The linear solves' scratch memory (nothing in it outlives a solve, so a lock that a
    /// panicking solve poisoned is safe to take).
    fn workspace(&self) -> std::sync::MutexGuard<'_, Workspace> {
        self.workspace
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
    }

    fn dense_system(&self, policy: &[u32]) -> DMatrix<f64> {
        let (n, gamma) = (self.mdp.n_states(), self.mdp.gamma());
        let mut matrix = DMatrix::<f64>::identity(n, n);
        for s in 0..n {
            let (next, p) = self.mdp.successors(s, policy[s] as usize);
            for (t, p) in next.iter().zip(p) {
                matrix[(s, *t as usize)] -= gamma * p;
            }
        }
        matrix
    }

    /// Q(s, a) = r(s, a) + gamma * sum p V(next) into `q`; returns max(1, max |Q|).
    fn q_values(&self, rewards: &[f64], values: &[f64], q: &mut [f64]) -> f64 {
        let (m, gamma) = (self.mdp.n_actions(), self.mdp.gamma());
        let rows = |first_state: usize, q: &mut [f64]| {
            let mut scale = 1.0f64;
            for (offset, q) in q.iter_mut().enumerate() {
                let row = first_state * m + offset;
                let (next, p) = self.mdp.successors(row / m, row % m);
                let expected: f64 = next
                    .iter()
                    .zip(p)
                    .map(|(t, p)| p * values[*t as usize])
                    .sum();
                *q = rewards[row] + gamma * expected;
                scale = scale.max(q.abs());
            }
            [scale, 0.0]
        };
        let half = sparse::split_point(self.mdp.n_states());
        let (low, high) = q.split_at_mut(half * m);
        let [scale, _] = sparse::in_halves(
            half < self.mdp.n_states(),
            |x, y| x.max(y),
            || rows(0, low),
            || rows(half, high),
        );
        scale
    }
}

/// Inexact evaluations at one accuracy before it is tightened.
const MAX_ROUGH_ROUNDS: usize = 8;

/// Re-evaluations allowed while moving states to their preferred tied actions.
const MAX_PREFER_ROUNDS: usize = 8;

/// What a policy-update sweep may change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// As `Improve`, on inexact evaluations (large models only).
    Rough,
    /// Switch a state's action only for a gain larger than the tolerance, so rounding cannot cycle.
    Improve,
    /// Move each state to the first action in preferred order among those tied for the best.
    Prefer,
}

/// One greedy sweep over all states; true if some action changed.
fn update_policy(
    policy: &mut [u32],
    q: &[f64],
    n_actions: usize,
    tolerance: f64,
    phase: Phase,
) -> bool {
    let mut changed = false;
    for (s, action) in policy.iter_mut().enumerate() {
        let row = &q[s * n_actions..(s + 1) * n_actions];
        let best = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let current = *action as usize;
        if phase != Phase::Prefer && row[current] >= best - tolerance {
            continue;
        }
        let next = row
            .iter()
            .position(|v| *v >= best - tolerance)
            .unwrap_or(current);
        if next != current {
            *action = next as u32;
            changed = true;
        }
    }
    changed
}

/// The first index whose value is within the tie tolerance of the maximum.
fn preferred_best(values: &[f64], tie_tolerance: f64) -> usize {
    let best = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let tolerance = tie_tolerance * best.abs().max(1.0);
    values
        .iter()
        .position(|v| *v >= best - tolerance)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::building::{Building, DEFAULT_BUILDING};
    use crate::qlearning::{Sampled, rollout_feature_expectations};
    use irle_common::SplitMix64;

    fn weights(values: &[f64]) -> Weights {
        Weights::new(values.to_vec()).unwrap()
    }

    /// Worked by hand: with w = 1, a goes to b (reward 1), b stays (0.5 per step).
    /// V(b) = 0.5 / (1 - 0.5) = 1, V(a) = 1 + 0.5 V(b) = 1.5, and mu = V(a) as w = 1, p0 = a.
    #[test]
    fn two_state_mdp_worked_by_hand() {
        let text = include_str!("../../docs/examples/two-states.toml");
        let mdp = Mdp::from_toml_str("two-states.toml", text).unwrap();
        let solution = ExactSolver::new(&mdp).solve(&weights(&[1.0])).unwrap();
        assert_eq!(solution.policy.0, vec![1, 0]);
        assert!((solution.values[0] - 1.5).abs() < 1e-12);
        assert!((solution.values[1] - 1.0).abs() < 1e-12);
        assert!((solution.mu.as_slice()[0] - 1.5).abs() < 1e-12);
        assert!((solution.eval - 1.5).abs() < 1e-12);
        // With w = -1 the cost is avoided: a stays, b leaves towards a.
        let avoid = ExactSolver::new(&mdp).solve(&weights(&[-1.0])).unwrap();
        assert_eq!(avoid.policy.0, vec![0, 1]);
        assert!(avoid.eval.abs() < 1e-12);
    }

    #[test]
    fn reference_layout_values_of_the_default_building() {
        let building = Building::embedded_default().unwrap();
        let expected = [
            (
                "walker",
                -0.8517,
                -0.7744,
                "BBBBBBBBBBBFFF",
                "BBBBBBBBBBBFFF",
            ),
            (
                "puller",
                -0.7942,
                -0.7681,
                "BBXBBBBBFXBXFF",
                "BBBBBBBBBXBFFF",
            ),
            (
                "crawler",
                -0.7446,
                -0.6812,
                "BBBBBBBFFFFXFF",
                "BBBBBBBFFFFFFF",
            ),
        ];
        for (robot, eval1, eval2, policy1, policy2) in expected {
            let mdp = building.robot(robot).unwrap();
            for (objective, eval, policy) in [("w1", eval1, policy1), ("w2", eval2, policy2)] {
                let w = &building
                    .objectives()
                    .iter()
                    .find(|(id, _)| id.as_str() == objective)
                    .unwrap()
                    .1;
                let solution = ExactSolver::new(mdp).solve(w).unwrap();
                assert!(
                    (solution.eval - eval).abs() < 5e-5,
                    "{robot} {objective}: {}",
                    solution.eval
                );
                assert_eq!(letters(mdp, &solution), policy, "{robot} {objective}");
            }
        }
    }

    fn letters(mdp: &Mdp, solution: &Solution) -> String {
        let rooms = mdp.n_states() - 1;
        solution.policy.0[..rooms]
            .iter()
            .map(|a| match mdp.action_names()[*a as usize].as_str() {
                "forward" => 'F',
                "backward" => 'B',
                _ => 'X',
            })
            .collect()
    }

    #[test]
    fn ties_are_broken_by_the_building_action_order() {
        // A walker never crosses a door, so door-only weights make every action tie at 0.
        let door_only = weights(&[0.0, -1.0, 0.0]);
        let building = Building::embedded_default().unwrap();
        let walker = building.robot("walker").unwrap();
        let solution = ExactSolver::new(walker).solve(&door_only).unwrap();
        assert_eq!(letters(walker, &solution), "B".repeat(14));
        let reordered = DEFAULT_BUILDING.replace(
            "action_order = [\"backward\", \"room-cross\", \"forward\"]",
            "action_order = [\"forward\", \"backward\", \"room-cross\"]",
        );
        let building = Building::from_toml_str("reordered.toml", &reordered).unwrap();
        let walker = building.robot("walker").unwrap();
        let solution = ExactSolver::new(walker).solve(&door_only).unwrap();
        assert_eq!(letters(walker, &solution), "F".repeat(14));
    }

    #[test]
    fn exact_mu_agrees_with_monte_carlo_rollouts() {
        let building = Building::embedded_default().unwrap();
        let mut rng = SplitMix64::new(11);
        for (_, mdp) in building.robots() {
            let solution = ExactSolver::new(mdp)
                .solve(&weights(&[-0.1, -0.3, -0.6]))
                .unwrap();
            let estimate = rollout_feature_expectations(
                &mut Sampled(mdp),
                &solution.policy,
                4000,
                1e-9,
                &mut rng,
            );
            for i in 0..3 {
                let gap = (estimate.mean[i] - solution.mu.as_slice()[i]).abs();
                assert!(
                    gap <= 4.0 * estimate.standard_error[i] + 1e-9,
                    "feature {i}: {gap} vs se {}",
                    estimate.standard_error[i]
                );
            }
        }
    }

    #[test]
    fn sparse_and_dense_linear_solves_agree() {
        let building = Building::embedded_default().unwrap();
        let mdp = building.robot("puller").unwrap();
        let w = weights(&[-0.1, -0.15, -0.75]);
        let dense = ExactSolver::new(mdp).solve(&w).unwrap();
        let sparse_settings = SolverSettings {
            dense_limit: 0,
            ..SolverSettings::default()
        };
        let sparse = ExactSolver::with_settings(mdp, sparse_settings)
            .solve(&w)
            .unwrap();
        assert_eq!(dense.policy, sparse.policy);
        for (a, b) in dense.mu.as_slice().iter().zip(sparse.mu.as_slice()) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
    }

    #[test]
    fn warm_start_gives_the_same_answer_and_rejects_wrong_lengths() {
        let building = Building::embedded_default().unwrap();
        let mdp = building.robot("crawler").unwrap();
        let mut solver = ExactSolver::new(mdp);
        let first = solver.solve(&weights(&[-0.1, -0.15, -0.75])).unwrap();
        let second = solver.solve(&weights(&[-0.1, -0.3, -0.6])).unwrap();
        assert!(second.stats.warm_started);
        let cold = ExactSolver::new(mdp)
            .solve(&weights(&[-0.1, -0.3, -0.6]))
            .unwrap();
        assert_eq!(second.policy, cold.policy);
        assert_ne!(first.policy, second.policy);
        assert!(matches!(
            solver.solve(&weights(&[1.0])),
            Err(Error::WeightsLength {
                expected: 3,
                actual: 1
            })
        ));
    }

    /// A random MDP: `n` states, 3 actions, 1 to 5 random successors per action, 3 features.
    fn random_mdp(n: usize, gamma: f64, rng: &mut SplitMix64) -> Mdp {
        let names =
            |prefix: &str, count: usize| (0..count).map(|i| format!("{prefix}{i}")).collect();
        let mut builder = crate::MdpBuilder::new(
            "<random>",
            gamma,
            names("s", n),
            names("a", 3),
            names("f", 3),
        );
        for _ in 0..n * 3 {
            let count = 1 + rng.below(5);
            let raw: Vec<(usize, f64)> = (0..count)
                .map(|_| (rng.below(n), 0.05 + rng.next_f64()))
                .collect();
            let total: f64 = raw.iter().map(|(_, p)| p).sum();
            let mut successors: Vec<(usize, f64)> = Vec::new();
            for (t, p) in raw {
                match successors.iter_mut().find(|(s, _)| *s == t) {
                    Some(entry) => entry.1 += p / total,
                    None => successors.push((t, p / total)),
                }
            }
            let phi: Vec<f64> = (0..3).map(|_| rng.next_f64()).collect();
            builder.push_row(&successors, &phi);
        }
        builder.build(vec![1.0 / n as f64; n]).unwrap()
    }

    /// The sparse path (inexact rounds, then exact BiCGSTAB evaluations) finds the policy and
    /// mu that dense LU policy iteration finds, cold and warm, on random models.
    #[test]
    fn the_sparse_solver_equals_dense_policy_iteration_on_random_models() {
        let mut rng = SplitMix64::new(0x5eed_50e7);
        for trial in 0..12 {
            let gamma = [0.9, 0.95, 0.99][trial % 3];
            let mdp = random_mdp(100 + rng.below(200), gamma, &mut rng);
            let dense_settings = SolverSettings {
                dense_limit: usize::MAX,
                ..SolverSettings::default()
            };
            let mut sparse = ExactSolver::new(&mdp);
            for _ in 0..3 {
                let w = weights(&[
                    rng.next_f64() - 0.5,
                    rng.next_f64() - 0.5,
                    rng.next_f64() - 0.5,
                ]);
                let ours = sparse.solve(&w).unwrap();
                let dense = ExactSolver::with_settings(&mdp, dense_settings.clone())
                    .solve(&w)
                    .unwrap();
                assert_eq!(ours.policy, dense.policy, "trial {trial}, gamma {gamma}");
                for (a, b) in ours.mu.as_slice().iter().zip(dense.mu.as_slice()) {
                    assert!(
                        (a - b).abs() <= 1e-9 * b.abs().max(1.0),
                        "trial {trial}: {a} vs {b}"
                    );
                }
            }
        }
    }
}
