//! The limit every strategy is read against: the fewest answers that certify a run's true
//! policy, found by exhaustive search over pairs of candidate policies knowing the true
//! weights; and the study over random secret weights on the building.
//!
//! Candidates are the preferred optimal policies on a grid of the weight simplex. A set of
//! answers certifies the true policy when it is optimal among the candidates at every vertex
//! of the weights the answers leave (regret is convex in w, so the vertices decide).

use anyhow::{Result, anyhow};
use irle_common::{FeatureExpectations, SplitMix64, Verdict, Weights, dot};
use irle_evaluator::LinearEvaluator;
use irle_launcher::experiment;
use irle_launcher::in_process::{LocalEvaluator, LocalSolver};
use irle_learner::polytope::{Cut, Polytope};
use irle_learner::strategy::Strategy;
use irle_learner::{FeatureSign, LearnerSettings, Problem, RunSettings, Signs, WeightSign};
use irle_simulator::{Building, ExactSolver, Mdp};

/// Grid steps per unit of the simplex for the candidates (k = 3: 1,891 points).
const GRID_STEPS: usize = 60;

/// Grid steps per coordinate of the u simplex when some sign is unknown (k + unknown + 1
/// coordinates: a finer grid would have millions of points).
const LIFTED_GRID_STEPS: usize = 12;

/// Deepest search for the floor; a run whose floor is deeper reports "more than" this.
const MAX_DEPTH: usize = 6;

/// The distinct preferred optimal policies (their mu) on a grid of the u simplex of `signs`
/// (finer for known signs, whose simplex has fewer coordinates).
pub fn grid_candidates(mdp: &Mdp, signs: &Signs) -> Result<Vec<Vec<f64>>> {
    let steps = if signs.all_known() {
        GRID_STEPS
    } else {
        LIFTED_GRID_STEPS
    };
    let mut solver = ExactSolver::new(mdp);
    let mut found: Vec<Vec<f64>> = Vec::new();
    for point in compositions(signs.dimension(), steps) {
        let u: Vec<f64> = point.iter().map(|c| *c as f64 / steps as f64).collect();
        let w = signs.solving_weights(&u);
        let mu = solver.solve(&Weights::new(w)?)?.mu;
        if !found.iter().any(|known| same(known, mu.as_slice())) {
            found.push(mu.as_slice().to_vec());
        }
    }
    Ok(found)
}

/// Every way to write `total` as an ordered sum of `parts` non-negative integers.
fn compositions(parts: usize, total: usize) -> Vec<Vec<usize>> {
    if parts <= 1 {
        return vec![vec![total]];
    }
    (0..=total)
        .flat_map(|first| {
            compositions(parts - 1, total - first)
                .into_iter()
                .map(move |mut rest| {
                    rest.insert(0, first);
                    rest
                })
        })
        .collect()
}

fn same(a: &[f64], b: &[f64]) -> bool {
    let scale = a.iter().chain(b).fold(1.0f64, |m, v| m.max(v.abs()));
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-12 * scale)
}

/// The fewest answers (by `secret`) to questions between `candidates` that certify the
/// candidate optimal at `secret`; `None` when more than [`MAX_DEPTH`] are needed.
pub fn floor(candidates: &[Vec<f64>], secret: &Weights, signs: &Signs) -> Option<usize> {
    let values: Vec<f64> = candidates
        .iter()
        .map(|mu| dot(secret.as_slice(), mu))
        .collect();
    let best = (0..candidates.len()).max_by(|a, b| values[*a].total_cmp(&values[*b]))?;
    let mut questions = Vec::new();
    for a in 0..candidates.len() {
        for b in a + 1..candidates.len() {
            let gap = values[a] - values[b];
            let verdict = if gap.abs() <= 1e-12 * values[a].abs().max(1.0) {
                Verdict::Indifferent
            } else if gap > 0.0 {
                Verdict::PreferFirst
            } else {
                Verdict::PreferSecond
            };
            questions.extend(signs.verdict_constraint(&candidates[a], &candidates[b], verdict));
        }
    }
    let search = Search {
        candidates,
        best,
        questions: &questions,
        signs,
    };
    let simplex = Polytope::simplex(signs.dimension());
    (0..=MAX_DEPTH).find(|&depth| search.certifies_within(&simplex, depth))
}

