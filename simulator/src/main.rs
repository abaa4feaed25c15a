//! `irle-simulator`: serves the `solve` service for every robot of a building, or for MDP files.
//! It parses the command line and hands off to `irle_simulator::ipc::serve`.

use anyhow::{Context, Result};
use clap::Parser;
use irle_common::cli::permanent;
use irle_common::services;
use irle_common::wire::{AdvantageRequest, AdvantageResponse};
use irle_simulator::cli::Args;
use irle_simulator::{Building, Mdp};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

fn run(cli: Args) -> Result<()> {
    let _telemetry = irle_common::telemetry::init("irle-simulator", cli.service.trace.as_deref())
        .context("cannot open the trace file")?;
    let models: Vec<(String, Mdp)> = if cli.mdp.is_empty() {
        let building = Building::load(cli.building.as_deref()).map_err(permanent)?;
        building
            .robots()
            .iter()
            .map(|(id, mdp)| (id.to_string(), mdp.clone()))
            .collect()
    } else {
        irle_simulator::cli::load_models(&cli.mdp).map_err(permanent)?
    };
    let robots: Vec<(String, &Mdp)> = models.iter().map(|(n, m)| (n.clone(), m)).collect();
    let (experiment, transport) = (&cli.service.experiment, cli.service.transport());
    // `solve` here, `advantages` beside it; when one ends (a signal, an error) both stop.
    let stop = AtomicBool::new(false);
    let (solve, advantages) = std::thread::scope(|scope| {
        let advantages = scope.spawn(|| {
            let served = irle_ipc::open_node("irle-simulator-advantages")
                .context("cannot join iceoryx2")
                .and_then(|node| {
                    irle_simulator::ipc::serve_advantages(
                        &node, experiment, &robots, &transport, &stop,
                    )
                    .context("serving advantages")
                });
            stop.store(true, Ordering::Relaxed);
            wake_sibling(experiment, &services::solve(experiment), transport.limits);
            served
        });
        let solve = irle_ipc::open_node("irle-simulator")
            .context("cannot join iceoryx2")
            .and_then(|node| {
                // A learner looks for `advantages` once, after its first solves: so `solve` is
                // served only once `advantages` is (or has failed), whatever the threads' order.
                irle_ipc::wait_until_served::<AdvantageRequest, AdvantageResponse>(
                    &node,
                    &services::advantages(experiment),
                    transport.limits,
                    Duration::from_secs(60),
                    || advantages.is_finished(),
                )
                .context("waiting for the advantages service")?;
                irle_simulator::ipc::serve(&node, experiment, &robots, &transport, &stop)
                    .context("serving solve")
            });
        stop.store(true, Ordering::Relaxed);
        wake_sibling(
            experiment,
            &services::advantages(experiment),
            transport.limits,
        );
        let advantages = advantages
            .join()
            .unwrap_or_else(|_| Err(anyhow::anyhow!("the advantages service panicked")));
        (solve, advantages)
    });
    solve?;
    advantages?;
    tracing::info!("stopped");
    Ok(())
}

/// Wakes the other serving thread, so that it sees the stop at once rather than at its next
/// tick; if that fails, it stops at its tick (within a second).
fn wake_sibling(experiment: &str, service: &str, limits: irle_common::services::Limits) {
    let woken = irle_ipc::open_node("irle-simulator-stop")
        .and_then(|node| irle_ipc::wake_server(&node, service, limits));
    if let Err(error) = woken {
        tracing::debug!("could not wake the other server of {experiment}: {error}");
    }
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle-simulator", run(Args::parse()))
}
