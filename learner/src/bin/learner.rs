//! `irle-learner`: one learner process — one robot, one evaluator, one strategy — talking to
//! the simulator and the evaluator over iceoryx2 and publishing its progress.

use anyhow::{Context, Result};
use clap::Parser;
use irle_common::cli::ServiceArgs;
use irle_common::wire::{ProgressReport, progress_state};
use irle_learner::feasibility::{Journal, Query};
use irle_learner::ipc::{ProgressSender, RemoteEvaluator, RemoteSolver};
use irle_learner::replay::Replayed;
use irle_learner::sampled::{self, SampledRule, SampledSettings};
use irle_learner::state::{LearnerState, STATE_VERSION};
use irle_learner::voting::MajorityVote;
use irle_learner::{
    FeasibilitySettings, IncrementalFeasibility, StepOutcome, WeightSign, strategy,
};
use std::process::ExitCode;
use std::time::Duration;

/// Learn one robot's reward weights from an evaluator's verdicts (the Incremental Feasibility
/// Algorithm), asking the simulator for policies and the evaluator for preferences.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
    /// The robot to learn for (served by irle-simulator).
    #[arg(long)]
    robot: String,
    /// The evaluator to ask (the name it serves under, e.g. w1).
    #[arg(long)]
    evaluator: String,
    /// The query strategy: paper, implied, active, volume-removal or random.
    #[arg(long, default_value = "paper")]
    strategy: String,
    /// Which learner runs the strategy: `vertices` (the Incremental Feasibility Algorithm over
    /// W's vertex list: an exact regret bound every iteration), `samples` (vertex-free, for many
    /// features: LPs and hit-and-run samples of W; the exact certificate from the simulator's
    /// advantages service, or a sampled stop without it; active, volume-removal or random) or
    /// `auto` (samples above 8 features for those strategies, else vertices).
    #[arg(long, default_value = "auto", value_parser = ["auto", "vertices", "samples"])]
    learner: String,
    /// The seed of the vertex-free learner's samples.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The number of features.
    #[arg(long, default_value_t = 3)]
    features: usize,
    /// The sign of the weights: negative when every feature is undesirable.
    #[arg(long, default_value = "negative", value_parser = ["negative", "positive"])]
    sign: String,
    /// This learner's name in service names and questions (default: <robot>-<evaluator>).
    #[arg(long)]
    name: Option<String>,
    /// Answers the learner may overrule when they admit no linear evaluator (a noisy or
    /// changing evaluator); 0 stops and names the contradicting answers instead.
    #[arg(long, default_value_t = 0)]
    tolerate: usize,
    /// Ask each question until one verdict leads the others by this many answers (majority
    /// voting against an evaluator that errs now and then; 3 makes a 10%-noisy evaluator's
    /// wrong verdict win about once in 700 questions). 1 asks once.
    #[arg(long, default_value_t = 1, value_name = "LEAD", value_parser = clap::value_parser!(u32).range(1..=20))]
    confirm: u32,
    /// Save every question and answer to FILE (atomically, after each batch of answers), so an
    /// interrupted learner can resume without asking anything twice.
    #[arg(long, value_name = "FILE")]
    state: Option<std::path::PathBuf>,
    /// Start from the answers saved in another finished learner's state FILE (same evaluator
    /// and features): a shared answer pool. Repeatable; applied in the order given.
    #[arg(long, value_name = "FILE")]
    prior: Vec<std::path::PathBuf>,
    /// Continue the run saved in --state FILE: replay it, asking only what is new.
    #[arg(long)]
    resume: bool,
    /// Write SVG pictures of the run here when it converges: the regret bound against questions
    /// and, for 3 features, the consistent set on the weight simplex after each iteration.
    #[arg(long, value_name = "DIR")]
    plots: Option<std::path::PathBuf>,
    /// Feature names for the pictures, comma-separated (default: f1, f2, ...).
    #[arg(long, value_delimiter = ',')]
    feature_names: Vec<String>,
    /// Seconds to stay after finishing so monitors can read the result (SIGTERM ends it early).
    #[arg(long, default_value_t = 0.5)]
    linger: f64,
}