/// The search's fixed inputs: the candidates, the best one, and every question's answer.
struct Search<'a> {
    candidates: &'a [Vec<f64>],
    best: usize,
    questions: &'a [irle_learner::constraint::Constraint],
    signs: &'a Signs,
}

impl Search<'_> {
    /// Whether at most `depth` more answers certify the best candidate in W. A vertex of W
    /// where another candidate is better must be cut off by one of them, so the search
    /// branches only over the answers that cut off such a vertex (the one cut off by fewest).
    fn certifies_within(&self, w: &Polytope, depth: usize) -> bool {
        let violating: Vec<&[f64]> = w
            .vertices()
            .iter()
            .map(|v| v.point.as_slice())
            .filter(|v| !self.optimal_at(v))
            .collect();
        if violating.is_empty() {
            return true;
        }
        if depth == 0 {
            return false;
        }
        let cutting = |v: &[f64]| -> Vec<usize> {
            (0..self.questions.len())
                .filter(|&q| {
                    let slack = self.questions[q].slack(v);
                    slack < -CUT || self.questions[q].is_equality() && slack > CUT
                })
                .collect()
        };
        let Some(branches) = violating.iter().map(|v| cutting(v)).min_by_key(Vec::len) else {
            return false;
        };
        branches.into_iter().any(|q| {
            let mut cut = w.clone();
            let narrowed = matches!(cut.cut(self.questions[q].clone()), Ok(Cut::Narrowed));
            narrowed && self.certifies_within(&cut, depth - 1)
        })
    }

    /// Whether the best candidate is optimal among the candidates at `point`.
    fn optimal_at(&self, point: &[f64]) -> bool {
        let value = |mu: &[f64]| dot(point, &self.signs.values(mu));
        let own = value(&self.candidates[self.best]);
        self.candidates
            .iter()
            .all(|mu| value(mu) <= own + 1e-9 * own.abs().max(1.0))
    }
}

/// An answer cuts a vertex off when the vertex violates it by more than this.
const CUT: f64 = 1e-9;

/// The floor of each of the six rescue runs (robot-major, as `irle-bench questions` lists),
/// for learners told `sign`.
pub fn rescue_floors(building: &Building, sign: &WeightSign) -> Result<Vec<Option<usize>>> {
    let mut floors = Vec::new();
    for (_, mdp) in building.robots() {
        let signs = sign.of(mdp.n_features()).map_err(anyhow::Error::msg)?;
        let candidates = grid_candidates(mdp, &signs)?;
        for (_, secret) in building.objectives() {
            floors.push(floor(&candidates, secret, &signs));
        }
    }
    Ok(floors)
}

/// What one strategy's runs of the study add up to.
#[derive(Default)]
struct Tally {
    total: usize,
    max: usize,
    runs: usize,
    optimal: usize,
    seconds: f64,
}

impl Tally {
    fn add(&mut self, questions: usize, optimal: bool) {
        self.total += questions;
        self.max = self.max.max(questions);
        self.runs += 1;
        self.optimal += usize::from(optimal);
    }

    /// Questions per run.
    fn mean(&self) -> f64 {
        self.total as f64 / self.runs.max(1) as f64
    }

    fn line(&self, label: &str) -> String {
        let timing = if self.seconds > 0.0 {
            format!(
                "  {:>6.2} ms/question",
                self.seconds * 1000.0 / self.total.max(1) as f64
            )
        } else {
            String::new()
        };
        format!(
            "  {label:<15} mean {:>5.2}  max {:>3}  optimal {}/{}{timing}",
            self.mean(),
            self.max,
            self.optimal,
            self.runs
        )
    }
}

