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
//! # strategy = "paper", name = "crawler-careful", seed = 3 (optional; the strategy defaults
//! # to split; seed: of the learner's draws, default the strategy's own)
//! ```
//!
//! Instead of a building, `[[models]]` (name, file) serve general MDP files as robots, with any
//! number of features. `sign` (top level, or on a learner) says which way the features count:
//! `"negative"` (the default), `"positive"`, `"any"`, or one of `+`, `-`, `?` per feature.
//! Relative paths are relative to the experiment file.

use crate::Error;
use crate::launcher::{EvaluatorSpec, LaunchPlan, LearnerSpec, RemoteService};
use clap::Parser;
use irle_evaluator::cli::Args as EvaluatorArgs;
use irle_ipc::ServiceArgs;
use irle_learner::WeightSign;
use irle_learner::cli::Args as LearnerArgs;
use irle_learner::strategy::Strategy;
use irle_simulator::cli::{Args as SimulatorArgs, ModelArg};
use irle_simulator::{Building, Mdp};
use serde::Deserialize;
use std::path::{Path, PathBuf};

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
    tls: Option<PathBuf>,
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
    sign: Option<String>,
    seed: Option<u64>,
}

/// A parsed, checked experiment: the launch plan.
pub struct ExperimentFile {
    /// What to start.
    pub plan: LaunchPlan,
}

/// The robots an experiment serves: a building's, or models from files.
struct Robots {
    /// The building, if the experiment has one (its objectives name evaluators' weights).
    building: Option<Building>,
    /// How the simulator serves them.
    simulator: SimulatorArgs,
    /// Each robot's name and the names of its features.
    features: Vec<(String, Vec<String>)>,
}

