//! `irle-evaluator`: serves the `verdict` service with a linear, noisy or stdin/stdout judge.
//! It parses the command line and hands off to `irle_evaluator::ipc::serve`.

use anyhow::{Context, Result};
use clap::Parser;
use irle_common::Weights;
use irle_common::cli::permanent;
use irle_evaluator::cli::Args;
use irle_evaluator::{Judge, LinearEvaluator, NoisyEvaluator, StreamJudge};
use irle_simulator::Building;
use std::process::ExitCode;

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

/// The linear (optionally noisy) judge of `--weights` or `--objective`, and its default name.
fn linear_judge(cli: &Args) -> Result<(String, Box<dyn Judge + 'static>)> {
    let (name, weights) = match (&cli.weights, &cli.objective) {
        (Some(text), None) => (
            "linear".to_string(),
            parse_weights(text).map_err(permanent)?,
        ),
        (None, Some(objective)) => {
            let building = Building::load(cli.building.as_deref()).map_err(permanent)?;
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
            let weights = weights.ok_or_else(|| {
                permanent(format!(
                    "unknown objective {objective:?}; the building has {}",
                    known.join(", ")
                ))
            })?;
            (objective.clone(), weights)
        }
        _ => Err(permanent(
            "give the evaluator --weights, --objective, --stdin or --human",
        ))?,
    };
    let linear = LinearEvaluator::new(weights)
        .with_indifference(cli.indifference)
        .map_err(permanent)?;
    Ok(if cli.noise > 0.0 {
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
    })
}

fn run(cli: Args) -> Result<()> {
    let _telemetry = irle_common::telemetry::init("irle-evaluator", cli.service.trace.as_deref())
        .context("cannot open the trace file")?;
    if !(0.0..=1.0).contains(&cli.noise) {
        Err(permanent(format!(
            "--noise {} is not a probability in [0, 1]",
            cli.noise
        )))?;
    }
    let node = irle_ipc::open_node("irle-evaluator").context("cannot join iceoryx2")?;
    let (default_name, mut judge): (String, Box<dyn Judge + '_>) = if cli.human {
        let building = Building::load(cli.building.as_deref()).map_err(permanent)?;
        let stop = Box::new(|| !irle_ipc::pause(&node, std::time::Duration::ZERO));
        let judge = irle_evaluator::human::HumanJudge::new(
            irle_evaluator::human::stdin_lines(),
            std::io::stdout(),
            building,
            stop,
        );
        ("human".into(), Box::new(judge))
    } else if cli.web {
        let building = Building::load(cli.building.as_deref()).map_err(permanent)?;
        let stop = Box::new(|| !irle_ipc::pause(&node, std::time::Duration::ZERO));
        let judge = irle_evaluator::web::WebJudge::serve(cli.port, building, stop)?;
        tracing::info!("answer in a browser at {}", judge.url());
        ("web".into(), Box::new(judge))
    } else if cli.stdin {
        let judge = StreamJudge::new(std::io::stdin().lock(), std::io::stdout(), cli.features);
        ("stdin".into(), Box::new(judge))
    } else {
        linear_judge(&cli)?
    };
    if cli.think_ms > 0 {
        judge = Box::new(irle_evaluator::judge::Paced {
            inner: judge,
            think: std::time::Duration::from_millis(cli.think_ms),
        });
    }
    if let Some(path) = &cli.log {
        let logged = irle_evaluator::log::LoggedJudge::open(judge, path).map_err(permanent)?;
        tracing::info!(
            "{} replayed from {}{}",
            irle_common::cli::count(logged.replayed, "answer"),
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
        .map_err(|m| permanent(format!("invalid --name: {m}")))?;
    irle_evaluator::ipc::serve(
        &node,
        &cli.service.experiment,
        &name,
        judge.as_mut(),
        &cli.service.transport(),
    )
    .context("serving verdict")?;
    tracing::info!("stopped");
    Ok(())
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle-evaluator", run(Args::parse()))
}
