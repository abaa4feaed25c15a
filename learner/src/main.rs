//! `irle-learner`: one learner process — one robot, one evaluator, one strategy — talking to
//! the simulator and the evaluator over iceoryx2 and publishing its progress.

use anyhow::{Context, Result};
use clap::Parser;
use irle_common::cli::permanent;
use irle_common::wire::{ProgressReport, ProgressState};
use irle_ipc::IpcNode;
use irle_learner::cli::{Args, LearnerKind};
use irle_learner::feasibility::{Journal, Query};
use irle_learner::ipc::{ProgressSender, RemoteEvaluator, RemoteSolver};
use irle_learner::replay::Replayed;
use irle_learner::sampled::{self, SampledRule, SampledSettings};
use irle_learner::state::{LearnerState, STATE_VERSION};
use irle_learner::strategy::QueryStrategy;
use irle_learner::voting::MajorityVote;
use irle_learner::{FeasibilitySettings, IncrementalFeasibility, StepOutcome};
use std::process::ExitCode;
use std::time::Duration;

/// The answers recorded in the state file to resume from (none for a fresh run, which must not
/// overwrite a state), and the journal that saves every new answer there.
fn durability(
    path: &std::path::Path,
    resume: bool,
    fresh: LearnerState,
) -> Result<(Vec<Query>, Journal)> {
    let recorded = if resume {
        let saved = match irle_learner::state::load(path) {
            Err(irle_learner::Error::StateDamaged { reason, .. }) => {
                set_aside_damaged(path, &reason)?;
                return Ok((Vec::new(), journal(path, fresh)));
            }
            loaded => loaded?,
        };
        if saved.setup() != fresh.setup() {
            return Err(irle_learner::Error::StateMismatch {
                path: path.to_path_buf(),
                saved: saved.setup(),
                current: fresh.setup(),
            }
            .into());
        }
        tracing::info!(
            "resuming with {} from {}",
            irle_common::cli::count(saved.queries.len(), "recorded answer"),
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
    Ok((recorded, journal(path, fresh)))
}

/// Saves the learner's answers to `path` after each one, as `fresh` with them.
fn journal(path: &std::path::Path, fresh: LearnerState) -> Journal {
    let path = path.to_path_buf();
    Box::new(move |queries| {
        let state = LearnerState {
            queries: queries.to_vec(),
            ..fresh.clone()
        };
        irle_learner::state::save(&path, &state).map_err(|e| e.to_string())
    })
}

/// Keeps a damaged state file as `<path>.damaged` (never read as answers) and says what that
/// costs: the learner starts over, and its evaluator answers every question it logged from its
/// log (the launcher's evaluators log every answer), so a person is not asked them again.
fn set_aside_damaged(path: &std::path::Path, reason: &str) -> Result<()> {
    let mut aside = path.as_os_str().to_owned();
    aside.push(".damaged");
    let aside = std::path::PathBuf::from(aside);
    std::fs::rename(path, &aside).with_context(|| {
        format!(
            "{} is damaged ({reason}) and cannot be moved aside to {}",
            path.display(),
            aside.display()
        )
    })?;
    tracing::warn!(
        "{} is damaged ({reason}): none of its answers are used; kept as {}. Starting over: \
         the evaluator answers the questions in its answer log without asking again",
        path.display(),
        aside.display()
    );
    Ok(())
}

/// What the learner's state file (`--state`) records about its setup.
fn fresh_state(cli: &Args, name: &str) -> LearnerState {
    LearnerState {
        version: STATE_VERSION,
        learner: name.to_string(),
        robot: cli.robot.clone(),
        evaluator: cli.evaluator.clone(),
        strategy: cli.strategy.name().to_string(),
        n_features: cli.features as u32,
        queries: Vec::new(),
    }
}

fn run(cli: Args) -> Result<()> {
    let _telemetry = irle_common::telemetry::init("irle-learner", cli.service.trace.as_deref())
        .context("cannot open the trace file")?;
    let name = cli.learner_name();
    irle_common::cli::parse_experiment(&name)
        .map_err(|m| permanent(format!("invalid learner name: {m}")))?;
    let vertex_free = vertex_free_rule(&cli).map_err(permanent)?;
    if cli.resume && cli.state.is_none() {
        Err(permanent("--resume needs --state FILE"))?;
    }
    let node =
        irle_ipc::open_node(&format!("irle-learner-{name}")).context("cannot join iceoryx2")?;
    let ports = Ports::connect(&node, &cli, &name)?;
    let prior = shared_answers(&cli).map_err(permanent)?;
    if !cli.prior.is_empty() {
        let shared = irle_common::cli::count(prior.len(), "shared answer");
        tracing::info!("{name} starts from {shared}");
    }
    match vertex_free {
        Some(rule) => run_vertex_free(&cli, &name, rule, ports, prior),
        None => run_vertices(&cli, &name, ports, prior),
    }
}

/// What a learner process talks through: its node, progress publisher and the two ports.
struct Ports<'n> {
    node: &'n IpcNode,
    progress: ProgressSender,
    solver: RemoteSolver<'n>,
    evaluator: MajorityVote<RemoteEvaluator<'n>>,
}

impl<'n> Ports<'n> {
    /// Connects learner `name` to the simulator and the evaluator, and publishes its progress.
    fn connect(node: &'n IpcNode, cli: &Args, name: &str) -> Result<Self> {
        let (experiment, transport) = (&cli.service.experiment, cli.service.transport());
        let progress = ProgressSender::create(node, experiment, name, transport.limits)?;
        let solver = RemoteSolver::connect(node, experiment, name, &cli.robot, &transport)?;
        let evaluator = RemoteEvaluator::connect(
            node,
            experiment,
            &cli.evaluator,
            name,
            &cli.robot,
            &transport,
        )?;
        Ok(Self {
            node,
            progress,
            solver,
            evaluator: MajorityVote::new(evaluator, cli.confirm),
        })
    }
}

/// Stays `cli.linger` seconds so a monitor that subscribed can read the final report (a
/// termination signal ends it early).
fn linger(node: &IpcNode, cli: &Args) {
    irle_ipc::pause(node, Duration::from_secs_f64(cli.linger.max(0.0)));
}

/// The constraints of the answers saved by the learners of `--prior` (same evaluator and
/// number of features), in the order given.
fn shared_answers(cli: &Args) -> Result<Vec<irle_learner::constraint::Constraint>> {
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
            cli.sign,
        ));
    }
    Ok(prior)
}

