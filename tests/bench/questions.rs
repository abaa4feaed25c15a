//! Questions per strategy: the six rescue scenarios, and random gridworld MDPs with a hidden
//! random linear evaluator, k = 4 and 8 (more with `--features`). Baseline in the same run: the
//! paper's strategy on the rescue scenarios, and random pairs on the MDPs.

use super::floor;
use anyhow::Result;
use irle_common::{SplitMix64, Weights};
use irle_evaluator::LinearEvaluator;
use irle_launcher::experiment;
use irle_launcher::experiment::Learning;
use irle_launcher::in_process::{LocalEvaluator, LocalSolver};
use irle_learner::plots::Series;
use irle_learner::strategy::Strategy;
use irle_learner::{Backend, LearnerReport, LearnerSettings, Problem, RunSettings, WeightSign};
use irle_simulator::gridworld::gridworld;
use irle_simulator::{Building, ExactSolver};
use std::time::Instant;

/// Flags of `irle-bench questions`.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct QuestionsArgs {
    /// Random MDPs per feature count.
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    /// Feature counts of the random MDPs.
    #[arg(long, value_delimiter = ',', default_values_t = [4usize, 8], value_parser = super::at_most::<{ irle_common::wire::MAX_FEATURES }>)]
    pub features: Vec<usize>,
    /// Grid side of the random MDPs (|S| = side^2).
    #[arg(long, default_value_t = 15, value_parser = super::at_most::<1000>)]
    pub side: usize,
    /// Random secret weights per robot in the study of the building (0: no study).
    #[arg(long, default_value_t = 200)]
    pub study: usize,
    /// Write SVG pictures (regret bound per strategy, the consistent set on the simplex) here.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<std::path::PathBuf>,
    /// Seed of the secret weights of the mixed-sign study (another seed: another 200 per robot).
    #[arg(long, default_value_t = floor::MIXED_SEED)]
    pub mixed_seed: u64,
    /// The strategies to compare (all by default), e.g. `--strategies paper,split`.
    #[arg(long, value_delimiter = ',', value_parser = Strategy::parse, default_values_t = Strategy::ALL)]
    pub strategies: Vec<Strategy>,
    /// The seed of every learner's random draws (`irle reproduce --seed`); default: each
    /// strategy's own.
    #[arg(long)]
    pub strategy_seed: Option<u64>,
    /// Also run the six rescue scenarios at the strategy seeds 1 to N of each strategy compared
    /// that draws at random (volume-removal, random, split), signs known and unknown, and print
    /// each total with their mean and range: how much a count owes to the draws (0: not).
    #[arg(long, default_value_t = 0)]
    pub spread: u64,
    /// Also find the floor of every secret of the mixed-sign study, told the signs and told
    /// nothing (exhaustive search: about 2 s per secret).
    #[arg(long)]
    pub mixed_floors: bool,
}

/// How the learners of strategy `name` told `sign` learn, drawing from `seed`.
fn learning(name: Strategy, sign: &WeightSign, seed: Option<u64>) -> Learning {
    let mut learning = Learning::of(name);
    (learning.sign, learning.settings.seed) = (sign.clone(), seed);
    learning
}

/// The strategies compared on random MDPs; `implied` (all vertex pairs, as the paper) only
/// while k is small, since its questions grow with the square of the vertex count.
fn compared(k: usize, chosen: &[Strategy]) -> Vec<Strategy> {
    let all = if k <= 4 {
        vec![
            Strategy::Random,
            Strategy::VolumeRemoval,
            Strategy::Implied,
            Strategy::Active,
            Strategy::Split,
        ]
    } else {
        vec![
            Strategy::Random,
            Strategy::VolumeRemoval,
            Strategy::Active,
            Strategy::Split,
        ]
    };
    all.into_iter().filter(|s| chosen.contains(s)).collect()
}

