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
/// measures beside them; with `with_floors`, each secret's floor either way too.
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
