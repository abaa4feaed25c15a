//! The launcher's two entry points as library code: the paper's experiment across processes,
//! and any launch plan, each with the per-stage latency summary from the processes' traces.

use crate::experiment::{self, LearnedCell, Tables};
use crate::launcher::{self, EvaluatorSpec, LaunchError, LaunchOutcome, LaunchPlan, LearnerSpec};
use crate::{Error, WeightSign};
use irle_common::cli::ServiceArgs;
use irle_common::telemetry::{self, StageLatency, TracePart};
use irle_common::wire::{ProgressReport, progress_state};
use irle_simulator::Building;
use std::path::{Path, PathBuf};

/// A temporary directory for the children's traces, removed on drop.
pub struct TraceDir(pub PathBuf);

impl TraceDir {
    /// A fresh directory for experiment `experiment`.
    pub fn create(experiment: &str) -> std::io::Result<Self> {
        let path =
            std::env::temp_dir().join(format!("irle-traces-{experiment}-{}", std::process::id()));
        std::fs::create_dir_all(&path)?;
        Ok(Self(path))
    }
}

impl Drop for TraceDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Merges the traces (into `output` if given) and summarises latency per stage.
pub fn summarise(
    traces: &[TracePart],
    output: Option<&Path>,
) -> std::io::Result<Vec<StageLatency>> {
    Ok(telemetry::latency_summary(&telemetry::merge_traces(
        traces, output,
    )?))
}

/// The learners' progress for a person watching: on a terminal one live line per learner,
/// redrawn in place; elsewhere (a log file, CI) a plain line per report.
pub struct ProgressView {
    learners: Vec<String>,
    lines: Vec<String>,
    terminal: bool,
    drawn: bool,
}

impl ProgressView {
    /// A view of `learners` on standard error (live if it is a terminal).
    pub fn new(learners: Vec<String>) -> Self {
        use std::io::IsTerminal;
        let terminal = std::io::stderr().is_terminal();
        Self::with_terminal(learners, terminal)
    }

    /// A view that is live (`terminal`) or plain, whatever standard error is.
    pub fn with_terminal(learners: Vec<String>, terminal: bool) -> Self {
        let lines = learners
            .iter()
            .map(|l| format!("{l:<16} waiting to start"))
            .collect();
        Self {
            learners,
            lines,
            terminal,
            drawn: false,
        }
    }

    /// One learner's line for `report`.
    pub fn line(report: &ProgressReport) -> String {
        let state = match report.state {
            progress_state::DONE => "done",
            progress_state::FAILED => "FAILED",
            _ => "learning",
        };
        format!(
            "{:<16} {state:<9} iteration {:>3}  questions {:>4}  consistent-set vertices {:>3}",
            report.learner, report.iteration, report.n_queries, report.n_vertices
        )
    }

    /// Takes a report: redraws the block on a terminal, else prints its line.
    pub fn update(&mut self, report: &ProgressReport) {
        let line = Self::line(report);
        if !self.terminal {
            eprintln!("irle: {line}");
            return;
        }
        if let Some(i) = self.learners.iter().position(|l| *l == report.learner) {
            self.lines[i] = line;
        }
        let mut block = String::new();
        if self.drawn {
            block.push_str(&format!("\x1b[{}A", self.lines.len()));
        }
        for line in &self.lines {
            block.push_str("\x1b[2K");
            block.push_str(line);
            block.push('\n');
        }
        eprint!("{block}");
        self.drawn = true;
    }
}

/// How the paper's experiment is run across processes, beyond the building.
#[derive(Debug, Clone)]
pub struct PaperOptions {
    /// Every learner's query strategy.
    pub strategy: String,
    /// The sign of the objectives' weights.
    pub sign: WeightSign,
    /// The evaluators' probability of a wrong answer (0: honest).
    pub noise: f64,
    /// The seed of the evaluators' wrong answers.
    pub noise_seed: u64,
    /// Milliseconds each evaluator thinks before an answer.
    pub think_ms: u64,
    /// Each learner asks until one verdict leads by this many answers (1: once).
    pub confirm: u32,
    /// Answers each learner may overrule.
    pub tolerate: usize,
    /// Where learners write their pictures, if anywhere.
    pub plots: Option<PathBuf>,
    /// Each learner starts from the answers its objective's evaluator gave the learners of
    /// the robots before it (in building order), which then run first.
    pub share_answers: bool,
}

