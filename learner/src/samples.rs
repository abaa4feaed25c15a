//! The vertex-free learner, for many features (k up to 16 and more), where enumerating the
//! vertices of the consistent set W is hopeless: every step works from linear programs and
//! from samples of W.
//!
//! Each round takes W's Chebyshev centre c (an LP) and its preferred optimal policy pi_c (the
//! current policy), draws samples of W by hit-and-run from c, and solves for their policies
//! (the candidates). The strategy picks the question:
//! - `active`: the pair (among pi_c and the candidates) whose separating hyperplane passes
//!   nearest W's Chebyshev centre, of those that split the samples: either answer removes
//!   about half of W; when none splits them, pi_c against its strongest rival.
//! - `volume-removal`: the literature's sampling baseline: the pair of sampled policies whose
//!   answer, in the worse case, removes most samples (Sadigh et al. 2017).
//! - `random`: two random distinct sampled policies.
//! - `split`: the pair of sampled policies whose worse answer leaves the fewest policies
//!   optimal at some sample ([`crate::split`] with the samples as the only witnesses).
//!
//! Stop (the same for every strategy): no candidate can beat pi_c anywhere in W by more than
//! the tolerance, and then, when the solver gives pi_c's advantage features (in process, or
//! the simulator's `advantages` service across processes), the exact certificate of Theorem
//! 1's condition: pi_c is optimal for every w in W iff no advantage <w, g(s, a)> is positive
//! on W, one LP per state and other action; a point of W where one is positive yields the
//! rival to ask about next. Ports that cannot give advantage features (a simulator behind a
//! bridge) get a *sampled* stop instead, after looking harder (more samples, vertices of W by
//! LP): a policy no sample found could still beat pi_c in a sliver of W.

use crate::constraint::{Constraint, Relation};
use crate::contradiction;
use crate::lp::{self, LpOutcome};
use crate::ports::{Evaluator, PolicySolution, RlSolver};
use crate::problem::{Problem, Query};
use crate::report::{Budget, IterationRecord, LearnerReport, Outcome, Snapshot};
use crate::settings::{Backend, LearnerSettings};
use crate::sign::Signs;
use crate::split::Pool;
use crate::strategy::Strategy;
use crate::{Error, Step};
use irle_common::{SplitMix64, Weights, dot};

/// Maps a point of u space to weights.
type ToWeights = dyn Fn(&[f64]) -> Result<Weights, irle_common::Error>;

/// The vertex-free learner's state: the answers' constraints on u, and what it has asked.
pub(crate) struct SampleLearner<S, E> {
    solver: S,
    evaluator: E,
    settings: LearnerSettings,
    /// Which way each feature counts, and the map from u to w.
    signs: Signs,
    /// The number of features.
    k: usize,
    /// The number of coordinates of u.
    dimension: usize,
    rng: SplitMix64,
    /// The simplex, the prior answers, then this run's answers (u space).
    constraints: Vec<Constraint>,
    queries: Vec<Query>,
    history: Vec<IterationRecord>,
    /// W's Chebyshev centre in the last round: the current estimate (u space).
    centre: Vec<f64>,
    rounds: u32,
    outcome: Option<Outcome>,
}

impl<S: RlSolver, E: Evaluator> SampleLearner<S, E> {
    /// A learner of `problem` asking as `settings` say (the strategy runs without vertices).
    pub(crate) fn new(
        problem: Problem,
        signs: Signs,
        settings: &LearnerSettings,
        solver: S,
        evaluator: E,
    ) -> Self {
        let (k, dimension) = (problem.n_features, signs.dimension());
        let mut constraints = Constraint::simplex(dimension);
        constraints.extend(problem.prior);
        Self {
            solver,
            evaluator,
            settings: settings.clone(),
            signs,
            k,
            dimension,
            rng: SplitMix64::new(settings.seed.unwrap_or(crate::settings::SAMPLES_SEED)),
            constraints,
            queries: Vec::new(),
            history: Vec::new(),
            centre: vec![1.0 / dimension as f64; dimension],
            rounds: 0,
            outcome: None,
        }
    }

    /// The evaluator port.
    pub(crate) fn evaluator(&self) -> &E {
        &self.evaluator
    }

