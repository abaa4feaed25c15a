//! The Incremental Feasibility Algorithm (Table I of the paper), with the readings of
//! `docs/reading-table-1.md`: work in u = -w for negative weights, closure vertices, "not implied by G",
//! one constraint per iteration, and every answer cached so no pair is ever asked twice.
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
//! This module does not know how the RL-solver or the evaluator are reached.

use crate::Error;
use crate::constraint::Constraint;
use crate::lp::{self, LpOutcome};
use crate::polytope::Polytope;
use crate::polytope::TIGHT_TOLERANCE;
use crate::ports::{Evaluator, PolicySolution, RlSolver};
use crate::split::{Pool, Split};
use crate::strategy::{Candidate, Mode, QueryStrategy};
use irle_common::wire::AskProgress;
use irle_common::{FeatureExpectations, Verdict, Weights};
use serde::Serialize;
use std::collections::HashMap;

/// Which sign the evaluator's weights have; the polytope lives in u = sign * w on the simplex.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightSign {
    /// w = u: all features desirable.
    Positive,
    /// w = -u: all features undesirable (the paper's experiment).
    Negative,
}

impl serde::Serialize for WeightSign {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl WeightSign {
    /// The sign's name on command lines and in files: positive or negative.
    pub fn name(self) -> &'static str {
        match self {
            WeightSign::Positive => "positive",
            WeightSign::Negative => "negative",
        }
    }

    /// The sign called `name`, or an error that names both.
    pub fn parse(name: &str) -> Result<Self, String> {
        [WeightSign::Positive, WeightSign::Negative]
            .into_iter()
            .find(|sign| sign.name() == name)
            .ok_or_else(|| format!("sign {name:?} is neither \"positive\" nor \"negative\""))
    }

    /// w = factor * u.
    pub fn factor(self) -> f64 {
        match self {
            WeightSign::Positive => 1.0,
            WeightSign::Negative => -1.0,
        }
    }

    /// The u-space normal of the hyperplane where mu' and mu'' are worth the same.
    pub fn difference(self, first: &[f64], second: &[f64]) -> Vec<f64> {
        let factor = self.factor();
        first
            .iter()
            .zip(second)
            .map(|(a, b)| factor * (a - b))
            .collect()
    }

    /// The constraint a verdict on (mu', mu'') puts on u; `None` if the two are the same.
    pub fn verdict_constraint(
        self,
        first: &[f64],
        second: &[f64],
        verdict: Verdict,
    ) -> Option<Constraint> {
        let difference = self.difference(first, second);
        match verdict {
            Verdict::PreferFirst => Constraint::greater(difference, 0.0),
            Verdict::PreferSecond => {
                Constraint::greater(difference.iter().map(|d| -d).collect(), 0.0)
            }
            Verdict::Indifferent => Constraint::equal(difference, 0.0),
        }
    }
}

/// Settings of one learning run.
#[derive(Debug, Clone)]
pub struct FeasibilitySettings {
    /// The sign convention of the weights.
    pub sign: WeightSign,
    /// Iterations before the run gives up.
    pub max_iterations: u32,
    /// Feature-expectation pairs closer than this (max norm, relative to max(1, |mu|)) are one.
    pub same_mu_tolerance: f64,
    /// A regret bound at most this (relative to max(1, |mu|)) certifies the current policy.
    pub certificate_tolerance: f64,
    /// Answers the learner may overrule when they admit no linear evaluator (0: none; stop
    /// and name them instead).
    pub tolerate: usize,
}

impl Default for FeasibilitySettings {
    fn default() -> Self {
        Self {
            sign: WeightSign::Negative,
            max_iterations: 500,
            same_mu_tolerance: 1e-12,
            certificate_tolerance: 1e-9,
            tolerate: 0,
        }
    }
}

