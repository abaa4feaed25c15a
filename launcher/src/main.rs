//! `irle`: the user-facing launcher. It parses the command line and hands off to the library.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use irle_common::cli::ServiceArgs;
use irle_common::telemetry::{self, StageLatency};
use irle_launcher::reproduce::{self, TraceDir};
use irle_launcher::{experiment, launcher};
use irle_learner::strategy::Strategy;
use irle_learner::{FeasibilitySettings, WeightSign};
use irle_simulator::{Building, ExactSolver, Mdp};
use std::path::PathBuf;
use std::process::ExitCode;

/// Inverse Reinforcement Learning with Evaluation: learn reward weights from an evaluator's
/// preferences between pairs of policies.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reproduce the paper's experiment (Tables II, III and IV) and print it beside the paper's values.
    Reproduce(ReproduceArgs),
    /// Run a user-defined set of (robot, evaluator, strategy) learners from a TOML file, each as
    /// its own process (format: docs/experiment-format.md).
    Experiment {
        /// The experiment file.
        file: PathBuf,
        #[command(flatten)]
        service: ServiceArgs,
        /// Also write the results as JSON to this file.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        #[command(flatten)]
        durability: DurabilityArgs,
    },
    /// Print one robot's preferred optimal policy, its feature expectations mu and Eval = <w, mu>.
    Solve {
        /// The robot of the building (ignored with --mdp).
        #[arg(long, required_unless_present = "mdp")]
        robot: Option<String>,
        /// The weights, comma-separated, one per feature (e.g. -0.1,-0.15,-0.75).
        #[arg(long, allow_hyphen_values = true, value_parser = parse_weights)]
        weights: WeightList,
        /// A building file to use instead of the embedded default.
        #[arg(long, value_name = "FILE", conflicts_with = "mdp")]
        building: Option<PathBuf>,
        /// A general MDP file (see docs/mdp-format.md) instead of a building.
        #[arg(long, value_name = "FILE")]
        mdp: Option<PathBuf>,
        /// Print {"policy": [...], "mu": [...], "eval": x} instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Print a random gridworld as an MDP file (docs/mdp-format.md), to try many features:
    /// side x side states, actions up/down/left/right (0.7 where meant, 0.1 each other way),
    /// seeded random features in [0, 1) per (state, action), a uniform start, gamma 0.9.
    Gridworld {
        /// States per side.
        #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u64).range(1..=1000))]
        side: u64,
        /// Features.
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=64))]
        features: u64,
        /// The seed of the features.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

/// How the paper's evaluators answer and how the learners treat their answers (across
/// processes only).
#[derive(clap::Args)]
struct EvaluatorArgs {
    /// Each evaluator answers wrongly with this probability (seeded by --noise-seed).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// The seed of the evaluators' wrong answers.
    #[arg(long, default_value_t = 1)]
    noise_seed: u64,
    /// Each evaluator thinks this many milliseconds before an answer (a person's pace).
    #[arg(long, default_value_t = 0, value_name = "MS")]
    think_ms: u64,
    /// Learners ask each question until one verdict leads by LEAD answers (majority voting
    /// against --noise); 1 asks once.
    #[arg(long, default_value_t = 1, value_name = "LEAD", value_parser = clap::value_parser!(u32).range(1..=20))]
    confirm: u32,
    /// Answers each learner may overrule when they admit no linear evaluator.
    #[arg(long, default_value_t = 0)]
    tolerate: usize,
}

/// Where a multi-process run keeps what survives a crash.
#[derive(clap::Args)]
struct DurabilityArgs {
    /// Keep learners' state files and evaluators' answer logs here (default:
    /// $XDG_STATE_HOME/irle/<experiment>, else ~/.local/state/irle/<experiment>).
    #[arg(long, value_name = "DIR")]
    state_dir: Option<PathBuf>,
    /// Continue the unfinished run saved in the state directory: no answered question is asked
    /// again.
    #[arg(long)]
    resume: bool,
    /// Keep the state directory (the answers) after a successful run; by default it is removed.
    #[arg(long)]
    keep_state: bool,
    /// Restarts allowed per process (simulator, evaluator, learner) that dies mid-run.
    #[arg(long, default_value_t = 3)]
    max_restarts: u32,
}

impl DurabilityArgs {
    fn durability(&self, experiment: &str) -> launcher::Durability {
        launcher::Durability {
            state_dir: self
                .state_dir
                .clone()
                .unwrap_or_else(|| launcher::Durability::default_dir(experiment)),
            resume: self.resume,
            keep: self.keep_state,
            max_restarts: self.max_restarts,
        }
    }
}