    /// Ends the run with `outcome`.
    fn finish(&mut self, outcome: Outcome) -> Step {
        self.outcome = Some(outcome.clone());
        Step::Done(outcome)
    }

    /// One round: the centre, its policy and the samples' policies, the stop test, and
    /// (unless it stops) one question.
    pub(crate) fn step(&mut self) -> Result<Step, Error> {
        if let Some(outcome) = &self.outcome {
            return Ok(Step::Done(outcome.clone()));
        }
        self.rounds += 1;
        let m = self.dimension;
        let centre = match lp::chebyshev_center(m, &self.constraints) {
            LpOutcome::Optimal { point, .. } => point[..m].to_vec(),
            _ => {
                let (constraints, queries) = (&self.constraints, &self.queries);
                let found = contradiction::find(m, m + 1, constraints, queries, &self.signs);
                return Ok(self.finish(Outcome::Inconsistent(found)));
            }
        };
        self.centre.clone_from(&centre);
        let signs = self.signs.clone();
        let to_w = move |u: &[f64]| Weights::new(signs.solving_weights(u));
        let (round, gains, certified) = self.look(&centre, &to_w)?;
        let tolerance = self.settings.certificate_tolerance * round.scale(0);
        let best_gain = gains.iter().copied().fold(0.0f64, f64::max);
        self.history.push(IterationRecord {
            questions: self.queries.len(),
            regret_bound: if certified { 0.0 } else { best_gain },
            current_mu: round.policies[0].mu.as_slice().to_vec(),
            vertices: Vec::new(),
        });
        if certified {
            return Ok(self.finish(Outcome::Certified));
        }
        if best_gain <= tolerance {
            return Ok(self.finish(Outcome::SampledStop));
        }
        if self.queries.len() >= self.settings.max_questions {
            let budget = Budget::Questions(self.settings.max_questions);
            return Ok(self.finish(Outcome::GaveUp(budget)));
        }
        // The candidate with most to gain: the question of last resort.
        let strongest = 1
            + (0..gains.len())
                .max_by(|a, b| gains[*a].total_cmp(&gains[*b]).then(b.cmp(a)))
                .unwrap_or(0);
        let strategy = self.settings.strategy;
        let (first, second) =
            round.choose(strategy, strongest, &centre, &self.signs, &mut self.rng);
        self.ask(&round.policies[first], &round.policies[second])?;
        Ok(Step::Continue)
    }

    /// The round at `centre`: the current policy (index 0) and the samples' policies, the
    /// most each could gain over it in W, and whether the exact certificate holds.
    fn look(&mut self, centre: &[f64], to_w: &ToWeights) -> Result<(Round, Vec<f64>, bool), Error> {
        let (signs, constraints) = (&self.signs, &self.constraints);
        let mut round = Round::new(self.k);
        round.add(
            self.solver.solve(&to_w(centre)?).map_err(Error::Solver)?,
            None,
        )?;
        let points = hit_and_run(
            constraints,
            centre,
            self.settings.samples,
            self.settings.thinning,
            &mut self.rng,
        );
        round.solve(&mut self.solver, to_w, points)?;
        let tolerance = self.settings.certificate_tolerance * round.scale(0);
        let mut gains = round.gains(constraints, signs, 1);
        let mut certified = false;
        if gains.iter().all(|g| *g <= tolerance) {
            let check = certificate(
                &mut self.solver,
                to_w,
                centre,
                &mut round,
                &mut gains,
                constraints,
                (signs, tolerance),
            )?;
            match check {
                Some(Certificate::Optimal) => certified = true,
                // The witness's rival is in the round, its gain in `gains`.
                Some(Certificate::Witness(_)) => {}
                None => {
                    let known = round.policies.len();
                    let points = look_harder(constraints, centre, &self.settings, &mut self.rng);
                    round.solve(&mut self.solver, to_w, points)?;
                    gains.extend(round.gains(constraints, signs, known));
                }
            }
        }
        Ok((round, gains, certified))
    }