/// The vertex learner of this process.
type VertexLearner<'n> = IncrementalFeasibility<
    RemoteSolver<'n>,
    MajorityVote<RemoteEvaluator<'n>>,
    Box<dyn QueryStrategy>,
>;

/// The progress report of `learner` in `state`; `latest` are the weights last reported, for
/// a learner that can no longer report (a failure: its current weights, not zeros).
fn report_of(
    learner: &VertexLearner,
    name: &str,
    latest: &[f64],
    state: ProgressState,
    message: String,
) -> ProgressReport {
    let (weights, n_vertices, pair_visits) = match learner.report() {
        Ok(report) => (
            report.weights.as_slice().to_vec(),
            report.vertices.len() as u32,
            report.pair_visits as u64,
        ),
        Err(_) => (latest.to_vec(), 0, 0),
    };
    ProgressReport {
        learner: name.to_string(),
        state,
        iteration: learner.iteration(),
        n_vertices,
        n_queries: learner.queries().len() as u32,
        pair_visits,
        weights,
        message,
    }
}

/// The Incremental Feasibility Algorithm over W's vertices, publishing each iteration.
fn run_vertices(
    cli: &Args,
    name: &str,
    ports: Ports,
    prior: Vec<irle_learner::constraint::Constraint>,
) -> Result<()> {
    let settings = FeasibilitySettings {
        sign: cli.sign,
        tolerate: cli.tolerate,
        ..FeasibilitySettings::default()
    };
    let (k, strategy) = (cli.features, cli.strategy.build());
    let mut learner =
        IncrementalFeasibility::new(k, ports.solver, ports.evaluator, strategy, settings)
            .with_prior(prior);
    if let Some(path) = &cli.state {
        let (recorded, journal) =
            durability(path, cli.resume, fresh_state(cli, name)).map_err(permanent)?;
        learner = learner.with_recorded(&recorded)?.with_journal(journal);
    }
    let mut latest = vec![0.0; k];
    let outcome = loop {
        match learner.step() {
            Ok(StepOutcome::Continue) => {
                let running = ProgressState::Running;
                let report = report_of(&learner, name, &latest, running, String::new());
                latest.clone_from(&report.weights);
                ports
                    .progress
                    .send(&report)
                    .map_err(anyhow::Error::from_boxed)?;
            }
            Ok(StepOutcome::Converged) => break Ok(()),
            Err(error) => break Err(error),
        }
    };
    if let (Ok(()), Some(dir)) = (&outcome, &cli.plots) {
        let names: Vec<String> = if cli.feature_names.len() == k {
            cli.feature_names.clone()
        } else {
            (1..=k).map(|i| format!("f{i}")).collect()
        };
        irle_learner::plots::learner_pictures(dir, name, &names, &learner.report()?)
            .with_context(|| format!("cannot write pictures to {}", dir.display()))?;
    }
    let final_report = match &outcome {
        Ok(()) => report_of(&learner, name, &latest, ProgressState::Done, String::new()),
        Err(error) => report_of(
            &learner,
            name,
            &latest,
            ProgressState::Failed,
            error.to_string(),
        ),
    };
    ports
        .progress
        .send(&final_report)
        .map_err(anyhow::Error::from_boxed)?;
    println!(
        "{}",
        serde_json::json!({"learner": name, "state": final_report.state.name(), "weights": learner.report().is_ok().then_some(&final_report.weights), "queries": final_report.n_queries, "iterations": final_report.iteration, "askings": learner.evaluator().askings, "outvoted": learner.evaluator().outvoted, "overruled": learner.report().map(|r| r.overruled).unwrap_or(0)})
    );
    linger(ports.node, cli);
    outcome.with_context(|| format!("learner {name} failed"))
}

