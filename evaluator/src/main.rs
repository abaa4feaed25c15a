//! `irle-evaluator`: serves the `verdict` service with a linear, noisy, stdin/stdout, terminal
//! or browser judge. It parses the command line, sets the judge up once (who answers, whether
//! it logs) and hands off to `irle_evaluator::ipc::serve`.

use anyhow::{Context, Result};
use clap::Parser;
use irle_common::cli::permanent;
use irle_evaluator::cli::Args;
use irle_evaluator::ipc::Serving;
use irle_evaluator::judge::{Answerer, Paced};
use irle_evaluator::log::LoggedJudge;
use irle_evaluator::scene::Scene;
use irle_evaluator::{Judge, StreamJudge};
use irle_simulator::Building;
use std::process::ExitCode;
use std::time::Duration;

/// What a person's judge shows of each robot: `--building`'s robots and the models of `--mdp`.
fn scene(cli: &Args) -> Result<Scene> {
    let building = Building::load(cli.building.as_deref()).map_err(permanent)?;
    let models = irle_simulator::cli::load_models(&cli.mdp).map_err(permanent)?;
    Ok(Scene::new(building, models))
}

/// The judge the flags ask for, and its default name.
fn judge<'n>(cli: &Args, node: &'n irle_ipc::IpcNode) -> Result<(String, Box<dyn Judge + 'n>)> {
    let stop = move || !irle_ipc::pause(node, Duration::ZERO);
    Ok(match cli.answerer() {
        Answerer::Person if cli.human => {
            let scene = scene(cli)?;
            let lines = irle_evaluator::human::stdin_lines();
            let judge = irle_evaluator::human::HumanJudge::new(
                lines,
                std::io::stdout(),
                scene,
                cli.features,
                Box::new(stop),
            );
            ("human".into(), Box::new(judge))
        }
        Answerer::Person => {
            let judge = irle_evaluator::web::WebJudge::serve(
                cli.port,
                scene(cli)?,
                cli.features,
                Box::new(stop),
            )?;
            tracing::info!("answer in a browser at {}", judge.url());
            ("web".into(), Box::new(judge))
        }
        Answerer::Stream => {
            let judge = StreamJudge::on_stdin(std::io::stdout(), cli.features, stop);
            ("stdin".into(), Box::new(judge))
        }
        Answerer::Costly | Answerer::Program => cli.program_judge().map_err(permanent)?,
    })
}

fn run(cli: Args) -> Result<()> {
    let _telemetry = irle_common::telemetry::init("irle-evaluator", cli.service.trace.as_deref())
        .context("cannot open the trace file")?;
    if !(0.0..=1.0).contains(&cli.noise) {
        let message = format!("--noise {} is not a probability in [0, 1]", cli.noise);
        Err(permanent(message))?;
    }
    let node = irle_ipc::open_node("irle-evaluator").context("cannot join iceoryx2")?;
    let (default_name, mut judge) = judge(&cli, &node)?;
    if cli.think_ms > 0 {
        let think = Duration::from_millis(cli.think_ms);
        judge = Box::new(Paced {
            inner: judge,
            think,
        });
    }
    let answerer = cli.answerer();
    if let Some(path) = &cli.log {
        let logged = LoggedJudge::open(judge, path, answerer).map_err(permanent)?;
        let torn = if logged.dropped_torn_record {
            "; a torn last record was dropped"
        } else {
            ""
        };
        let replayed = irle_common::cli::count(logged.replayed, "answer");
        tracing::info!("{replayed} replayed from {}{torn}", path.display());
        judge = Box::new(logged);
    }
    let name = cli.name.clone().unwrap_or(default_name);
    irle_common::cli::parse_experiment(&name)
        .map_err(|m| permanent(format!("invalid --name: {m}")))?;
    let serving = Serving {
        answerer,
        logged: cli.log.is_some(),
    };
    let (experiment, transport) = (&cli.service.experiment, cli.service.transport());
    irle_evaluator::ipc::serve(
        &node,
        experiment,
        &name,
        judge.as_mut(),
        serving,
        &transport,
    )
    .context("serving verdict")?;
    tracing::info!("stopped");
    Ok(())
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle-evaluator", run(Args::parse()))
}
