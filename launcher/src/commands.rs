//! What each subcommand of `irle` does: `reproduce` (the paper's experiment, in this process
//! or as processes), `experiment` (a TOML file of learners), `solve`, `gridworld` and
//! `convert`. Each writes its results to the writer it is given; the `irle` binary passes
//! standard output.

use crate::cli::{
    Args, Command, ConvertArgs, DurabilityArgs, ModelFormat, ReproduceArgs, WeightList,
};
use crate::report::{self, LearnerRow, Report};
use crate::reproduce::{self, TraceDir};
use crate::{Error, experiment, launcher, outputs};
use irle_common::telemetry::{self, StageLatency};
use irle_ipc::ServiceArgs;
use irle_simulator::{Building, ExactSolver, Mdp};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Runs the subcommand of `args`, its results written to `out`.
pub fn run(args: Args, out: &mut dyn Write) -> Result<(), Error> {
    // An in-process run traces this process, so it installs the subscriber with its trace file.
    let in_process = matches!(&args.command, Command::Reproduce(args) if args.in_process);
    let _telemetry = if in_process {
        None
    } else {
        Some(telemetry::init("irle", None).map_err(Error::Trace)?)
    };
    match args.command {
        Command::Reproduce(args) => reproduce(&args, out),
        Command::Experiment {
            file,
            service,
            json,
            report,
            durability,
        } => run_experiment(&file, &service, (json, report), &durability, out),
        Command::Solve {
            robot,
            weights,
            building,
            mdp,
            json,
        } => solve(robot, &weights, (building, mdp), json, out),
        Command::Gridworld {
            side,
            features,
            seed,
            gamma,
            format,
            output,
        } => gridworld(side, features, seed, gamma, (format, output), out),
        Command::Convert(args) => convert(&args),
    }
}

/// The tables, the processes that made them (none in process), the latency by stage and the
/// saved answers to remove once the results are written.
type Reproduced = (
    experiment::Tables,
    Option<Vec<launcher::ProcessInfo>>,
    Vec<StageLatency>,
    Option<launcher::FinishedState>,
);

/// `irle reproduce`: Tables II-IV beside the paper's, the latency by stage, and the files asked for.
fn reproduce(args: &ReproduceArgs, out: &mut dyn Write) -> Result<(), Error> {
    check_reproduce_flags(args)?;
    outputs::check(
        &[args.json.as_deref(), args.service.trace.as_deref()],
        &[args.report.as_deref(), args.plots.as_deref()],
    )?;
    let building = Building::load(args.building.as_deref())?;
    experiment::check_objectives_fit(&building, &args.sign)?;
    let trace_dir = TraceDir::create(&args.service.experiment).map_err(Error::Trace)?;
    let (tables, processes, stages, finished_state) = if args.in_process {
        reproduce_in_process(args, &building, &trace_dir)?
    } else {
        reproduce_across_processes(args, &building, &trace_dir)?
    };
    if let Some(dir) = pictures_dir(args) {
        write_pictures(dir, &building, &tables)?;
    }
    write!(out, "{}", tables.render(args.building.is_none())).map_err(Error::Write)?;
    print_latency(out, &stages)?;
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
        writeln!(out, "\nReport: {}", path.display()).map_err(Error::Write)?;
    }
    if let Some(path) = &args.json {
        let mut document = tables.to_json();
        if let Some(processes) = processes {
            document["processes"] = serde_json::to_value(processes).map_err(Error::Json)?;
        }
        document["latency"] = serde_json::to_value(stages).map_err(Error::Json)?;
        // What the run was told, so a result file says how to repeat it.
        document["settings"] = serde_json::to_value(args).map_err(Error::Json)?;
        write_json(path, &document)?;
    }
    if let Some(state) = finished_state {
        state.remove();
    }
    Ok(())
}

/// Writes `document` to `path`, pretty-printed.
fn write_json(path: &Path, document: &serde_json::Value) -> Result<(), Error> {
    let text = serde_json::to_string_pretty(document).map_err(Error::Json)? + "\n";
    std::fs::write(path, text).map_err(|source| Error::Output {
        path: path.to_path_buf(),
        source,
    })
}