/// `secrets` seeded random secret weights per robot of the building (negative, on the
/// simplex): questions per run of every strategy, beside the floor.
pub fn study(
    building: &Building,
    secrets: usize,
    strategies: &[Strategy],
    seed: Option<u64>,
) -> Result<()> {
    println!(
        "\n{secrets} random secret weights per robot ({} runs per strategy; questions per run):",
        secrets * building.robots().len()
    );
    let mut tallies: Vec<Tally> = strategies.iter().map(|_| Tally::default()).collect();
    let (mut floors, mut deeper) = (Tally::default(), 0);
    let mut rng = SplitMix64::new(2026);
    for (_, mdp) in building.robots() {
        let candidates = grid_candidates(
            mdp,
            &Signs::uniform(FeatureSign::Negative, mdp.n_features()),
        )?;
        for _ in 0..secrets {
            let raw: Vec<f64> = (0..mdp.n_features())
                .map(|_| -(1.0 - rng.next_f64()).ln())
                .collect();
            let total: f64 = raw.iter().sum();
            let secret = Weights::new(raw.iter().map(|x| -x / total).collect())?;
            match floor(
                &candidates,
                &secret,
                &Signs::uniform(FeatureSign::Negative, secret.len()),
            ) {
                Some(depth) => floors.add(depth, true),
                None => deeper += 1,
            }
            for (strategy, tally) in strategies.iter().zip(&mut tallies) {
                let started = std::time::Instant::now();
                let settings = LearnerSettings {
                    seed,
                    ..LearnerSettings::of(*strategy)
                };
                let run = one_run(mdp, &secret, &settings, &WeightSign::NEGATIVE)?;
                tally.seconds += started.elapsed().as_secs_f64();
                tally.add(run.questions, run.optimal);
            }
        }
    }
    println!("{}", floors.line("floor"));
    if deeper > 0 {
        println!("  (floor deeper than {MAX_DEPTH} in {deeper} runs, not counted)");
    }
    for (strategy, tally) in strategies.iter().zip(&tallies) {
        println!("{}", tally.line(strategy.name()));
    }
    Ok(())
}

/// What one run against a known secret gave.
#[derive(Debug, Clone, Copy)]
pub struct Run {
    /// Distinct questions asked.
    pub questions: usize,
    /// Whether the learned weights' policy is optimal for the secret.
    pub optimal: bool,
    /// Whether the run stopped on its certificate.
    pub certified: bool,
    /// cos(learned weights, secret).
    pub alignment: f64,
    /// The secret's value of its optimal policy less that of the learned weights' policy,
    /// the secret at |w|_1 = 1.
    pub regret: f64,
}

/// One run with `settings`, told `sign`, against a linear evaluator of `secret`.
pub fn one_run(
    mdp: &Mdp,
    secret: &Weights,
    settings: &LearnerSettings,
    sign: &WeightSign,
) -> Result<Run> {
    let report = experiment::learn(
        Problem::new(mdp.n_features(), sign.clone()),
        LocalSolver(ExactSolver::new(mdp)),
        LocalEvaluator(LinearEvaluator::new(secret.clone())),
        RunSettings::of(settings.clone()),
    )?;
    let mut solver = ExactSolver::new(mdp);
    let best = solver.solve(secret)?.mu;
    let learned: FeatureExpectations = solver.solve(&report.weights)?.mu;
    let scale: f64 = secret
        .as_slice()
        .iter()
        .map(|w| w.abs())
        .sum::<f64>()
        .max(1e-300);
    let (best, learned) = (
        dot(secret.as_slice(), best.as_slice()) / scale,
        dot(secret.as_slice(), learned.as_slice()) / scale,
    );
    if !best.is_finite() {
        return Err(anyhow!("the optimal value is not finite"));
    }
    Ok(Run {
        questions: report.queries.len(),
        optimal: best - learned <= 1e-9 * best.abs().max(1.0),
        certified: report.certified(),
        alignment: irle_common::alignment(report.weights.as_slice(), secret.as_slice()),
        regret: best - learned,
    })
}

/// What one strategy's runs of the mixed-sign study add up to, for one sign told.
#[derive(Default)]
struct Mixed {
    questions: Tally,
    certified: usize,
    alignment: f64,
    worst_regret: f64,
}

impl Mixed {
    fn add(&mut self, run: Run) {
        self.questions.add(run.questions, run.optimal);
        self.certified += usize::from(run.certified);
        self.alignment += run.alignment;
        self.worst_regret = self.worst_regret.max(run.regret);
    }

    fn mean(&self) -> f64 {
        self.questions.total as f64 / self.questions.runs.max(1) as f64
    }

    fn line(&self, label: &str) -> String {
        format!(
            "{}  certified {}/{}  alignment {:.3}  worst regret {:.1e}",
            self.questions.line(label),
            self.certified,
            self.questions.runs,
            self.alignment / self.questions.runs.max(1) as f64,
            self.worst_regret
        )
    }
}