    /// Asks the evaluator about `first` against `second` and enters the answer.
    fn ask(&mut self, first: &PolicySolution, second: &PolicySolution) -> Result<(), Error> {
        self.evaluator.set_progress(irle_common::wire::AskProgress {
            answered: self.queries.len() as u32,
            at_most: None,
        });
        let verdict = self
            .evaluator
            .compare(first, second)
            .map_err(Error::Evaluator)?;
        let (first_mu, second_mu) = (first.mu.as_slice(), second.mu.as_slice());
        self.constraints
            .extend(self.signs.verdict_constraint(first_mu, second_mu, verdict));
        self.queries.push(Query {
            iteration: self.rounds,
            first_weights: Vec::new(),
            second_weights: Vec::new(),
            first_mu: first_mu.to_vec(),
            second_mu: second_mu.to_vec(),
            verdict: verdict.code(),
        });
        Ok(())
    }

    /// The current estimate, in w space.
    fn weights(&self) -> Result<Weights, Error> {
        Ok(Weights::new(self.signs.reported_weights(&self.centre))?)
    }

    /// The report of the run so far.
    pub(crate) fn report(&self) -> Result<LearnerReport, Error> {
        Ok(LearnerReport {
            outcome: self.outcome.clone(),
            backend: Backend::Samples,
            weights: self.weights()?,
            vertices: Vec::new(),
            queries: self.queries.clone(),
            iterations: self.rounds,
            pair_visits: self.queries.len(),
            identical_pairs: 0,
            implied_skips: 0,
            history: self.history.clone(),
            overruled: 0,
            constraints: self.constraints.clone(),
            askings: self.queries.len(),
            outvoted: 0,
        })
    }

    /// Where the run is.
    pub(crate) fn snapshot(&self) -> Result<Snapshot, Error> {
        Ok(Snapshot {
            iteration: self.rounds,
            vertices: 0,
            questions: self.queries.len(),
            pair_visits: 0,
            weights: self.weights()?,
        })
    }
}

/// Whether a policy is optimal for every weight vector of W.
#[derive(Debug, Clone, PartialEq)]
pub enum Certificate {
    /// No advantage is positive anywhere in W: the policy is optimal for every w in W.
    Optimal,
    /// A point of W (in the learner's u coordinates) where the policy is not optimal.
    Witness(Vec<f64>),
}

/// Checks the `advantages` (in w coordinates, as `OptimalityCheck` has them) over the closure
/// of W: first at `points` of W, then by one LP each; `None` if an LP fails.
pub fn certify(
    advantages: &[Vec<f64>],
    constraints: &[Constraint],
    points: &[Vec<f64>],
    signs: &Signs,
    tolerance: f64,
) -> Option<Certificate> {
    let directions: Vec<Vec<f64>> = advantages.iter().map(|g| signs.values(g)).collect();
    // The largest value of each advantage at the points; the LPs then go from the advantages
    // nearest to positive there, where a witness is likeliest, so a refuted policy costs few.
    let mut nearest: Vec<(f64, usize)> = Vec::with_capacity(directions.len());
    for (i, direction) in directions.iter().enumerate() {
        let mut best = f64::NEG_INFINITY;
        for point in points {
            let value = dot(direction, point);
            if value > tolerance {
                return Some(Certificate::Witness(point.clone()));
            }
            best = best.max(value);
        }
        nearest.push((best, i));
    }
    nearest.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    for direction in nearest.iter().map(|(_, i)| &directions[*i]) {
        match lp::range(direction, constraints).1 {
            LpOutcome::Optimal { value, point } if value > tolerance => {
                return Some(Certificate::Witness(point[..direction.len()].to_vec()));
            }
            LpOutcome::Optimal { .. } => {}
            _ => return None,
        }
    }
    Some(Certificate::Optimal)
}

