//! The `irle-evaluator` command line, typed, so the launcher builds it as a value.

use crate::judge::{Answerer, Judge};
use crate::{Error, LinearEvaluator, NoisyEvaluator};
use irle_common::Weights;
use irle_ipc::ServiceArgs;
use irle_simulator::Building;
use std::path::PathBuf;

/// Serve an evaluator: given two feature expectations mu' and mu'', answer 1 (prefer mu'),
/// 0 (indifferent) or -1 (prefer mu'').
#[derive(Debug, Clone, PartialEq, clap::Parser, serde::Serialize)]
#[command(name = "irle-evaluator", version)]
#[command(group(clap::ArgGroup::new("person").args(["human", "web"])))]
pub struct Args {
    /// The experiment, service limits and trace file.
    #[command(flatten)]
    #[serde(flatten)]
    pub service: ServiceArgs,
    /// The evaluator's name in the service name (default: the objective's name, else "linear").
    #[arg(long)]
    pub name: Option<String>,
    /// The linear evaluator's weights, comma-separated (e.g. -0.1,-0.15,-0.75).
    #[arg(long, allow_hyphen_values = true, conflicts_with = "objective")]
    pub weights: Option<String>,
    /// A named objective of the building (e.g. w1) as the linear evaluator's weights.
    #[arg(long)]
    pub objective: Option<String>,
    /// The building whose objectives --objective names (default: the embedded building).
    #[arg(long, value_name = "FILE")]
    pub building: Option<PathBuf>,
    /// |<w, mu' - mu''>| below this is indifference.
    #[arg(long, default_value_t = crate::DEFAULT_INDIFFERENCE)]
    pub indifference: f64,
    /// Probability of a wrong answer (a noisy evaluator); flips depend only on --seed and the question.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// The seed of the noisy evaluator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Ask on stdout and read each verdict from stdin (a person or any program can answer).
    #[arg(long, conflicts_with_all = ["weights", "objective"])]
    pub stdin: bool,
    /// A person at this terminal answers: each question shows the asking learner, both
    /// behaviours drawn on the building (--building) and the feature table; answer 1, 2, = or
    /// ?. Questions from several learners queue up and take turns.
    #[arg(long, conflicts_with_all = ["weights", "objective", "stdin", "noise"])]
    pub human: bool,
    /// A person in a browser answers: serve a page on 127.0.0.1 (only) showing both
    /// behaviours, feature bars, answer buttons (keys 1, 2, =), the queue and the history.
    #[arg(long, conflicts_with_all = ["weights", "objective", "stdin", "noise", "human"])]
    pub web: bool,
    /// With --human or --web: show the robot NAME's behaviours by the states, actions and
    /// features of the MDP FILE (docs/mdp-format.md, e.g. the simulator's --mdp), listing the
    /// states where the two behaviours differ; repeatable.
    #[arg(
        long,
        value_name = "NAME=FILE",
        value_parser = irle_simulator::cli::ModelArg::parse,
        requires = "person"
    )]
    pub mdp: Vec<irle_simulator::cli::ModelArg>,
    /// The page's port with --web (0: any free port; the URL is printed).
    #[arg(long, default_value_t = 8321, requires = "web")]
    pub port: u16,
    /// The number of features every question must have; a learner asking with another
    /// number gets an error saying so (default: as many as --weights or --objective has, any
    /// for --stdin, --human and --web).
    #[arg(long)]
    pub features: Option<usize>,
    /// Think this many milliseconds before each new answer (a person's pace; answers replayed
    /// from --log come at once).
    #[arg(long, default_value_t = 0, value_name = "MS")]
    pub think_ms: u64,
    /// Append every answer to FILE (checksummed) and, on restart, answer repeated questions
    /// from it without asking again.
    #[arg(long, value_name = "FILE")]
    pub log: Option<PathBuf>,
}

impl Args {
    /// Who answers the judge these flags make: a person (`--human`, `--web`), a stream
    /// (`--stdin`), a costly program (`--think-ms`) or a program whose answers are a function
    /// of the question alone (asking again costs nothing, so they need no log).
    pub fn answerer(&self) -> Answerer {
        if self.human || self.web {
            Answerer::Person
        } else if self.stdin {
            Answerer::Stream
        } else if self.think_ms > 0 {
            Answerer::Costly
        } else {
            Answerer::Program
        }
    }
}

impl Args {
    /// The linear (optionally noisy) judge of `--weights` or `--objective`, and its default
    /// name; an error names what is wrong with the flags.
    pub fn program_judge(&self) -> Result<(String, Box<dyn Judge + 'static>), Error> {
        let (name, weights) = match (&self.weights, &self.objective) {
            (Some(text), None) => ("linear".to_string(), parse_weights(text)?),
            (None, Some(objective)) => (objective.clone(), self.objective_weights(objective)?),
            _ => {
                return Err(Error::Judge(
                    "give the evaluator --weights, --objective, --stdin or --human".into(),
                ));
            }
        };
        if let Some(k) = self.features.filter(|k| *k != weights.len()) {
            return Err(Error::Judge(format!(
                "--features {k} but the weights have {} components",
                weights.len()
            )));
        }
        let linear = LinearEvaluator::new(weights).with_indifference(self.indifference)?;
        if self.noise == 0.0 {
            return Ok((name, Box::new(linear)));
        }
        let noisy = NoisyEvaluator {
            inner: linear,
            noise: self.noise,
            seed: self.seed,
        };
        Ok((name, Box::new(noisy)))
    }

    /// The weights of the building's objective `objective`.
    fn objective_weights(&self, objective: &str) -> Result<Weights, Error> {
        let building =
            Building::load(self.building.as_deref()).map_err(|e| Error::Judge(e.to_string()))?;
        building.objective(objective).cloned().ok_or_else(|| {
            let known: Vec<String> = building
                .objectives()
                .iter()
                .map(|(id, _)| id.to_string())
                .collect();
            Error::Judge(format!(
                "unknown objective {objective:?}; the building has {}",
                known.join(", ")
            ))
        })
    }
}

/// `--weights`: comma-separated numbers.
fn parse_weights(text: &str) -> Result<Weights, Error> {
    let values = text
        .split(',')
        .map(|part| {
            part.trim()
                .parse::<f64>()
                .map_err(|_| Error::Judge(format!("--weights: {part:?} is not a number")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Weights::new(values).map_err(|e| Error::Judge(format!("invalid --weights: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use irle_common::cli::CommandLine;

    #[test]
    fn the_flags_parse_back_into_the_same_arguments() {
        let mut args = Args::parse_from(["irle-evaluator"]);
        args.service.max_clients = 7;
        args.name = Some("w1".into());
        args.weights = Some("-0.1,-0.15,-0.75".into());
        args.noise = 0.1;
        args.log = Some("/tmp/w1.log".into());
        assert_eq!(args.reparse().unwrap(), args);
        let mut args = Args::parse_from(["irle-evaluator"]);
        args.web = true;
        args.port = 0;
        args.features = Some(3);
        args.mdp = ["taxi=/tmp/taxi.npz", "lake=/tmp/a=b.toml"]
            .map(|m| irle_simulator::cli::ModelArg::parse(m).unwrap())
            .to_vec();
        assert_eq!(args.reparse().unwrap(), args);
    }
}