/// A seeded random secret of `k` features: magnitudes Dirichlet(1) (|w|_1 = 1), each sign +
/// or - with even odds.
fn mixed_secret(k: usize, rng: &mut SplitMix64) -> Result<Weights> {
    let raw: Vec<f64> = (0..k).map(|_| -(1.0 - rng.next_f64()).ln()).collect();
    let total: f64 = raw.iter().sum();
    let signed = raw
        .iter()
        .map(|x| {
            if rng.below(2) == 0 {
                x / total
            } else {
                -x / total
            }
        })
        .collect();
    Ok(Weights::new(signed)?)
}

/// The signs of `secret`, one per feature (+ for a zero weight).
fn signs_of(secret: &Weights) -> WeightSign {
    let each = secret
        .as_slice()
        .iter()
        .map(|w| {
            if *w < 0.0 {
                FeatureSign::Negative
            } else {
                FeatureSign::Positive
            }
        })
        .collect();
    WeightSign::Each(each)
}

/// The default seed of the mixed-sign study's secrets.
pub const MIXED_SEED: u64 = 2028;

/// `secrets` random secret weights of random signs (from `secret_seed`) per robot of the
/// building: each learned by every strategy told the signs (`+,-,...`) and told nothing
/// (`--sign any`), drawing from `seed`, with the ratio of their mean questions, and APReL's
/// measures beside them, and the information bound below every learner; with `with_floors`,
/// each secret's floor either way too.
pub fn mixed_study(
    building: &Building,
    (secrets, secret_seed): (usize, u64),
    strategies: &[Strategy],
    seed: Option<u64>,
    with_floors: bool,
) -> Result<()> {
    println!(
        "\n{secrets} random secret weights of random signs per robot ({} runs per strategy; known signs / --sign any):",
        secrets * building.robots().len()
    );
    let strategies: Vec<Strategy> = strategies
        .iter()
        .copied()
        .filter(|s| *s != Strategy::Paper)
        .collect();
    let mut known: Vec<Mixed> = strategies.iter().map(|_| Mixed::default()).collect();
    let mut any: Vec<Mixed> = strategies.iter().map(|_| Mixed::default()).collect();
    let mut rng = SplitMix64::new(secret_seed);
    let mut floors = Floors::default();
    for (_, mdp) in building.robots() {
        let mut candidates = SignCandidates::new(mdp);
        for _ in 0..secrets {
            let secret = mixed_secret(mdp.n_features(), &mut rng)?;
            if with_floors {
                floors.add(&mut candidates, &secret)?;
            }
            for (i, strategy) in strategies.iter().enumerate() {
                let settings = LearnerSettings {
                    seed,
                    ..LearnerSettings::of(*strategy)
                };
                known[i].add(one_run(mdp, &secret, &settings, &signs_of(&secret))?);
                any[i].add(one_run(mdp, &secret, &settings, &WeightSign::ANY)?);
            }
        }
    }
    if with_floors {
        println!("{}", floors.line());
    }
    let draws = (secrets * INFORMATION_DRAWS_PER_SECRET).max(1000);
    println!(
        "{}",
        information_bound(building, draws, secret_seed)?.line(draws)
    );
    for (i, strategy) in strategies.iter().enumerate() {
        println!("{}", known[i].line(&format!("{strategy} known")));
        println!(
            "{}  = {:.2}x known",
            any[i].line(&format!("{strategy} any")),
            any[i].mean() / known[i].mean().max(1e-9)
        );
    }
    Ok(())
}

/// One robot's candidate policies for the floor, per sign told (found on first use).
struct SignCandidates<'a> {
    mdp: &'a Mdp,
    found: Vec<(Signs, Vec<Vec<f64>>)>,
}

impl<'a> SignCandidates<'a> {
    fn new(mdp: &'a Mdp) -> Self {
        Self {
            mdp,
            found: Vec::new(),
        }
    }

