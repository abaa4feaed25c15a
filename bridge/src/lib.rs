//! `irle-bridge`: carries one irle service between hosts over zenoh, so learners on one machine
//! can ask an evaluator (often a person) or a simulator on another. Learners, evaluators and
//! the simulator are unchanged: on each host they see an ordinary local iceoryx2 service.
//!
//! - [`export`], on the host that has the service: answers zenoh queries on
//!   `irle/<network>/evaluator/<name>/verdict` (or `.../simulator/solve`) by calling the local
//!   service, repeated requests from a cache;
//! - [`import`], on the host that has the learners: serves the same service locally and
//!   forwards each request as a zenoh query, many in flight, with backoff;
//! - [`session`]: the quiet zenoh session both use; [`cli`]: the typed command line, which the
//!   launcher uses to start bridges (without the `engine` feature, `cli` is all there is, so
//!   the launcher does not build zenoh).
//!
//! Messages travel as their fixed `#[repr(C)]` bytes and are validated on receipt like any other.
#![warn(missing_docs)]

pub mod cli;
#[cfg(feature = "engine")]
mod error;
#[cfg(feature = "engine")]
pub mod export;
#[cfg(feature = "engine")]
pub mod import;
#[cfg(feature = "engine")]
pub mod session;
#[cfg(feature = "engine")]
pub mod status;

#[cfg(feature = "engine")]
pub use error::Error;

/// Requests a learner keeps in flight on the importing bridge's lanes: each answer is a round
/// trip away, so a learner gets this many per round trip (a local service allows
/// `irle_ipc::MAX_IN_FLIGHT`, 4).
pub const WINDOW: usize = 64;

#[cfg(feature = "engine")]
use irle_common::wire::{SolveRequest, SolveResponse, VerdictRequest, VerdictResponse};

/// Exports (or, with `exporting` false, imports) the service `args` name until a termination
/// signal.
#[cfg(feature = "engine")]
pub fn run(args: &cli::BridgeArgs, exporting: bool) -> Result<(), Error> {
    use irle_common::services;
    let experiment = &args.service.experiment;
    let network = match &args.network {
        Some(name) => irle_common::cli::parse_experiment(name).map_err(Error::Usage)?,
        None => experiment.clone(),
    };
    let node = irle_ipc::open_node("irle-bridge")?;
    let seconds = |s: f64| std::time::Duration::from_secs_f64(s.max(0.1));
    let Some(name) = &args.evaluator else {
        let (local, key) = (services::solve(experiment), services::solve(&network));
        let peer = "the simulator";
        if exporting {
            return export::export::<SolveRequest, SolveResponse>(
                args,
                &node,
                (&local, &key),
                peer,
                false,
            );
        }
        let timeout = seconds(args.answer_timeout.unwrap_or(60.0));
        return import::import::<SolveRequest, SolveResponse>(
            args,
            &node,
            (&local, &key),
            peer,
            timeout,
        );
    };
    irle_common::cli::parse_experiment(name)
        .map_err(|m| Error::Usage(format!("--evaluator: {m}")))?;
    let (local, key) = (
        services::verdict(experiment, name),
        services::verdict(&network, name),
    );
    let peer = format!("evaluator {name:?}");
    if exporting {
        return export::export::<VerdictRequest, VerdictResponse>(
            args,
            &node,
            (&local, &key),
            &peer,
            true,
        );
    }
    let timeout = seconds(args.answer_timeout.unwrap_or(600.0));
    import::import::<VerdictRequest, VerdictResponse>(args, &node, (&local, &key), &peer, timeout)
}