/// The exact certificate of the round's current policy, if the solver can give one for it. A
/// witness's policy joins the round (its gain joins `gains`); a witness whose policy gains no
/// more than the tolerance anywhere in W is a near-tie, so the advantages it shows positive are
/// set aside and the check goes on: the certificate holds to the tolerance of the gains.
fn certificate<S: RlSolver>(
    solver: &mut S,
    to_w: &ToWeights,
    centre: &[f64],
    round: &mut Round,
    gains: &mut Vec<f64>,
    constraints: &[Constraint],
    (signs, tolerance): (&Signs, f64),
) -> Result<Option<Certificate>, Error> {
    let check = solver
        .optimality_check(&to_w(centre)?)
        .map_err(Error::Solver)?;
    let Some(check) = check.filter(|check| round.index_of(&check.solution) == Some(0)) else {
        return Ok(None);
    };
    let mut open = check.advantages;
    loop {
        let point = match certify(&open, constraints, &round.points, signs, tolerance) {
            Some(Certificate::Witness(point)) => point,
            decided => return Ok(decided),
        };
        let known = round.policies.len();
        round.solve(solver, to_w, vec![point.clone()])?;
        let new = round.gains(constraints, signs, known);
        let gainful = new.iter().any(|g| *g > tolerance);
        gains.extend(new);
        if gainful {
            return Ok(Some(Certificate::Witness(point)));
        }
        open.retain(|g| dot(&signs.values(g), &point) <= tolerance);
    }
}

/// Without a certificate, points where a rival is likeliest before a sampled stop: 4x the
/// samples, and vertices of W (LPs in random directions), where regret is largest.
fn look_harder(
    constraints: &[Constraint],
    centre: &[f64],
    settings: &LearnerSettings,
    rng: &mut SplitMix64,
) -> Vec<Vec<f64>> {
    let k = centre.len();
    let samples = settings.samples * 4;
    let mut points = hit_and_run(constraints, centre, samples, settings.thinning, rng);
    for _ in 0..2 * k {
        let direction: Vec<f64> = (0..k).map(|_| gaussian(rng)).collect();
        if let LpOutcome::Optimal { point, .. } = lp::range(&direction, constraints).1 {
            points.push(point[..k].to_vec());
        }
    }
    points
}

/// The distinct policies of one round (the current policy first) and the samples of W with
/// the policy each is optimal at.
struct Round {
    k: usize,
    policies: Vec<PolicySolution>,
    points: Vec<Vec<f64>>,
    labels: Vec<usize>,
}

impl Round {
    fn new(k: usize) -> Self {
        Self {
            k,
            policies: Vec::new(),
            points: Vec::new(),
            labels: Vec::new(),
        }
    }

    /// The index of the policy with `policy`'s feature expectations, if the round has it.
    fn index_of(&self, policy: &PolicySolution) -> Option<usize> {
        let scale = policy
            .mu
            .as_slice()
            .iter()
            .fold(1.0f64, |m, v| m.max(v.abs()));
        self.policies.iter().position(|known| {
            known
                .mu
                .as_slice()
                .iter()
                .zip(policy.mu.as_slice())
                .all(|(x, y)| (x - y).abs() <= 1e-12 * scale)
        })
    }

    /// Adds `policy` (optimal at `point`, if given) unless the round has it.
    fn add(&mut self, policy: PolicySolution, point: Option<Vec<f64>>) -> Result<(), Error> {
        check_dimension(&policy, self.k)?;
        let index = self.index_of(&policy).unwrap_or_else(|| {
            self.policies.push(policy);
            self.policies.len() - 1
        });
        if let Some(point) = point {
            self.points.push(point);
            self.labels.push(index);
        }
        Ok(())
    }

    /// Solves at `points` (in u coordinates) and adds what they are optimal at.
    fn solve<S: RlSolver>(
        &mut self,
        solver: &mut S,
        to_w: &ToWeights,
        points: Vec<Vec<f64>>,
    ) -> Result<(), Error> {
        let weights: Vec<Weights> = points.iter().map(|p| to_w(p)).collect::<Result<_, _>>()?;
        let solved = solver.solve_many(&weights).map_err(Error::Solver)?;
        for (solution, point) in solved.into_iter().zip(points) {
            self.add(solution, Some(point))?;
        }
        Ok(())
    }

    /// max(1, |mu|) of policy `i`: the scale of its tolerances.
    fn scale(&self, i: usize) -> f64 {
        self.policies[i]
            .mu
            .as_slice()
            .iter()
            .fold(1.0f64, |m, v| m.max(v.abs()))
    }

