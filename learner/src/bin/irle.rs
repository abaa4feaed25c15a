//! `irle`: the user-facing launcher. It parses the command line and hands off to the library.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use irle_common::cli::ServiceArgs;
use irle_learner::experiment;
use irle_learner::launcher::{self, EvaluatorSpec, LaunchPlan, LearnerSpec, ProcessInfo};
use irle_learner::{FeasibilitySettings, WeightSign};
use irle_simulator::{Building, ExactSolver, Mdp};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Inverse Reinforcement Learning with Evaluation: learn reward weights from an evaluator's
/// preferences between pairs of policies.
#[derive(Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reproduce the paper's experiment (Tables II, III and IV) and print it beside the paper's values.
    Reproduce {
        /// Run every learner, the simulator and the evaluators inside this process instead of
        /// as 1 simulator, 1 evaluator per objective and 1 learner per (robot, objective).
        #[arg(long)]
        in_process: bool,
        #[command(flatten)]
        service: ServiceArgs,
        /// Also write the tables as JSON to this file.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// A building file to use instead of the embedded default (see docs/building-format.md).
        #[arg(long, value_name = "FILE")]
        building: Option<PathBuf>,
        /// The query strategy of every learner.
        #[arg(long, default_value = "paper")]
        strategy: String,
        /// The sign of the objectives' weights: negative when every feature is undesirable.
        #[arg(long, value_enum, default_value_t = Sign::Negative)]
        sign: Sign,
    },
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
}