/// The answers recorded in the state file to resume from (none for a fresh run, which must not
/// overwrite a state), and the journal that saves every new answer there.
fn durability(
    path: &std::path::Path,
    resume: bool,
    fresh: LearnerState,
) -> Result<(Vec<Query>, Journal)> {
    let recorded = if resume {
        let saved = irle_learner::state::load(path)?;
        if saved.setup() != fresh.setup() {
            return Err(irle_learner::state::StateError::Mismatch {
                path: path.to_path_buf(),
                saved: saved.setup(),
                current: fresh.setup(),
            }
            .into());
        }
        eprintln!(
            "irle-learner: resuming with {} recorded answers from {}",
            saved.queries.len(),
            path.display()
        );
        saved.queries
    } else {
        if path.exists() {
            anyhow::bail!(
                "{} already holds a learner's state; pass --resume to continue it, or remove it",
                path.display()
            );
        }
        Vec::new()
    };
    let path = path.to_path_buf();
    let journal: Journal = Box::new(move |queries| {
        let state = LearnerState {
            queries: queries.to_vec(),
            ..fresh.clone()
        };
        irle_learner::state::save(&path, &state).map_err(|e| e.to_string())
    });
    Ok((recorded, journal))
}

/// What the learner's state file (`--state`) records about its setup.
fn fresh_state(cli: &Cli, name: &str) -> LearnerState {
    LearnerState {
        version: STATE_VERSION,
        learner: name.to_string(),
        robot: cli.robot.clone(),
        evaluator: cli.evaluator.clone(),
        strategy: cli.strategy.clone(),
        n_features: cli.features as u32,
        queries: Vec::new(),
    }
}

