//! The vertex learner: the Incremental Feasibility Algorithm (Table I of the paper), with the
//! readings of `docs/reading-table-1.md`: work in u = -w for negative weights, closure
//! vertices, "not implied by G", one constraint per iteration, and every answer cached so no
//! pair is ever asked twice.
//!
//! ```text
//! H = {c0: sum(u) = 1}, G = {c_i: u_i >= 0}
//! repeat
//!     move the chosen c from H to G; P_W = LIS-solver(G); H = {}
//!     for each vertex pair (u', u'') chosen by the strategy:
//!         (pi', mu') = RL-solver(s u'), (pi'', mu'') = RL-solver(s u'')
//!         verdict = f_e(mu', mu'')                       (cached; identical mu are not asked)
//!         c = <s u, mu' - mu''> (> | = | <) 0            (by the verdict)
//!         if c is not implied by G: H = H + {c}
//! until H is empty
//! ```
//!
//! Every strategy but the paper's also stops on the regret certificate (the exact regret
//! bound over P_W's vertices). This module does not know how the RL-solver or the evaluator
//! are reached, nor whether their answers are durable: that is the ports' business.

use crate::Error;
use crate::Step;
use crate::constraint::Constraint;
use crate::contradiction::{self, Contradiction};
use crate::lp::{self, LpOutcome};
use crate::polytope::{Cut, Polytope, TIGHT_TOLERANCE};
use crate::ports::{Evaluator, PolicySolution, RlSolver};
use crate::problem::{Problem, Query};
use crate::report::{Budget, IterationRecord, LearnerReport, Outcome, Snapshot};
use crate::settings::{Backend, LearnerSettings};
use crate::sign::Signs;
use crate::split::{Pool, Split};
use crate::strategy::{Asking, Candidate, Chooser};
use irle_common::wire::AskProgress;
use irle_common::{FeatureExpectations, Verdict, Weights};
use std::collections::HashMap;

/// The vertex learner's state: the polytope, the pending constraints H, the answer cache and
/// the split rule's candidates.
pub(crate) struct VertexLearner<S, E> {
    solver: S,
    evaluator: E,
    chooser: Chooser,
    settings: LearnerSettings,
    /// Which way each feature counts, and the map from u to w.
    signs: Signs,
    /// The number of coordinates of u.
    dimension: usize,
    /// P_W and G; `None` until the first iteration moves c0 into G.
    polytope: Option<Polytope>,
    /// H: constraints not implied by G, in generation order.
    pending: Vec<Constraint>,
    /// RL-solver answers by vertex (bit pattern of u), so a vertex is solved once.
    solutions: HashMap<Vec<u64>, PolicySolution>,
    /// Evaluator answers by ordered (mu', mu'') bit patterns.
    answers: HashMap<PairKey, Verdict>,
    queries: Vec<Query>,
    pair_visits: usize,
    identical_pairs: usize,
    /// Questions not asked because W implied their answers.
    implied_skips: usize,
    /// How the run ended, once it has.
    outcome: Option<Outcome>,
    /// Where each iteration started.
    history: Vec<IterationRecord>,
    /// Constraints from answers given to other learners, entered in the first iteration.
    prior: Vec<Constraint>,
    /// Answers overruled in tolerant mode, never entered again.
    overruled: Vec<Constraint>,
    /// One point per distinct policy solved so far, in discovery order (`Split` candidates).
    found: Vec<Vec<f64>>,
    /// The feature expectations of each of `found`, which every new sample is matched against.
    found_mu: Vec<FeatureExpectations>,
    /// The index in `found` each policy id was last matched to: a sample of a policy seen
    /// before is then matched by one comparison, not a scan of `found_mu`.
    found_ids: HashMap<u64, usize>,
    /// Which of `found` are optimal nowhere in W any more (W only shrinks, cells too).
    dead: Vec<bool>,
    /// Interior points of W solved so far, with the index in `found` of their policy.
    witnesses: Vec<(Vec<f64>, usize)>,
    /// The last question the split rule chose.
    last_split: Option<Split>,
    iteration: u32,
}

/// This iteration's P_W, or the contradiction among the answers that ends the run.
enum Settled {
    Polytope(Polytope),
    Contradicted(Contradiction),
}

