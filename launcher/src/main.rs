//! `irle`: the user-facing launcher. It parses the command line, hands off to
//! `irle_launcher::commands::run` with standard output, and turns its result into an exit
//! code (2 for flags it does not offer, as for any bad command line or learner settings that
//! cannot run, and for a --resume with nothing to resume or of another setup).

use clap::Parser;
use irle_common::cli::permanent;
use irle_launcher::Error;
use irle_launcher::cli::Args;
use std::process::ExitCode;

fn main() -> ExitCode {
    let result = irle_launcher::commands::run(Args::parse(), &mut std::io::stdout().lock());
    let result = result.map_err(|error| match error {
        Error::Usage(_)
        | Error::NothingToResume { .. }
        | Error::ResumeMismatch { .. }
        | Error::Learn(irle_learner::Error::Unsupported(_)) => anyhow::Error::new(permanent(error)),
        other => anyhow::Error::new(other),
    });
    irle_common::cli::exit_code("irle", result)
}
