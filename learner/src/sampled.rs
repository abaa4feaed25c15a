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
//! - `split`: the pair of sampled policies whose worse answer leaves the fewest policies
//!   optimal at some sample ([`crate::split`] with the samples as the only witnesses).
//!
//! Stop (the same for every rule): no candidate can beat pi_c anywhere in W by more than the
//! tolerance, and then, when the solver gives pi_c's advantage features (in process, or the
//! simulator's `advantages` service across processes), the exact
//! certificate of Theorem 1's condition: pi_c is optimal for every w in W iff no advantage
//! <w, g(s, a)> is positive on W, one LP per state and other action; a point of W where one is
//! positive yields the rival to ask about next. Ports that cannot give advantage features (a
//! simulator behind a bridge) get a *sampled* stop instead, after looking harder (more samples, vertices of W by LP): a
//! policy no sample found could still beat pi_c in a sliver of W.

use crate::constraint::{Constraint, Relation};
use crate::lp::{self, LpOutcome};
use crate::ports::{Evaluator, PolicySolution, RlSolver};
use crate::split::Pool;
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
    /// The pair whose worse answer leaves the fewest sampled policies optimal.
    Split,
}

impl SampledRule {
    /// The rule that runs `strategy` without vertices, if it has one.
    pub fn of(strategy: crate::strategy::Strategy) -> Option<Self> {
        use crate::strategy::Strategy;
        match strategy {
            Strategy::Active => Some(Self::Active),
            Strategy::VolumeRemoval => Some(Self::VolumeRemoval),
            Strategy::Random => Some(Self::Random),
            Strategy::Split => Some(Self::Split),
            Strategy::Paper | Strategy::Implied => None,
        }
    }