/// Up to this many candidates not known dead, LPs decide which are live; above, the samples.
const EXACT_POOL: usize = 48;

/// Samples of W the split rule keeps as witnesses (the newest).
const MAX_WITNESSES: usize = 480;

/// Witnesses drawn for each split question with unknown signs (W has more corners to tell).
const LIFTED_SAMPLES: usize = 1000;

/// Whether `point` lies in W (inside every inequality, on every equality).
fn inside(polytope: &Polytope, point: &[f64]) -> bool {
    within(polytope, point, |slack| slack > 0.0)
}

/// Whether `point` lies in the closure of W.
fn on_or_inside(polytope: &Polytope, point: &[f64]) -> bool {
    within(polytope, point, |slack| slack >= 0.0)
}

/// Whether `point` is on every equality of W and its slack in every inequality is `enough`.
fn within(polytope: &Polytope, point: &[f64], enough: impl Fn(f64) -> bool) -> bool {
    polytope.constraints().iter().all(|c| {
        let slack = c.slack(point);
        match c.is_equality() {
            true => slack.abs() <= TIGHT_TOLERANCE,
            false => enough(slack),
        }
    })
}

/// W's vertices followed by the vertex average.
fn with_average<'a>(points: &[&'a [f64]], average: &'a [f64]) -> Vec<&'a [f64]> {
    let mut all = points.to_vec();
    all.push(average);
    all
}

/// Above this many vertex pairs, one-at-a-time strategies look at a sample of them.
const MAX_CANDIDATE_PAIRS: usize = 2000;

/// LP values within this (times |d|) of 0 do not imply an answer.
const IMPLIED_MARGIN: f64 = 1e-7;

/// The exact keys of a question's two feature expectations.
type PairKey = (Vec<u64>, Vec<u64>);

/// The verdict `answers` holds on the pair `key`, asked either way round.
fn either_way(answers: &HashMap<PairKey, Verdict>, (a, b): &PairKey) -> Option<Verdict> {
    answers
        .get(&(a.clone(), b.clone()))
        .copied()
        .or_else(|| answers.get(&(b.clone(), a.clone())).map(|v| v.reversed()))
}

fn bits(values: &[f64]) -> Vec<u64> {
    values.iter().map(|v| v.to_bits()).collect()
}
impl<S: RlSolver, E: Evaluator> VertexLearner<S, E> {
    /// A learner of `problem`, whose signs are `signs`, asking as `settings` say.
    pub(crate) fn new(
        problem: Problem,
        signs: Signs,
        settings: &LearnerSettings,
        solver: S,
        evaluator: E,
    ) -> Self {
        Self {
            solver,
            evaluator,
            chooser: Chooser::new(settings.strategy, settings.seed),
            settings: settings.clone(),
            dimension: signs.dimension(),
            signs,
            polytope: None,
            pending: Vec::new(),
            solutions: HashMap::new(),
            answers: HashMap::new(),
            queries: Vec::new(),
            pair_visits: 0,
            identical_pairs: 0,
            implied_skips: 0,
            outcome: None,
            history: Vec::new(),
            prior: problem.prior,
            overruled: Vec::new(),
            found: Vec::new(),
            found_mu: Vec::new(),
            found_ids: HashMap::new(),
            dead: Vec::new(),
            witnesses: Vec::new(),
            last_split: None,
            iteration: 0,
        }
    }

    /// The current polytope P_W, after the first iteration.
    pub(crate) fn polytope(&self) -> Option<&Polytope> {
        self.polytope.as_ref()
    }

    /// The evaluator port.
    pub(crate) fn evaluator(&self) -> &E {
        &self.evaluator
    }

    /// The last question the split rule chose, with its bound on the questions to come.
    pub(crate) fn last_split(&self) -> Option<Split> {
        self.last_split
    }

    /// Maps a point of u space to weights.
    fn to_weights(&self, point: &[f64]) -> Result<Weights, Error> {
        Ok(Weights::new(self.signs.to_weights(point))?)
    }

    /// Ends the run with `outcome`.
    fn finish(&mut self, outcome: Outcome) -> Step {
        self.outcome = Some(outcome.clone());
        Step::Done(outcome)
    }