fn run(cli: Cli) -> Result<()> {
    let name = cli
        .name
        .clone()
        .unwrap_or_else(|| format!("{}-{}", cli.robot, cli.evaluator));
    irle_common::cli::parse_experiment(&name)
        .map_err(anyhow::Error::msg)
        .context("invalid learner name")?;
    let strategy = strategy::by_name(&cli.strategy).with_context(|| {
        format!(
            "unknown strategy {:?}; this build offers: {}",
            cli.strategy,
            strategy::STRATEGIES.join(", ")
        )
    })?;
    let sign = settings_sign(&cli);
    let vertex_free = vertex_free_rule(&cli)?;
    if cli.resume && cli.state.is_none() {
        anyhow::bail!("--resume needs --state FILE");
    }
    let (experiment, limits, wait) = (
        &cli.service.experiment,
        cli.service.limits(),
        cli.service.wait(),
    );
    let _telemetry = irle_common::telemetry::init(cli.service.trace.as_deref())
        .context("cannot open the trace file")?;
    let node = irle_common::ipc::open_node(&format!("irle-learner-{name}"))
        .context("cannot join iceoryx2")?;
    let progress = ProgressSender::create(&node, experiment, &name, limits)?;
    let solver = RemoteSolver::connect(&node, experiment, &name, &cli.robot, limits, wait)?;
    let evaluator = RemoteEvaluator::connect(
        &node,
        experiment,
        &cli.evaluator,
        &name,
        &cli.robot,
        limits,
        wait,
    )?;
    let settings = FeasibilitySettings {
        sign,
        tolerate: cli.tolerate,
        ..FeasibilitySettings::default()
    };
    let evaluator = MajorityVote::new(evaluator, cli.confirm);
    let mut prior = Vec::new();
    for path in &cli.prior {
        let saved = irle_learner::state::load(path)?;
        if saved.evaluator != cli.evaluator || saved.n_features as usize != cli.features {
            anyhow::bail!(
                "{} holds answers of evaluator {:?} with {} features; this learner asks {:?} with {}",
                path.display(),
                saved.evaluator,
                saved.n_features,
                cli.evaluator,
                cli.features
            );
        }
        prior.extend(irle_learner::feasibility::answer_constraints(
            &saved.queries,
            sign,
        ));
    }
    if !cli.prior.is_empty() {
        eprintln!(
            "irle-learner: {name} starts from {} shared answers",
            prior.len()
        );
    }
    if let Some(rule) = vertex_free {
        return run_vertex_free(
            &cli, &name, rule, solver, evaluator, &progress, prior, &node,
        );
    }
    let mut learner =
        IncrementalFeasibility::new(cli.features, solver, evaluator, strategy, settings)
            .with_prior(prior);
    if let Some(path) = &cli.state {
        let (recorded, journal) = durability(path, cli.resume, fresh_state(&cli, &name))?;
        learner = learner.with_recorded(&recorded)?.with_journal(journal);
    }

    let report_of = |learner: &IncrementalFeasibility<_, _, _>,
                     state: u32,
                     message: String|
     -> ProgressReport {
        let (weights, n_vertices, pair_visits) = match learner.report() {
            Ok(report) => (
                report.weights.as_slice().to_vec(),
                report.vertices.len() as u32,
                report.pair_visits as u64,
            ),
            Err(_) => (vec![0.0; cli.features], 0, 0),
        };
        ProgressReport {
            learner: name.clone(),
            state,
            iteration: learner.iteration(),
            n_vertices,
            n_queries: learner.queries().len() as u32,
            pair_visits,
            weights,
            message,
        }
    };
    let outcome = loop {
        match learner.step() {
            Ok(StepOutcome::Continue) => progress
                .send(&report_of(&learner, progress_state::RUNNING, String::new()))
                .map_err(anyhow::Error::from_boxed)?,
            Ok(StepOutcome::Converged) => break Ok(()),
            Err(error) => break Err(error),
        }
    };
    if let (Ok(()), Some(dir)) = (&outcome, &cli.plots) {
        let names: Vec<String> = if cli.feature_names.len() == cli.features {
            cli.feature_names.clone()
        } else {
            (1..=cli.features).map(|i| format!("f{i}")).collect()
        };
        let report = learner.report()?;
        irle_learner::plots::learner_pictures(dir, &name, &names, &report)
            .with_context(|| format!("cannot write pictures to {}", dir.display()))?;
    }
    let final_report = match &outcome {
        Ok(()) => report_of(&learner, progress_state::DONE, String::new()),
        Err(error) => report_of(&learner, progress_state::FAILED, error.to_string()),
    };
    progress
        .send(&final_report)
        .map_err(anyhow::Error::from_boxed)?;
    println!(
        "{}",
        serde_json::json!({"learner": name, "state": if outcome.is_ok() { "done" } else { "failed" }, "weights": final_report.weights, "queries": final_report.n_queries, "iterations": final_report.iteration, "askings": learner.evaluator().askings, "outvoted": learner.evaluator().outvoted, "overruled": learner.report().map(|r| r.overruled).unwrap_or(0)})
    );
    // Stay briefly so a monitor that subscribed can read the final report.
    irle_common::ipc::pause(&node, Duration::from_secs_f64(cli.linger.max(0.0)));
    outcome.with_context(|| format!("learner {name} failed"))
}

/// The sign of `--sign`.
fn settings_sign(cli: &Cli) -> WeightSign {
    if cli.sign == "positive" {
        WeightSign::Positive
    } else {
        WeightSign::Negative
    }
}

/// `--learner auto` runs the vertex-free learner above this many features.
const VERTEX_FREE_ABOVE: usize = 8;

