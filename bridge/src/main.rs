//! `irle-bridge`: carries one irle service between hosts over zenoh (see the library,
//! `irle_bridge`). It parses the command line and hands off to `irle_bridge::run`, or to its
//! benchmark (`bench`, and the `echo` peer the benchmark starts).

mod bench;

use anyhow::{Context, Result};
use clap::Parser;
use irle_bridge::Error;
use irle_bridge::cli::{Args, Mode};
use irle_common::cli::permanent;
use std::process::ExitCode;

fn run(cli: Args) -> Result<()> {
    let trace = match &cli.mode {
        Mode::Export(args) | Mode::Import(args) => args.service.trace.as_deref(),
        Mode::Bench(_) | Mode::Echo(_) => None,
    };
    let _telemetry =
        irle_common::telemetry::init("irle-bridge", trace).context("cannot open the trace file")?;
    let served = match &cli.mode {
        Mode::Export(args) => irle_bridge::run(args, true),
        Mode::Import(args) => irle_bridge::run(args, false),
        Mode::Bench(args) => return bench::run(args),
        Mode::Echo(args) => return bench::echo(args),
    };
    match served {
        Ok(()) => Ok(()),
        // A restart cannot mend a flag.
        Err(error @ Error::Usage(_)) => Err(permanent(error).into()),
        Err(error) => Err(error.into()),
    }
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle-bridge", run(Args::parse()))
}
