//! `irle-simulator`: serves the `solve` service for every robot of a building, or for MDP files.
//! It parses the command line and hands off to `irle_simulator::ipc::serve`.

use anyhow::{Context, Result};
use clap::Parser;
use irle_common::cli::ServiceArgs;
use irle_simulator::{Building, Mdp};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

/// Serve the RL-solver: (robot, w) -> (policy id, mu, Eval) for every robot of a building.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
    /// A building file to serve instead of the embedded default.
    #[arg(long, value_name = "FILE", conflicts_with = "mdp")]
    building: Option<PathBuf>,
    /// Serve the general MDP FILE (docs/mdp-format.md) as the robot NAME instead of a
    /// building's robots; repeatable. Any number of features up to 64.
    #[arg(long, value_name = "NAME=FILE", value_parser = parse_model)]
    mdp: Vec<(String, PathBuf)>,
}

/// NAME=FILE of --mdp.
fn parse_model(text: &str) -> Result<(String, PathBuf), String> {
    let (name, path) = text
        .split_once('=')
        .ok_or_else(|| format!("{text:?} is not NAME=FILE"))?;
    irle_common::RobotId::new(name).map_err(|e| format!("robot name {name:?}: {e}"))?;
    Ok((name.to_string(), PathBuf::from(path)))
}

fn run(cli: Cli) -> Result<()> {
    let models: Vec<(String, Mdp)> = if cli.mdp.is_empty() {
        let building = match &cli.building {
            Some(path) => Building::from_file(path)?,
            None => Building::embedded_default()?,
        };
        building
            .robots()
            .iter()
            .map(|(id, mdp)| (id.to_string(), mdp.clone()))
            .collect()
    } else {
        let mut models = Vec::new();
        for (name, path) in &cli.mdp {
            if models.iter().any(|(known, _)| known == name) {
                anyhow::bail!("--mdp names the robot {name:?} twice");
            }
            models.push((name.clone(), Mdp::from_file(path)?));
        }
        models
    };
    let robots: Vec<(String, &Mdp)> = models.iter().map(|(n, m)| (n.clone(), m)).collect();
    let _telemetry = irle_common::telemetry::init(cli.service.trace.as_deref())
        .context("cannot open the trace file")?;
    let (experiment, limits) = (&cli.service.experiment, cli.service.limits());
    // `solve` here, `advantages` beside it; when one ends (a signal, an error) both stop.
    let stop = AtomicBool::new(false);
    let (solve, advantages) = std::thread::scope(|scope| {
        let advantages = scope.spawn(|| {
            let served = irle_common::ipc::open_node("irle-simulator-advantages")
                .context("cannot join iceoryx2")
                .and_then(|node| {
                    irle_simulator::ipc::serve_advantages(&node, experiment, &robots, limits, &stop)
                        .context("serving advantages")
                });
            stop.store(true, Ordering::Relaxed);
            served
        });
        let solve = irle_common::ipc::open_node("irle-simulator")
            .context("cannot join iceoryx2")
            .and_then(|node| {
                irle_simulator::ipc::serve(&node, experiment, &robots, limits, &stop)
                    .context("serving solve")
            });
        stop.store(true, Ordering::Relaxed);
        let advantages = advantages
            .join()
            .unwrap_or_else(|_| Err(anyhow::anyhow!("the advantages service panicked")));
        (solve, advantages)
    });
    solve?;
    advantages?;
    eprintln!("irle-simulator: stopped");
    Ok(())
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle-simulator", run(Cli::parse()))
}