/// The per-stage latency table.
fn print_latency(out: &mut dyn Write, stages: &[StageLatency]) -> Result<(), Error> {
    writeln!(
        out,
        "\nLatency by stage (microseconds, from the processes' traces)"
    )
    .and_then(|()| write!(out, "{}", telemetry::render_summary(stages)))
    .map_err(Error::Write)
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

/// Refuses flag combinations `irle reproduce` does not offer.
fn check_reproduce_flags(args: &ReproduceArgs) -> Result<(), Error> {
    let usage = |message: String| Err(Error::Usage(message));
    let remote = !args.remote_evaluator.is_empty() || args.remote_simulator.is_some();
    if args.in_process && remote {
        return usage(
            "--remote-evaluator applies to the multi-process run; drop --in-process to use it"
                .into(),
        );
    }
    if args.remote_tls.is_some() && !remote {
        return usage("--remote-tls applies to --remote-evaluator and --remote-simulator".into());
    }
    let evaluators = &args.evaluators;
    if !(0.0..=1.0).contains(&evaluators.noise) {
        return usage(format!(
            "--noise {} is not a probability in [0, 1]",
            evaluators.noise
        ));
    }
    if !args.in_process {
        return Ok(());
    }
    if args.share_answers && evaluators.noise > 0.0 {
        return usage("--share-answers with --noise is not offered".into());
    }
    let multi_process_only = [
        (evaluators.noise > 0.0, "noise"),
        (evaluators.think_ms > 0, "think-ms"),
        (evaluators.confirm > 1, "confirm"),
        (args.durability.resume, "resume"),
        (args.durability.state_dir.is_some(), "state-dir"),
    ];
    match multi_process_only.iter().find(|(given, _)| *given) {
        Some((_, flag)) => usage(format!(
            "--{flag} applies to the multi-process run; drop --in-process to use it"
        )),
        None => Ok(()),
    }
}

/// The paper's experiment in this process, traced into `trace_dir`.
fn reproduce_in_process(
    args: &ReproduceArgs,
    building: &Building,
    trace_dir: &TraceDir,
) -> Result<Reproduced, Error> {
    let part = telemetry::TracePart {
        path: trace_dir.0.join("irle.json"),
        label: "irle (in process)".into(),
    };
    let guard = telemetry::init("irle", Some(&part.path)).map_err(Error::Trace)?;
    let learning = experiment::Learning {
        settings: irle_learner::LearnerSettings {
            tolerate: args.evaluators.tolerate,
            seed: args.seed,
            ..irle_learner::LearnerSettings::of(args.strategy)
        },
        sign: args.sign.clone(),
    };
    let tables = if args.share_answers {
        experiment::reproduce_with_shared_answers(building, &learning)
    } else {
        experiment::reproduce_in_process(building, &learning)
    }?;
    drop(guard);
    let stages =
        reproduce::summarise(&[part], args.service.trace.as_deref()).map_err(Error::Trace)?;
    Ok((tables, None, stages, None))
}

/// The paper's experiment as one process per simulator, evaluator and learner.
fn reproduce_across_processes(
    args: &ReproduceArgs,
    building: &Building,
    trace_dir: &TraceDir,
) -> Result<Reproduced, Error> {
    let (service, evaluators) = (&args.service, &args.evaluators);
    let options = reproduce::PaperOptions {
        strategy: args.strategy,
        sign: args.sign.clone(),
        seed: args.seed,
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
    let (tables, outcome) = reproduce::across_processes(building, &plan)?;
    let stages =
        reproduce::summarise(&outcome.traces, service.trace.as_deref()).map_err(Error::Trace)?;
    Ok((
        tables,
        Some(outcome.processes),
        stages,
        outcome.finished_state,
    ))
}

/// Table IV's heat map, and each learner's pictures when the reports are at hand (in process;
/// across processes the learners write their own).
fn write_pictures(
    dir: &Path,
    building: &Building,
    tables: &experiment::Tables,
) -> Result<(), Error> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Output {
        path: dir.to_path_buf(),
        source,
    })?;
    for (r, (robot, mdp)) in building.robots().iter().enumerate() {
        for (o, (objective, _)) in building.objectives().iter().enumerate() {
            if let Some(report) = &tables.learned[r][o].report {
                let name = format!("{robot}-{objective}");
                irle_learner::plots::pictures(dir, &name, mdp.feature_names(), report)?;
            }
        }
    }
    crate::heat_map::transfer_heat_map(&dir.join("table4-heat-map.svg"), tables)?;
    tracing::info!("pictures written to {}", dir.display());
    Ok(())
}

