//! Learning with many features (k up to 16 and more), where enumerating the vertices of the
//! consistent set W is hopeless: every step works from linear programs and from samples of W.
//!
//! Each round takes W's Chebyshev centre c (an LP) and its preferred optimal policy pi_c (the
//! current policy), draws samples of W by hit-and-run from c, and solves for their policies
//! (the candidates). Rules:
//! - `active`: the pair (among pi_c and the candidates) whose separating hyperplane passes
//!   nearest W's Chebyshev centre, of those that split the samples: either answer removes
//!   about half of W; when none splits them, pi_c against its strongest rival.
//! - `volume-removal`: the literature's sampling baseline: the pair of sampled policies whose
//!   answer, in the worse case, removes most samples (Sadigh et al. 2017).
//! - `random`: two random distinct sampled policies.
//!
//! Stop (the same for every rule): no candidate can beat pi_c anywhere in W by more than the
//! tolerance. This is a *sampled* stop, not the exact certificate of the vertex-based learner:
//! a policy no sample found could still beat pi_c in a sliver of W. Benchmarks therefore also
//! report the true regret against the hidden weights.

use crate::constraint::{Constraint, Relation};
use crate::lp::{self, LpOutcome};
use crate::ports::{Evaluator, PolicySolution, RlSolver};
use crate::{Error, WeightSign};
use irle_common::{SplitMix64, Weights, dot};

/// How the next question is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampledRule {
    /// The current policy against its strongest rival in W.
    Active,
    /// The pair whose worse answer removes most samples.
    VolumeRemoval,
    /// Two random sampled policies.
    Random,
}

impl SampledRule {
    /// The rule's name in output.
    pub fn name(self) -> &'static str {
        match self {
            SampledRule::Active => "active",
            SampledRule::VolumeRemoval => "volume-removal",
            SampledRule::Random => "random",
        }
    }
}

/// Settings of a sampled run.
#[derive(Debug, Clone)]
pub struct SampledSettings {
    /// The sign convention of the weights.
    pub sign: WeightSign,
    /// Samples of W per round.
    pub samples: usize,
    /// Hit-and-run steps between kept samples.
    pub thinning: usize,
    /// The seed of the samples (and of the random rule).
    pub seed: u64,
    /// Questions after which the run gives up.
    pub max_questions: usize,
    /// Regret below this (relative to max(1, |mu|)) counts as none.
    pub tolerance: f64,
}

impl Default for SampledSettings {
    fn default() -> Self {
        Self {
            sign: WeightSign::Negative,
            samples: 48,
            thinning: 8,
            seed: 1,
            max_questions: 400,
            tolerance: 1e-9,
        }
    }
}

/// The result of a sampled run.
#[derive(Debug, Clone)]
pub struct SampledReport {
    /// The learned weights: W's Chebyshev centre at the stop, in w space.
    pub weights: Weights,
    /// Questions asked.
    pub questions: usize,
    /// The current policy's mu at the start of each round, with the questions asked before it.
    pub history: Vec<(usize, Vec<f64>)>,
    /// Whether the sampled stop was reached (else `max_questions` ran out).
    pub stopped: bool,
}

