//! The `irle` command line, typed like every binary's (`CommandLine::to_args` writes it back).

use crate::launcher;
use irle_ipc::ServiceArgs;
use irle_learner::WeightSign;
use irle_learner::strategy::Strategy;
use std::path::PathBuf;

/// Inverse Reinforcement Learning with Evaluation: learn reward weights from an evaluator's
/// preferences between pairs of policies.
#[derive(Debug, Clone, PartialEq, clap::Parser, serde::Serialize)]
#[command(name = "irle", version)]
pub struct Args {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands of `irle`.
#[derive(Debug, Clone, PartialEq, clap::Subcommand, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Command {
    /// Reproduce the paper's experiment (Tables II, III and IV) and print it beside the paper's values.
    Reproduce(Box<ReproduceArgs>),
    /// Run a user-defined set of (robot, evaluator, strategy) learners from a TOML file, each as
    /// its own process (format: docs/experiment-format.md).
    Experiment {
        /// The experiment file.
        file: PathBuf,
        /// The experiment, service limits and trace file.
        #[command(flatten)]
        #[serde(flatten)]
        service: ServiceArgs,
        /// Also write the results as JSON to this file.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// Write a report a browser opens to DIR/index.html: the learners, every learner's
        /// pictures, the latency by stage and the processes (self-contained, no network).
        #[arg(long, value_name = "DIR")]
        report: Option<PathBuf>,
        /// Where the run keeps what survives a crash.
        #[command(flatten)]
        #[serde(flatten)]
        durability: DurabilityArgs,
    },
    /// Print one robot's preferred optimal policy, its feature expectations mu and Eval = <w, mu>.
    Solve {
        /// The robot of the building (not with --mdp: an MDP file is one robot).
        #[arg(long, required_unless_present = "mdp", conflicts_with = "mdp")]
        robot: Option<String>,
        /// The weights, comma-separated, one per feature (e.g. -0.1,-0.15,-0.75).
        #[arg(long, allow_hyphen_values = true, value_parser = WeightList::parse)]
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
    /// Print a random gridworld as an MDP file (docs/mdp-format.md), to try many features or
    /// big models: side x side states, actions up/down/left/right (0.7 where meant, 0.1 each
    /// other way), seeded random features in [0, 1) per (state, action), a uniform start.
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
        /// The discount factor, in (0, 1).
        #[arg(long, default_value_t = 0.9, value_parser = parse_discount)]
        gamma: f64,
        /// The file format (docs/mdp-format.md): TOML text, or a NumPy .npz archive, which
        /// loads about ten times faster (it needs --output).
        #[arg(long, value_enum, default_value_t = ModelFormat::Toml)]
        format: ModelFormat,
        /// Write the model to FILE instead of printing it.
        #[arg(long, value_name = "FILE")]
        output: Option<PathBuf>,
    },
    /// Write a model file in the other format: TOML as a NumPy .npz archive, which reads in a
    /// fraction of the time and memory (a 144 MB TOML model of 160,000 states took 7-13 s and
    /// 4.1 GB to read, its .npz 0.5 s and 0.2 GB), or an archive as TOML, to read or edit.
    Convert(ConvertArgs),
}

/// Where `irle convert` reads a model and writes it in the other format.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct ConvertArgs {
    /// The model file to read (docs/mdp-format.md): a NumPy .npz archive, or TOML.
    pub mdp: PathBuf,
    /// Where to write it: a name ending in .npz gets an archive, any other TOML.
    #[arg(long, value_name = "FILE")]
    pub output: PathBuf,
}

/// The formats a model file can be written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelFormat {
    /// TOML text.
    Toml,
    /// A NumPy .npz archive of scipy.sparse CSR arrays.
    Npz,
}

/// A discount factor strictly between 0 and 1.
pub fn parse_discount(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(gamma) if gamma > 0.0 && gamma < 1.0 => Ok(gamma),
        Ok(gamma) => Err(format!("{gamma} is not in (0, 1)")),
        Err(error) => Err(format!("{text:?} is not a number: {error}")),
    }
}