    /// The rule's name in output.
    pub fn name(self) -> &'static str {
        match self {
            SampledRule::Active => "active",
            SampledRule::VolumeRemoval => "volume-removal",
            SampledRule::Random => "random",
            SampledRule::Split => "split",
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
    /// The largest gain over the current policy found at each round's samples of W (a lower
    /// bound on its regret over W, 0 at a certified stop), with the questions asked before it.
    pub gains: Vec<(usize, f64)>,
    /// Whether the run stopped (else `max_questions` ran out).
    pub stopped: bool,
    /// Whether the stop was certified exactly (the solver gave advantage features and no
    /// advantage is positive in W); else it was a sampled stop.
    pub certified: bool,
}

/// Learns with `rule` from `k` features.
pub fn learn<S: RlSolver, E: Evaluator>(
    k: usize,
    solver: S,
    evaluator: E,
    rule: SampledRule,
    settings: &SampledSettings,
) -> Result<SampledReport, Error> {
    learn_observed(
        k,
        solver,
        evaluator,
        rule,
        settings,
        Vec::new(),
        &mut |_, _| {},
    )
}

/// Learns with `rule` from `k` features, starting from the `prior` constraints on u (answers
/// shared by other learners), and calls `observe` with the questions asked so far and W's
/// centre (in w coordinates) at the start of every round.
pub fn learn_observed<S: RlSolver, E: Evaluator>(
    k: usize,
    mut solver: S,
    mut evaluator: E,
    rule: SampledRule,
    settings: &SampledSettings,
    prior: Vec<Constraint>,
    observe: &mut dyn FnMut(usize, &Weights),
) -> Result<SampledReport, Error> {
    let sign = settings.sign;
    let to_w = |u: &[f64]| Weights::new(u.iter().map(|x| sign.factor() * x).collect());
    let mut rng = SplitMix64::new(settings.seed);
    let mut constraints = Constraint::simplex(k);
    if let Some(wrong) = prior.iter().find(|c| c.normal.len() != k) {
        return Err(Error::Dimension {
            expected: k,
            actual: wrong.normal.len(),
        });
    }
    constraints.extend(prior);
    let (mut history, mut round_gains) = (Vec::new(), Vec::new());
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
        observe(questions, &to_w(&centre)?);
        // The current policy (index 0) is the centre's; the candidates are the samples'.
        let mut round = Round::new(k);
        round.add(solver.solve(&to_w(&centre)?).map_err(Error::Solver)?, None)?;
        history.push((questions, round.policies[0].mu.as_slice().to_vec()));
        let points = hit_and_run(&constraints, &centre, settings.samples, settings, &mut rng);
        round.solve(&mut solver, &to_w, points)?;
        let tolerance = settings.tolerance * round.scale(0);
        let mut gains = round.gains(&constraints, sign, 1);
        let mut certified = false;
        if gains.iter().all(|g| *g <= tolerance) {
            let certificate = certificate(
                &mut solver,
                &to_w,
                &centre,
                &mut round,
                &mut gains,
                &constraints,
                settings,
            )?;
            match certificate {
                Some(Certificate::Optimal) => certified = true,
                // The witness's rival is in the round, its gain in `gains`.
                Some(Certificate::Witness(_)) => {}
                None => {
                    let known = round.policies.len();
                    let points = look_harder(&constraints, &centre, settings, &mut rng);
                    round.solve(&mut solver, &to_w, points)?;
                    gains.extend(round.gains(&constraints, sign, known));
                }
            }
        }
        let best_gain = gains.iter().copied().fold(0.0f64, f64::max);
        round_gains.push((questions, if certified { 0.0 } else { best_gain }));
        if certified || best_gain <= tolerance || questions >= settings.max_questions {
            return Ok(SampledReport {
                weights: to_w(&centre)?,
                questions,
                history,
                gains: round_gains,
                stopped: certified || best_gain <= tolerance,
                certified,
            });
        }
        // The candidate with most to gain: the question of last resort.
        let strongest = 1
            + (0..gains.len())
                .max_by(|a, b| gains[*a].total_cmp(&gains[*b]).then(b.cmp(a)))
                .unwrap_or(0);
        let (first, second) = round.choose(rule, strongest, &centre, sign, &mut rng);
        let (first, second) = (&round.policies[first], &round.policies[second]);
        evaluator.set_progress(irle_common::wire::AskProgress {
            answered: questions as u32,
            at_most: None,
        });
        let verdict = evaluator.compare(first, second).map_err(Error::Evaluator)?;
        questions += 1;
        constraints.extend(sign.verdict_constraint(
            first.mu.as_slice(),
            second.mu.as_slice(),
            verdict,
        ));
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
    sign: WeightSign,
    tolerance: f64,
) -> Option<Certificate> {
    let directions: Vec<Vec<f64>> = advantages
        .iter()
        .map(|g| g.iter().map(|x| sign.factor() * x).collect())
        .collect();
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
    to_w: &impl Fn(&[f64]) -> Result<Weights, irle_common::Error>,
    centre: &[f64],
    round: &mut Round,
    gains: &mut Vec<f64>,
    constraints: &[Constraint],
    settings: &SampledSettings,
) -> Result<Option<Certificate>, Error> {
    let check = solver
        .optimality_check(&to_w(centre)?)
        .map_err(Error::Solver)?;
    let Some(check) = check.filter(|check| round.index_of(&check.solution) == Some(0)) else {
        return Ok(None);
    };
    let (sign, tolerance) = (settings.sign, settings.tolerance * round.scale(0));
    let mut open = check.advantages;
    loop {
        let point = match certify(&open, constraints, &round.points, sign, tolerance) {
            Some(Certificate::Witness(point)) => point,
            decided => return Ok(decided),
        };
        let known = round.policies.len();
        round.solve(solver, to_w, vec![point.clone()])?;
        let new = round.gains(constraints, sign, known);
        let gainful = new.iter().any(|g| *g > tolerance);
        gains.extend(new);
        if gainful {
            return Ok(Some(Certificate::Witness(point)));
        }
        open.retain(|g| sign.factor() * dot(g, &point) <= tolerance);
    }
}

/// Without a certificate, points where a rival is likeliest before a sampled stop: 4x the
/// samples, and vertices of W (LPs in random directions), where regret is largest.
fn look_harder(
    constraints: &[Constraint],
    centre: &[f64],
    settings: &SampledSettings,
    rng: &mut SplitMix64,
) -> Vec<Vec<f64>> {
    let k = centre.len();
    let mut points = hit_and_run(constraints, centre, settings.samples * 4, settings, rng);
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
        to_w: &impl Fn(&[f64]) -> Result<Weights, irle_common::Error>,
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
    fn gains(&self, constraints: &[Constraint], sign: WeightSign, from: usize) -> Vec<f64> {
        let current = self.policies[0].mu.as_slice();
        self.policies[from.max(1)..]
            .iter()
            .map(|policy| {
                let direction = sign.difference(policy.mu.as_slice(), current);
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
        rule: SampledRule,
        strongest: usize,
        centre: &[f64],
        sign: WeightSign,
        rng: &mut SplitMix64,
    ) -> (usize, usize) {
        if rule == SampledRule::Random {
            let n = self.policies.len();
            let i = rng.below(n);
            let j = (i + 1 + rng.below(n - 1)) % n;
            return (i, j);
        }
        if rule == SampledRule::Split {
            return self.split(centre, sign).unwrap_or((0, strongest));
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
                let d = sign.difference(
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
            SampledRule::Active => splitting.iter().min_by(|a, b| a.3.total_cmp(&b.3)),
            // The pair whose worse answer removes most samples.
            _ => splitting.iter().max_by(|a, b| a.2.total_cmp(&b.2)),
        };
        chosen.map_or((0, strongest), |(i, j, _, _)| (*i, *j))
    }
}

impl Round {
    /// The split rule over the round's policies, the samples as witnesses.
    fn split(&self, centre: &[f64], sign: WeightSign) -> Option<(usize, usize)> {
        let values: Vec<Vec<f64>> = self
            .policies
            .iter()
            .map(|p| p.mu.as_slice().iter().map(|m| sign.factor() * m).collect())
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
    let mut points = Vec::with_capacity(samples);
    for _ in 0..samples * settings.thinning {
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
