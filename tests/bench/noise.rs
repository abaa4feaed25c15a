//! A noisy evaluator on the six rescue scenarios: how often the learner still ends with the
//! evaluator's optimal policy, and at what cost in questions, for majority-voting leads 1
//! (ask once: the baseline, in the same run), 2 and 3, with the tolerant mode on.

use anyhow::Result;
use irle_evaluator::{LinearEvaluator, NoisyEvaluator};
use irle_launcher::experiment;
use irle_launcher::experiment::Learning;
use irle_learner::LearnerSettings;
use irle_learner::strategy::Strategy;
use irle_simulator::{Building, ExactSolver};

/// Flags of `irle-bench noise`.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct NoiseArgs {
    /// Evaluator seeds (each a different pattern of wrong answers).
    #[arg(long, default_value_t = 20, value_parser = super::positive::<u64>)]
    pub seeds: u64,
    /// Probability that the evaluator answers wrongly.
    #[arg(long, default_value_t = 0.1, value_parser = super::probability)]
    pub noise: f64,
    /// The query strategy.
    #[arg(long, value_parser = Strategy::parse, default_value = "active")]
    pub strategy: Strategy,
    /// Answers the tolerant mode may overrule per run.
    #[arg(long, default_value_t = 10)]
    pub tolerate: usize,
}

pub fn run(args: &NoiseArgs) -> Result<()> {
    println!(
        "command: cargo run --release -p irle-tests --bin irle-bench -- noise --seeds {} --noise {} --strategy {} --tolerate {}",
        args.seeds, args.noise, args.strategy, args.tolerate
    );
    let building = Building::embedded_default()?;
    let optimal = experiment::optimal_evaluations(&building)?;
    let learning = Learning {
        settings: LearnerSettings {
            tolerate: args.tolerate,
            ..LearnerSettings::of(args.strategy)
        },
        ..Learning::of(args.strategy)
    };
    println!(
        "\n{} seeds x 6 scenarios, noise {}, strategy {}, --tolerate {}",
        args.seeds, args.noise, args.strategy, args.tolerate
    );
    println!(
        "{:>5} {:>10} {:>8} {:>12} {:>10} {:>9} {:>9}",
        "lead", "optimal", "failed", "questions", "askings", "outvoted", "overruled"
    );
    for lead in [1u32, 2, 3] {
        let (mut optimal_runs, mut failed, mut total) = (0usize, 0usize, 0usize);
        let (mut questions, mut askings, mut outvoted, mut overruled) = (0, 0, 0, 0);
        for seed in 0..args.seeds {
            for (r, (_, mdp)) in building.robots().iter().enumerate() {
                for (o, (_, weights)) in building.objectives().iter().enumerate() {
                    total += 1;
                    let judge = NoisyEvaluator {
                        inner: LinearEvaluator::new(weights.clone()),
                        noise: args.noise,
                        seed: seed * 31 + (r * 2 + o) as u64,
                    };
                    let run = experiment::learn_with_judge(&building, r, &learning, judge, lead);
                    match run {
                        Ok(run) if run.outcome.as_ref().is_some_and(|o| o.is_success()) => {
                            let mu = ExactSolver::new(mdp).solve(&run.weights)?.mu;
                            if (weights.evaluate(&mu) - optimal[r][o]).abs() < 1e-9 {
                                optimal_runs += 1;
                            }
                            questions += run.queries.len();
                            askings += run.askings;
                            outvoted += run.outvoted;
                            overruled += run.overruled;
                        }
                        _ => failed += 1,
                    }
                }
            }
        }
        let finished = (total - failed).max(1) as f64;
        println!(
            "{lead:>5} {:>9.1}% {failed:>8} {:>12.1} {:>10.1} {:>9.2} {:>9.2}",
            100.0 * optimal_runs as f64 / total as f64,
            questions as f64 / finished,
            askings as f64 / finished,
            outvoted as f64 / finished,
            overruled as f64 / finished,
        );
    }
    println!(
        "(questions, askings, outvoted, overruled: means per finished run; askings count repetitions)"
    );
    Ok(())
}