    /// The most each policy from index `from` on could gain over the current policy somewhere
    /// in W (an LP each).
    fn gains(&self, constraints: &[Constraint], signs: &Signs, from: usize) -> Vec<f64> {
        let current = self.policies[0].mu.as_slice();
        self.policies[from.max(1)..]
            .iter()
            .map(|policy| {
                let direction = signs.difference(policy.mu.as_slice(), current);
                match lp::range(&direction, constraints).1 {
                    LpOutcome::Optimal { value, .. } => value,
                    _ => 0.0,
                }
            })
            .collect()
    }

    /// The next question by `rule`, as two policy indices; `strongest` is asked against the
    /// current policy when no pair splits the samples.
    fn choose(
        &self,
        rule: Strategy,
        strongest: usize,
        centre: &[f64],
        signs: &Signs,
        rng: &mut SplitMix64,
    ) -> (usize, usize) {
        if rule == Strategy::Random {
            let n = self.policies.len();
            let i = rng.below(n);
            let j = (i + 1 + rng.below(n - 1)) % n;
            return (i, j);
        }
        if rule == Strategy::Split {
            return self.split(centre, signs).unwrap_or((0, strongest));
        }
        // Pairs among the current policy and up to 12 other policies (the most sampled), with
        // the smaller share of samples on either side of their hyperplane and its distance
        // from the centre.
        let mut counts = vec![0usize; self.policies.len()];
        self.labels.iter().for_each(|l| counts[*l] += 1);
        let mut pool: Vec<usize> = (1..self.policies.len()).collect();
        pool.sort_by(|a, b| counts[*b].cmp(&counts[*a]).then(a.cmp(b)));
        pool.truncate(12);
        pool.insert(0, 0);
        let mut splitting = Vec::new();
        for (a, i) in pool.iter().enumerate() {
            for j in &pool[a + 1..] {
                let d = signs.difference(
                    self.policies[*i].mu.as_slice(),
                    self.policies[*j].mu.as_slice(),
                );
                let ahead = self.points.iter().filter(|p| dot(&d, p) > 0.0).count();
                if ahead == 0 || ahead == self.points.len() {
                    continue;
                }
                let share = ahead as f64 / self.points.len() as f64;
                let distance = dot(&d, centre).abs() / dot(&d, &d).sqrt().max(1e-300);
                splitting.push((*i, *j, share.min(1.0 - share), distance));
            }
        }
        let chosen = match rule {
            // The hyperplane nearest W's centre: an answer either way removes about half of W.
            Strategy::Active => splitting.iter().min_by(|a, b| a.3.total_cmp(&b.3)),
            // The pair whose worse answer removes most samples.
            _ => splitting.iter().max_by(|a, b| a.2.total_cmp(&b.2)),
        };
        chosen.map_or((0, strongest), |(i, j, _, _)| (*i, *j))
    }
}

impl Round {
    /// The split rule over the round's policies, the samples as witnesses.
    fn split(&self, centre: &[f64], signs: &Signs) -> Option<(usize, usize)> {
        let values: Vec<Vec<f64>> = self
            .policies
            .iter()
            .map(|p| signs.values(p.mu.as_slice()))
            .collect();
        // The centre is a point of W too, with the current policy (index 0) optimal there.
        let witnesses: Vec<(Vec<f64>, usize)> = self
            .points
            .iter()
            .cloned()
            .zip(self.labels.iter().copied())
            .chain(std::iter::once((centre.to_vec(), 0)))
            .collect();
        let pool = Pool {
            values: &values,
            witnesses: &witnesses,
            constraints: &[],
            span: &self.points,
            centre,
            exact: false,
            by_information: false,
        };
        let all: Vec<usize> = (0..values.len()).collect();
        pool.choose(&pool.live(&all)).map(|s| (s.first, s.second))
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

/// `samples` points of the closure of W by hit-and-run from the interior point `start`,
/// moving only within the equalities' subspace.
fn hit_and_run(
    constraints: &[Constraint],
    start: &[f64],
    samples: usize,
    thinning: usize,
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
    let mut points = Vec::with_capacity(samples);
    for _ in 0..samples * thinning {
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
        .filter(|(i, _)| (i + 1) % thinning.max(1) == 0)
        .map(|(_, p)| p)
        .collect()
}