    /// The floor of `secret` for a learner told `sign`.
    fn floor(&mut self, secret: &Weights, sign: &WeightSign) -> Result<Option<usize>> {
        let signs = sign.of(self.mdp.n_features()).map_err(anyhow::Error::msg)?;
        let index = match self.found.iter().position(|(s, _)| *s == signs) {
            Some(index) => index,
            None => {
                let candidates = grid_candidates(self.mdp, &signs)?;
                self.found.push((signs.clone(), candidates));
                self.found.len() - 1
            }
        };
        Ok(floor(&self.found[index].1, secret, &signs))
    }
}

/// The mixed-sign study's floors, told the signs and told nothing.
#[derive(Default)]
struct Floors {
    known: Tally,
    any: Tally,
    deeper: usize,
}

impl Floors {
    fn add(&mut self, candidates: &mut SignCandidates, secret: &Weights) -> Result<()> {
        let known = candidates.floor(secret, &signs_of(secret))?;
        let any = candidates.floor(secret, &WeightSign::ANY)?;
        match (known, any) {
            (Some(known), Some(any)) => {
                self.known.add(known, true);
                self.any.add(any, true);
            }
            _ => self.deeper += 1,
        }
        Ok(())
    }

    fn line(&self) -> String {
        let deeper = match self.deeper {
            0 => String::new(),
            n => format!(" ({n} runs deeper than {MAX_DEPTH}, not counted)"),
        };
        format!(
            "{}\n{}  = {:.2}x known{deeper}",
            self.known.line("floor known"),
            self.any.line("floor any"),
            self.any.mean() / self.known.mean().max(1e-9)
        )
    }
}

/// Draws per secret of the study for the information bound (200 secrets: 200,000 per robot,
/// about 3 s).
const INFORMATION_DRAWS_PER_SECRET: usize = 1000;

/// The fewest questions a learner can average on the study's secrets, from what the answers
/// must tell: the entropy (bits) of the optimal policy told the signs; told nothing, the same
/// with every run at least the rank of the robot's policy differences (see [`difference_rank`]).
/// Answers are binary but for ties, which random secrets almost never meet, and the answers of
/// a certified run name its optimal policy, so they are a prefix code for it (Shannon).
struct InformationBound {
    known: f64,
    any: f64,
    /// The length of the six rescue runs' words in the code of `any` (robot-major).
    rescue: Vec<f64>,
}

impl InformationBound {
    fn line(&self, draws: usize) -> String {
        format!(
            "  information     known {:.2}  any {:.2}  = {:.2}x known  (the least mean any learner can take: the optimal policy's entropy in bits, told nothing with at least the rank per run; {draws} secrets per robot drawn as the study's)",
            self.known,
            self.any,
            self.any / self.known.max(1e-9)
        ) + &format!(
            "\n  information     the six rescue runs with no sign known: {} = {:.1} (each secret's word in the code of that bound)",
            self.rescue
                .iter()
                .map(|l| format!("{l:.1}"))
                .collect::<Vec<_>>()
                .join(", "),
            self.rescue.iter().sum::<f64>()
        )
    }
}

/// [`InformationBound`] from `draws` secrets per robot drawn as the mixed-sign study's (from
/// a seed beside `secret_seed`, so the study's own secrets stay as they are), the mean over
/// the robots.
fn information_bound(
    building: &Building,
    draws: usize,
    secret_seed: u64,
) -> Result<InformationBound> {
    let mut rng = SplitMix64::new(secret_seed ^ 0x1bf0_43a1);
    let (mut any, mut known, mut rescue) = (0.0, 0.0, Vec::new());
    for (_, mdp) in building.robots() {
        let mut solver = ExactSolver::new(mdp);
        let mut all: Counts = Vec::new();
        for counts in draw_cells(&mut solver, mdp.n_features(), draws, &mut rng)? {
            let n: usize = counts.iter().map(|c| c.1).sum();
            known += n as f64 / draws as f64 * shortest_mean(&shares(&counts), 0);
            for (mu, c) in &counts {
                count(&mut all, mu, *c);
            }
        }
        let policies: Vec<Vec<f64>> = all.iter().map(|(mu, _)| mu.clone()).collect();
        let least = difference_rank(&policies);
        any += shortest_mean(&shares(&all), least);
        for (_, secret) in building.objectives() {
            let mu = solver.solve(secret)?.mu;
            // A cell no draw met is given one draw's share: a length at most its own.
            let mut p = shares(&all);
            let index = match policies.iter().position(|m| same(m, mu.as_slice())) {
                Some(index) => index,
                None => {
                    p.push(0.0);
                    p.len() - 1
                }
            };
            p[index] = p[index].max(1.0 / draws as f64);
            rescue.push(code_lengths(&p, least)[index]);
        }
    }
    let robots = building.robots().len().max(1) as f64;
    Ok(InformationBound {
        any: any / robots,
        known: known / robots,
        rescue,
    })
}

