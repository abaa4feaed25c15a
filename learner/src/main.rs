//! `irle-learner`: one learner process (one robot, one evaluator, one strategy). It parses the
//! command line, opens its ports over iceoryx2, hands off to `irle_learner::run` and turns
//! the outcome into an exit code.

use anyhow::{Context, Result, anyhow};
use clap::Parser;
use irle_common::cli::permanent;
use irle_learner::cli::Args;
use irle_learner::{Snapshot, ipc, report};
use std::process::ExitCode;
use std::time::Duration;

fn run(cli: Args) -> Result<()> {
    let _telemetry = irle_common::telemetry::init("irle-learner", cli.service.trace.as_deref())
        .context("cannot open the trace file")?;
    let name = cli.learner_name();
    irle_common::cli::parse_experiment(&name)
        .map_err(|m| permanent(format!("invalid learner name: {m}")))?;
    let (problem, settings) = cli.prepare(&name).map_err(permanent)?;
    let node =
        irle_ipc::open_node(&format!("irle-learner-{name}")).context("cannot join iceoryx2")?;
    let (progress, ports) = ipc::connect(&node, &cli, &name)?;
    // Stays so a monitor that subscribed can read the final report (a signal ends it early).
    let linger = || irle_ipc::pause(&node, Duration::from_secs_f64(cli.linger.max(0.0)));
    let (mut last, mut unsent) = (None::<Snapshot>, None);
    let outcome = irle_learner::run(
        problem,
        ports,
        settings,
        &mut |snapshot| {
            if let Err(error) = progress.running(snapshot) {
                unsent.get_or_insert(error);
            }
            last = Some(snapshot.clone());
        },
        &mut || irle_ipc::pause(&node, Duration::ZERO),
    );
    if let Some(error) = unsent {
        return Err(anyhow::Error::from_boxed(error).context("cannot publish progress"));
    }
    let report = match outcome {
        Ok(report) => report,
        Err(error) => {
            let message = error.to_string();
            progress
                .failed(last.as_ref(), cli.features, message)
                .map_err(anyhow::Error::from_boxed)?;
            println!("{}", report::failure_summary(&name, last.as_ref()));
            linger();
            return Err(irle_learner::cli::exit_error(
                &name,
                cli.state.as_deref(),
                error,
            ));
        }
    };
    let outcome = report
        .outcome
        .clone()
        .unwrap_or(irle_learner::Outcome::Stopped);
    if let (Some(dir), true) = (&cli.plots, outcome.is_success()) {
        irle_learner::plots::pictures(dir, &name, &cli.picture_names(), &report)?;
    }
    progress
        .finished(&report)
        .map_err(anyhow::Error::from_boxed)?;
    println!("{}", report.summary(&name));
    linger();
    if !outcome.is_success() {
        return Err(anyhow!("learner {name}: {outcome}"));
    }
    Ok(())
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle-learner", run(Args::parse()))
}