pub fn run(args: &QuestionsArgs) -> Result<()> {
    let features: Vec<String> = args.features.iter().map(|k| k.to_string()).collect();
    let strategies: Vec<String> = args.strategies.iter().map(|s| s.to_string()).collect();
    println!(
        "command: cargo run --release -p irle-tests --bin irle-bench -- questions --seeds {} --features {} --side {} --study {} --mixed-seed {} --strategies {}{} --spread {}{}",
        args.seeds,
        features.join(","),
        args.side,
        args.study,
        args.mixed_seed,
        strategies.join(","),
        args.strategy_seed
            .map_or(String::new(), |s| format!(" --strategy-seed {s}")),
        args.spread,
        if args.mixed_floors {
            " --mixed-floors"
        } else {
            ""
        }
    );
    let seed = args.strategy_seed;
    rescue(&WeightSign::NEGATIVE, &args.strategies, seed)?;
    rescue(&WeightSign::ANY, &args.strategies, seed)?;
    if args.spread > 0 {
        spread(args.spread, &args.strategies)?;
    }
    if args.study > 0 {
        let building = Building::embedded_default()?;
        floor::study(&building, args.study, &args.strategies, seed)?;
        floor::mixed_study(
            &building,
            (args.study, args.mixed_seed),
            &args.strategies,
            seed,
            args.mixed_floors,
        )?;
    }
    if let Some(dir) = &args.plots {
        pictures(dir)?;
    }
    for k in args.features.iter().filter(|_| args.seeds > 0) {
        random_mdps(*k, args, &WeightSign::POSITIVE)?;
    }
    for k in args.features.iter().filter(|_| args.seeds > 0) {
        random_mdps(*k, args, &WeightSign::ANY)?;
    }
    Ok(())
}

/// The six rescue scenarios with every strategy, for learners told `sign` (the paper's
/// strategy only when every sign is known) of `chosen`, drawing from `seed`; with shared
/// answers too for the known signs.
fn rescue(sign: &WeightSign, chosen: &[Strategy], seed: Option<u64>) -> Result<()> {
    let building = Building::embedded_default()?;
    let optimal = experiment::optimal_evaluations(&building)?;
    println!(
        "\nThe six rescue scenarios, --sign {sign} (questions per run; all final policies checked optimal):"
    );
    let floors = floor::rescue_floors(&building, sign)?;
    let floor_total: usize = floors.iter().map(|f| f.unwrap_or(0)).sum();
    let shown: Vec<String> = floors
        .iter()
        .map(|f| f.map_or("?".into(), |f| f.to_string()))
        .collect();
    println!(
        "  {:<15} total {floor_total:>3} ({}): the fewest answers that certify each run, knowing the weights",
        "floor",
        shown.join(", ")
    );
    let known = sign.of(3).map_err(anyhow::Error::msg)?.all_known();
    let strategies: Vec<Strategy> = chosen
        .iter()
        .copied()
        .filter(|s| known || *s != Strategy::Paper)
        .collect();
    let mut baseline = None;
    for name in &strategies {
        let (counts, all_optimal) = six_runs(&building, &optimal, &learning(*name, sign, seed))?;
        let total: usize = counts.iter().sum();
        let baseline = *baseline.get_or_insert((name.name(), total));
        let shown: Vec<String> = counts.iter().map(|c| c.to_string()).collect();
        println!(
            "  {name:<15} total {total:>3} ({}) = {:.2}x {}, {:.2}x floor; optimal: {all_optimal}",
            shown.join(", "),
            total as f64 / baseline.1.max(1) as f64,
            baseline.0,
            total as f64 / floor_total.max(1) as f64
        );
    }
    if let (true, Some((_, alone))) = (known, baseline) {
        shared_rescue(&building, alone, chosen, seed)?;
    }
    Ok(())
}

/// Each rescue run's questions as `learning` says (robot-major), and whether every final
/// policy is optimal (`optimal`: each run's optimal evaluation).
fn six_runs(
    building: &Building,
    optimal: &[Vec<f64>],
    learning: &Learning,
) -> Result<(Vec<usize>, bool)> {
    let mut counts = Vec::new();
    let mut all_optimal = true;
    for (r, (_, mdp)) in building.robots().iter().enumerate() {
        for (o, (_, original)) in building.objectives().iter().enumerate() {
            let report = experiment::learn_in_process(building, r, o, learning)?;
            let mu = ExactSolver::new(mdp).solve(&report.weights)?.mu;
            all_optimal &= (original.evaluate(&mu) - optimal[r][o]).abs() < 1e-9;
            counts.push(report.queries.len());
        }
    }
    Ok((counts, all_optimal))
}