/// How the paper's evaluators answer and how the learners treat their answers (across
/// processes only).
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct EvaluatorArgs {
    /// Each evaluator answers wrongly with this probability (seeded by --noise-seed).
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// The seed of the evaluators' wrong answers.
    #[arg(long, default_value_t = 1)]
    pub noise_seed: u64,
    /// Each evaluator thinks this many milliseconds before an answer (a person's pace).
    #[arg(long, default_value_t = 0, value_name = "MS")]
    pub think_ms: u64,
    /// Learners ask each question until one verdict leads by LEAD answers (majority voting
    /// against --noise); 1 asks once.
    #[arg(long, default_value_t = 1, value_name = "LEAD", value_parser = clap::value_parser!(u32).range(1..=20))]
    pub confirm: u32,
    /// Answers each learner may overrule when they admit no linear evaluator.
    #[arg(long, default_value_t = 0)]
    pub tolerate: usize,
}

/// Where a multi-process run keeps what survives a crash.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct DurabilityArgs {
    /// Keep learners' state files and evaluators' answer logs here (default:
    /// $XDG_STATE_HOME/irle/<experiment>, else ~/.local/state/irle/<experiment>).
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
    /// Continue the unfinished run saved in the state directory: no answered question is asked
    /// again.
    #[arg(long)]
    pub resume: bool,
    /// Keep the state directory (the answers) after a successful run; by default it is removed.
    #[arg(long)]
    pub keep_state: bool,
    /// Restarts allowed per process (simulator, evaluator, learner) that dies mid-run.
    #[arg(long, default_value_t = 3)]
    pub max_restarts: u32,
}

impl DurabilityArgs {
    /// The durability of a launch of `experiment` with these flags.
    pub fn durability(&self, experiment: &str) -> launcher::Durability {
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

/// `NAME=ENDPOINT` of `--remote-evaluator`: an evaluator and its exporting bridge.
#[derive(Debug, Clone, PartialEq)]
pub struct RemoteArg {
    /// The evaluator's name.
    pub name: String,
    /// The zenoh endpoint of its exporting bridge.
    pub endpoint: String,
}

impl RemoteArg {
    /// Parses `NAME=ENDPOINT`, with a valid name and an endpoint such as tcp/10.0.0.2:17447.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (name, endpoint) = text
            .split_once('=')
            .ok_or_else(|| format!("{text:?} is not NAME=ENDPOINT (e.g. w1=tcp/10.0.0.2:17447)"))?;
        irle_common::cli::parse_experiment(name)?;
        irle_bridge::cli::check_endpoint(endpoint).map_err(|why| format!("{endpoint:?}: {why}"))?;
        Ok(Self {
            name: name.to_string(),
            endpoint: endpoint.to_string(),
        })
    }
}

impl serde::Serialize for RemoteArg {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(&format_args!("{}={}", self.name, self.endpoint))
    }
}

/// Weights as typed on the command line, before validation.
#[derive(Debug, Clone, PartialEq)]
pub struct WeightList(pub Vec<f64>);

impl WeightList {
    /// Parses comma-separated weights such as `-0.1,-0.15,-0.75`.
    pub fn parse(text: &str) -> Result<Self, String> {
        text.split(',')
            .map(|part| {
                part.trim()
                    .parse::<f64>()
                    .map_err(|_| format!("{part:?} is not a number"))
            })
            .collect::<Result<_, _>>()
            .map(WeightList)
    }
}

impl serde::Serialize for WeightList {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let parts: Vec<String> = self.0.iter().map(f64::to_string).collect();
        serializer.collect_str(&parts.join(","))
    }
}

