//! `irle experiment FILE`: a user-defined set of (robot, evaluator, strategy) learners.
//!
//! ```toml
//! building = "my-building.toml"        # optional; default: the embedded building
//!
//! [[evaluators]]
//! name = "careful"                     # the name it serves under
//! objective = "w1"                     # a building objective, or: weights = [-0.2, -0.2, -0.6]
//! # indifference = 1e-10, noise = 0.1, seed = 7 (optional)
//!
//! [[evaluators]]
//! name = "person"                      # served on another host, through its bridge:
//! remote = "tcp/10.0.0.2:17447"        # `irle-bridge export --evaluator person --listen ...`
//! # network = "mine" (the experiment's name there, if different)
//!
//! [[learners]]
//! robot = "crawler"
//! evaluator = "careful"
//! # strategy = "paper", name = "crawler-careful" (optional)
//! ```
//!
//! Instead of a building, `[[models]]` (name, file) serve general MDP files as robots, with any
//! number of features; `sign = "positive"` says the weights are positive (default negative).
//! Relative paths are relative to the experiment file.

use crate::launcher::{EvaluatorSpec, LaunchPlan, LearnerSpec};
use crate::strategy;
use irle_common::cli::ServiceArgs;
use irle_simulator::{Building, Mdp};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Why an experiment file cannot be run.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct ExperimentFileError {
    /// The file.
    pub file: String,
    /// What is wrong.
    pub message: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExperiment {
    building: Option<PathBuf>,
    #[serde(default)]
    models: Vec<RawModel>,
    sign: Option<String>,
    #[serde(default)]
    evaluators: Vec<RawEvaluator>,
    learners: Vec<RawLearner>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEvaluator {
    name: String,
    objective: Option<String>,
    weights: Option<Vec<f64>>,
    indifference: Option<f64>,
    noise: Option<f64>,
    seed: Option<u64>,
    remote: Option<String>,
    network: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawModel {
    name: String,
    file: PathBuf,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLearner {
    robot: String,
    evaluator: String,
    strategy: Option<String>,
    name: Option<String>,
}

/// A parsed, checked experiment: the launch plan.
pub struct ExperimentFile {
    /// What to start.
    pub plan: LaunchPlan,
}

/// Reads and checks an experiment file; `service`, `bin_dir` and `trace_dir` complete the plan.
pub fn load(
    path: &Path,
    service: &ServiceArgs,
    bin_dir: PathBuf,
    trace_dir: PathBuf,
) -> Result<ExperimentFile, ExperimentFileError> {
    let file = path.display().to_string();
    let fail = |message: String| ExperimentFileError {
        file: file.clone(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| fail(format!("cannot read: {e}")))?;
    let raw: RawExperiment = toml::from_str(&text).map_err(|e| fail(e.to_string()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let (building, building_args, models) = if raw.models.is_empty() {
        let building_path = raw.building.as_ref().map(|p| base.join(p));
        let building = match &building_path {
            Some(p) => Building::from_file(p),
            None => Building::embedded_default(),
        }
        .map_err(|e| fail(e.to_string()))?;
        let args: Vec<String> = building_path
            .iter()
            .flat_map(|p| ["--building".to_string(), p.display().to_string()])
            .collect();
        let models: Vec<(String, usize)> = building
            .robots()
            .iter()
            .map(|(id, mdp)| (id.to_string(), mdp.n_features()))
            .collect();
        (Some(building), args, models)
    } else {
        if raw.building.is_some() {
            return Err(fail("give a building or [[models]], not both".into()));
        }
        let (mut args, mut models) = (Vec::new(), Vec::new());
        for model in &raw.models {
            irle_common::RobotId::new(&model.name)
                .map_err(|e| fail(format!("model name {:?}: {e}", model.name)))?;
            if models.iter().any(|(name, _)| *name == model.name) {
                return Err(fail(format!("two models are called {:?}", model.name)));
            }
            let file = base.join(&model.file);
            let mdp = Mdp::from_file(&file).map_err(|e| fail(e.to_string()))?;
            models.push((model.name.clone(), mdp.n_features()));
            args.extend([
                "--mdp".to_string(),
                format!("{}={}", model.name, file.display()),
            ]);
        }
        (None, args, models)
    };
    let sign = match raw.sign.as_deref() {
        None | Some("negative") => "negative",
        Some("positive") => "positive",
        Some(other) => {
            return Err(fail(format!(
                "sign {other:?} is neither \"positive\" nor \"negative\""
            )));
        }
    };

    let mut evaluators = Vec::new();
    let mut remote_evaluators = Vec::new();
    for e in &raw.evaluators {
        irle_common::cli::parse_experiment(&e.name)
            .map_err(|m| fail(format!("evaluator name: {m}")))?;
        if let Some(endpoint) = &e.remote {
            let local_only = [
                e.objective.is_some(),
                e.weights.is_some(),
                e.indifference.is_some(),
                e.noise.is_some(),
                e.seed.is_some(),
            ];
            if local_only.iter().any(|given| *given) {
                return Err(fail(format!(
                    "evaluator {:?} is remote: its objective, weights and noise are set on its own host",
                    e.name
                )));
            }
            if !endpoint.contains('/') {
                return Err(fail(format!(
                    "evaluator {:?}: remote {endpoint:?} is not a zenoh endpoint such as tcp/10.0.0.2:17447",
                    e.name
                )));
            }
            let network = match &e.network {
                Some(n) => irle_common::cli::parse_experiment(n)
                    .map_err(|m| fail(format!("evaluator {:?} network: {m}", e.name)))?,
                None => service.experiment.clone(),
            };
            remote_evaluators.push(crate::launcher::RemoteService {
                name: e.name.clone(),
                endpoint: endpoint.clone(),
                network,
            });
            continue;
        }
        let mut args = match (&e.objective, &e.weights) {
            (Some(objective), None) => {
                let Some(building) = &building else {
                    return Err(fail(format!(
                        "evaluator {:?}: objectives belong to a building; give weights",
                        e.name
                    )));
                };
                if !building
                    .objectives()
                    .iter()
                    .any(|(id, _)| id.as_str() == objective)
                {
                    return Err(fail(format!(
                        "evaluator {:?}: the building has no objective {objective:?}",
                        e.name
                    )));
                }
                [
                    vec!["--objective".to_string(), objective.clone()],
                    building_args.clone(),
                ]
                .concat()
            }
            (None, Some(weights)) => {
                // Every robot its learners learn for must have as many features.
                let asked_by = raw.learners.iter().filter(|l| l.evaluator == e.name);
                for robot in asked_by.map(|l| &l.robot) {
                    let k = models.iter().find(|(name, _)| name == robot).map(|m| m.1);
                    if let Some(k) = k
                        && weights.len() != k
                    {
                        return Err(fail(format!(
                            "evaluator {:?} has {} weights for the {k} features of {robot:?}",
                            e.name,
                            weights.len()
                        )));
                    }
                }
                let joined: Vec<String> = weights.iter().map(|w| w.to_string()).collect();
                vec![format!("--weights={}", joined.join(","))]
            }
            _ => {
                return Err(fail(format!(
                    "evaluator {:?} needs exactly one of objective or weights",
                    e.name
                )));
            }
        };
        for (flag, value) in [
            ("--indifference", e.indifference.map(|v| v.to_string())),
            ("--noise", e.noise.map(|v| v.to_string())),
            ("--seed", e.seed.map(|v| v.to_string())),
        ] {
            if let Some(value) = value {
                args.extend([flag.to_string(), value]);
            }
        }
        evaluators.push(EvaluatorSpec {
            name: e.name.clone(),
            args,
        });
    }

    let mut learners: Vec<LearnerSpec> = Vec::new();
    for l in &raw.learners {
        let Some((_, n_features)) = models.iter().find(|(name, _)| *name == l.robot) else {
            let known: Vec<&str> = models.iter().map(|(name, _)| name.as_str()).collect();
            return Err(fail(format!(
                "unknown robot {:?}; the experiment has {}",
                l.robot,
                known.join(", ")
            )));
        };
        let strategy_name = l.strategy.clone().unwrap_or_else(|| "paper".into());
        if strategy::by_name(&strategy_name).is_none() {
            return Err(fail(format!(
                "unknown strategy {strategy_name:?}; this build offers: {}",
                strategy::STRATEGIES.join(", ")
            )));
        }
        let name = l
            .name
            .clone()
            .unwrap_or_else(|| format!("{}-{}", l.robot, l.evaluator));
        irle_common::cli::parse_experiment(&name)
            .map_err(|m| fail(format!("learner name: {m}")))?;
        if learners.iter().any(|other| other.name == name) {
            return Err(fail(format!(
                "two learners are called {name:?}; give one a `name`"
            )));
        }
        learners.push(LearnerSpec {
            name,
            robot: l.robot.clone(),
            evaluator: l.evaluator.clone(),
            args: vec![
                "--strategy".into(),
                strategy_name,
                "--features".into(),
                n_features.to_string(),
                "--sign".into(),
                sign.into(),
            ],
            after: Vec::new(),
        });
    }
    if learners.is_empty() {
        return Err(fail(
            "an experiment needs at least one [[learners]] entry".into(),
        ));
    }
    let plan = LaunchPlan {
        service: service.clone(),
        bin_dir,
        simulator_args: building_args,
        evaluators,
        learners,
        trace_dir,
        durability: None,
        remote_evaluators,
        remote_simulator: None,
    };
    Ok(ExperimentFile { plan })
}