/// One question put to the evaluator, with everything needed to audit it.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Query {
    /// The iteration that asked it (1-based).
    pub iteration: u32,
    /// The weights of the first policy (w').
    pub first_weights: Vec<f64>,
    /// The weights of the second policy (w'').
    pub second_weights: Vec<f64>,
    /// mu'.
    pub first_mu: Vec<f64>,
    /// mu''.
    pub second_mu: Vec<f64>,
    /// The verdict f_e(mu', mu''): 1, 0 or -1.
    pub verdict: i8,
}

/// What one iteration did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StepOutcome {
    /// A new constraint is waiting in H: another iteration is needed.
    Continue,
    /// H is empty: the run has converged.
    Converged,
}

/// The result of a finished run.
#[derive(Debug, Clone)]
pub struct FeasibilityReport {
    /// The learned weights: the average of the final vertices, in w space.
    pub weights: Weights,
    /// The final vertices of P_W, in w space.
    pub vertices: Vec<Weights>,
    /// Every distinct question asked, in order.
    pub queries: Vec<Query>,
    /// Vertex pairs visited over all iterations, cached answers included.
    pub pair_visits: usize,
    /// Pairs not asked because both policies had the same feature expectations.
    pub identical_pairs: usize,
    /// Iterations (LIS-solver calls) performed.
    pub iterations: u32,
    /// The constraints G at the end, in u space.
    pub constraints: Vec<Constraint>,
    /// Questions not asked because W already implied their answers (`implied`).
    pub implied_skips: usize,
    /// The regret bound of the current policy at the start of each iteration.
    pub regret_bounds: Vec<f64>,
    /// Whether the run stopped on the regret certificate (zero regret over W).
    pub certified: bool,
    /// Where each iteration started: questions so far, regret bound, current policy's mu.
    pub history: Vec<IterationRecord>,
    /// Answers overruled in tolerant mode.
    pub overruled: usize,
}

/// The state at the start of one iteration, for plots and benchmarks.
#[derive(Debug, Clone, Serialize)]
pub struct IterationRecord {
    /// Distinct questions asked before this iteration.
    pub questions: usize,
    /// The regret bound of the current policy over W.
    pub regret_bound: f64,
    /// The current policy's (optimal at the vertex average) feature expectations.
    pub current_mu: Vec<f64>,
    /// The vertices of P_W (u space) at this iteration, for pictures of the consistent set.
    pub vertices: Vec<Vec<f64>>,
}

/// The stateful learner: the polytope, the pending constraints H and the answer cache.
pub struct IncrementalFeasibility<S, E, Q> {
    solver: S,
    evaluator: E,
    strategy: Q,
    settings: FeasibilitySettings,
    /// P_W and G; `None` until the first iteration moves c0 into G.
    polytope: Option<Polytope>,
    dimension: usize,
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
    /// The regret bound at the start of each iteration.
    regret_bounds: Vec<f64>,
    /// Whether the run stopped on the regret certificate.
    certified: bool,
    /// Where each iteration started.
    history: Vec<IterationRecord>,
    /// Constraints from answers given to other learners, entered in the first iteration.
    prior: Vec<Constraint>,
    /// Answers overruled in tolerant mode, never entered again.
    overruled: Vec<Constraint>,
    /// Answers of an earlier, interrupted run, by (mu', mu'') bit patterns.
    recorded: HashMap<PairKey, Verdict>,
    /// Called with every question so far after each new answer (durable state).
    journal: Option<Journal>,
    /// Answers of the current batch already saved but not yet recorded in `queries`.
    pending_journal: Vec<Query>,
    /// One point per distinct policy solved so far, in discovery order (`Split` candidates).
    found: Vec<Vec<f64>>,
    /// Which of `found` are optimal nowhere in W any more (W only shrinks, cells too).
    dead: Vec<bool>,
    /// Interior points of W solved so far, with the index in `found` of their policy.
    witnesses: Vec<(Vec<f64>, usize)>,
    /// The last question the split rule chose.
    last_split: Option<Split>,
    iteration: u32,
}

