//! `irle`: the user-facing launcher. It parses the command line and hands off to the library.

use anyhow::{Context, Result, bail};
use clap::Parser;
use irle_common::telemetry::{self, StageLatency};
use irle_ipc::ServiceArgs;
use irle_launcher::cli::{self, Args, Command, DurabilityArgs, ReproduceArgs, WeightList};
use irle_launcher::report::{self, LearnerRow, Report};
use irle_launcher::reproduce::{self, TraceDir};
use irle_launcher::{experiment, launcher};
use irle_simulator::{Building, ExactSolver, Mdp};
use std::path::PathBuf;
use std::process::ExitCode;

fn write_json(path: &PathBuf, document: &serde_json::Value) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(document)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))
}

fn print_latency(stages: &[StageLatency]) {
    println!("\nLatency by stage (microseconds, from the processes' traces)");
    print!("{}", telemetry::render_summary(stages));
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
    if let Some(dir) = pictures_dir(&args) {
        write_pictures(dir, &building, &tables)?;
    }
    print!("{}", tables.render(args.building.is_none()));
    print_latency(&stages);
    if let Some(dir) = &args.report {
        let report = Report {
            title: "irle reproduce: the paper's experiment".to_string(),
            command: std::env::args().collect(),
            tables: Some(&tables),
            paper: args.building.is_none(),
            learners: table3_rows(&tables),
            processes: processes.as_deref(),
            stages: &stages,
        };
        let path = report::write(dir, &report)?;
        println!("\nReport: {}", path.display());
    }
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

/// Where pictures go: the report's directory, else `--plots`.
fn pictures_dir(args: &ReproduceArgs) -> Option<&PathBuf> {
    args.report.as_ref().or(args.plots.as_ref())
}

/// Table III's cells as the report's learner rows.
fn table3_rows(tables: &experiment::Tables) -> Vec<LearnerRow> {
    let mut rows = Vec::new();
    for (r, robot) in tables.robots.iter().enumerate() {
        for (o, objective) in tables.objectives.iter().enumerate() {
            let cell = &tables.learned[r][o];
            rows.push(LearnerRow {
                name: format!("{robot}-{objective}"),
                robot: robot.clone(),
                evaluator: objective.clone(),
                questions: cell.queries,
                weights: cell.weights.clone(),
            });
        }
    }
    rows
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
    if args.remote_tls.is_some() && !remote {
        bail!("--remote-tls applies to --remote-evaluator and --remote-simulator");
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
    let learning = experiment::Learning {
        settings: irle_learner::LearnerSettings {
            tolerate: args.evaluators.tolerate,
            ..irle_learner::LearnerSettings::of(args.strategy)
        },
        sign: args.sign,
    };
    let tables = if args.share_answers {
        experiment::reproduce_with_shared_answers(building, &learning)
    } else {
        experiment::reproduce_in_process(building, &learning)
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
        plots: pictures_dir(args).cloned(),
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
        tls: args.remote_tls.clone(),
    };
    plan.remote_evaluators = args
        .remote_evaluator
        .iter()
        .map(|r| remote(&r.name, &r.endpoint))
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
                irle_learner::plots::pictures(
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
    outputs: (Option<PathBuf>, Option<PathBuf>),
    durability: DurabilityArgs,
) -> Result<()> {
    let (json, report_dir) = outputs;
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
    if let Some(dir) = &report_dir {
        for learner in &mut plan.learners {
            learner.args.plots = Some(dir.clone());
        }
    }
    let node = irle_ipc::open_node("irle-launcher").context("cannot join iceoryx2")?;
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
    let mut learners = Vec::new();
    for (spec, report) in plan.learners.iter().zip(&outcome.results) {
        learners.push(LearnerRow {
            name: spec.name.clone(),
            robot: spec.args.robot.clone(),
            evaluator: spec.args.evaluator.clone(),
            questions: report.n_queries as usize,
            weights: report.weights.clone(),
        });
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
    if let Some(dir) = &report_dir {
        let report = Report {
            title: format!("irle experiment: {}", file.display()),
            command: std::env::args().collect(),
            tables: None,
            paper: false,
            learners,
            processes: Some(&outcome.processes),
            stages: &stages,
        };
        let path = report::write(dir, &report)?;
        println!("\nReport: {}", path.display());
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
    let scale = weights
        .as_slice()
        .iter()
        .fold(0.0f64, |m, w| m.max(w.abs()));
    if scale == 0.0 {
        bail!("--weights are all zero: every policy is optimal, so there is none to prefer");
    }
    // The optimal policy does not depend on the scale of w: solve at max |w_i| = 1, so a
    // huge or tiny scale cannot overflow or vanish, and give Eval at the scale asked.
    let unit = irle_common::Weights::new(weights.as_slice().iter().map(|w| w / scale).collect())?;
    let mut solution = ExactSolver::new(&model).solve(&unit)?;
    solution.eval = irle_common::dot(weights.as_slice(), solution.mu.as_slice());
    if !solution.eval.is_finite() {
        bail!("Eval = <w, mu> overflows at the scale of these --weights (max |w| = {scale:e})");
    }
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

fn run(cli: Args) -> Result<()> {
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
            report,
            durability,
        } => run_experiment(file, service, (json, report), durability),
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
            gamma,
            format,
            output,
        } => write_gridworld(side, features, seed, gamma, (format, output)),
    }
}

/// `irle gridworld`: makes the model and prints it, or writes it to the output file.
fn write_gridworld(
    side: u64,
    features: u64,
    seed: u64,
    gamma: f64,
    (format, output): (cli::ModelFormat, Option<PathBuf>),
) -> Result<()> {
    let mdp = irle_simulator::gridworld::gridworld(side as usize, features as usize, gamma, seed)?;
    match (format, output) {
        (cli::ModelFormat::Npz, Some(path)) => mdp.to_npz(&path)?,
        (cli::ModelFormat::Npz, None) => bail!(irle_common::cli::permanent(
            "--format npz writes a binary archive: name its file with --output FILE"
        )),
        (cli::ModelFormat::Toml, Some(path)) => std::fs::write(&path, mdp.to_toml())
            .with_context(|| format!("writing {}", path.display()))?,
        (cli::ModelFormat::Toml, None) => print!("{}", mdp.to_toml()),
    }
    Ok(())
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle", run(Args::parse()))
}
