//! The model-free RL-solver, for users whose simulator is a black box: tabular Q-learning from
//! sampled transitions, and feature expectations estimated from seeded Monte-Carlo rollouts.
//!
//! A black box is anything that implements [`Environment`]; an [`Mdp`] is one, by sampling its
//! own transitions, so the model-free and the exact solver can be compared on the same model.

use crate::mdp::Mdp;
use irle_common::{Policy, SplitMix64, Weights, dot};

/// A simulator that can only be sampled: start an episode, take an action, observe.
pub trait Environment {
    /// The number of states.
    fn n_states(&self) -> usize;
    /// The number of actions, in preferred order.
    fn n_actions(&self) -> usize;
    /// The number of features.
    fn n_features(&self) -> usize;
    /// The discount factor.
    fn gamma(&self) -> f64;
    /// Draws a start state from the initial distribution.
    fn reset(&mut self, rng: &mut SplitMix64) -> usize;
    /// Takes `action` in `state`: the next state, with phi(state, action) written to `features`.
    fn step(
        &mut self,
        state: usize,
        action: usize,
        rng: &mut SplitMix64,
        features: &mut [f64],
    ) -> usize;
}

/// An [`Mdp`] seen as a black box that is only sampled.
#[derive(Debug, Clone, Copy)]
pub struct Sampled<'m>(pub &'m Mdp);

impl Environment for Sampled<'_> {
    fn n_states(&self) -> usize {
        self.0.n_states()
    }
    fn n_actions(&self) -> usize {
        self.0.n_actions()
    }
    fn n_features(&self) -> usize {
        self.0.n_features()
    }
    fn gamma(&self) -> f64 {
        self.0.gamma()
    }
    fn reset(&mut self, rng: &mut SplitMix64) -> usize {
        rng.pick(self.0.initial())
    }
    fn step(
        &mut self,
        state: usize,
        action: usize,
        rng: &mut SplitMix64,
        features: &mut [f64],
    ) -> usize {
        features.copy_from_slice(self.0.features(state, action));
        let (next, probabilities) = self.0.successors(state, action);
        next[rng.pick(probabilities)] as usize
    }
}

/// Knobs of Q-learning and of the rollouts that estimate mu.
#[derive(Debug, Clone)]
pub struct QLearningSettings {
    /// The seed of every random draw; equal seeds give equal results.
    pub seed: u64,
    /// Learning episodes, each started by `reset`.
    pub episodes: usize,
    /// Steps per learning episode.
    pub episode_length: usize,
    /// Probability of a uniformly random action while learning.
    pub exploration: f64,
    /// The learning rate of the n-th update of (s, a) is max(min_rate, n^-rate_decay).
    pub rate_decay: f64,
    /// The floor of the learning rate.
    pub min_rate: f64,
    /// Actions whose Q is within this fraction of max(1, max |Q|) of the best are tied.
    pub tie_tolerance: f64,
    /// Rollouts used to estimate mu.
    pub rollouts: usize,
    /// Rollouts stop once gamma^t falls below this.
    pub horizon_discount: f64,
}

impl Default for QLearningSettings {
    fn default() -> Self {
        Self {
            seed: 1,
            episodes: 20_000,
            episode_length: 200,
            exploration: 0.3,
            rate_decay: 0.6,
            min_rate: 0.0,
            tie_tolerance: 1e-6,
            rollouts: 4_000,
            horizon_discount: 1e-9,
        }
    }
}

/// A Monte-Carlo estimate of feature expectations.
#[derive(Debug, Clone)]
pub struct MuEstimate {
    /// The sample mean of the discounted feature sums.
    pub mean: Vec<f64>,
    /// The standard error of each component of the mean.
    pub standard_error: Vec<f64>,
}

/// The model-free solver's answer.
#[derive(Debug, Clone)]
pub struct QLearningSolution {
    /// The greedy policy, ties broken by the preferred action order.
    pub policy: Policy,
    /// The estimated feature expectations of that policy.
    pub mu: MuEstimate,
    /// The learned Q table, row-major by (state, action).
    pub q: Vec<f64>,
}

