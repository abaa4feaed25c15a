//! The `irle-learner` command line, typed, so the launcher builds it as a value.

use crate::problem::Problem;
use crate::run::RunSettings;
use crate::settings::{Backend, LearnerSettings};
use crate::sign::WeightSign;
use crate::state::{self, LearnerState, STATE_VERSION};
use crate::strategy::Strategy;
use irle_ipc::ServiceArgs;
use std::path::Path;

/// Learn one robot's reward weights from an evaluator's verdicts (the Incremental Feasibility
/// Algorithm), asking the simulator for policies and the evaluator for preferences.
#[derive(Debug, Clone, PartialEq, clap::Parser, serde::Serialize)]
#[command(name = "irle-learner", version)]
pub struct Args {
    /// The experiment, service limits and trace file.
    #[command(flatten)]
    #[serde(flatten)]
    pub service: ServiceArgs,
    /// The robot to learn for (served by irle-simulator).
    #[arg(long)]
    pub robot: String,
    /// The evaluator to ask (the name it serves under, e.g. w1).
    #[arg(long)]
    pub evaluator: String,
    /// The query strategy: paper, implied, active, volume-removal, random or split.
    #[arg(long, value_parser = Strategy::parse, default_value = "paper")]
    pub strategy: Strategy,
    /// Which learner runs the strategy: `vertices` (the Incremental Feasibility Algorithm over
    /// W's vertex list: an exact regret bound every iteration), `samples` (vertex-free, for many
    /// features: LPs and hit-and-run samples of W; the exact certificate from the simulator's
    /// advantages service, or a sampled stop without it; active, volume-removal, random or split) or
    /// `auto` (samples above 8 features for those strategies, else vertices).
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    pub learner: Backend,
    /// The seed of the learner's random draws: the samples of W that volume-removal, random
    /// and split draw, and the vertex-free learner's. Default: each strategy's own, so a run
    /// repeats; another seed shows how much a result owes to the draws.
    #[arg(long)]
    pub seed: Option<u64>,
    /// The number of features, 1 to 64.
    #[arg(long, default_value_t = 3, value_parser = feature_count)]
    pub features: usize,
    /// Which way the features count: `negative` (every weight at most 0, the paper's),
    /// `positive`, `any` (unknown: the learner finds out), or one of +, - and ? per feature
    /// (e.g. --sign=+,-,?).
    #[arg(long, value_parser = WeightSign::parse, default_value = "negative", allow_hyphen_values = true)]
    pub sign: WeightSign,
    /// This learner's name in service names and questions (default: <robot>-<evaluator>).
    #[arg(long)]
    pub name: Option<String>,
    /// Answers the learner may overrule when they admit no linear evaluator (a noisy or
    /// changing evaluator); 0 stops and names the contradicting answers instead.
    #[arg(long, default_value_t = 0)]
    pub tolerate: usize,
    /// Ask each question until one verdict leads the others by this many answers (majority
    /// voting against an evaluator that errs now and then; 3 makes a 10%-noisy evaluator's
    /// wrong verdict win about once in 700 questions). 1 asks once.
    #[arg(long, default_value_t = 1, value_name = "LEAD", value_parser = clap::value_parser!(u32).range(1..=20))]
    pub confirm: u32,
    /// Save every question and answer to FILE (atomically, after each batch of answers), so an
    /// interrupted learner can resume without asking anything twice.
    #[arg(long, value_name = "FILE")]
    pub state: Option<std::path::PathBuf>,
    /// Start from the answers saved in another finished learner's state FILE (same evaluator
    /// and features): a shared answer pool. Repeatable; applied in the order given.
    #[arg(long, value_name = "FILE")]
    pub prior: Vec<std::path::PathBuf>,
    /// Continue the run saved in --state FILE: replay it, asking only what is new.
    #[arg(long)]
    pub resume: bool,
    /// Write SVG pictures of the run here when it converges: the regret bound against questions
    /// and, for 3 features, the consistent set on the weight simplex after each iteration.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<std::path::PathBuf>,
    /// Feature names for the pictures, comma-separated, one per feature (default: f1, f2, ...).
    #[arg(long, value_delimiter = ',')]
    pub feature_names: Vec<String>,
    /// Seconds to stay after finishing so monitors can read the result (SIGTERM ends it early),
    /// 0 to 3600.
    #[arg(long, default_value_t = 0.5, value_parser = |s: &str| irle_common::cli::parse_seconds(s, 0.0, 3600.0))]
    pub linger: f64,
}

impl Args {
    /// The defaults, for learner `robot` asking evaluator `evaluator`.
    pub fn new(robot: &str, evaluator: &str) -> Self {
        clap::Parser::parse_from(["irle-learner", "--robot", robot, "--evaluator", evaluator])
    }

    /// The learner's name: `--name`, else `<robot>-<evaluator>`.
    pub fn learner_name(&self) -> String {
        self.name
            .clone()
            .unwrap_or_else(|| format!("{}-{}", self.robot, self.evaluator))
    }