/// The six rescue runs' total questions at strategy seeds 1 to `seeds`, for each of `chosen`
/// that draws at random, with the signs known (negative) and unknown (`any`).
fn spread(seeds: u64, chosen: &[Strategy]) -> Result<()> {
    let building = Building::embedded_default()?;
    let optimal = experiment::optimal_evaluations(&building)?;
    println!(
        "\nThe six rescue scenarios at strategy seeds 1-{seeds} (--seed; total questions per seed, then mean [min-max]):"
    );
    for &name in chosen.iter().filter(|s| s.draws()) {
        let mut means = Vec::new();
        for sign in [WeightSign::NEGATIVE, WeightSign::ANY] {
            let mut totals = Vec::new();
            for seed in 1..=seeds {
                let (counts, all_optimal) =
                    six_runs(&building, &optimal, &learning(name, &sign, Some(seed)))?;
                anyhow::ensure!(
                    all_optimal,
                    "{name} --sign {sign} --seed {seed}: not optimal"
                );
                totals.push(counts.iter().sum::<usize>());
            }
            let mean = totals.iter().sum::<usize>() as f64 / totals.len().max(1) as f64;
            let shown: Vec<String> = totals.iter().map(usize::to_string).collect();
            println!(
                "  {name:<15} --sign {sign:<8} {} = {mean:.2} [{}-{}]; every final policy optimal",
                shown.join(" "),
                totals.iter().min().unwrap_or(&0),
                totals.iter().max().unwrap_or(&0)
            );
            means.push(mean);
        }
        println!(
            "  {name:<15} unknown / known signs: {:.2}x",
            means[1] / means[0].max(1e-9)
        );
    }
    Ok(())
}

/// The six rescue scenarios with a shared answer pool per objective for each of `chosen`,
/// against the first strategy's `alone` questions without it.
fn shared_rescue(
    building: &Building,
    alone: usize,
    chosen: &[Strategy],
    seed: Option<u64>,
) -> Result<()> {
    println!(
        "With a shared answer pool per objective (irle reproduce --in-process --share-answers):"
    );
    for &name in chosen {
        let learning = learning(name, &WeightSign::NEGATIVE, seed);
        let tables = experiment::reproduce_with_shared_answers(building, &learning)?;
        let counts: Vec<usize> = tables.learned.iter().flatten().map(|c| c.queries).collect();
        let all_optimal = (0..tables.robots.len()).all(|r| {
            (0..tables.objectives.len())
                .all(|o| (tables.transfer[r][o][r] - tables.optimal[r][o]).abs() < 1e-9)
        });
        let total: usize = counts.iter().sum();
        let shown: Vec<String> = counts.iter().map(|c| c.to_string()).collect();
        println!(
            "  {name:<15} total {total:>3} ({}) = {:.2}x {} alone; optimal: {all_optimal}",
            shown.join(", "),
            total as f64 / alone.max(1) as f64,
            chosen[0]
        );
    }
    Ok(())
}

/// Questions until the current policy has zero true regret, and until the certified stop.
fn milestones(report: &LearnerReport, hidden: &Weights, best: f64) -> (usize, usize) {
    let scale = best.abs().max(1.0);
    let zero_regret = report
        .history
        .iter()
        .find(|h| best - irle_common::dot(hidden.as_slice(), &h.current_mu) <= 1e-9 * scale)
        .map(|h| h.questions)
        .unwrap_or(report.queries.len());
    (zero_regret, report.queries.len())
}