/// Reads and checks an experiment file; `service`, `bin_dir` and `trace_dir` complete the plan.
/// Nothing is started: every error names the file and what is wrong.
pub fn load(
    path: &Path,
    service: &ServiceArgs,
    bin_dir: PathBuf,
    trace_dir: PathBuf,
) -> Result<ExperimentFile, Error> {
    let fail = |message: String| Error::ExperimentFile {
        file: path.display().to_string(),
        message,
    };
    let limit = irle_common::files::limits::EXPERIMENT;
    let text = irle_common::files::read_text_limited(path, limit, "an experiment file")
        .map_err(|e| fail(format!("cannot read: {e}")))?;
    let raw: RawExperiment = toml::from_str(&text).map_err(|e| fail(e.to_string()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let robots = robots(&raw, base).map_err(fail)?;
    let sign = match &raw.sign {
        Some(text) => WeightSign::parse(text).map_err(fail)?,
        None => WeightSign::NEGATIVE,
    };
    let mut evaluators = Vec::new();
    let mut remote_evaluators = Vec::new();
    for e in &raw.evaluators {
        irle_common::cli::parse_experiment(&e.name)
            .map_err(|m| fail(format!("evaluator name: {m}")))?;
        if e.remote.is_some() {
            remote_evaluators.push(remote_evaluator(e, service, base).map_err(fail)?);
        } else {
            evaluators.push(local_evaluator(e, &raw.learners, &robots).map_err(fail)?);
        }
    }
    let learners = learners(&raw.learners, &robots, &sign).map_err(fail)?;
    for learner in &learners {
        check_sign(learner, &raw.evaluators, &robots).map_err(fail)?;
    }
    let plan = LaunchPlan {
        service: service.clone(),
        bin_dir,
        simulator: robots.simulator,
        evaluators,
        learners,
        trace_dir,
        durability: None,
        remote_evaluators,
        remote_simulator: None,
    };
    crate::launcher::validate(&plan).map_err(|e| fail(e.to_string()))?;
    Ok(ExperimentFile { plan })
}

/// The robots of `raw`: its building's (or the embedded one's), or its `[[models]]`.
fn robots(raw: &RawExperiment, base: &Path) -> Result<Robots, String> {
    let mut simulator = SimulatorArgs::parse_from(["irle-simulator"]);
    if raw.models.is_empty() {
        simulator.building = raw.building.as_ref().map(|p| base.join(p));
        let building = Building::load(simulator.building.as_deref()).map_err(|e| e.to_string())?;
        let features = building
            .robots()
            .iter()
            .map(|(id, mdp)| (id.to_string(), mdp.feature_names().to_vec()))
            .collect();
        return Ok(Robots {
            building: Some(building),
            simulator,
            features,
        });
    }
    if raw.building.is_some() {
        return Err("give a building or [[models]], not both".into());
    }
    let mut features: Vec<(String, Vec<String>)> = Vec::new();
    for model in &raw.models {
        let name = &model.name;
        irle_common::RobotId::new(name).map_err(|e| format!("model name {name:?}: {e}"))?;
        if features.iter().any(|(known, _)| known == name) {
            return Err(format!("two models are called {name:?}"));
        }
        let file = base.join(&model.file);
        let mdp = Mdp::from_file(&file).map_err(|e| e.to_string())?;
        features.push((name.clone(), mdp.feature_names().to_vec()));
        simulator.mdp.push(ModelArg {
            name: name.clone(),
            path: file,
        });
    }
    Ok(Robots {
        building: None,
        simulator,
        features,
    })
}

/// An evaluator on another host: only its name, endpoint and network may be given here.
fn remote_evaluator(
    e: &RawEvaluator,
    service: &ServiceArgs,
    base: &Path,
) -> Result<RemoteService, String> {
    let local_only = [
        e.objective.is_some(),
        e.weights.is_some(),
        e.indifference.is_some(),
        e.noise.is_some(),
        e.seed.is_some(),
    ];
    if local_only.iter().any(|given| *given) {
        return Err(format!(
            "evaluator {:?} is remote: its objective, weights and noise are set on its own host",
            e.name
        ));
    }
    let endpoint = e.remote.clone().unwrap_or_default();
    irle_bridge::cli::check_endpoint(&endpoint)
        .map_err(|why| format!("evaluator {:?}: remote {endpoint:?}: {why}", e.name))?;
    let network = match &e.network {
        Some(n) => irle_common::cli::parse_experiment(n)
            .map_err(|m| format!("evaluator {:?} network: {m}", e.name))?,
        None => service.experiment.clone(),
    };
    Ok(RemoteService {
        name: e.name.clone(),
        endpoint,
        network,
        tls: e.tls.as_ref().map(|dir| base.join(dir)),
    })
}

/// An evaluator this host starts: a building objective or explicit weights (as many as the
/// features of every robot it is asked about), with its noise settings.
fn local_evaluator(
    e: &RawEvaluator,
    learners: &[RawLearner],
    robots: &Robots,
) -> Result<EvaluatorSpec, String> {
    let mut args = EvaluatorArgs::parse_from(["irle-evaluator"]);
    match (&e.objective, &e.weights) {
        (Some(objective), None) => {
            let Some(building) = &robots.building else {
                return Err(format!(
                    "evaluator {:?}: objectives belong to a building; give weights",
                    e.name
                ));
            };
            if building.objective(objective).is_none() {
                return Err(format!(
                    "evaluator {:?}: the building has no objective {objective:?}",
                    e.name
                ));
            }
            args.objective = Some(objective.clone());
            args.building = robots.simulator.building.clone();
        }
        (None, Some(weights)) => {
            irle_common::Weights::new(weights.clone())
                .map_err(|error| format!("evaluator {:?}: {error}", e.name))?;
            check_weight_count(e, weights.len(), learners, robots)?;
            let joined: Vec<String> = weights.iter().map(|w| w.to_string()).collect();
            args.weights = Some(joined.join(","));
        }
        _ => {
            return Err(format!(
                "evaluator {:?} needs exactly one of objective or weights",
                e.name
            ));
        }
    }
    args.indifference = e.indifference.unwrap_or(args.indifference);
    args.noise = e.noise.unwrap_or(args.noise);
    if !(0.0..=1.0).contains(&args.noise) {
        return Err(format!(
            "evaluator {:?}: noise {} is not a probability in [0, 1]",
            e.name, args.noise
        ));
    }
    if !(args.indifference.is_finite() && args.indifference >= 0.0) {
        return Err(format!(
            "evaluator {:?}: indifference {} must be finite and non-negative",
            e.name, args.indifference
        ));
    }
    args.seed = e.seed.unwrap_or(args.seed);
    Ok(EvaluatorSpec {
        name: e.name.clone(),
        args,
    })
}

/// Every robot that evaluator `e`'s learners learn for must have `count` features.
fn check_weight_count(
    e: &RawEvaluator,
    count: usize,
    learners: &[RawLearner],
    robots: &Robots,
) -> Result<(), String> {
    for robot in learners
        .iter()
        .filter(|l| l.evaluator == e.name)
        .map(|l| &l.robot)
    {
        let k = robots
            .features
            .iter()
            .find(|(name, _)| name == robot)
            .map(|m| m.1.len());
        if let Some(k) = k
            && count != k
        {
            return Err(format!(
                "evaluator {:?} has {} for the {} of {robot:?}",
                e.name,
                irle_common::cli::count(count, "weight"),
                irle_common::cli::count(k, "feature")
            ));
        }
    }
    Ok(())
}

/// A learner whose evaluator the file gives weights (or a building objective) must be told
/// signs those weights have: otherwise the learner searches where its evaluator is not, and its
/// answers may well not show it.
fn check_sign(
    learner: &LearnerSpec,
    evaluators: &[RawEvaluator],
    robots: &Robots,
) -> Result<(), String> {
    let Some(e) = evaluators.iter().find(|e| e.name == learner.args.evaluator) else {
        return Ok(());
    };
    let weights = match (&e.weights, &e.objective, &robots.building) {
        (Some(weights), _, _) => weights.clone(),
        (None, Some(objective), Some(building)) => match building.objective(objective) {
            Some(weights) => weights.as_slice().to_vec(),
            None => return Ok(()),
        },
        _ => return Ok(()),
    };
    let names = &learner.args.feature_names;
    let Some((against, theirs)) = learner.args.sign.against(&weights, names) else {
        return Ok(());
    };
    Err(format!(
        "learner {:?} is told the sign {}, but evaluator {:?}'s weights count the other way on \
         {}: {}",
        learner.name,
        learner.args.sign,
        e.name,
        against.join(", "),
        crate::experiment::give_the_sign(&theirs, true)
    ))
}

/// The learners of the file: known robots, known strategies, unique valid names.
fn learners(
    raw: &[RawLearner],
    robots: &Robots,
    sign: &WeightSign,
) -> Result<Vec<LearnerSpec>, String> {
    let mut learners: Vec<LearnerSpec> = Vec::new();
    for l in raw {
        let Some((_, feature_names)) = robots.features.iter().find(|(name, _)| *name == l.robot)
        else {
            let known: Vec<&str> = robots
                .features
                .iter()
                .map(|(name, _)| name.as_str())
                .collect();
            return Err(format!(
                "unknown robot {:?}; the experiment has {}",
                l.robot,
                known.join(", ")
            ));
        };
        let mut args = LearnerArgs::new(&l.robot, &l.evaluator);
        // What people run asks the fewest questions; `irle reproduce` keeps the paper's strategy.
        args.strategy = Strategy::parse(l.strategy.as_deref().unwrap_or(Strategy::Split.name()))?;
        args.features = feature_names.len();
        args.feature_names = feature_names.clone();
        args.seed = l.seed;
        args.sign = match &l.sign {
            Some(text) => WeightSign::parse(text)?,
            None => sign.clone(),
        };
        let signs = args.sign.of(args.features)?;
        if args.strategy == Strategy::Paper && !signs.all_known() {
            return Err(format!(
                "learner of {}: the paper's strategy needs every feature's sign, not {}",
                l.robot, args.sign
            ));
        }
        let name = l.name.clone().unwrap_or_else(|| args.learner_name());
        irle_common::cli::parse_experiment(&name).map_err(|m| format!("learner name: {m}"))?;
        if learners.iter().any(|other| other.name == name) {
            return Err(format!(
                "two learners are called {name:?}; give one a `name`"
            ));
        }
        learners.push(LearnerSpec {
            name,
            args,
            after: Vec::new(),
        });
    }
    if learners.is_empty() {
        return Err("an experiment needs at least one [[learners]] entry".into());
    }
    Ok(learners)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A learner's `seed` reaches its arguments; a learner without one draws from its
    /// strategy's own seed.
    #[test]
    fn a_learners_seed_reaches_its_arguments() {
        let dir = std::env::temp_dir().join(format!("irle-seed-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("experiment.toml");
        let text = "[[evaluators]]\nname = \"e\"\nobjective = \"w1\"\n\n\
                    [[learners]]\nrobot = \"walker\"\nevaluator = \"e\"\nseed = 3\n\n\
                    [[learners]]\nrobot = \"puller\"\nevaluator = \"e\"\n";
        std::fs::write(&path, text).unwrap();
        let loaded = load(&path, &ServiceArgs::default(), dir.clone(), dir.clone());
        std::fs::remove_dir_all(&dir).unwrap();
        let seeds: Vec<Option<u64>> = loaded
            .unwrap()
            .plan
            .learners
            .iter()
            .map(|l| l.args.seed)
            .collect();
        assert_eq!(seeds, [Some(3), None]);
    }
}