/// `irle experiment FILE`: the file's learners as processes, their results and latency.
fn run_experiment(
    file: &Path,
    service: &ServiceArgs,
    (json, report_dir): (Option<PathBuf>, Option<PathBuf>),
    durability: &DurabilityArgs,
    out: &mut dyn Write,
) -> Result<(), Error> {
    outputs::check(
        &[json.as_deref(), service.trace.as_deref()],
        &[report_dir.as_deref()],
    )?;
    let trace_dir = TraceDir::create(&service.experiment).map_err(Error::Trace)?;
    let bin_dir = irle_common::cli::sibling_dir();
    let mut plan = crate::experiment_file::load(file, service, bin_dir, trace_dir.0.clone())?.plan;
    plan.durability = Some(durability.durability(&service.experiment));
    if let Some(dir) = &report_dir {
        for learner in &mut plan.learners {
            learner.args.plots = Some(dir.clone());
        }
    }
    let node = irle_ipc::open_node("irle-launcher")?;
    let names = plan.learners.iter().map(|l| l.name.clone()).collect();
    let mut view = reproduce::ProgressView::new(names);
    let outcome = launcher::launch(&node, &plan, |report| view.update(report))?;
    let stages =
        reproduce::summarise(&outcome.traces, service.trace.as_deref()).map_err(Error::Trace)?;
    let learners = experiment_rows(&plan, &outcome.results);
    print_experiment(out, &learners, &outcome.results)?;
    print_latency(out, &stages)?;
    if let Some(path) = json {
        let rows: Vec<serde_json::Value> = learners
            .iter()
            .zip(&outcome.results)
            .zip(&plan.learners)
            .map(|((row, report), spec)| serde_json::json!({"name": row.name, "robot": row.robot, "evaluator": row.evaluator, "strategy": spec.args.strategy, "sign": spec.args.sign, "seed": spec.args.seed, "weights": row.weights, "queries": row.questions, "iterations": report.iteration}))
            .collect();
        let document = serde_json::json!({"learners": rows, "processes": outcome.processes, "latency": stages});
        write_json(&path, &document)?;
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
        writeln!(out, "\nReport: {}", path.display()).map_err(Error::Write)?;
    }
    if let Some(state) = outcome.finished_state {
        state.remove();
    }
    Ok(())
}

/// Each learner of `plan` with its final report, as a row.
fn experiment_rows(
    plan: &launcher::LaunchPlan,
    results: &[irle_common::wire::ProgressReport],
) -> Vec<LearnerRow> {
    plan.learners
        .iter()
        .zip(results)
        .map(|(spec, report)| LearnerRow {
            name: spec.name.clone(),
            robot: spec.args.robot.clone(),
            evaluator: spec.args.evaluator.clone(),
            questions: report.n_queries as usize,
            weights: report.weights.clone(),
        })
        .collect()
}

/// The table of an experiment's learners.
fn print_experiment(
    out: &mut dyn Write,
    rows: &[LearnerRow],
    results: &[irle_common::wire::ProgressReport],
) -> Result<(), Error> {
    let mut text = format!(
        "{:<24} {:<10} {:<12} {:>9} {:>10}  weights\n",
        "learner", "robot", "evaluator", "questions", "iterations"
    );
    for (row, report) in rows.iter().zip(results) {
        let weights: Vec<String> = row.weights.iter().map(|w| format!("{w:.4}")).collect();
        text.push_str(&format!(
            "{:<24} {:<10} {:<12} {:>9} {:>10}  ({})\n",
            row.name,
            row.robot,
            row.evaluator,
            row.questions,
            report.iteration,
            weights.join(", ")
        ));
    }
    write!(out, "{text}").map_err(Error::Write)
}