    /// One iteration of Table I.
    pub(crate) fn step(&mut self) -> Result<Step, Error> {
        if let Some(outcome) = &self.outcome {
            return Ok(Step::Done(outcome.clone()));
        }
        if self.iteration >= self.settings.max_iterations {
            let budget = Budget::Iterations(self.settings.max_iterations);
            return Ok(self.finish(Outcome::GaveUp(budget)));
        }
        self.iteration += 1;
        let _span = tracing::info_span!("iteration", iteration = self.iteration).entered();
        let settled = {
            let _lis = tracing::info_span!("lis_solve", iteration = self.iteration).entered();
            self.next_polytope()?
        };
        let polytope = match settled {
            Settled::Polytope(polytope) => polytope,
            Settled::Contradicted(contradiction) => {
                return Ok(self.finish(Outcome::Inconsistent(contradiction)));
            }
        };
        self.pending.clear();
        let points: Vec<&[f64]> = polytope
            .vertices()
            .iter()
            .map(|v| v.point.as_slice())
            .collect();
        let average = polytope.vertex_average();
        self.solve_iteration(&points, &average)?;
        let regret = self.regret_bound(&points, &average);
        self.history.push(IterationRecord {
            questions: self.queries.len(),
            regret_bound: regret,
            current_mu: self.solutions[&bits(&average)].mu.as_slice().to_vec(),
            vertices: points.iter().map(|p| p.to_vec()).collect(),
        });
        if self.chooser.strategy().certifies() && self.is_certified(regret, &average) {
            self.polytope = Some(polytope);
            return Ok(self.finish(Outcome::Certified));
        }
        // The current policy (optimal at the vertex average) is a candidate endpoint too.
        match self.chooser.strategy().asking() {
            Asking::AllPairs => self.ask_pairs(&points, &polytope)?,
            Asking::OneAtATime => self.ask_one(&with_average(&points, &average), &polytope)?,
            Asking::Split => self.ask_split(&with_average(&points, &average), &polytope)?,
        }
        self.polytope = Some(polytope);
        Ok(if self.pending.is_empty() {
            self.finish(Outcome::Converged)
        } else {
            Step::Continue
        })
    }

    /// This iteration's P_W: the simplex cut by the prior answers at first, then the last one
    /// cut by the first pending constraint; a contradiction is settled.
    fn next_polytope(&mut self) -> Result<Settled, Error> {
        let polytope = match self.polytope.take() {
            // The first iteration moves c0 into G, which makes P_W the simplex; answers shared
            // by other learners of the same evaluator are constraints too.
            None => {
                let mut simplex = Polytope::simplex(self.dimension);
                for constraint in std::mem::take(&mut self.prior) {
                    if !simplex.implies(&constraint)
                        && simplex.cut(constraint.clone())? == Cut::Emptied
                    {
                        let mut all = simplex.constraints().to_vec();
                        all.push(constraint);
                        return self.settle(all);
                    }
                }
                simplex
            }
            Some(polytope) if self.pending.is_empty() => polytope,
            Some(mut polytope) => {
                let constraint = self.pending.remove(0);
                if polytope.cut(constraint.clone())? == Cut::Emptied {
                    // The closure itself emptied: overrule answers, or name them.
                    let mut all = polytope.constraints().to_vec();
                    all.push(constraint);
                    return self.settle(all);
                }
                polytope
            }
        };
        if contradiction::consistent(self.dimension, polytope.constraints()) {
            Ok(Settled::Polytope(polytope))
        } else {
            self.settle(polytope.constraints().to_vec())
        }
    }

    /// Solves, as one batch, every point this iteration needs that is not solved yet: W's
    /// vertices and their average. A remote simulator sees one batch per iteration instead of
    /// one round trip each.
    fn solve_iteration(&mut self, points: &[&[f64]], average: &[f64]) -> Result<(), Error> {
        let mut needed: Vec<&[f64]> = Vec::new();
        for point in points.iter().copied().chain(std::iter::once(average)) {
            if !self.solutions.contains_key(&bits(point)) && !needed.contains(&point) {
                needed.push(point);
            }
        }
        self.solve_all(&needed)
    }