/// Parses `NAME=ENDPOINT`.
fn parse_remote(text: &str) -> Result<(String, String), String> {
    let (name, endpoint) = text
        .split_once('=')
        .ok_or_else(|| format!("{text:?} is not NAME=ENDPOINT (e.g. w1=tcp/10.0.0.2:17447)"))?;
    irle_common::cli::parse_experiment(name)?;
    if !endpoint.contains('/') {
        return Err(format!(
            "{endpoint:?} is not a zenoh endpoint such as tcp/10.0.0.2:17447"
        ));
    }
    Ok((name.to_string(), endpoint.to_string()))
}

/// Weights as typed on the command line, before validation.
#[derive(Clone)]
struct WeightList(Vec<f64>);

/// Parses comma-separated weights such as `-0.1,-0.15,-0.75`.
fn parse_weights(text: &str) -> Result<WeightList, String> {
    text.split(',')
        .map(|part| {
            part.trim()
                .parse::<f64>()
                .map_err(|_| format!("{part:?} is not a number"))
        })
        .collect::<Result<_, _>>()
        .map(WeightList)
}

fn write_json(path: &PathBuf, document: &serde_json::Value) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(document)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))
}

fn print_latency(stages: &[StageLatency]) {
    println!("\nLatency by stage (microseconds, from the processes' traces)");
    print!("{}", telemetry::render_summary(stages));
}

/// The flags of `irle reproduce`.
#[derive(clap::Args)]
struct ReproduceArgs {
    /// Run every learner, the simulator and the evaluators inside this process instead of
    /// as 1 simulator, 1 evaluator per objective and 1 learner per (robot, objective).
    #[arg(long)]
    in_process: bool,
    #[command(flatten)]
    service: ServiceArgs,
    /// Also write the tables (and processes, latency) as JSON to this file.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// A building file to use instead of the embedded default (see docs/building-format.md).
    #[arg(long, value_name = "FILE")]
    building: Option<PathBuf>,
    /// The query strategy of every learner: paper (Table I), implied (skip answers W already
    /// implies), active (one question at a time, certified stop), volume-removal (the
    /// sampling baseline of the literature), random (random informative pairs).
    #[arg(long, value_parser = Strategy::parse, default_value = "paper")]
    strategy: Strategy,
    /// The sign of the objectives' weights: negative (every feature undesirable) or positive.
    #[arg(long, value_parser = WeightSign::parse, default_value = "negative")]
    sign: WeightSign,
    /// Let the learners of one objective start from each other's answers: each robot's
    /// learner starts from the answers its evaluator gave the robots before it (building
    /// order), which therefore run first.
    #[arg(long)]
    share_answers: bool,
    #[command(flatten)]
    evaluators: EvaluatorArgs,
    #[command(flatten)]
    durability: DurabilityArgs,
    /// Use evaluator NAME on another host, reached through its `irle-bridge export` at
    /// ENDPOINT (e.g. w1=tcp/10.0.0.2:17447); repeatable. Needs the bridge build.
    #[arg(long, value_name = "NAME=ENDPOINT", value_parser = parse_remote)]
    remote_evaluator: Vec<(String, String)>,
    /// Use the simulator on another host, reached through its `irle-bridge export
    /// --simulator` at ENDPOINT. Needs the bridge build.
    #[arg(long, value_name = "ENDPOINT")]
    remote_simulator: Option<String>,
    /// The experiment's name on the network, if the other host names it differently.
    #[arg(long, value_name = "NAME")]
    remote_network: Option<String>,
    /// Write SVG pictures here: per learner the regret bound against questions and (k = 3)
    /// the consistent set on the simplex after each iteration; Table IV as a heat map.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
}

fn reproduce(args: ReproduceArgs) -> Result<()> {
    check_reproduce_flags(&args)?;
    let building = Building::load(args.building.as_deref())?;
    let trace_dir = TraceDir::create(&args.service.experiment)
        .context("cannot create a directory for traces")?;
    let (tables, processes, stages) = if args.in_process {
        reproduce_in_process(&args, &building, &trace_dir)?
    } else {
        reproduce_across_processes(&args, &building, &trace_dir)?
    };
    if let Some(dir) = &args.plots {
        write_pictures(dir, &building, &tables)?;
    }
    print!("{}", tables.render(args.building.is_none()));
    print_latency(&stages);
    if let Some(path) = &args.json {
        let mut document = tables.to_json();
        if let Some(processes) = processes {
            document["processes"] = serde_json::to_value(processes)?;
        }
        document["latency"] = serde_json::to_value(stages)?;
        write_json(path, &document)?;
    }
    Ok(())
}