/// `irle solve`: one robot's (or MDP's) preferred optimal policy, mu and Eval.
fn solve(
    robot: Option<String>,
    weights: &WeightList,
    (building, mdp): (Option<PathBuf>, Option<PathBuf>),
    json: bool,
    out: &mut dyn Write,
) -> Result<(), Error> {
    let model: Mdp = match &mdp {
        Some(path) => Mdp::from_file(path)?,
        None => {
            let building = Building::load(building.as_deref())?;
            let robot =
                robot.ok_or_else(|| Error::Usage("--robot is required with a building".into()))?;
            building.robot(&robot)?.clone()
        }
    };
    let weights = irle_common::Weights::new(weights.0.clone())?;
    let scale = weights
        .as_slice()
        .iter()
        .fold(0.0f64, |m, w| m.max(w.abs()));
    if scale == 0.0 {
        return Err(Error::Usage(
            "--weights are all zero: every policy is optimal, so there is none to prefer".into(),
        ));
    }
    // The optimal policy does not depend on the scale of w: solve at max |w_i| = 1, so a
    // huge or tiny scale cannot overflow or vanish, and give Eval at the scale asked.
    let unit = irle_common::Weights::new(weights.as_slice().iter().map(|w| w / scale).collect())?;
    let mut solution = ExactSolver::new(&model).solve(&unit)?;
    solution.eval = irle_common::dot(weights.as_slice(), solution.mu.as_slice());
    if !solution.eval.is_finite() {
        return Err(Error::Usage(format!(
            "Eval = <w, mu> overflows at the scale of these --weights (max |w| = {scale:e})"
        )));
    }
    let text = if json {
        let document = serde_json::json!({"policy": solution.policy.0, "mu": solution.mu.as_slice(), "eval": solution.eval});
        format!("{document}\n")
    } else {
        solution_text(&model, &solution)
    };
    write!(out, "{text}").map_err(Error::Write)
}

/// A solution as a table of states and actions, then mu and Eval.
fn solution_text(model: &Mdp, solution: &irle_simulator::Solution) -> String {
    let mut text = format!("{:<12} action\n", "state");
    for (state, action) in solution.policy.0.iter().enumerate() {
        text.push_str(&format!(
            "{:<12} {}\n",
            model.state_names()[state],
            model.action_names()[*action as usize]
        ));
    }
    let mu: Vec<String> = model
        .feature_names()
        .iter()
        .zip(solution.mu.as_slice())
        .map(|(n, v)| format!("{n}={v:.6}"))
        .collect();
    text.push_str(&format!(
        "mu   {}\neval {:.6}\n",
        mu.join(" "),
        solution.eval
    ));
    text
}

/// `irle gridworld`: makes the model and prints it, or writes it to the output file.
fn gridworld(
    side: u64,
    features: u64,
    seed: u64,
    gamma: f64,
    (format, output): (ModelFormat, Option<PathBuf>),
    out: &mut dyn Write,
) -> Result<(), Error> {
    let mdp = irle_simulator::gridworld::gridworld(side as usize, features as usize, gamma, seed)?;
    write_model(&mdp, (format, output), out)
}

/// `irle convert`: the model of `args.mdp` written to `args.output` in the format its name says.
fn convert(args: &ConvertArgs) -> Result<(), Error> {
    let same = |a: &Path, b: &Path| matches!((a.canonicalize(), b.canonicalize()), (Ok(a), Ok(b)) if a == b);
    if same(&args.mdp, &args.output) {
        return Err(Error::Usage(format!(
            "--output {} is the model being read; name another file",
            args.output.display()
        )));
    }
    let mdp = Mdp::from_file(&args.mdp)?;
    let npz = args.output.extension().is_some_and(|e| e == "npz");
    let format = if npz {
        ModelFormat::Npz
    } else {
        ModelFormat::Toml
    };
    write_model_file(&mdp, format, &args.output)
}

/// Writes `mdp` in `format` to the file `output`, or to `out` as TOML text when none is named.
fn write_model(
    mdp: &Mdp,
    (format, output): (ModelFormat, Option<PathBuf>),
    out: &mut dyn Write,
) -> Result<(), Error> {
    match (format, output) {
        (format, Some(path)) => write_model_file(mdp, format, &path),
        (ModelFormat::Npz, None) => Err(Error::Usage(
            "--format npz writes a binary archive: name its file with --output FILE".into(),
        )),
        (ModelFormat::Toml, None) => write!(out, "{}", mdp.to_toml()).map_err(Error::Write),
    }
}

/// Writes `mdp` in `format` to the file `path`: beside its place, then renamed there, so a
/// failed write leaves no torn model.
fn write_model_file(mdp: &Mdp, format: ModelFormat, path: &Path) -> Result<(), Error> {
    let temporary = irle_common::files::temporary(path);
    let written = match format {
        ModelFormat::Npz => mdp.to_npz(&temporary).map_err(Error::from),
        ModelFormat::Toml => {
            std::fs::write(&temporary, mdp.to_toml()).map_err(|source| Error::Output {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    let renamed = written.and_then(|()| {
        std::fs::rename(&temporary, path).map_err(|source| Error::Output {
            path: path.to_path_buf(),
            source,
        })
    });
    if renamed.is_err() {
        let _ = std::fs::remove_file(&temporary);
    }
    renamed
}