    /// Table I's questions: every vertex pair's verdict, as one batch; each new constraint
    /// pends.
    fn ask_pairs(&mut self, points: &[&[f64]], polytope: &Polytope) -> Result<(), Error> {
        let n = points.len();
        let pairs: Vec<(usize, usize)> = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .collect();
        self.pair_visits += pairs.len();
        let verdicts = self.verdicts(&pairs, points, polytope)?;
        for (&(i, j), verdict) in pairs.iter().zip(verdicts) {
            if let Some(verdict) = verdict {
                self.pend(points[i], points[j], verdict, polytope)?;
            }
        }
        Ok(())
    }

    /// One question, the strategy's pick among the candidate pairs of `points`.
    fn ask_one(&mut self, points: &[&[f64]], polytope: &Polytope) -> Result<(), Error> {
        let candidates = self.candidates(points, polytope);
        if candidates.is_empty() {
            return Ok(());
        }
        let chosen = self
            .chooser
            .pick(&candidates, polytope, &points[..points.len() - 1])
            .min(candidates.len() - 1);
        let (i, j) = (candidates[chosen].first, candidates[chosen].second);
        self.pair_visits += 1;
        if let Some(Some(verdict)) = self.verdicts(&[(i, j)], points, polytope)?.pop() {
            self.pend(points[i], points[j], verdict, polytope)?;
        }
        Ok(())
    }

    /// Points of W for the split rule's witnesses: with every sign known, combinations of
    /// W's vertices; with unknown signs, weights uniform over W's directions (W's vertices
    /// crowd toward 0 there), or combinations of its distinct vertices when W is too small
    /// a part of the sphere for rejection.
    fn split_samples(&mut self, points: &[&[f64]], polytope: &Polytope) -> Vec<Vec<f64>> {
        let vertices = &points[..points.len() - 1];
        if self.signs.all_known() {
            return self
                .chooser
                .split_samples(vertices, crate::strategy::SAMPLES);
        }
        let signs = &self.signs;
        self.chooser
            .sphere_samples(signs, LIFTED_SAMPLES, |p| on_or_inside(polytope, p))
            .unwrap_or_else(|| {
                let spread = signs.distinct(vertices);
                self.chooser.split_samples(&spread, LIFTED_SAMPLES)
            })
    }

    /// One question by the split rule among every policy found so far, at `points` (W's
    /// vertices and the current policy's point) and at the strategy's samples of W; the
    /// strategy's `pick` over the vertex pairs when no pair of candidates cuts W.
    fn ask_split(&mut self, points: &[&[f64]], polytope: &Polytope) -> Result<(), Error> {
        let samples = self.split_samples(points, polytope);
        let unsolved: Vec<&[f64]> = samples
            .iter()
            .map(Vec::as_slice)
            .filter(|p| !self.solutions.contains_key(&bits(p)))
            .collect();
        self.solve_all(&unsolved)?;
        for point in points.iter().copied() {
            self.discover(point);
        }
        // Earlier samples still inside W stay witnesses; the newest are kept when there are many.
        // With unknown signs, W holds 0 and many samples lie on its boundary.
        let lifted = !self.signs.all_known();
        self.witnesses.retain(|(p, _)| match lifted {
            true => on_or_inside(polytope, p),
            false => inside(polytope, p),
        });
        for point in samples {
            let label = self.discover(&point);
            self.witnesses.push((point, label));
        }
        let excess = self.witnesses.len().saturating_sub(MAX_WITNESSES);
        self.witnesses.drain(..excess);
        let values: Vec<Vec<f64>> = self
            .found_mu
            .iter()
            .map(|mu| self.signs.values(mu.as_slice()))
            .collect();
        let centre = match lp::chebyshev_center(self.dimension, polytope.constraints()) {
            LpOutcome::Optimal { point, .. } => point[..self.dimension].to_vec(),
            _ => polytope.vertex_average(),
        };
        let span: Vec<Vec<f64>> = polytope
            .vertices()
            .iter()
            .map(|v| v.point.clone())
            .collect();
        let pool = Pool {
            values: &values,
            witnesses: &self.witnesses,
            constraints: polytope.constraints(),
            span: &span,
            centre: &centre,
            exact: true,
            by_information: lifted,
        };
        let among: Vec<usize> = (0..self.found.len()).filter(|c| !self.dead[*c]).collect();
        // With many candidates (many features), the samples alone tell which are live.
        let pool = Pool {
            exact: among.len() <= EXACT_POOL,
            ..pool
        };
        let live = pool.live(&among);
        tracing::debug!(
            "split: {} found, {} among, {} live, exact {}",
            self.found.len(),
            among.len(),
            live.len(),
            pool.exact
        );
        let chosen = pool.choose(&live);
        if pool.exact {
            for c in among.into_iter().filter(|c| !live.contains(c)) {
                self.dead[c] = true;
            }
        }
        self.last_split = chosen;
        let Some(split) = chosen else {
            return self.ask_one(points, polytope);
        };
        let (first, second) = (
            self.found[split.first].clone(),
            self.found[split.second].clone(),
        );
        let pair = [first.as_slice(), second.as_slice()];
        self.pair_visits += 1;
        if let Some(Some(verdict)) = self.verdicts(&[(0, 1)], &pair, polytope)?.pop() {
            self.pend(pair[0], pair[1], verdict, polytope)?;
        }
        Ok(())
    }