/// The optimal policies of `draws` secrets drawn as the mixed-sign study's, counted per
/// pattern of the secrets' signs.
fn draw_cells(
    solver: &mut ExactSolver,
    k: usize,
    draws: usize,
    rng: &mut SplitMix64,
) -> Result<Vec<Counts>> {
    let mut cells: Vec<(Vec<bool>, Counts)> = Vec::new();
    for _ in 0..draws {
        let secret = mixed_secret(k, rng)?;
        let mu = solver.solve(&secret)?.mu;
        let pattern: Vec<bool> = secret.as_slice().iter().map(|w| *w < 0.0).collect();
        let index = match cells.iter().position(|(p, _)| *p == pattern) {
            Some(index) => index,
            None => {
                cells.push((pattern, Vec::new()));
                cells.len() - 1
            }
        };
        count(&mut cells[index].1, mu.as_slice(), 1);
    }
    Ok(cells.into_iter().map(|(_, counts)| counts).collect())
}

/// Distinct policies (their mu), each with how many draws it was optimal at.
type Counts = Vec<(Vec<f64>, usize)>;

/// Counts `n` more of `mu` among `counts`.
fn count(counts: &mut Counts, mu: &[f64], n: usize) {
    match counts.iter_mut().find(|(known, _)| same(known, mu)) {
        Some((_, c)) => *c += n,
        None => counts.push((mu.to_vec(), n)),
    }
}

/// The shares of `counts`, in order.
fn shares(counts: &Counts) -> Vec<f64> {
    let n: usize = counts.iter().map(|c| c.1).sum();
    counts
        .iter()
        .map(|c| c.1 as f64 / n.max(1) as f64)
        .collect()
}

/// The least mean length of a binary prefix code for the distribution `p` whose every word
/// has at least `least` letters (relaxed to real lengths, so a lower bound). With `least` 0,
/// the entropy in bits.
pub fn shortest_mean(p: &[f64], least: usize) -> f64 {
    p.iter()
        .zip(code_lengths(p, least))
        .filter(|(p, _)| **p > 0.0)
        .map(|(p, length)| p * length)
        .sum()
}

/// The word lengths of [`shortest_mean`]'s code, one per share of `p` (infinite for 0):
/// max(least, log2(t / p)), t making the Kraft sum 1.
fn code_lengths(p: &[f64], least: usize) -> Vec<f64> {
    let floor = 0.5f64.powi(least as i32);
    let kraft = |t: f64| p.iter().map(|p| floor.min(p / t)).sum::<f64>();
    let words = p.iter().filter(|p| **p > 0.0).count();
    let t = if words as f64 * floor <= 1.0 {
        f64::MIN_POSITIVE
    } else {
        // kraft(1) <= 1 < kraft(0+): bisect for kraft(t) = 1.
        let (mut low, mut high) = (0.0, 1.0);
        for _ in 0..100 {
            let mid = (low + high) / 2.0;
            if kraft(mid) > 1.0 {
                low = mid
            } else {
                high = mid
            }
        }
        high
    };
    p.iter()
        .map(|p| (least as f64).max((t / p).log2()))
        .collect()
}

/// The rank of the differences between `policies`' feature expectations: with no sign known,
/// a certificate needs at least this many answers, since with fewer W holds a line, w and -w,
/// and a policy optimal at both ties with every other along it.
pub fn difference_rank(policies: &[Vec<f64>]) -> usize {
    let Some(first) = policies.first() else {
        return 0;
    };
    let k = first.len();
    let rows: Vec<f64> = policies
        .iter()
        .flat_map(|mu| mu.iter().zip(first).map(|(a, b)| a - b))
        .collect();
    let scale = rows.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    nalgebra::DMatrix::from_row_slice(policies.len(), k, &rows).rank(1e-9 * scale.max(1e-300))
}