/// `--learner auto` runs the vertex-free learner above this many features.
const VERTEX_FREE_ABOVE: usize = 8;

/// The rule of the vertex-free learner if `--learner` (and the feature count) ask for it;
/// refuses flags it does not support.
fn vertex_free_rule(cli: &Args) -> Result<Option<SampledRule>> {
    let rule = SampledRule::of(cli.strategy);
    let wanted = match cli.learner {
        LearnerKind::Samples => true,
        LearnerKind::Vertices => false,
        LearnerKind::Auto => cli.features > VERTEX_FREE_ABOVE && rule.is_some(),
    };
    if !wanted {
        return Ok(None);
    }
    let rule = rule.with_context(|| {
        format!(
            "the vertex-free learner runs active, volume-removal or random; {:?} needs the \
             vertex list (--learner vertices)",
            cli.strategy.name()
        )
    })?;
    if cli.tolerate > 0 {
        anyhow::bail!(
            "the vertex-free learner (--learner samples, or auto above {VERTEX_FREE_ABOVE} \
             features) does not support --tolerate"
        );
    }
    Ok(Some(rule))
}

/// The vertex-free learner (`learner::sampled`) over the same ports and progress service.
fn run_vertex_free(
    cli: &Args,
    name: &str,
    rule: SampledRule,
    ports: Ports,
    prior: Vec<irle_learner::constraint::Constraint>,
) -> Result<()> {
    let Ports {
        node,
        progress,
        solver,
        evaluator,
    } = ports;
    // Durable by replay: the learner is deterministic, so answering its recorded questions
    // from the state file brings it back to where it was, asking nothing twice.
    let mut evaluator = match &cli.state {
        Some(path) => {
            let (recorded, journal) =
                durability(path, cli.resume, fresh_state(cli, name)).map_err(permanent)?;
            Replayed::new(evaluator, recorded, Some(journal))
        }
        None => Replayed::new(evaluator, Vec::new(), None),
    };
    let settings = SampledSettings {
        sign: cli.sign,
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
                ProgressState::Running,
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
        Ok(done) if done.stopped => (ProgressState::Done, String::new()),
        Ok(_) => (
            ProgressState::Failed,
            format!("no stop within {} questions", settings.max_questions),
        ),
        Err(error) => (ProgressState::Failed, error.to_string()),
    };
    progress
        .send(&report(state, rounds, questions, &weights, message.clone()))
        .map_err(anyhow::Error::from_boxed)?;
    println!(
        "{}",
        serde_json::json!({"learner": name, "state": state.name(), "weights": (rounds > 0).then_some(&weights), "queries": questions, "iterations": rounds, "askings": evaluator.inner().askings, "outvoted": evaluator.inner().outvoted, "overruled": 0, "vertex_free": true, "certified": outcome.as_ref().is_ok_and(|r| r.certified)})
    );
    linger(node, cli);
    let report = outcome.with_context(|| format!("learner {name} failed"))?;
    if let Some(dir) = &cli.plots {
        irle_learner::plots::sampled_pictures(dir, name, &report)
            .with_context(|| format!("cannot write pictures to {}", dir.display()))?;
    }
    if !report.stopped {
        anyhow::bail!("learner {name}: {message}");
    }
    Ok(())
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle-learner", run(Args::parse()))
}