    /// The index in `found` of the policy solved at `point`, added if it is new.
    fn discover(&mut self, point: &[f64]) -> usize {
        let solution = &self.solutions[&bits(point)];
        let (id, mu) = (solution.policy_id, &solution.mu);
        // The id is a fingerprint from another process, so its match is checked, not trusted.
        let seen = self
            .found_ids
            .get(&id)
            .copied()
            .filter(|&index| self.same_mu(&self.found_mu[index], mu));
        let index = match seen.or_else(|| self.found_mu.iter().position(|m| self.same_mu(m, mu))) {
            Some(index) => index,
            None => {
                self.found_mu.push(mu.clone());
                self.found.push(point.to_vec());
                self.dead.push(false);
                self.found.len() - 1
            }
        };
        self.found_ids.insert(id, index);
        index
    }

    /// The verdict on the policies at `first` and `second` as a constraint, kept pending
    /// unless `polytope` implies it already or it was overruled.
    fn pend(
        &mut self,
        first: &[f64],
        second: &[f64],
        verdict: Verdict,
        polytope: &Polytope,
    ) -> Result<(), Error> {
        let first_mu = &self.solutions[&bits(first)].mu;
        let second_mu = &self.solutions[&bits(second)].mu;
        if let Some(constraint) = self.constraint_for(first_mu, second_mu, verdict)?
            && !polytope.implies(&constraint)
            && !self.is_overruled(&constraint)
        {
            self.pending.push(constraint);
        }
        Ok(())
    }

    /// The largest regret of the current policy (optimal at `average`) over the closure of W:
    /// max over vertices v of <w_v, mu_v - mu_current>, exact because regret is convex in w.
    fn regret_bound(&self, points: &[&[f64]], average: &[f64]) -> f64 {
        let current = &self.solutions[&bits(average)].mu;
        points
            .iter()
            .filter_map(|point| self.solutions.get(&bits(point)).map(|s| (point, s)))
            .map(|(point, solution)| {
                let gain = self
                    .signs
                    .difference(solution.mu.as_slice(), current.as_slice());
                irle_common::dot(&gain, point).max(0.0)
            })
            .fold(0.0, f64::max)
    }

    /// Whether the regret bound certifies the current policy (relative to its evaluation).
    fn is_certified(&self, regret: f64, average: &[f64]) -> bool {
        let scale = self.solutions[&bits(average)]
            .mu
            .as_slice()
            .iter()
            .fold(1.0f64, |m, v| m.max(v.abs()));
        regret <= self.settings.certificate_tolerance * scale
    }