    /// The problem these flags pose and how learner `name` runs it: the shared answers of
    /// `--prior`, the state of `--state` (resumed with `--resume`), settings that can run.
    /// Every error here is one a restart cannot change.
    pub fn prepare(&self, name: &str) -> Result<(Problem, RunSettings), crate::Error> {
        if self.resume && self.state.is_none() {
            return Err(crate::Error::Unsupported(
                "--resume needs --state FILE".into(),
            ));
        }
        if let Some(dir) = &self.plots {
            // Made now, so a directory that cannot be is refused before anyone is asked.
            std::fs::create_dir_all(dir).map_err(|source| crate::Error::PictureIo {
                path: dir.clone(),
                source,
            })?;
        }
        let mut record = match &self.state {
            Some(path) => Some(state::open(path, self.resume, self.fresh_state(name))?),
            None => None,
        };
        let own = record.as_ref().and_then(|r| r.judge);
        let (prior, judge) =
            state::shared_answers(&self.prior, &self.evaluator, self.features, &self.sign, own)?;
        if let Some(record) = &mut record {
            // The first live answer must come from the judge of the shared answers too.
            record.judge = judge;
        }
        if !self.prior.is_empty() {
            let shared = irle_common::cli::count(prior.len(), "shared answer");
            tracing::info!("{name} starts from {shared}");
        }
        let learner = self.settings();
        self.check_settings()?;
        let problem = Problem::new(self.features, self.sign.clone()).with_prior(prior);
        Ok((
            problem,
            RunSettings {
                learner,
                confirm: self.confirm,
                record,
            },
        ))
    }

    /// The learner settings these flags give.
    pub fn settings(&self) -> LearnerSettings {
        LearnerSettings {
            strategy: self.strategy,
            backend: self.learner,
            tolerate: self.tolerate,
            seed: self.seed,
            ..LearnerSettings::default()
        }
    }

    /// The learner that runs these flags' strategy on their signs, or why none can (the
    /// paper's strategy with an unknown sign, say): a check that needs no file and no peer.
    pub fn check_settings(&self) -> Result<Backend, crate::Error> {
        let names = self.feature_names.len();
        if names > 0 && names != self.features {
            return Err(crate::Error::Unsupported(format!(
                "--feature-names gives {} for {}",
                irle_common::cli::count(names, "name"),
                irle_common::cli::count(self.features, "feature")
            )));
        }
        let signs = self
            .sign
            .of(self.features)
            .map_err(crate::Error::Unsupported)?;
        self.settings().resolve(&signs)
    }

    /// What the state file (`--state`) of learner `name` records about its setup.
    pub fn fresh_state(&self, name: &str) -> LearnerState {
        LearnerState {
            version: STATE_VERSION,
            learner: name.to_string(),
            robot: self.robot.clone(),
            evaluator: self.evaluator.clone(),
            strategy: self.strategy.name().to_string(),
            n_features: self.features as u32,
            sign: Some(self.sign.name()),
            queries: Vec::new(),
            judge: None,
            seed: self.seed,
        }
    }

    /// The feature names of the pictures: `--feature-names`, else f1, f2, ...
    pub fn picture_names(&self) -> Vec<String> {
        if !self.feature_names.is_empty() {
            self.feature_names.clone()
        } else {
            (1..=self.features).map(|i| format!("f{i}")).collect()
        }
    }
}

/// `--features`: 1 to [`MAX_FEATURES`](irle_common::wire::MAX_FEATURES), as a message holds.
fn feature_count(text: &str) -> Result<usize, String> {
    irle_common::cli::parse_count(text, irle_common::wire::MAX_FEATURES)
}

/// What a learner whose run ended in `error` exits with: a stop asked for (a signal) says what
/// it kept, anything else is a failure.
pub fn exit_error(name: &str, state: Option<&Path>, error: crate::Error) -> anyhow::Error {
    if let Some(signal) = interrupted(&error) {
        let saved = match state {
            Some(path) if path.exists() => format!("its answers are saved in {}", path.display()),
            Some(_) => "it had no answer to save yet".to_string(),
            None => "without --state its answers are not kept".to_string(),
        };
        return anyhow::anyhow!("learner {name} stopped: {signal}; {saved}");
    }
    let context = format!("learner {name} failed");
    match error.is_permanent() {
        true => anyhow::Error::new(irle_common::cli::permanent(format!("{context}: {error}"))),
        false => anyhow::Error::new(error).context(context),
    }
}

/// The interruption, if the run ended because SIGINT or SIGTERM arrived while it waited for a
/// port: a stop asked for, not a failure.
fn interrupted(error: &crate::Error) -> Option<&irle_ipc::Error> {
    let (crate::Error::Evaluator(port) | crate::Error::Solver(port)) = error else {
        return None;
    };
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(port.as_ref());
    while let Some(e) = cause {
        if let Some(signal @ irle_ipc::Error::Interrupted(_)) = e.downcast_ref() {
            return Some(signal);
        }
        cause = e.source();
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use irle_common::cli::CommandLine;

    #[test]
    fn the_flags_parse_back_into_the_same_arguments() {
        let mut args = Args::new("walker", "w1");
        assert_eq!(args.reparse().unwrap(), args);
        args.strategy = Strategy::VolumeRemoval;
        args.learner = Backend::Samples;
        args.sign = WeightSign::parse("+,-,?").unwrap();
        args.service.experiment = "x--rel".into();
        args.prior = vec!["/tmp/a.state".into(), "/tmp/b.state".into()];
        args.state = Some("/tmp/c.state".into());
        args.resume = true;
        args.feature_names = vec!["time".into(), "-energy".into()];
        args.linger = 60.0;
        args.confirm = 3;
        assert_eq!(args.reparse().unwrap(), args);
    }
}