/// Learns the preferred greedy policy for `weights` by Q-learning, then estimates its mu.
pub fn solve(
    env: &mut impl Environment,
    weights: &Weights,
    settings: &QLearningSettings,
) -> QLearningSolution {
    let (n, m, k, gamma) = (
        env.n_states(),
        env.n_actions(),
        env.n_features(),
        env.gamma(),
    );
    let mut rng = SplitMix64::new(settings.seed);
    let mut q = vec![0.0; n * m];
    let mut visits = vec![0u32; n * m];
    let mut phi = vec![0.0; k];
    for _ in 0..settings.episodes {
        let mut state = env.reset(&mut rng);
        for _ in 0..settings.episode_length {
            let action = if rng.next_f64() < settings.exploration {
                rng.below(m)
            } else {
                greedy(&q[state * m..(state + 1) * m], settings.tie_tolerance)
            };
            let next = env.step(state, action, &mut rng, &mut phi);
            let reward = dot(weights.as_slice(), &phi);
            let target = reward
                + gamma
                    * q[next * m..(next + 1) * m]
                        .iter()
                        .copied()
                        .fold(f64::NEG_INFINITY, f64::max);
            let row = state * m + action;
            visits[row] += 1;
            let rate = (visits[row] as f64)
                .powf(-settings.rate_decay)
                .max(settings.min_rate);
            q[row] += rate * (target - q[row]);
            state = next;
        }
    }
    let scale = q.iter().fold(1.0f64, |acc, v| acc.max(v.abs()));
    let policy: Vec<u32> = (0..n)
        .map(|s| greedy(&q[s * m..(s + 1) * m], settings.tie_tolerance * scale) as u32)
        .collect();
    let policy = Policy(policy);
    let mu = rollout_feature_expectations(
        env,
        &policy,
        settings.rollouts,
        settings.horizon_discount,
        &mut rng,
    );
    QLearningSolution { policy, mu, q }
}

/// The first action (in preferred order) whose value is within `tolerance` of the best.
fn greedy(row: &[f64], tolerance: f64) -> usize {
    let best = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    row.iter().position(|v| *v >= best - tolerance).unwrap_or(0)
}

/// Estimates mu(policy) from `rollouts` episodes, each cut once gamma^t < `horizon_discount`.
pub fn rollout_feature_expectations(
    env: &mut impl Environment,
    policy: &Policy,
    rollouts: usize,
    horizon_discount: f64,
    rng: &mut SplitMix64,
) -> MuEstimate {
    let (k, gamma) = (env.n_features(), env.gamma());
    let mut sum = vec![0.0; k];
    let mut sum_squares = vec![0.0; k];
    let mut phi = vec![0.0; k];
    let mut episode = vec![0.0; k];
    for _ in 0..rollouts {
        episode.iter_mut().for_each(|v| *v = 0.0);
        let mut state = env.reset(rng);
        let mut discount = 1.0;
        while discount >= horizon_discount {
            state = {
                let next = env.step(state, policy.action(state), rng, &mut phi);
                for (total, value) in episode.iter_mut().zip(&phi) {
                    *total += discount * value;
                }
                next
            };
            discount *= gamma;
        }
        for i in 0..k {
            sum[i] += episode[i];
            sum_squares[i] += episode[i] * episode[i];
        }
    }
    let count = rollouts.max(1) as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / count).collect();
    let standard_error = (0..k)
        .map(|i| {
            let variance = (sum_squares[i] / count - mean[i] * mean[i]).max(0.0) * count
                / (count - 1.0).max(1.0);
            (variance / count).sqrt()
        })
        .collect();
    MuEstimate {
        mean,
        standard_error,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::building::Building;
    use crate::solver::ExactSolver;

    /// Q-learning from samples finds the exact solver's policy on every robot of the default
    /// building, and its rollout estimate of mu is within 4 standard errors (plus 1e-6) of the
    /// exact mu.
    #[test]
    fn model_free_solver_agrees_with_the_exact_solver_on_the_building() {
        let building = Building::embedded_default().unwrap();
        for (robot, mdp) in building.robots() {
            for (objective, weights) in building.objectives() {
                let exact = ExactSolver::new(mdp).solve(weights).unwrap();
                let learned = solve(&mut Sampled(mdp), weights, &QLearningSettings::default());
                assert_eq!(learned.policy, exact.policy, "{robot} {objective}");
                for i in 0..mdp.n_features() {
                    let gap = (learned.mu.mean[i] - exact.mu.as_slice()[i]).abs();
                    assert!(
                        gap <= 4.0 * learned.mu.standard_error[i] + 1e-6,
                        "{robot} {objective} feature {i}: gap {gap}"
                    );
                }
            }
        }
    }

    #[test]
    fn equal_seeds_give_equal_results() {
        let building = Building::embedded_default().unwrap();
        let (_, mdp) = &building.robots()[1];
        let settings = QLearningSettings {
            episodes: 500,
            rollouts: 100,
            ..QLearningSettings::default()
        };
        let w = &building.objectives()[0].1;
        let a = solve(&mut Sampled(mdp), w, &settings);
        let b = solve(&mut Sampled(mdp), w, &settings);
        assert_eq!(a.q, b.q);
        assert_eq!(a.mu.mean, b.mu.mean);
    }
}