impl Default for PaperOptions {
    fn default() -> Self {
        Self {
            strategy: "paper".into(),
            sign: WeightSign::Negative,
            noise: 0.0,
            noise_seed: 1,
            think_ms: 0,
            confirm: 1,
            tolerate: 0,
            plots: None,
            share_answers: false,
        }
    }
}

/// The launch plan of the paper's experiment: 1 simulator, 1 evaluator per objective, 1 learner
/// per (robot, objective).
pub fn paper_plan(
    building: &Building,
    building_path: Option<&Path>,
    service: &ServiceArgs,
    options: &PaperOptions,
    trace_dir: PathBuf,
) -> LaunchPlan {
    let building_args: Vec<String> = building_path
        .iter()
        .flat_map(|p| ["--building".to_string(), p.display().to_string()])
        .collect();
    let sign = match options.sign {
        WeightSign::Negative => "negative",
        WeightSign::Positive => "positive",
    };
    let evaluators = building
        .objectives()
        .iter()
        .map(|(id, _)| {
            let mut args = vec!["--objective".to_string(), id.to_string()];
            args.extend(building_args.iter().cloned());
            if options.noise > 0.0 {
                args.extend([
                    "--noise".to_string(),
                    options.noise.to_string(),
                    "--seed".to_string(),
                    options.noise_seed.to_string(),
                ]);
            }
            if options.think_ms > 0 {
                args.extend(["--think-ms".to_string(), options.think_ms.to_string()]);
            }
            EvaluatorSpec {
                name: id.to_string(),
                args,
            }
        })
        .collect();
    let n_features = building.robots()[0].1.n_features().to_string();
    let mut learners = Vec::new();
    for (r, (robot, mdp)) in building.robots().iter().enumerate() {
        for (objective, _) in building.objectives() {
            let after = if options.share_answers {
                building.robots()[..r]
                    .iter()
                    .map(|(earlier, _)| format!("{earlier}-{objective}"))
                    .collect()
            } else {
                Vec::new()
            };
            let mut pictures = Vec::new();
            if let Some(dir) = &options.plots {
                pictures = vec![
                    "--plots".to_string(),
                    dir.display().to_string(),
                    "--feature-names".to_string(),
                    mdp.feature_names().join(","),
                ];
            }
            learners.push(LearnerSpec {
                name: format!("{robot}-{objective}"),
                robot: robot.to_string(),
                evaluator: objective.to_string(),
                args: [
                    "--strategy",
                    &options.strategy,
                    "--sign",
                    sign,
                    "--features",
                    &n_features,
                    "--confirm",
                    &options.confirm.to_string(),
                    "--tolerate",
                    &options.tolerate.to_string(),
                ]
                .map(String::from)
                .into_iter()
                .chain(pictures)
                .collect(),
                after,
            });
        }
    }
    LaunchPlan {
        service: service.clone(),
        bin_dir: launcher::sibling_dir(),
        simulator_args: building_args,
        evaluators,
        learners,
        trace_dir,
        durability: None,
        remote_evaluators: Vec::new(),
        remote_simulator: None,
    }
}

/// Runs the paper's experiment across processes and assembles Tables II-IV from the learners'
/// final reports.
pub fn across_processes(
    building: &Building,
    plan: &LaunchPlan,
) -> Result<(Tables, LaunchOutcome), ReproduceError> {
    let node = irle_common::ipc::open_node("irle-launcher").map_err(LaunchError::from)?;
    let mut view = ProgressView::new(plan.learners.iter().map(|l| l.name.clone()).collect());
    let outcome = launcher::launch(&node, plan, |report| view.update(report))?;
    let n_objectives = building.objectives().len().max(1);
    let cells: Vec<LearnedCell> = outcome
        .results
        .iter()
        .map(|report| LearnedCell {
            weights: report.weights.clone(),
            queries: report.n_queries as usize,
            report: None,
        })
        .collect();
    let learned: Vec<Vec<LearnedCell>> = cells
        .chunks(n_objectives)
        .map(<[LearnedCell]>::to_vec)
        .collect();
    Ok((experiment::assemble(building, learned)?, outcome))
}

/// Failures of [`across_processes`].
#[derive(Debug, thiserror::Error)]
pub enum ReproduceError {
    /// Starting or following the processes failed.
    #[error(transparent)]
    Launch(#[from] LaunchError),
    /// Computing Tables II and IV failed.
    #[error(transparent)]
    Tables(#[from] Error),
}