/// Learns with `rule` from `k` features.
pub fn learn<S: RlSolver, E: Evaluator>(
    k: usize,
    mut solver: S,
    mut evaluator: E,
    rule: SampledRule,
    settings: &SampledSettings,
) -> Result<SampledReport, Error> {
    let (sign, factor) = (settings.sign, settings.sign.factor());
    let to_w = |u: &[f64]| Weights::new(u.iter().map(|x| factor * x).collect());
    let mut rng = SplitMix64::new(settings.seed);
    let mut constraints = Constraint::simplex(k);
    let mut history = Vec::new();
    let mut questions = 0;
    loop {
        let centre = match lp::chebyshev_center(k, &constraints) {
            LpOutcome::Optimal { point, .. } => point[..k].to_vec(),
            _ => {
                return Err(Error::Inconsistent(
                    "the answers leave no weights (a non-linear or noisy evaluator?)".into(),
                ));
            }
        };
        let current = solver.solve(&to_w(&centre)?).map_err(Error::Solver)?;
        check_dimension(&current, k)?;
        history.push((questions, current.mu.as_slice().to_vec()));
        let scale = current
            .mu
            .as_slice()
            .iter()
            .fold(1.0f64, |m, v| m.max(v.abs()));
        let same = |a: &PolicySolution, b: &PolicySolution| {
            a.mu.as_slice()
                .iter()
                .zip(b.mu.as_slice())
                .all(|(x, y)| (x - y).abs() <= 1e-12 * scale)
        };
        let mut candidates: Vec<(PolicySolution, Vec<f64>)> = Vec::new();
        let mut gains: Vec<f64> = Vec::new();
        let mut points = hit_and_run(&constraints, &centre, settings, &mut rng);
        let mut confirming = false;
        loop {
            let weights: Vec<Weights> = points.iter().map(|p| to_w(p)).collect::<Result<_, _>>()?;
            let solved = solver.solve_many(&weights).map_err(Error::Solver)?;
            for (solution, point) in solved.into_iter().zip(points) {
                check_dimension(&solution, k)?;
                if same(&solution, &current) || candidates.iter().any(|(c, _)| same(c, &solution)) {
                    continue;
                }
                // The most this candidate could gain over the current policy somewhere in W.
                let direction = sign.difference(solution.mu.as_slice(), current.mu.as_slice());
                gains.push(match lp::range(&direction, &constraints).1 {
                    LpOutcome::Optimal { value, .. } => value,
                    _ => 0.0,
                });
                candidates.push((solution, point));
            }
            let strongest = gains.iter().copied().fold(0.0f64, f64::max);
            if strongest > settings.tolerance * scale || confirming {
                break;
            }
            // Before stopping, look harder: more samples, and vertices of W (LPs in random
            // directions), where regret is largest.
            confirming = true;
            points = hit_and_run(
                &constraints,
                &centre,
                &SampledSettings {
                    samples: settings.samples * 4,
                    ..settings.clone()
                },
                &mut rng,
            );
            for _ in 0..2 * k {
                let direction: Vec<f64> = (0..k).map(|_| gaussian(&mut rng)).collect();
                if let LpOutcome::Optimal { point, .. } = lp::range(&direction, &constraints).1 {
                    points.push(point[..k].to_vec());
                }
            }
        }
        let best_gain = gains.iter().copied().fold(0.0f64, f64::max);
        if best_gain <= settings.tolerance * scale {
            return Ok(SampledReport {
                weights: to_w(&centre)?,
                questions,
                history,
                stopped: true,
            });
        }
        if questions >= settings.max_questions {
            return Ok(SampledReport {
                weights: to_w(&centre)?,
                questions,
                history,
                stopped: false,
            });
        }
        // Pairs among the current policy and up to 12 candidates, with the share of samples
        // on the first policy's side of their hyperplane.
        let mut pool: Vec<&PolicySolution> = vec![&current];
        pool.extend(candidates.iter().take(12).map(|(c, _)| c));
        let samples: Vec<&Vec<f64>> = candidates.iter().map(|(_, p)| p).collect();
        let normal = |a: &PolicySolution, b: &PolicySolution| {
            sign.difference(a.mu.as_slice(), b.mu.as_slice())
        };
        let mut splitting = Vec::new();
        for i in 0..pool.len() {
            for j in i + 1..pool.len() {
                let d = normal(pool[i], pool[j]);
                let ahead = samples.iter().filter(|p| dot(&d, p) > 0.0).count();
                let share = ahead as f64 / samples.len().max(1) as f64;
                let distance = dot(&d, &centre).abs() / dot(&d, &d).sqrt().max(1e-300);
                if share > 0.0 && share < 1.0 {
                    splitting.push((i, j, share, distance));
                }
            }
        }
        let strongest = (0..gains.len())
            .max_by(|a, b| gains[*a].total_cmp(&gains[*b]).then(b.cmp(a)))
            .unwrap_or(0);
        let fallback = (current.clone(), candidates[strongest].0.clone());
        let (first, second) = match rule {
            // The hyperplane nearest W's centre among those that split the samples: an answer
            // either way removes about half of W.
            SampledRule::Active => splitting
                .iter()
                .min_by(|a, b| a.3.total_cmp(&b.3))
                .map_or(fallback, |(i, j, _, _)| {
                    (pool[*i].clone(), pool[*j].clone())
                }),
            // The pair whose worse answer removes most samples.
            SampledRule::VolumeRemoval => splitting
                .iter()
                .max_by(|a, b| a.2.min(1.0 - a.2).total_cmp(&b.2.min(1.0 - b.2)))
                .map_or(fallback, |(i, j, _, _)| {
                    (pool[*i].clone(), pool[*j].clone())
                }),
            SampledRule::Random => {
                let mut pool: Vec<&PolicySolution> = vec![&current];
                pool.extend(candidates.iter().map(|(c, _)| c));
                let i = rng.below(pool.len());
                let mut j = rng.below(pool.len() - 1);
                if j >= i {
                    j += 1;
                }
                (pool[i].clone(), pool[j].clone())
            }
        };
        let verdict = evaluator
            .compare(&first, &second)
            .map_err(Error::Evaluator)?;
        questions += 1;
        constraints.extend(sign.verdict_constraint(
            first.mu.as_slice(),
            second.mu.as_slice(),
            verdict,
        ));
    }
}

