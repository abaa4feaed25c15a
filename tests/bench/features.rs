//! Many features without vertices (`learner::sampled`): random gridworld MDPs with a hidden
//! random linear evaluator, k = 4 to 16, 20 seeds; questions until the current policy has zero
//! true regret and until the sampled stop, per rule. Baseline in the same run: random pairs.

use anyhow::Result;
use irle_common::{SplitMix64, Weights, dot};
use irle_evaluator::LinearEvaluator;
use irle_learner::WeightSign;
use irle_learner::in_process::{LocalEvaluator, LocalSolver};
use irle_learner::sampled::{self, SampledRule, SampledSettings};
use irle_simulator::ExactSolver;
use irle_simulator::gridworld::gridworld;
use std::time::Instant;

/// Flags of `irle-bench features`.
#[derive(clap::Args)]
pub struct FeaturesArgs {
    /// Random MDPs per feature count.
    #[arg(long, default_value_t = 20)]
    seeds: u64,
    /// Feature counts.
    #[arg(long, value_delimiter = ',', default_values_t = [4usize, 8, 12, 16])]
    features: Vec<usize>,
    /// Grid side (|S| = side^2).
    #[arg(long, default_value_t = 15)]
    side: usize,
}

pub fn run(args: &FeaturesArgs) -> Result<()> {
    let features: Vec<String> = args.features.iter().map(|k| k.to_string()).collect();
    println!(
        "command: cargo run --release -p irle-tests --bin irle-bench -- features --seeds {} --features {} --side {}",
        args.seeds,
        features.join(","),
        args.side
    );
    for k in &args.features {
        println!(
            "\nk = {k}, {0}x{0} gridworlds ({1} states), {2} seeds: mean questions to zero true regret / to the sampled stop",
            args.side,
            args.side * args.side,
            args.seeds
        );
        let mut random_zero = None;
        for rule in [
            SampledRule::Random,
            SampledRule::VolumeRemoval,
            SampledRule::Active,
        ] {
            let (mut to_zero, mut to_stop, mut millis, mut optimal, mut stopped) =
                (0.0, 0.0, 0.0, 0, 0);
            for seed in 0..args.seeds {
                let mdp = gridworld(args.side, *k, 0.9, 100 + seed)?;
                let mut rng = SplitMix64::new(seed);
                let raw: Vec<f64> = (0..*k).map(|_| rng.next_f64()).collect();
                let total: f64 = raw.iter().sum();
                let hidden = Weights::new(raw.iter().map(|w| w / total).collect())?;
                let best = ExactSolver::new(&mdp).solve(&hidden)?.eval;
                let settings = SampledSettings {
                    sign: WeightSign::Positive,
                    seed,
                    ..SampledSettings::default()
                };
                let started = Instant::now();
                let report = sampled::learn(
                    *k,
                    LocalSolver(ExactSolver::new(&mdp)),
                    LocalEvaluator(LinearEvaluator::new(hidden.clone())),
                    rule,
                    &settings,
                )?;
                millis += started.elapsed().as_secs_f64() * 1000.0 / report.questions.max(1) as f64;
                let tolerance = 1e-9 * best.abs().max(1.0);
                let zero = report
                    .history
                    .iter()
                    .find(|(_, mu)| best - dot(hidden.as_slice(), mu) <= tolerance)
                    .map_or(report.questions, |(q, _)| *q);
                to_zero += zero as f64;
                to_stop += report.questions as f64;
                stopped += usize::from(report.stopped);
                let last = report
                    .history
                    .last()
                    .map(|(_, mu)| dot(hidden.as_slice(), mu));
                optimal += usize::from(last.is_some_and(|v| best - v <= tolerance));
            }
            let n = args.seeds as f64;
            let ratio = match random_zero {
                None => {
                    random_zero = Some(to_zero / n);
                    "baseline".to_string()
                }
                Some(r) => format!(
                    "{:.2}x fewer to zero regret than random",
                    r / (to_zero / n).max(1e-9)
                ),
            };
            println!(
                "  {:<15} {:>6.1} / {:>6.1}  {:>7.1} ms/question  stopped {stopped}/{}  optimal at the stop {optimal}/{}  ({ratio})",
                rule.name(),
                to_zero / n,
                to_stop / n,
                millis / n,
                args.seeds,
                args.seeds
            );
        }
    }
    Ok(())
}