/// The constraints (u space) that a run's answers impose, for other learners of the same
/// evaluator and features: a verdict depends only on the two feature expectations.
pub fn answer_constraints(queries: &[Query], sign: WeightSign) -> Vec<Constraint> {
    queries
        .iter()
        .filter_map(|q| {
            let verdict = Verdict::from_code(q.verdict as i64).unwrap_or(Verdict::Indifferent);
            sign.verdict_constraint(&q.first_mu, &q.second_mu, verdict)
        })
        .collect()
}

/// Up to this many candidates not known dead, LPs decide which are live; above, the samples.
const EXACT_POOL: usize = 48;

/// Samples of W the split rule keeps as witnesses (the newest).
const MAX_WITNESSES: usize = 480;

/// Whether `point` lies in W (inside every inequality, on every equality).
fn inside(polytope: &Polytope, point: &[f64]) -> bool {
    polytope.constraints().iter().all(|c| {
        let slack = c.slack(point);
        if c.is_equality() {
            slack.abs() <= TIGHT_TOLERANCE
        } else {
            slack > 0.0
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

/// A callback that makes the questions asked so far durable.
pub type Journal = Box<dyn FnMut(&[Query]) -> Result<(), String>>;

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

impl<S: RlSolver, E: Evaluator, Q: QueryStrategy> IncrementalFeasibility<S, E, Q> {
    /// A learner over `dimension` features.
    pub fn new(
        dimension: usize,
        solver: S,
        evaluator: E,
        strategy: Q,
        settings: FeasibilitySettings,
    ) -> Self {
        Self {
            solver,
            evaluator,
            strategy,
            settings,
            polytope: None,
            dimension,
            pending: Vec::new(),
            solutions: HashMap::new(),
            answers: HashMap::new(),
            queries: Vec::new(),
            pair_visits: 0,
            identical_pairs: 0,
            implied_skips: 0,
            regret_bounds: Vec::new(),
            certified: false,
            history: Vec::new(),
            prior: Vec::new(),
            overruled: Vec::new(),
            recorded: HashMap::new(),
            journal: None,
            pending_journal: Vec::new(),
            found: Vec::new(),
            dead: Vec::new(),
            witnesses: Vec::new(),
            last_split: None,
            iteration: 0,
        }
    }

    /// Starts from answers other learners got from the same evaluator (see [`answer_constraints`]).
    pub fn with_prior(mut self, constraints: Vec<Constraint>) -> Self {
        self.prior = constraints;
        self
    }

    /// Resumes from the questions an interrupted run recorded: the run replays the same path
    /// (it is deterministic given the answers) and asks the evaluator only what is new.
    pub fn with_recorded(mut self, queries: &[Query]) -> Result<Self, Error> {
        for query in queries {
            let verdict = Verdict::from_code(query.verdict as i64)?;
            if query.first_mu.len() != self.dimension || query.second_mu.len() != self.dimension {
                return Err(Error::Dimension {
                    expected: self.dimension,
                    actual: query.first_mu.len(),
                });
            }
            self.recorded
                .insert((bits(&query.first_mu), bits(&query.second_mu)), verdict);
        }
        Ok(self)
    }

    /// Calls `journal` with every question so far after each batch of new answers.
    pub fn with_journal(mut self, journal: Journal) -> Self {
        self.journal = Some(journal);
        self
    }

    /// The current polytope P_W, after the first iteration.
    pub fn polytope(&self) -> Option<&Polytope> {
        self.polytope.as_ref()
    }

    /// The questions asked so far.
    pub fn queries(&self) -> &[Query] {
        &self.queries
    }

    /// The evaluator port (e.g. to read a voting wrapper's counts).
    pub fn evaluator(&self) -> &E {
        &self.evaluator
    }

    /// Iterations done so far.
    pub fn iteration(&self) -> u32 {
        self.iteration
    }

    /// The last question the split rule chose, with its bound on the questions to come.
    pub fn last_split(&self) -> Option<Split> {
        self.last_split
    }

    /// Maps a point of u space to weights.
    fn to_weights(&self, point: &[f64]) -> Result<Weights, Error> {
        let factor = self.settings.sign.factor();
        Ok(Weights::new(
            point.iter().map(|x| factor * x + 0.0).collect(),
        )?)
    }

    /// One iteration of Table I.
    pub fn step(&mut self) -> Result<StepOutcome, Error> {
        if self.iteration >= self.settings.max_iterations {
            return Err(Error::NotConverged(self.settings.max_iterations));
        }
        self.iteration += 1;
        let _span = tracing::info_span!("iteration", iteration = self.iteration).entered();
        let polytope = {
            let _lis = tracing::info_span!("lis_solve", iteration = self.iteration).entered();
            self.next_polytope()?
        };
        self.pending.clear();
        let points: Vec<&[f64]> = polytope
            .vertices()
            .iter()
            .map(|v| v.point.as_slice())
            .collect();
        let pairs = match self.strategy.mode() {
            Mode::AllPairs => self.strategy.pairs(polytope.vertices()),
            Mode::OneAtATime | Mode::Split => Vec::new(),
        };
        let average = polytope.vertex_average();
        self.solve_iteration(&points, &pairs, &average)?;
        let regret = self.regret_bound(&points, &average);
        self.regret_bounds.push(regret);
        self.history.push(IterationRecord {
            questions: self.queries.len(),
            regret_bound: regret,
            current_mu: self.solutions[&bits(&average)].mu.as_slice().to_vec(),
            vertices: points.iter().map(|p| p.to_vec()).collect(),
        });
        if self.strategy.certified_stop() && self.is_certified(regret, &average) {
            self.certified = true;
            self.polytope = Some(polytope);
            return Ok(StepOutcome::Converged);
        }
        match self.strategy.mode() {
            Mode::AllPairs => self.ask_pairs(&pairs, &points, &polytope)?,
            // The current policy (optimal at the vertex average) is a candidate endpoint too.
            Mode::OneAtATime => self.ask_one(&with_average(&points, &average), &polytope)?,
            Mode::Split => self.ask_split(&with_average(&points, &average), &polytope)?,
        }
        self.polytope = Some(polytope);
        Ok(if self.pending.is_empty() {
            StepOutcome::Converged
        } else {
            StepOutcome::Continue
        })
    }

    /// This iteration's P_W: the simplex cut by the prior answers at first, then the last one
    /// cut by the strategy's choice of the pending constraints; a contradiction is settled.
    fn next_polytope(&mut self) -> Result<Polytope, Error> {
        let polytope = match self.polytope.take() {
            // The first iteration moves c0 into G, which makes P_W the simplex.
            None => {
                // Answers shared by other learners of the same evaluator are constraints too.
                let mut simplex = Polytope::simplex(self.dimension);
                for constraint in std::mem::take(&mut self.prior) {
                    if !simplex.implies(&constraint) {
                        simplex.cut(constraint)?;
                    }
                }
                simplex
            }
            Some(polytope) if self.pending.is_empty() => polytope,
            Some(mut polytope) => {
                let chosen = self.strategy.choose(&self.pending);
                let constraint = self.pending.remove(chosen.min(self.pending.len() - 1));
                match polytope.cut(constraint.clone()) {
                    Ok(()) => polytope,
                    // The closure itself emptied: overrule answers, or name them.
                    Err(Error::Infeasible) => {
                        let mut all = polytope.constraints().to_vec();
                        all.push(constraint);
                        self.settle(all)?
                    }
                    Err(error) => return Err(error),
                }
            }
        };
        match self.check_consistent(&polytope) {
            Ok(()) => Ok(polytope),
            Err(_) => self.settle(polytope.constraints().to_vec()),
        }
    }

    /// Solves, as one batch, every point this iteration needs that is not solved yet: the
    /// vertices of `pairs` (every vertex when asking one at a time) and the vertex average.
    /// A remote simulator sees one batch per iteration instead of one round trip each.
    fn solve_iteration(
        &mut self,
        points: &[&[f64]],
        pairs: &[(usize, usize)],
        average: &[f64],
    ) -> Result<(), Error> {
        let involved: Vec<usize> = match self.strategy.mode() {
            Mode::AllPairs => pairs.iter().flat_map(|(i, j)| [*i, *j]).collect(),
            Mode::OneAtATime | Mode::Split => (0..points.len()).collect(),
        };
        let mut needed: Vec<&[f64]> = Vec::new();
        for point in involved
            .iter()
            .map(|i| points[*i])
            .chain(std::iter::once(average))
        {
            if !self.solutions.contains_key(&bits(point)) && !needed.contains(&point) {
                needed.push(point);
            }
        }
        self.solve_all(&needed)
    }

    /// Table I's questions: every pair's verdict, as one batch; each new constraint pends.
    fn ask_pairs(
        &mut self,
        pairs: &[(usize, usize)],
        points: &[&[f64]],
        polytope: &Polytope,
    ) -> Result<(), Error> {
        self.pair_visits += pairs.len();
        let verdicts = self.verdicts(pairs, points, polytope)?;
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
            .strategy
            .pick(&candidates, polytope)
            .min(candidates.len() - 1);
        let (i, j) = (candidates[chosen].first, candidates[chosen].second);
        self.pair_visits += 1;
        if let Some(Some(verdict)) = self.verdicts(&[(i, j)], points, polytope)?.pop() {
            self.pend(points[i], points[j], verdict, polytope)?;
        }
        Ok(())
    }

    /// One question by the split rule among every policy found so far, at `points` (W's
    /// vertices and the current policy's point) and at the strategy's samples of W; the
    /// strategy's `pick` over the vertex pairs when no pair of candidates cuts W.
    fn ask_split(&mut self, points: &[&[f64]], polytope: &Polytope) -> Result<(), Error> {
        let samples = self.strategy.split_samples(polytope);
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
        self.witnesses.retain(|(p, _)| inside(polytope, p));
        for point in samples {
            let label = self.discover(&point);
            self.witnesses.push((point, label));
        }
        let excess = self.witnesses.len().saturating_sub(MAX_WITNESSES);
        self.witnesses.drain(..excess);
        let factor = self.settings.sign.factor();
        let values: Vec<Vec<f64>> = self
            .found
            .iter()
            .map(|p| {
                self.solutions[&bits(p)]
                    .mu
                    .as_slice()
                    .iter()
                    .map(|m| factor * m)
                    .collect()
            })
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
        };
        let among: Vec<usize> = (0..self.found.len()).filter(|c| !self.dead[*c]).collect();
        // With many candidates (many features), the samples alone tell which are live.
        let pool = Pool {
            exact: among.len() <= EXACT_POOL,
            ..pool
        };
        let live = pool.live(&among);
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
        let mu = &self.solutions[&bits(point)].mu;
        match self
            .found
            .iter()
            .position(|p| self.same_mu(&self.solutions[&bits(p)].mu, mu))
        {
            Some(index) => index,
            None => {
                self.found.push(point.to_vec());
                self.dead.push(false);
                self.found.len() - 1
            }
        }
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
        let factor = self.settings.sign.factor();
        points
            .iter()
            .filter_map(|point| self.solutions.get(&bits(point)).map(|s| (point, s)))
            .map(|(point, solution)| {
                let gain: f64 = point
                    .iter()
                    .zip(solution.mu.as_slice().iter().zip(current.as_slice()))
                    .map(|(u, (a, b))| factor * u * (a - b))
                    .sum();
                gain.max(0.0)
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
                let normal = self
                    .settings
                    .sign
                    .difference(first.as_slice(), second.as_slice());
                let Some(unit) = Constraint::at_least(normal.clone(), 0.0) else {
                    continue;
                };
                let slacks = polytope.vertices().iter().map(|v| unit.slack(&v.point));
                let (low, high) = slacks.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                    (l.min(x), h.max(x))
                });
                if low < -TIGHT_TOLERANCE && high > TIGHT_TOLERANCE {
                    // How much the answer can matter: the largest value gap at a vertex.
                    let stake = polytope
                        .vertices()
                        .iter()
                        .map(|v| irle_common::dot(&normal, &v.point).abs())
                        .fold(0.0, f64::max);
                    candidates.push(Candidate {
                        first: i,
                        second: j,
                        normal,
                        involves_current: j == points.len() - 1,
                        stake,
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

    /// Iterates until H is empty and reports.
    pub fn run(mut self) -> Result<FeasibilityReport, Error> {
        while self.step()? == StepOutcome::Continue {}
        self.report()
    }

    /// The report of the run so far.
    pub fn report(&self) -> Result<FeasibilityReport, Error> {
        let polytope = self.polytope.as_ref().ok_or(Error::NotStarted)?;
        let vertices = polytope
            .vertices()
            .iter()
            .map(|v| self.to_weights(&v.point))
            .collect::<Result<_, _>>()?;
        Ok(FeasibilityReport {
            weights: self.to_weights(&polytope.vertex_average())?,
            vertices,
            queries: self.queries.clone(),
            pair_visits: self.pair_visits,
            identical_pairs: self.identical_pairs,
            iterations: self.iteration,
            constraints: polytope.constraints().to_vec(),
            implied_skips: self.implied_skips,
            regret_bounds: self.regret_bounds.clone(),
            certified: self.certified,
            history: self.history.clone(),
            overruled: self.overruled.len(),
        })
    }

    /// Refuses to go on when the answers admit no linear evaluator (strictly).
    fn check_consistent(&self, polytope: &Polytope) -> Result<(), Error> {
        match lp::strict_margin(self.dimension, polytope.constraints()) {
            LpOutcome::Optimal { value, .. } if value > 1e-9 => Ok(()),
            LpOutcome::Optimal { .. } | LpOutcome::Infeasible => {
                Err(self.contradiction(polytope.constraints()))
            }
            // An unreliable LP must not stop a run the vertex enumeration says is fine.
            LpOutcome::Inconclusive(_) => Ok(()),
        }
    }

    /// Answers that admit no linear evaluator: with `tolerate` to spare, overrule the fewest
    /// (least total violation, by LP) and rebuild P_W from the rest; else name them.
    fn settle(&mut self, constraints: Vec<Constraint>) -> Result<Polytope, Error> {
        let n_base = (self.dimension + 1).min(constraints.len());
        let (base, answers) = constraints.split_at(n_base);
        let violated: Vec<usize> = match lp::least_violation(self.dimension, base, answers, 1e-6) {
            LpOutcome::Optimal { point, .. } => (0..answers.len())
                .filter(|i| point[self.dimension + i] > 1e-7)
                .collect(),
            _ => return Err(self.contradiction(&constraints)),
        };
        if violated.is_empty() || self.overruled.len() + violated.len() > self.settings.tolerate {
            return Err(self.contradiction(&constraints));
        }
        for i in &violated {
            self.overruled.push(answers[*i].clone());
        }
        let mut polytope = Polytope::simplex(self.dimension);
        for (i, constraint) in answers.iter().enumerate() {
            if !violated.contains(&i)
                && !polytope.implies(constraint)
                && polytope.cut(constraint.clone()).is_err()
            {
                return Err(self.contradiction(&constraints));
            }
        }
        self.check_consistent(&polytope)?;
        // W grew back: a candidate dead in the old W may be optimal somewhere in the new one.
        self.dead.iter_mut().for_each(|d| *d = false);
        Ok(polytope)
    }

    /// Whether `constraint` repeats an overruled answer.
    fn is_overruled(&self, constraint: &Constraint) -> bool {
        self.overruled.iter().any(|o| {
            o.relation == constraint.relation
                && o.normal
                    .iter()
                    .zip(&constraint.normal)
                    .all(|(a, b)| (a - b).abs() <= 1e-12)
        })
    }

    /// The report for answers that admit no linear evaluator: a small set of them that already
    /// contradict each other (a deletion filter: drop each answer the contradiction survives
    /// without), named by question.
    fn contradiction(&self, constraints: &[Constraint]) -> Error {
        let n_base = self.dimension + 1;
        let (base, answers) = constraints.split_at(n_base.min(constraints.len()));
        let consistent = |set: &[Constraint]| {
            let all: Vec<Constraint> = base.iter().chain(set).cloned().collect();
            matches!(lp::strict_margin(self.dimension, &all), LpOutcome::Optimal { value, .. } if value > 1e-9)
        };
        let mut kept: Vec<Constraint> = answers.to_vec();
        let mut index = 0;
        while index < kept.len() {
            let mut without = kept.clone();
            without.remove(index);
            if consistent(&without) {
                index += 1;
            } else {
                kept = without;
            }
        }
        let derived = answer_constraints(&self.queries, self.settings.sign);
        let mut named: Vec<String> = Vec::new();
        for constraint in &kept {
            let same = |c: &Constraint| {
                c.relation == constraint.relation
                    && c.normal
                        .iter()
                        .zip(&constraint.normal)
                        .all(|(a, b)| (a - b).abs() <= 1e-12)
            };
            if let Some(q) = derived.iter().position(same) {
                let query = &self.queries[q];
                let relation = match query.verdict {
                    1 => "preferred to",
                    -1 => "worse than",
                    _ => "as good as",
                };
                named.push(format!(
                    "question {} (iteration {}): {:?} {relation} {:?}",
                    q + 1,
                    query.iteration,
                    query.first_mu,
                    query.second_mu
                ));
            }
        }
        let sign = match self.settings.sign {
            WeightSign::Negative => "every weight <= 0",
            WeightSign::Positive => "every weight >= 0",
        };
        Error::Inconsistent(format!(
            "no linear evaluator with {sign} gives these {} answers: {}",
            named.len(),
            named.join("; ")
        ))
    }

    /// Solves every point not solved before, in one batch.
    fn solve_all(&mut self, points: &[&[f64]]) -> Result<(), Error> {
        if points.is_empty() {
            return Ok(());
        }
        let weights = points
            .iter()
            .map(|p| self.to_weights(p))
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
            if solution.mu.len() != self.dimension {
                return Err(Error::Dimension {
                    expected: self.dimension,
                    actual: solution.mu.len(),
                });
            }
            self.solutions.insert(bits(point), solution);
        }
        Ok(())
    }

    /// The verdict on each pair of `points` (`None` for pairs of one policy, and for pairs
    /// skipped as implied): from this run's answers, the recorded run, or the evaluator, which
    /// is asked only what neither holds, as one batch.
    fn verdicts(
        &mut self,
        pairs: &[(usize, usize)],
        points: &[&[f64]],
        polytope: &Polytope,
    ) -> Result<Vec<Option<Verdict>>, Error> {
        let (asked, keys) = self.unanswered(pairs, points, polytope);
        if !asked.is_empty() {
            // Answers recorded by an earlier, interrupted run are taken from the record: the
            // evaluator is never asked the same question twice.
            let recorded: Vec<Option<Verdict>> = keys
                .iter()
                .map(|key| either_way(&self.recorded, key))
                .collect();
            let fresh: Vec<(usize, usize)> = asked
                .iter()
                .zip(&recorded)
                .filter(|(_, r)| r.is_none())
                .map(|(p, _)| *p)
                .collect();
            let answers = if self.journal.is_some() {
                self.ask_journaled(&asked, &recorded, &fresh, points)?
            } else {
                self.ask_batch(&fresh, points)?
            };
            self.record(&asked, keys, &recorded, answers, points)?;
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
            if self.strategy.skip_implied() {
                let normal = self
                    .settings
                    .sign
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

    /// The evaluator's verdicts on `fresh`, asked as one batch.
    fn ask_batch(
        &mut self,
        fresh: &[(usize, usize)],
        points: &[&[f64]],
    ) -> Result<Vec<Verdict>, Error> {
        if fresh.is_empty() {
            return Ok(Vec::new());
        }
        let progress = AskProgress {
            answered: (self.queries.len() + self.pending_journal.len()) as u32,
            at_most: match self.strategy.mode() {
                Mode::Split => self.last_split.map(|s| s.worst as u32),
                _ => None,
            },
        };
        self.evaluator.set_progress(progress);
        let solutions = &self.solutions;
        let questions: Vec<(&PolicySolution, &PolicySolution)> = fresh
            .iter()
            .map(|(i, j)| (&solutions[&bits(points[*i])], &solutions[&bits(points[*j])]))
            .collect();
        self.evaluator
            .compare_many(&questions)
            .map_err(Error::Evaluator)
    }

    /// A durable learner asks one question at a time and saves each answer before the next
    /// question, so a crash loses no answer (a person answers one at a time anyway). Recorded
    /// answers of this batch stay in the file while the new ones are added.
    fn ask_journaled(
        &mut self,
        asked: &[(usize, usize)],
        recorded: &[Option<Verdict>],
        fresh: &[(usize, usize)],
        points: &[&[f64]],
    ) -> Result<Vec<Verdict>, Error> {
        for ((i, j), verdict) in asked.iter().zip(recorded) {
            if let Some(verdict) = verdict {
                let query = self.query(points[*i], points[*j], *verdict)?;
                self.pending_journal.push(query);
            }
        }
        let mut answers = Vec::with_capacity(fresh.len());
        for &(i, j) in fresh {
            let [verdict] = self.ask_batch(&[(i, j)], points)?[..] else {
                return Err(Error::Evaluator(
                    "the evaluator did not return one verdict for one question".into(),
                ));
            };
            answers.push(verdict);
            let partial = self.query(points[i], points[j], verdict)?;
            let mut so_far = self.queries.clone();
            so_far.extend(self.pending_journal.iter().cloned());
            so_far.push(partial.clone());
            self.pending_journal.push(partial);
            if let Some(journal) = &mut self.journal {
                journal(&so_far).map_err(Error::Journal)?;
            }
        }
        self.pending_journal.clear();
        Ok(answers)
    }

    /// Records the answers of `asked` (from the record where it has one, else the next fresh
    /// answer) as this run's questions, and saves them if the evaluator was asked.
    fn record(
        &mut self,
        asked: &[(usize, usize)],
        keys: Vec<PairKey>,
        recorded: &[Option<Verdict>],
        fresh: Vec<Verdict>,
        points: &[&[f64]],
    ) -> Result<(), Error> {
        let expected = recorded.iter().filter(|r| r.is_none()).count();
        if fresh.len() != expected {
            return Err(Error::Evaluator(
                format!("asked {expected} questions, got {} answers", fresh.len()).into(),
            ));
        }
        let asked_evaluator = !fresh.is_empty();
        let mut fresh = fresh.into_iter();
        for ((&(i, j), key), recorded) in asked.iter().zip(keys).zip(recorded) {
            let verdict = recorded
                .or_else(|| fresh.next())
                .ok_or_else(|| Error::Evaluator("an answer went missing".into()))?;
            let query = self.query(points[i], points[j], verdict)?;
            self.queries.push(query);
            self.answers.insert(key, verdict);
        }
        if asked_evaluator && let Some(journal) = &mut self.journal {
            journal(&self.queries).map_err(Error::Journal)?;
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
        Ok(self.settings.sign.verdict_constraint(
            first_mu.as_slice(),
            second_mu.as_slice(),
            verdict,
        ))
    }
}