/// A standard normal draw (Box-Muller).
fn gaussian(rng: &mut SplitMix64) -> f64 {
    let (a, b) = (rng.next_f64().max(1e-300), rng.next_f64());
    (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
}

fn check_dimension(solution: &PolicySolution, k: usize) -> Result<(), Error> {
    if solution.mu.len() != k {
        return Err(Error::Dimension {
            expected: k,
            actual: solution.mu.len(),
        });
    }
    Ok(())
}

/// `settings.samples` points of the closure of W by hit-and-run from the interior point `start`,
/// moving only within the equalities' subspace.
fn hit_and_run(
    constraints: &[Constraint],
    start: &[f64],
    settings: &SampledSettings,
    rng: &mut SplitMix64,
) -> Vec<Vec<f64>> {
    let k = start.len();
    // An orthonormal basis of the equalities' normals, to keep directions inside them.
    let mut basis: Vec<Vec<f64>> = Vec::new();
    for c in constraints.iter().filter(|c| c.relation == Relation::Equal) {
        let mut v = c.normal.clone();
        for q in &basis {
            let along = dot(&v, q);
            v.iter_mut().zip(q).for_each(|(x, y)| *x -= along * y);
        }
        let norm = dot(&v, &v).sqrt();
        if norm > 1e-9 {
            basis.push(v.iter().map(|x| x / norm).collect());
        }
    }
    let mut x = start.to_vec();
    let mut points = Vec::with_capacity(settings.samples);
    for _ in 0..settings.samples * settings.thinning {
        let mut d: Vec<f64> = (0..k).map(|_| gaussian(rng)).collect();
        for q in &basis {
            let along = dot(&d, q);
            d.iter_mut().zip(q).for_each(|(x, y)| *x -= along * y);
        }
        let norm = dot(&d, &d).sqrt();
        if norm < 1e-12 {
            break;
        }
        d.iter_mut().for_each(|v| *v /= norm);
        let (mut low, mut high) = (f64::NEG_INFINITY, f64::INFINITY);
        for c in constraints.iter().filter(|c| c.relation != Relation::Equal) {
            let (along, slack) = (dot(&c.normal, &d), c.slack(&x).max(0.0));
            if along > 1e-12 {
                low = low.max(-slack / along);
            } else if along < -1e-12 {
                high = high.min(slack / -along);
            }
        }
        if low.is_finite() && high.is_finite() && high > low {
            let t = low + (high - low) * rng.next_f64();
            x.iter_mut().zip(&d).for_each(|(x, d)| *x += t * d);
        }
        points.push(x.clone());
    }
    points
        .into_iter()
        .enumerate()
        .filter(|(i, _)| (i + 1) % settings.thinning.max(1) == 0)
        .map(|(_, p)| p)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::in_process::{LocalEvaluator, LocalSolver};
    use irle_evaluator::LinearEvaluator;
    use irle_simulator::ExactSolver;
    use irle_simulator::gridworld::gridworld;

    /// On small random MDPs with a hidden linear evaluator, every rule stops with a policy of
    /// zero true regret, and within the question budget.
    #[test]
    fn every_rule_stops_with_an_optimal_policy_on_small_random_mdps() {
        for seed in 0..4 {
            let k = 4;
            let mdp = gridworld(6, k, 0.9, 40 + seed).unwrap();
            let mut rng = SplitMix64::new(seed);
            let raw: Vec<f64> = (0..k).map(|_| rng.next_f64()).collect();
            let total: f64 = raw.iter().sum();
            let hidden = Weights::new(raw.iter().map(|w| w / total).collect()).unwrap();
            let best = ExactSolver::new(&mdp).solve(&hidden).unwrap().eval;
            for rule in [
                SampledRule::Active,
                SampledRule::VolumeRemoval,
                SampledRule::Random,
            ] {
                let settings = SampledSettings {
                    sign: WeightSign::Positive,
                    seed,
                    ..SampledSettings::default()
                };
                let report = learn(
                    k,
                    LocalSolver(ExactSolver::new(&mdp)),
                    LocalEvaluator(LinearEvaluator::new(hidden.clone())),
                    rule,
                    &settings,
                )
                .unwrap();
                assert!(report.stopped, "{rule:?} seed {seed}: no stop");
                let eval = ExactSolver::new(&mdp).solve(&report.weights).unwrap();
                let value = dot(hidden.as_slice(), eval.mu.as_slice());
                assert!(
                    best - value <= 1e-7 * best.abs().max(1.0),
                    "{rule:?} seed {seed}: regret {}",
                    best - value
                );
            }
        }
    }
}