/// The flags of `irle reproduce`.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct ReproduceArgs {
    /// Run every learner, the simulator and the evaluators inside this process instead of
    /// as 1 simulator, 1 evaluator per objective and 1 learner per (robot, objective).
    #[arg(long)]
    pub in_process: bool,
    /// The experiment, service limits and trace file.
    #[command(flatten)]
    #[serde(flatten)]
    pub service: ServiceArgs,
    /// Also write the tables (and processes, latency, the settings given) as JSON to this
    /// file, every number at full precision (the printed tables round to 3 decimals).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// A building file to use instead of the embedded default (see docs/building-format.md).
    #[arg(long, value_name = "FILE")]
    pub building: Option<PathBuf>,
    /// The query strategy of every learner: paper (Table I), implied (skip answers W already
    /// implies), active (one question at a time, certified stop), volume-removal (the
    /// sampling baseline of the literature), random (random informative pairs), split (the
    /// pair of candidate policies whose worse answer leaves fewest, the fewest questions).
    #[arg(long, value_parser = Strategy::parse, default_value = "paper")]
    pub strategy: Strategy,
    /// Which way the features count: `negative` (the paper's: every weight at most 0),
    /// `positive`, `any` (unknown: the learners find out; not with --strategy paper), or one
    /// of +, - and ? per feature (e.g. --sign=-,-,?).
    #[arg(long, value_parser = WeightSign::parse, default_value = "negative", allow_hyphen_values = true)]
    pub sign: WeightSign,
    /// The seed of every learner's random draws (the samples of W that volume-removal, random
    /// and split draw). Default: each strategy's own, so the tables repeat; other seeds show
    /// how much a question count owes to the draws.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Let the learners of one objective start from each other's answers: each robot's
    /// learner starts from the answers its evaluator gave the robots before it (building
    /// order), which therefore run first.
    #[arg(long)]
    pub share_answers: bool,
    /// How the evaluators answer and the learners treat their answers.
    #[command(flatten)]
    #[serde(flatten)]
    pub evaluators: EvaluatorArgs,
    /// Where the run keeps what survives a crash.
    #[command(flatten)]
    #[serde(flatten)]
    pub durability: DurabilityArgs,
    /// Use evaluator NAME on another host, reached through its `irle-bridge export` at
    /// ENDPOINT (e.g. w1=tcp/10.0.0.2:17447); repeatable. Needs the bridge build.
    #[arg(long, value_name = "NAME=ENDPOINT", value_parser = RemoteArg::parse)]
    pub remote_evaluator: Vec<RemoteArg>,
    /// Use the simulator on another host, reached through its `irle-bridge export
    /// --simulator` at ENDPOINT. Needs the bridge build.
    #[arg(long, value_name = "ENDPOINT")]
    pub remote_simulator: Option<String>,
    /// The experiment's name on the network, if the other host names it differently.
    #[arg(long, value_name = "NAME")]
    pub remote_network: Option<String>,
    /// Reach the remote services over mutual TLS with DIR's ca.pem, cert.pem and key.pem
    /// (as `irle-bridge --tls`; the endpoints are then tls/HOST:PORT).
    #[arg(long, value_name = "DIR")]
    pub remote_tls: Option<PathBuf>,
    /// Write SVG pictures here: per learner the regret bound against questions and (k = 3)
    /// the consistent set on the simplex after each iteration; Table IV as a heat map.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Write a report a browser opens to DIR/index.html: Tables II-IV with the paper's values
    /// and the differences, every picture (drawn into DIR, so --plots is not needed), the
    /// latency by stage, the processes and this command (self-contained, no network).
    #[arg(long, value_name = "DIR", conflicts_with = "plots")]
    pub report: Option<PathBuf>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use irle_common::cli::CommandLine;

    fn round_trip(words: &[&str]) {
        let args = Args::parse_from(std::iter::once("irle").chain(words.iter().copied()));
        assert_eq!(
            args.reparse().unwrap(),
            args,
            "{words:?} as {:?}",
            args.to_args()
        );
    }

    #[test]
    fn the_flags_parse_back_into_the_same_arguments() {
        round_trip(&["reproduce"]);
        round_trip(&[
            "reproduce",
            "--experiment=x-rel",
            "--strategy",
            "volume-removal",
            "--sign",
            "positive",
            "--noise",
            "0.1",
            "--confirm",
            "3",
            "--remote-evaluator",
            "w1=tls/10.0.0.2:17447",
            "--remote-tls",
            "certs",
            "--keep-state",
            "--report",
            "out dir",
        ]);
        round_trip(&[
            "experiment",
            "--json",
            "out.json",
            "--resume",
            "--",
            "-odd name.toml",
        ]);
        round_trip(&[
            "solve",
            "--robot",
            "walker",
            "--weights=-0.1,-0.15,-0.75",
            "--json",
        ]);
        round_trip(&["gridworld", "--side", "4", "--features", "9"]);
        round_trip(&[
            "gridworld",
            "--gamma",
            "0.99",
            "--format",
            "npz",
            "--output",
            "grid.npz",
        ]);
    }

    #[test]
    fn a_robot_is_refused_beside_an_mdp_file_rather_than_ignored() {
        let words = [
            "irle",
            "solve",
            "--mdp",
            "m.npz",
            "--robot",
            "walker",
            "--weights=-1",
        ];
        let error = Args::try_parse_from(words).unwrap_err();
        assert_eq!(
            error.kind(),
            clap::error::ErrorKind::ArgumentConflict,
            "{error}"
        );
        assert!(error.to_string().contains("--robot"), "{error}");
    }
}
