//! `irle-evaluator`: serves the `verdict` service with a linear, noisy or stdin/stdout judge.
//! It parses the command line and hands off to `irle_evaluator::ipc::serve`.

use anyhow::{Context, Result, bail};
use clap::Parser;
use irle_common::Weights;
use irle_common::cli::ServiceArgs;
use irle_evaluator::{Judge, LinearEvaluator, NoisyEvaluator, StreamJudge};
use irle_simulator::Building;
use std::path::PathBuf;
use std::process::ExitCode;

/// Serve an evaluator: given two feature expectations mu' and mu'', answer 1 (prefer mu'),
/// 0 (indifferent) or -1 (prefer mu'').
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
    /// The evaluator's name in the service name (default: the objective's name, else "linear").
    #[arg(long)]
    name: Option<String>,
    /// The linear evaluator's weights, comma-separated (e.g. -0.1,-0.15,-0.75).
    #[arg(long, allow_hyphen_values = true, conflicts_with = "objective")]
    weights: Option<String>,
    /// A named objective of the building (e.g. w1) as the linear evaluator's weights.
    #[arg(long)]
    objective: Option<String>,
    /// The building whose objectives --objective names (default: the embedded building).
    #[arg(long, value_name = "FILE")]
    building: Option<PathBuf>,
    /// |<w, mu' - mu''>| below this is indifference.
    #[arg(long, default_value_t = irle_evaluator::DEFAULT_INDIFFERENCE)]
    indifference: f64,
    /// Probability of a wrong answer (a noisy evaluator); flips depend only on --seed and the question.
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// The seed of the noisy evaluator.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Ask on stdout and read each verdict from stdin (a person or any program can answer).
    #[arg(long, conflicts_with_all = ["weights", "objective"])]
    stdin: bool,
    /// A person at this terminal answers: each question shows the asking learner, both
    /// behaviours drawn on the building (--building) and the feature table; answer 1, 2, = or
    /// ?. Questions from several learners queue up and take turns.
    #[arg(long, conflicts_with_all = ["weights", "objective", "stdin", "noise"])]
    human: bool,
    /// A person in a browser answers: serve a page on 127.0.0.1 (only) showing both
    /// behaviours, feature bars, answer buttons (keys 1, 2, =), the queue and the history.
    #[arg(long, conflicts_with_all = ["weights", "objective", "stdin", "noise", "human"])]
    web: bool,
    /// The page's port with --web (0: any free port; the URL is printed).
    #[arg(long, default_value_t = 8321, requires = "web")]
    port: u16,
    /// With --stdin: the number of features to accept (default: any).
    #[arg(long)]
    features: Option<usize>,
    /// Think this many milliseconds before each new answer (a person's pace; answers replayed
    /// from --log come at once).
    #[arg(long, default_value_t = 0, value_name = "MS")]
    think_ms: u64,
    /// Append every answer to FILE (checksummed) and, on restart, answer repeated questions
    /// from it without asking again.
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
}

fn parse_weights(text: &str) -> Result<Weights> {
    let values = text
        .split(',')
        .map(|part| {
            part.trim()
                .parse::<f64>()
                .with_context(|| format!("--weights: {part:?} is not a number"))
        })
        .collect::<Result<Vec<_>>>()?;
    Weights::new(values).context("invalid --weights")
}

fn run(cli: Cli) -> Result<()> {
    if !(0.0..=1.0).contains(&cli.noise) {
        bail!("--noise {} is not a probability in [0, 1]", cli.noise);
    }
    let node = irle_common::ipc::open_node("irle-evaluator").context("cannot join iceoryx2")?;
    let (default_name, mut judge): (String, Box<dyn Judge + '_>) = if cli.human {
        let building = match &cli.building {
            Some(path) => Building::from_file(path)?,
            None => Building::embedded_default()?,
        };
        let stop = Box::new(|| node.wait(std::time::Duration::ZERO).is_err());
        let judge = irle_evaluator::human::HumanJudge::new(
            irle_evaluator::human::stdin_lines(),
            std::io::stdout(),
            building,
            stop,
        );
        ("human".into(), Box::new(judge))
    } else if cli.web {
        let building = match &cli.building {
            Some(path) => Building::from_file(path)?,
            None => Building::embedded_default()?,
        };
        let stop = Box::new(|| node.wait(std::time::Duration::ZERO).is_err());
        let judge = irle_evaluator::web::WebJudge::serve(cli.port, building, stop)?;
        eprintln!("irle-evaluator: answer in a browser at {}", judge.url());
        ("web".into(), Box::new(judge))
    } else if cli.stdin {
        let judge = StreamJudge::new(std::io::stdin().lock(), std::io::stdout(), cli.features);
        ("stdin".into(), Box::new(judge))
    } else {
        let (name, weights) = match (&cli.weights, &cli.objective) {
            (Some(text), None) => ("linear".to_string(), parse_weights(text)?),
            (None, Some(objective)) => {
                let building = match &cli.building {
                    Some(path) => Building::from_file(path)?,
                    None => Building::embedded_default()?,
                };
                let known: Vec<String> = building
                    .objectives()
                    .iter()
                    .map(|(id, _)| id.to_string())
                    .collect();
                let weights = building
                    .objectives()
                    .iter()
                    .find(|(id, _)| id.as_str() == objective)
                    .map(|(_, w)| w.clone());
                let weights = weights.with_context(|| {
                    format!(
                        "unknown objective {objective:?}; the building has {}",
                        known.join(", ")
                    )
                })?;
                (objective.clone(), weights)
            }
            _ => bail!("give the evaluator --weights, --objective, --stdin or --human"),
        };
        let linear = LinearEvaluator::new(weights).with_indifference(cli.indifference)?;
        if cli.noise > 0.0 {
            (
                name,
                Box::new(NoisyEvaluator {
                    inner: linear,
                    noise: cli.noise,
                    seed: cli.seed,
                }),
            )
        } else {
            (name, Box::new(linear))
        }
    };
    if cli.think_ms > 0 {
        judge = Box::new(irle_evaluator::judge::Paced {
            inner: judge,
            think: std::time::Duration::from_millis(cli.think_ms),
        });
    }
    if let Some(path) = &cli.log {
        let logged = irle_evaluator::log::LoggedJudge::open(judge, path)?;
        eprintln!(
            "irle-evaluator: {} answers replayed from {}{}",
            logged.replayed,
            path.display(),
            if logged.dropped_torn_record {
                "; a torn last record was dropped"
            } else {
                ""
            }
        );
        judge = Box::new(logged);
    }
    let name = cli.name.clone().unwrap_or(default_name);
    irle_common::cli::parse_experiment(&name)
        .map_err(anyhow::Error::msg)
        .context("invalid --name")?;
    let _telemetry = irle_common::telemetry::init(cli.service.trace.as_deref())
        .context("cannot open the trace file")?;
    irle_evaluator::ipc::serve(
        &node,
        &cli.service.experiment,
        &name,
        judge.as_mut(),
        cli.service.limits(),
    )
    .context("serving verdict")?;
    eprintln!("irle-evaluator: stopped");
    Ok(())
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle-evaluator", run(Cli::parse()))
}