/// The tables, the processes that made them (none in process) and the latency by stage.
type Reproduced = (
    experiment::Tables,
    Option<Vec<launcher::ProcessInfo>>,
    Vec<StageLatency>,
);

/// Refuses flag combinations `irle reproduce` does not offer.
fn check_reproduce_flags(args: &ReproduceArgs) -> Result<()> {
    let remote = !args.remote_evaluator.is_empty() || args.remote_simulator.is_some();
    if args.in_process && remote {
        bail!("--remote-evaluator applies to the multi-process run; drop --in-process to use it");
    }
    let evaluators = &args.evaluators;
    if !(0.0..=1.0).contains(&evaluators.noise) {
        bail!(
            "--noise {} is not a probability in [0, 1]",
            evaluators.noise
        );
    }
    if !args.in_process {
        return Ok(());
    }
    if args.share_answers && evaluators.noise > 0.0 {
        bail!("--share-answers with --noise is not offered");
    }
    let multi_process_only = [
        (evaluators.noise > 0.0, "noise"),
        (evaluators.think_ms > 0, "think-ms"),
        (evaluators.confirm > 1, "confirm"),
        (args.durability.resume, "resume"),
        (args.durability.state_dir.is_some(), "state-dir"),
    ];
    if let Some((_, flag)) = multi_process_only.iter().find(|(given, _)| *given) {
        bail!("--{flag} applies to the multi-process run; drop --in-process to use it");
    }
    Ok(())
}

/// The paper's experiment in this process, traced into `trace_dir`.
fn reproduce_in_process(
    args: &ReproduceArgs,
    building: &Building,
    trace_dir: &TraceDir,
) -> Result<Reproduced> {
    let part = telemetry::TracePart {
        path: trace_dir.0.join("irle.json"),
        label: "irle (in process)".into(),
    };
    let guard = telemetry::init("irle", Some(&part.path)).context("cannot open the trace file")?;
    let settings = FeasibilitySettings {
        sign: args.sign,
        tolerate: args.evaluators.tolerate,
        ..FeasibilitySettings::default()
    };
    let tables = if args.share_answers {
        experiment::reproduce_with_shared_answers(building, args.strategy, &settings)
    } else {
        experiment::reproduce_in_process(building, args.strategy, &settings)
    }
    .context("the experiment failed")?;
    drop(guard);
    let stages = reproduce::summarise(&[part], args.service.trace.as_deref())?;
    Ok((tables, None, stages))
}

/// The paper's experiment as one process per simulator, evaluator and learner.
fn reproduce_across_processes(
    args: &ReproduceArgs,
    building: &Building,
    trace_dir: &TraceDir,
) -> Result<Reproduced> {
    let (service, evaluators) = (&args.service, &args.evaluators);
    let options = reproduce::PaperOptions {
        strategy: args.strategy,
        sign: args.sign,
        noise: evaluators.noise,
        noise_seed: evaluators.noise_seed,
        think_ms: evaluators.think_ms,
        confirm: evaluators.confirm,
        tolerate: evaluators.tolerate,
        plots: args.plots.clone(),
        share_answers: args.share_answers,
    };
    let mut plan = reproduce::paper_plan(
        building,
        args.building.as_deref(),
        service,
        &options,
        trace_dir.0.clone(),
    );
    plan.durability = Some(args.durability.durability(&service.experiment));
    let network = args
        .remote_network
        .clone()
        .unwrap_or_else(|| service.experiment.clone());
    let remote = |name: &str, endpoint: &str| launcher::RemoteService {
        name: name.to_string(),
        endpoint: endpoint.to_string(),
        network: network.clone(),
    };
    plan.remote_evaluators = args
        .remote_evaluator
        .iter()
        .map(|(name, endpoint)| remote(name, endpoint))
        .collect();
    plan.remote_simulator = args
        .remote_simulator
        .as_deref()
        .map(|endpoint| remote("simulator", endpoint));
    let (tables, outcome) = reproduce::across_processes(building, &plan)
        .context("the multi-process experiment failed")?;
    let stages = reproduce::summarise(&outcome.traces, service.trace.as_deref())?;
    Ok((tables, Some(outcome.processes), stages))
}

/// Table IV's heat map, and each learner's pictures when the reports are at hand (in process;
/// across processes the learners write their own).
fn write_pictures(
    dir: &std::path::Path,
    building: &Building,
    tables: &experiment::Tables,
) -> Result<()> {
    let context = || format!("cannot write pictures to {}", dir.display());
    std::fs::create_dir_all(dir).with_context(context)?;
    for (r, (robot, mdp)) in building.robots().iter().enumerate() {
        for (o, (objective, _)) in building.objectives().iter().enumerate() {
            if let Some(report) = &tables.learned[r][o].report {
                irle_learner::plots::learner_pictures(
                    dir,
                    &format!("{robot}-{objective}"),
                    mdp.feature_names(),
                    report,
                )
                .with_context(context)?;
            }
        }
    }
    irle_launcher::heat_map::transfer_heat_map(&dir.join("table4-heat-map.svg"), tables)
        .with_context(context)?;
    tracing::info!("pictures written to {}", dir.display());
    Ok(())
}

