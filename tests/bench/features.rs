//! Many features without vertices (`learner::sampled`): random gridworld MDPs with a hidden
//! random linear evaluator, k = 4 to 16, 20 seeds; questions until the current policy has zero
//! true regret and until the stop, per rule (random, volume-removal, active, split). Baseline in
//! the same run: random pairs.

use anyhow::Result;
use irle_common::{SplitMix64, Weights, dot};
use irle_evaluator::LinearEvaluator;
use irle_launcher::experiment;
use irle_launcher::in_process::{LocalEvaluator, LocalSolver};
use irle_learner::ports::WithoutCertificate;
use irle_learner::{Backend, LearnerSettings, Problem, RunSettings, Strategy, WeightSign};
use irle_simulator::gridworld::gridworld;
use irle_simulator::{ExactSolver, SolverSettings};
use std::time::Instant;

/// Flags of `irle-bench features`.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct FeaturesArgs {
    /// Random MDPs per feature count.
    #[arg(long, default_value_t = 20, value_parser = super::positive::<u64>)]
    pub seeds: u64,
    /// Feature counts.
    #[arg(long, value_delimiter = ',', default_values_t = [4usize, 8, 12, 16], value_parser = super::at_most::<{ irle_common::wire::MAX_FEATURES }>)]
    pub features: Vec<usize>,
    /// Grid side (|S| = side^2).
    #[arg(long, default_value_t = 17, value_parser = super::at_most::<1000>)]
    pub side: usize,
    /// How runs stop: `certified` (the exact certificate from the advantage features the
    /// in-process solver gives) or `sampled` (what a port over IPC gets).
    #[arg(long, default_value = "certified", value_parser = ["certified", "sampled"])]
    pub stop: String,
    /// Models with more states than this are solved by sparse iteration (0: always; dense
    /// LU at 289 states is about 12x slower for these gridworlds).
    #[arg(long, default_value_t = 0)]
    pub dense_limit: usize,
}

/// What one rule's runs add up to at one k.
#[derive(Default)]
struct Totals {
    to_small: f64,
    to_zero: f64,
    to_stop: f64,
    millis: f64,
    stopped: usize,
    certified: usize,
    optimal: usize,
}

pub fn run(args: &FeaturesArgs) -> Result<()> {
    let features: Vec<String> = args.features.iter().map(|k| k.to_string()).collect();
    println!(
        "command: cargo run --release -p irle-tests --bin irle-bench -- features --seeds {} --features {} --side {} --stop {} --dense-limit {}",
        args.seeds,
        features.join(","),
        args.side,
        args.stop,
        args.dense_limit
    );
    let solver_settings = SolverSettings {
        dense_limit: args.dense_limit,
        ..SolverSettings::default()
    };
    for k in &args.features {
        println!(
            "\nk = {k}, {0}x{0} gridworlds ({1} states), {2} seeds: mean questions to regret below 0.1% / to zero true regret / to the {3} stop",
            args.side,
            args.side * args.side,
            args.seeds,
            args.stop
        );
        let mut random = None;
        for rule in [
            Strategy::Random,
            Strategy::VolumeRemoval,
            Strategy::Active,
            Strategy::Split,
        ] {
            let mut totals = Totals::default();
            for seed in 0..args.seeds {
                one_run(args, *k, seed, rule, &solver_settings, &mut totals)?;
            }
            let n = args.seeds as f64;
            let ratio = match random {
                None => {
                    random = Some((totals.to_zero / n, totals.to_stop / n));
                    "baseline".to_string()
                }
                Some((zero, stop)) => format!(
                    "{:.2}x fewer to zero regret, {:.2}x fewer to the stop than random",
                    zero / (totals.to_zero / n).max(1e-9),
                    stop / (totals.to_stop / n).max(1e-9)
                ),
            };
            println!(
                "  {:<15} {:>6.1} / {:>6.1} / {:>6.1}  {:>7.1} ms/question  stopped {}/{}  certified {}/{}  optimal at the stop {}/{}  ({ratio})",
                rule.name(),
                totals.to_small / n,
                totals.to_zero / n,
                totals.to_stop / n,
                totals.millis / n,
                totals.stopped,
                args.seeds,
                totals.certified,
                args.seeds,
                totals.optimal,
                args.seeds
            );
        }
    }
    Ok(())
}

fn one_run(
    args: &FeaturesArgs,
    k: usize,
    seed: u64,
    rule: Strategy,
    solver_settings: &SolverSettings,
    totals: &mut Totals,
) -> Result<()> {
    let mdp = gridworld(args.side, k, 0.9, 100 + seed)?;
    let mut rng = SplitMix64::new(seed);
    let raw: Vec<f64> = (0..k).map(|_| rng.next_f64()).collect();
    let total: f64 = raw.iter().sum();
    let hidden = Weights::new(raw.iter().map(|w| w / total).collect())?;
    let best = ExactSolver::with_settings(&mdp, solver_settings.clone())
        .solve(&hidden)?
        .eval;
    let settings = RunSettings::of(LearnerSettings {
        strategy: rule,
        backend: Backend::Samples,
        seed: Some(seed),
        ..LearnerSettings::default()
    });
    let problem = Problem::new(k, WeightSign::POSITIVE);
    let solver = LocalSolver(ExactSolver::with_settings(&mdp, solver_settings.clone()));
    let evaluator = LocalEvaluator(LinearEvaluator::new(hidden.clone()));
    let started = Instant::now();
    let report = if args.stop == "sampled" {
        experiment::learn(problem, WithoutCertificate(solver), evaluator, settings)?
    } else {
        experiment::learn(problem, solver, evaluator, settings)?
    };
    let questions = report.queries.len();
    totals.millis += started.elapsed().as_secs_f64() * 1000.0 / questions.max(1) as f64;
    let tolerance = 1e-9 * best.abs().max(1.0);
    let first_within = |tolerance: f64| {
        report
            .history
            .iter()
            .find(|h| best - dot(hidden.as_slice(), &h.current_mu) <= tolerance)
            .map_or(questions, |h| h.questions)
    };
    let zero = first_within(tolerance);
    totals.to_small += first_within(1e-3 * best.abs()) as f64;
    // Progress on stderr: one line per run (a k = 16 run takes minutes).
    eprintln!(
        "  k {k} {} seed {seed}: zero regret after {zero}, stop after {} questions",
        rule.name(),
        questions
    );
    totals.to_zero += zero as f64;
    totals.to_stop += questions as f64;
    let stopped = report.outcome.as_ref().is_some_and(|o| o.is_success());
    totals.stopped += usize::from(stopped);
    totals.certified += usize::from(report.certified());
    let last = report
        .history
        .last()
        .map(|h| dot(hidden.as_slice(), &h.current_mu));
    totals.optimal += usize::from(last.is_some_and(|v| best - v <= tolerance));
    Ok(())
}