#[derive(Clone, Copy, ValueEnum)]
enum Sign {
    Negative,
    Positive,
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

fn load_building(path: Option<&PathBuf>) -> Result<Building> {
    Ok(match path {
        Some(path) => Building::from_file(path)?,
        None => Building::embedded_default()?,
    })
}

/// The paper's experiment as separate processes: 1 simulator, 1 evaluator per objective and
/// 1 learner per (robot, objective), started unless already served.
fn reproduce_across_processes(
    building: &Building,
    building_path: Option<&Path>,
    service: &ServiceArgs,
    strategy: &str,
    sign: Sign,
) -> Result<(experiment::Tables, Vec<ProcessInfo>)> {
    let building_args: Vec<String> = match building_path {
        Some(path) => vec!["--building".into(), path.display().to_string()],
        None => Vec::new(),
    };
    let sign = match sign {
        Sign::Negative => "negative",
        Sign::Positive => "positive",
    };
    let evaluators = building
        .objectives()
        .iter()
        .map(|(id, _)| EvaluatorSpec {
            name: id.to_string(),
            args: [
                vec!["--objective".to_string(), id.to_string()],
                building_args.clone(),
            ]
            .concat(),
        })
        .collect();
    let n_features = building.robots()[0].1.n_features().to_string();
    let mut learners = Vec::new();
    for (robot, _) in building.robots() {
        for (objective, _) in building.objectives() {
            learners.push(LearnerSpec {
                name: format!("{robot}-{objective}"),
                robot: robot.to_string(),
                evaluator: objective.to_string(),
                args: [
                    "--strategy",
                    strategy,
                    "--sign",
                    sign,
                    "--features",
                    &n_features,
                ]
                .map(String::from)
                .to_vec(),
            });
        }
    }
    let plan = LaunchPlan {
        service: service.clone(),
        bin_dir: launcher::sibling_dir(),
        simulator_args: building_args,
        evaluators,
        learners,
    };
    let node = irle_common::ipc::open_node("irle-launcher").context("cannot join iceoryx2")?;
    let outcome = launcher::launch(&node, &plan, |report| {
        if report.state == irle_common::wire::progress_state::DONE {
            eprintln!(
                "irle: {} converged: {} questions in {} iterations",
                report.learner, report.n_queries, report.iteration
            );
        }
    })
    .context("the multi-process experiment failed")?;
    let n_objectives = building.objectives().len();
    let mut learned: Vec<Vec<experiment::LearnedCell>> = Vec::new();
    for (index, report) in outcome.results.into_iter().enumerate() {
        if index % n_objectives == 0 {
            learned.push(Vec::new());
        }
        if let Some(row) = learned.last_mut() {
            row.push(experiment::LearnedCell {
                weights: report.weights,
                queries: report.n_queries as usize,
                report: None,
            });
        }
    }
    Ok((experiment::assemble(building, learned)?, outcome.processes))
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Reproduce {
            in_process,
            service,
            json,
            building: building_path,
            strategy,
            sign,
        } => {
            let compare_with_paper = building_path.is_none();
            let building = load_building(building_path.as_ref())?;
            let (tables, processes) = if in_process {
                let sign = match sign {
                    Sign::Negative => WeightSign::Negative,
                    Sign::Positive => WeightSign::Positive,
                };
                let settings = FeasibilitySettings {
                    sign,
                    ..FeasibilitySettings::default()
                };
                (
                    experiment::reproduce_in_process(&building, &strategy, &settings)
                        .context("the experiment failed")?,
                    None,
                )
            } else {
                if irle_learner::strategy::by_name(&strategy).is_none() {
                    bail!(
                        "unknown strategy {strategy:?}; this build offers: {}",
                        irle_learner::strategy::STRATEGIES.join(", ")
                    );
                }
                let (tables, processes) = reproduce_across_processes(
                    &building,
                    building_path.as_deref(),
                    &service,
                    &strategy,
                    sign,
                )?;
                (tables, Some(processes))
            };
            print!("{}", tables.render(compare_with_paper));
            if let Some(path) = json {
                let mut document = tables.to_json();
                if let Some(processes) = processes {
                    document["processes"] = serde_json::to_value(processes)?;
                }
                let text = serde_json::to_string_pretty(&document)?;
                std::fs::write(&path, text + "\n")
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
        }
        Command::Experiment {
            file,
            service,
            json,
        } => {
            let loaded =
                irle_learner::experiment_file::load(&file, &service, launcher::sibling_dir())?;
            let node =
                irle_common::ipc::open_node("irle-launcher").context("cannot join iceoryx2")?;
            let outcome = launcher::launch(&node, &loaded.plan, |report| {
                if report.state == irle_common::wire::progress_state::DONE {
                    eprintln!(
                        "irle: {} converged: {} questions in {} iterations",
                        report.learner, report.n_queries, report.iteration
                    );
                }
            })
            .context("the experiment failed")?;
            let mut rows = Vec::new();
            println!(
                "{:<24} {:<10} {:<12} {:>9} {:>10}  weights",
                "learner", "robot", "evaluator", "questions", "iterations"
            );
            for (spec, report) in loaded.plan.learners.iter().zip(&outcome.results) {
                let weights: Vec<String> =
                    report.weights.iter().map(|w| format!("{w:.4}")).collect();
                println!(
                    "{:<24} {:<10} {:<12} {:>9} {:>10}  ({})",
                    spec.name,
                    spec.robot,
                    spec.evaluator,
                    report.n_queries,
                    report.iteration,
                    weights.join(", ")
                );
                rows.push(serde_json::json!({"name": spec.name, "robot": spec.robot, "evaluator": spec.evaluator, "weights": report.weights, "queries": report.n_queries, "iterations": report.iteration}));
            }
            if let Some(path) = json {
                let document =
                    serde_json::json!({"learners": rows, "processes": outcome.processes});
                std::fs::write(&path, serde_json::to_string_pretty(&document)? + "\n")
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
        }
        Command::Solve {
            robot,
            weights,
            building,
            mdp,
            json,
        } => {
            let loaded;
            let model: &Mdp = match &mdp {
                Some(path) => {
                    loaded = Mdp::from_file(path)?;
                    &loaded
                }
                None => {
                    let building = load_building(building.as_ref())?;
                    let robot = robot.context("--robot is required with a building")?;
                    loaded = building.robot(&robot)?.clone();
                    &loaded
                }
            };
            let weights = irle_common::Weights::new(weights.0).context("invalid --weights")?;
            let solution = ExactSolver::new(model).solve(&weights)?;
            if json {
                let value = serde_json::json!({
                    "policy": solution.policy.0,
                    "mu": solution.mu.as_slice(),
                    "eval": solution.eval,
                });
                println!("{value}");
            } else {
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
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("irle: {error:#}");
            ExitCode::FAILURE
        }
    }
}