/// The rule of the vertex-free learner if `--learner` (and the feature count) ask for it;
/// refuses flags it does not support.
fn vertex_free_rule(cli: &Cli) -> Result<Option<SampledRule>> {
    let rule = SampledRule::by_name(&cli.strategy);
    let wanted = match cli.learner.as_str() {
        "samples" => true,
        "vertices" => false,
        _ => cli.features > VERTEX_FREE_ABOVE && rule.is_some(),
    };
    if !wanted {
        return Ok(None);
    }
    let rule = rule.with_context(|| {
        format!(
            "the vertex-free learner runs active, volume-removal or random; {:?} needs the \
             vertex list (--learner vertices)",
            cli.strategy
        )
    })?;
    if cli.plots.is_some() || cli.tolerate > 0 {
        anyhow::bail!(
            "the vertex-free learner (--learner samples, or auto above {VERTEX_FREE_ABOVE} \
             features) does not support --plots or --tolerate"
        );
    }
    Ok(Some(rule))
}

/// The vertex-free learner (`learner::sampled`) over the same ports and progress service.
#[allow(clippy::too_many_arguments)]
fn run_vertex_free(
    cli: &Cli,
    name: &str,
    rule: SampledRule,
    solver: RemoteSolver,
    evaluator: MajorityVote<RemoteEvaluator>,
    progress: &ProgressSender,
    prior: Vec<irle_learner::constraint::Constraint>,
    node: &irle_common::ipc::IpcNode,
) -> Result<()> {
    // Durable by replay: the learner is deterministic, so answering its recorded questions
    // from the state file brings it back to where it was, asking nothing twice.
    let mut evaluator = match &cli.state {
        Some(path) => {
            let (recorded, journal) = durability(path, cli.resume, fresh_state(cli, name))?;
            Replayed::new(evaluator, recorded, Some(journal))
        }
        None => Replayed::new(evaluator, Vec::new(), None),
    };
    let settings = SampledSettings {
        sign: settings_sign(cli),
        seed: cli.seed,
        ..SampledSettings::default()
    };
    let report = |state, iteration, questions, weights: &[f64], message: String| ProgressReport {
        learner: name.to_string(),
        state,
        iteration,
        n_vertices: 0,
        n_queries: questions as u32,
        pair_visits: 0,
        weights: weights.to_vec(),
        message,
    };
    let (mut rounds, mut latest, mut unsent) = (0u32, (0, vec![0.0; cli.features]), None);
    let outcome = sampled::learn_observed(
        cli.features,
        solver,
        &mut evaluator,
        rule,
        &settings,
        prior,
        &mut |questions, weights| {
            rounds += 1;
            latest = (questions, weights.as_slice().to_vec());
            let sent = progress.send(&report(
                progress_state::RUNNING,
                rounds,
                questions,
                weights.as_slice(),
                String::new(),
            ));
            if let Err(error) = sent {
                unsent.get_or_insert(error);
            }
        },
    );
    if let Some(error) = unsent {
        return Err(anyhow::Error::from_boxed(error).context("cannot publish progress"));
    }
    let (questions, weights) = match &outcome {
        Ok(done) => (done.questions, done.weights.as_slice().to_vec()),
        Err(_) => latest,
    };
    let (state, message) = match &outcome {
        Ok(done) if done.stopped => (progress_state::DONE, String::new()),
        Ok(_) => (
            progress_state::FAILED,
            format!("no stop within {} questions", settings.max_questions),
        ),
        Err(error) => (progress_state::FAILED, error.to_string()),
    };
    progress
        .send(&report(state, rounds, questions, &weights, message.clone()))
        .map_err(anyhow::Error::from_boxed)?;
    println!(
        "{}",
        serde_json::json!({"learner": name, "state": if state == progress_state::DONE { "done" } else { "failed" }, "weights": weights, "queries": questions, "iterations": rounds, "askings": evaluator.inner().askings, "outvoted": evaluator.inner().outvoted, "overruled": 0, "vertex_free": true, "certified": outcome.as_ref().is_ok_and(|r| r.certified)})
    );
    irle_common::ipc::pause(node, Duration::from_secs_f64(cli.linger.max(0.0)));
    let report = outcome.with_context(|| format!("learner {name} failed"))?;
    if !report.stopped {
        anyhow::bail!("learner {name}: {message}");
    }
    Ok(())
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle-learner", run(Cli::parse()))
}