    /// Vertex pairs whose answer is not known yet: different mu, and W on both sides of the
    /// answer's hyperplane.
    fn candidates(&self, points: &[&[f64]], polytope: &Polytope) -> Vec<Candidate> {
        let mut candidates = Vec::new();
        // With many vertices, every pair against the current policy (the last point) plus a
        // seeded sample of the other pairs, so an iteration stays quadratic, not cubic.
        let n = points.len();
        let mut pairs: Vec<(usize, usize)> = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .collect();
        if pairs.len() > MAX_CANDIDATE_PAIRS {
            let mut rng = irle_common::SplitMix64::new(self.iteration as u64);
            let (mut kept, others): (Vec<_>, Vec<_>) =
                pairs.into_iter().partition(|(_, j)| *j == n - 1);
            for _ in 0..MAX_CANDIDATE_PAIRS.saturating_sub(kept.len()) {
                kept.push(others[rng.below(others.len())]);
            }
            kept.sort_unstable();
            kept.dedup();
            pairs = kept;
        }
        for (i, j) in pairs {
            {
                let (first, second) = (
                    &self.solutions[&bits(points[i])].mu,
                    &self.solutions[&bits(points[j])].mu,
                );
                if self.same_mu(first, second) {
                    continue;
                }
                let normal = self.signs.difference(first.as_slice(), second.as_slice());
                let Some(unit) = Constraint::at_least(normal.clone(), 0.0) else {
                    continue;
                };
                let slacks = polytope.vertices().iter().map(|v| unit.slack(&v.point));
                let (low, high) = slacks.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                    (l.min(x), h.max(x))
                });
                if low < -TIGHT_TOLERANCE && high > TIGHT_TOLERANCE {
                    candidates.push(Candidate {
                        first: i,
                        second: j,
                        normal,
                    });
                }
            }
        }
        candidates
    }

    /// The answer W already implies for the normal `d` (u space), from two LPs over G:
    /// min and max of d . u.
    fn implied_verdict(&self, normal: &[f64], polytope: &Polytope) -> Option<Verdict> {
        let (low, high) = lp::range(normal, polytope.constraints());
        let (LpOutcome::Optimal { value: low, .. }, LpOutcome::Optimal { value: high, .. }) =
            (low, high)
        else {
            return None;
        };
        let margin = IMPLIED_MARGIN * irle_common::dot(normal, normal).sqrt().max(1.0);
        if low > margin {
            Some(Verdict::PreferFirst)
        } else if high < -margin {
            Some(Verdict::PreferSecond)
        } else if low > -margin && high < margin {
            Some(Verdict::Indifferent)
        } else {
            None
        }
    }
    /// The report of the run so far.
    pub(crate) fn report(&self) -> Result<LearnerReport, Error> {
        let simplex;
        let polytope = match &self.polytope {
            Some(polytope) => polytope,
            None => {
                simplex = Polytope::simplex(self.dimension);
                &simplex
            }
        };
        let vertices = match &self.polytope {
            Some(polytope) => polytope
                .vertices()
                .iter()
                .map(|v| self.to_weights(&v.point))
                .collect::<Result<_, _>>()?,
            None => Vec::new(),
        };
        Ok(LearnerReport {
            outcome: self.outcome.clone(),
            backend: Backend::Vertices,
            weights: Weights::new(self.signs.reported_weights(&polytope.vertex_average()))?,
            vertices,
            queries: self.queries.clone(),
            iterations: self.iteration,
            pair_visits: self.pair_visits,
            identical_pairs: self.identical_pairs,
            implied_skips: self.implied_skips,
            history: self.history.clone(),
            overruled: self.overruled.len(),
            constraints: polytope.constraints().to_vec(),
            askings: self.queries.len(),
            outvoted: 0,
        })
    }

    /// Where the run is.
    pub(crate) fn snapshot(&self) -> Result<Snapshot, Error> {
        let (vertices, average) = match &self.polytope {
            Some(polytope) => (polytope.vertices().len(), polytope.vertex_average()),
            None => (0, Polytope::simplex(self.dimension).vertex_average()),
        };
        Ok(Snapshot {
            iteration: self.iteration,
            vertices,
            questions: self.queries.len(),
            pair_visits: self.pair_visits,
            weights: Weights::new(self.signs.reported_weights(&average))?,
        })
    }

    /// Answers that admit no linear evaluator: with `tolerate` to spare, overrule the fewest
    /// (least total violation, by LP) and rebuild P_W from the rest; else name them.
    fn settle(&mut self, constraints: Vec<Constraint>) -> Result<Settled, Error> {
        let n_base = (self.dimension + 1).min(constraints.len());
        let (base, answers) = constraints.split_at(n_base);
        let violated: Vec<usize> = match lp::least_violation(self.dimension, base, answers, 1e-6) {
            LpOutcome::Optimal { point, .. } => (0..answers.len())
                .filter(|i| point[self.dimension + i] > 1e-7)
                .collect(),
            _ => return Ok(self.contradicted(&constraints)),
        };
        if violated.is_empty() || self.overruled.len() + violated.len() > self.settings.tolerate {
            return Ok(self.contradicted(&constraints));
        }
        for i in &violated {
            self.overruled.push(answers[*i].clone());
        }
        let mut polytope = Polytope::simplex(self.dimension);
        for (i, constraint) in answers.iter().enumerate() {
            if !violated.contains(&i)
                && !polytope.implies(constraint)
                && polytope.cut(constraint.clone())? == Cut::Emptied
            {
                return Ok(self.contradicted(&constraints));
            }
        }
        if !contradiction::consistent(self.dimension, polytope.constraints()) {
            return Ok(self.contradicted(polytope.constraints()));
        }
        // W grew back: a candidate dead in the old W may be optimal somewhere in the new one.
        self.dead.iter_mut().for_each(|d| *d = false);
        Ok(Settled::Polytope(polytope))
    }

    /// The contradiction among `constraints` (the simplex's first), named by question.
    fn contradicted(&self, constraints: &[Constraint]) -> Settled {
        Settled::Contradicted(contradiction::find(
            self.dimension,
            self.dimension + 1,
            constraints,
            &self.queries,
            &self.signs,
        ))
    }

    /// Whether `constraint` repeats an overruled answer.
    fn is_overruled(&self, constraint: &Constraint) -> bool {
        self.overruled
            .iter()
            .any(|o| contradiction::same(o, constraint))
    }

    /// Solves every point not solved before, in one batch.
    fn solve_all(&mut self, points: &[&[f64]]) -> Result<(), Error> {
        if points.is_empty() {
            return Ok(());
        }
        let weights = points
            .iter()
            .map(|p| Weights::new(self.signs.solving_weights(p)))
            .collect::<Result<Vec<_>, _>>()?;
        let solutions = self.solver.solve_many(&weights).map_err(Error::Solver)?;
        if solutions.len() != points.len() {
            return Err(Error::Solver(
                format!(
                    "asked for {} solutions, got {}",
                    points.len(),
                    solutions.len()
                )
                .into(),
            ));
        }
        for (point, solution) in points.iter().zip(solutions) {
            if solution.mu.len() != self.signs.n_features() {
                return Err(Error::Dimension {
                    expected: self.signs.n_features(),
                    actual: solution.mu.len(),
                });
            }
            self.solutions.insert(bits(point), solution);
        }
        Ok(())
    }

    /// The verdict on each pair of `points` (`None` for pairs of one policy, and for pairs
    /// The verdict on each pair of `points` (`None` for pairs of one policy, and for pairs
    /// skipped as implied): from this run's answers, or from the evaluator, which is asked
    /// only what the run has not asked yet, as one batch.
    fn verdicts(
        &mut self,
        pairs: &[(usize, usize)],
        points: &[&[f64]],
        polytope: &Polytope,
    ) -> Result<Vec<Option<Verdict>>, Error> {
        let (asked, keys) = self.unanswered(pairs, points, polytope);
        if !asked.is_empty() {
            let answers = self.ask_batch(&asked, points)?;
            self.record(&asked, keys, answers, points)?;
        }
        Ok(pairs
            .iter()
            .map(|(i, j)| {
                let key = (self.mu_key(points[*i]), self.mu_key(points[*j]));
                either_way(&self.answers, &key)
            })
            .collect())
    }

    /// The feature expectations of the policy at `point`, as an exact key.
    fn mu_key(&self, point: &[f64]) -> Vec<u64> {
        bits(self.solutions[&bits(point)].mu.as_slice())
    }

    /// The pairs that need an answer (with their keys): not of one policy, not answered in
    /// this run, not twice in the batch, and (for strategies that skip them) not implied by W.
    fn unanswered(
        &mut self,
        pairs: &[(usize, usize)],
        points: &[&[f64]],
        polytope: &Polytope,
    ) -> (Vec<(usize, usize)>, Vec<PairKey>) {
        let (mut asked, mut keys): (Vec<(usize, usize)>, Vec<PairKey>) = (Vec::new(), Vec::new());
        for &(i, j) in pairs {
            let (first, second) = (
                &self.solutions[&bits(points[i])],
                &self.solutions[&bits(points[j])],
            );
            if self.same_mu(&first.mu, &second.mu) {
                self.identical_pairs += 1;
                continue;
            }
            let key = (self.mu_key(points[i]), self.mu_key(points[j]));
            let known = either_way(&self.answers, &key).is_some();
            let queued = keys
                .iter()
                .any(|(x, y)| (*x == key.0 && *y == key.1) || (*x == key.1 && *y == key.0));
            if known || queued {
                continue;
            }
            if self.chooser.strategy().skips_implied() {
                let normal = self
                    .signs
                    .difference(first.mu.as_slice(), second.mu.as_slice());
                if self.implied_verdict(&normal, polytope).is_some() {
                    // Its constraint would be implied too, so the answer changes nothing.
                    self.implied_skips += 1;
                    continue;
                }
            }
            asked.push((i, j));
            keys.push(key);
        }
        (asked, keys)
    }
    /// The evaluator's verdicts on `asked`, as one batch, told how far the learner is: the
    /// answers so far and, with the split rule, a bound on those to come.
    fn ask_batch(
        &mut self,
        asked: &[(usize, usize)],
        points: &[&[f64]],
    ) -> Result<Vec<Verdict>, Error> {
        self.evaluator.set_progress(AskProgress {
            answered: self.queries.len() as u32,
            at_most: self.last_split.map(|s| s.worst as u32),
        });
        let solutions = &self.solutions;
        let questions: Vec<(&PolicySolution, &PolicySolution)> = asked
            .iter()
            .map(|(i, j)| (&solutions[&bits(points[*i])], &solutions[&bits(points[*j])]))
            .collect();
        self.evaluator
            .compare_many(&questions)
            .map_err(Error::Evaluator)
    }

    /// Records the answers to `asked` as this run's questions.
    fn record(
        &mut self,
        asked: &[(usize, usize)],
        keys: Vec<PairKey>,
        answers: Vec<Verdict>,
        points: &[&[f64]],
    ) -> Result<(), Error> {
        if answers.len() != asked.len() {
            return Err(Error::Evaluator(
                format!(
                    "asked {} questions, got {} answers",
                    asked.len(),
                    answers.len()
                )
                .into(),
            ));
        }
        for ((&(i, j), key), verdict) in asked.iter().zip(keys).zip(answers) {
            let query = self.query(points[i], points[j], verdict)?;
            self.queries.push(query);
            self.answers.insert(key, verdict);
        }
        Ok(())
    }

    /// The record of the question comparing the policies of two solved points.
    fn query(&self, first: &[f64], second: &[f64], verdict: Verdict) -> Result<Query, Error> {
        Ok(Query {
            iteration: self.iteration,
            first_weights: self.to_weights(first)?.as_slice().to_vec(),
            second_weights: self.to_weights(second)?.as_slice().to_vec(),
            first_mu: self.solutions[&bits(first)].mu.as_slice().to_vec(),
            second_mu: self.solutions[&bits(second)].mu.as_slice().to_vec(),
            verdict: verdict.code(),
        })
    }

    /// Whether two feature expectations are the same within the tolerance.
    fn same_mu(&self, first: &FeatureExpectations, second: &FeatureExpectations) -> bool {
        let scale = first
            .as_slice()
            .iter()
            .chain(second.as_slice())
            .fold(1.0f64, |m, v| m.max(v.abs()));
        first
            .as_slice()
            .iter()
            .zip(second.as_slice())
            .all(|(a, b)| (a - b).abs() <= self.settings.same_mu_tolerance * scale)
    }

    /// c_{w', w''} in u space: <s u, mu' - mu''> compared with 0 as the verdict says (see
    /// [`WeightSign::verdict_constraint`]); vectors of different lengths are an error.
    fn constraint_for(
        &self,
        first_mu: &FeatureExpectations,
        second_mu: &FeatureExpectations,
        verdict: Verdict,
    ) -> Result<Option<Constraint>, Error> {
        first_mu.difference(second_mu)?;
        Ok(self
            .signs
            .verdict_constraint(first_mu.as_slice(), second_mu.as_slice(), verdict))
    }
}
