//! `irle-simulator`: serves the `solve` service for every robot of a building.
//! It parses the command line and hands off to `irle_simulator::ipc::serve`.

use anyhow::{Context, Result};
use clap::Parser;
use irle_common::cli::ServiceArgs;
use irle_simulator::Building;
use std::path::PathBuf;
use std::process::ExitCode;

/// Serve the RL-solver: (robot, w) -> (policy id, mu, Eval) for every robot of a building.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
    /// A building file to serve instead of the embedded default.
    #[arg(long, value_name = "FILE")]
    building: Option<PathBuf>,
}

fn run(cli: Cli) -> Result<()> {
    let building = match &cli.building {
        Some(path) => Building::from_file(path)?,
        None => Building::embedded_default()?,
    };
    let _telemetry = irle_common::telemetry::init(cli.service.trace.as_deref())
        .context("cannot open the trace file")?;
    let node = irle_common::ipc::open_node("irle-simulator").context("cannot join iceoryx2")?;
    irle_simulator::ipc::serve(
        &node,
        &cli.service.experiment,
        &building,
        cli.service.limits(),
    )
    .context("serving solve")?;
    eprintln!("irle-simulator: stopped");
    Ok(())
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle-simulator", run(Cli::parse()))
}