/// The hidden weights of seed `seed`: uniform magnitudes at |w|_1 = 1, all positive when
/// `sign` is, else each sign + or - with even odds.
fn hidden_weights(k: usize, seed: u64, sign: &WeightSign) -> Result<Weights> {
    let mut rng = SplitMix64::new(seed);
    let raw: Vec<f64> = (0..k).map(|_| rng.next_f64()).collect();
    let total: f64 = raw.iter().sum();
    let mixed = *sign == WeightSign::ANY;
    let signed = raw
        .iter()
        .map(|w| match mixed && rng.below(2) == 0 {
            true => -w / total,
            false => w / total,
        })
        .collect();
    Ok(Weights::new(signed)?)
}

/// Random gridworlds with `k` features against hidden weights the learners are told `sign`
/// of (`positive`, or `any` with weights of random signs).
fn random_mdps(k: usize, args: &QuestionsArgs, sign: &WeightSign) -> Result<()> {
    println!(
        "\nRandom {0}x{0} gridworlds, k = {k}, --sign {sign}, {1} seeds (mean questions to zero regret / to the certified stop, ms per question):",
        args.side, args.seeds
    );
    let strategies: Vec<Strategy> = compared(k, &args.strategies)
        .into_iter()
        .filter(|s| *sign != WeightSign::ANY || *s != Strategy::Implied)
        .collect();
    let mut baseline = None;
    for name in strategies {
        let (mut to_zero, mut to_stop, mut millis, mut questions) = (0.0, 0.0, 0.0, 0usize);
        for seed in 0..args.seeds {
            let mdp = gridworld(args.side, k, 0.9, 100 + seed)?;
            let hidden = hidden_weights(k, seed, sign)?;
            let best = ExactSolver::new(&mdp).solve(&hidden)?.eval;
            let settings = LearnerSettings {
                backend: Backend::Vertices,
                seed: args.strategy_seed,
                ..LearnerSettings::of(name)
            };
            let started = Instant::now();
            let report = experiment::learn(
                Problem::new(k, sign.clone()),
                LocalSolver(ExactSolver::new(&mdp)),
                LocalEvaluator(LinearEvaluator::new(hidden.clone())),
                RunSettings::of(settings),
            )?;
            millis += started.elapsed().as_secs_f64() * 1000.0;
            let (zero, stop) = milestones(&report, &hidden, best);
            to_zero += zero as f64;
            to_stop += stop as f64;
            questions += report.queries.len();
        }
        let seeds = args.seeds as f64;
        let ratio = match baseline {
            None => {
                baseline = Some(to_zero / seeds);
                "baseline".to_string()
            }
            Some(b) => format!(
                "{:.2}x fewer to zero regret than random",
                b / (to_zero / seeds).max(1e-9)
            ),
        };
        println!(
            "  {name:<15} {:>6.1} / {:>6.1} questions, {:>8.1} ms/question  ({ratio})",
            to_zero / seeds,
            to_stop / seeds,
            millis / questions.max(1) as f64
        );
    }
    Ok(())
}

/// Pictures of the puller learning w1 (the paper's longest run), one line per strategy.
fn pictures(dir: &std::path::Path) -> Result<()> {
    std::fs::create_dir_all(dir)?;
    let building = Building::embedded_default()?;
    let mut reports = Vec::new();
    for name in Strategy::ALL {
        reports.push((
            name.name(),
            experiment::learn_in_process(&building, 1, 0, &Learning::of(name))?,
        ));
    }
    let runs: Vec<Series> = reports.iter().map(|(n, r)| Series::of(n, r)).collect();
    irle_learner::plots::regret_plot(
        &dir.join("regret-puller-w1.svg"),
        "puller, w1: regret bound over W against questions",
        irle_learner::plots::REGRET_BOUND,
        &runs,
    )?;
    for (name, report) in &reports {
        irle_learner::plots::simplex_plot(
            &dir.join(format!("simplex-puller-w1-{name}.svg")),
            &format!("puller, w1, {name}: consistent set on the simplex (walk, door, stair)"),
            &["walk".into(), "door".into(), "stair".into()],
            report,
        )?;
    }
    println!("pictures written to {}", dir.display());
    Ok(())
}