fn run_experiment(
    file: PathBuf,
    service: ServiceArgs,
    json: Option<PathBuf>,
    durability: DurabilityArgs,
) -> Result<()> {
    let trace_dir =
        TraceDir::create(&service.experiment).context("cannot create a directory for traces")?;
    let loaded = irle_launcher::experiment_file::load(
        &file,
        &service,
        irle_common::cli::sibling_dir(),
        trace_dir.0.clone(),
    )?;
    let mut plan = loaded.plan;
    plan.durability = Some(durability.durability(&service.experiment));
    let node = irle_common::ipc::open_node("irle-launcher").context("cannot join iceoryx2")?;
    let mut view =
        reproduce::ProgressView::new(plan.learners.iter().map(|l| l.name.clone()).collect());
    let outcome = launcher::launch(&node, &plan, |report| view.update(report))
        .context("the experiment failed")?;
    let stages = reproduce::summarise(&outcome.traces, service.trace.as_deref())?;
    println!(
        "{:<24} {:<10} {:<12} {:>9} {:>10}  weights",
        "learner", "robot", "evaluator", "questions", "iterations"
    );
    let mut rows = Vec::new();
    for (spec, report) in plan.learners.iter().zip(&outcome.results) {
        let weights: Vec<String> = report.weights.iter().map(|w| format!("{w:.4}")).collect();
        println!(
            "{:<24} {:<10} {:<12} {:>9} {:>10}  ({})",
            spec.name,
            spec.args.robot,
            spec.args.evaluator,
            report.n_queries,
            report.iteration,
            weights.join(", ")
        );
        rows.push(serde_json::json!({"name": spec.name, "robot": spec.args.robot, "evaluator": spec.args.evaluator, "weights": report.weights, "queries": report.n_queries, "iterations": report.iteration}));
    }
    print_latency(&stages);
    if let Some(path) = json {
        write_json(
            &path,
            &serde_json::json!({"learners": rows, "processes": outcome.processes, "latency": stages}),
        )?;
    }
    Ok(())
}

fn solve(
    robot: Option<String>,
    weights: WeightList,
    building: Option<PathBuf>,
    mdp: Option<PathBuf>,
    json: bool,
) -> Result<()> {
    let model: Mdp = match &mdp {
        Some(path) => Mdp::from_file(path)?,
        None => {
            let building = Building::load(building.as_deref())?;
            let robot = robot.context("--robot is required with a building")?;
            building.robot(&robot)?.clone()
        }
    };
    let weights = irle_common::Weights::new(weights.0).context("invalid --weights")?;
    let solution = ExactSolver::new(&model).solve(&weights)?;
    if json {
        println!(
            "{}",
            serde_json::json!({"policy": solution.policy.0, "mu": solution.mu.as_slice(), "eval": solution.eval})
        );
        return Ok(());
    }
    println!("{:<12} action", "state");
    for (state, action) in solution.policy.0.iter().enumerate() {
        println!(
            "{:<12} {}",
            model.state_names()[state],
            model.action_names()[*action as usize]
        );
    }
    let mu: Vec<String> = model
        .feature_names()
        .iter()
        .zip(solution.mu.as_slice())
        .map(|(n, v)| format!("{n}={v:.6}"))
        .collect();
    println!("mu   {}", mu.join(" "));
    println!("eval {:.6}", solution.eval);
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    // An in-process run traces this process, so it installs the subscriber with its trace file.
    let in_process = matches!(&cli.command, Command::Reproduce(args) if args.in_process);
    let _telemetry = if in_process {
        None
    } else {
        Some(telemetry::init("irle", None).context("cannot install logging")?)
    };
    match cli.command {
        Command::Reproduce(args) => reproduce(args),
        Command::Experiment {
            file,
            service,
            json,
            durability,
        } => run_experiment(file, service, json, durability),
        Command::Solve {
            robot,
            weights,
            building,
            mdp,
            json,
        } => solve(robot, weights, building, mdp, json),
        Command::Gridworld {
            side,
            features,
            seed,
        } => {
            let mdp =
                irle_simulator::gridworld::gridworld(side as usize, features as usize, 0.9, seed)?;
            print!("{}", mdp.to_toml());
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle", run(Cli::parse()))
}
