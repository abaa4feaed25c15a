//! `irle-bridge`: carries one irle service between hosts over zenoh, so learners on one machine
//! can ask an evaluator (often a person) or a simulator on another. Learners, evaluators and
//! the simulator are unchanged: on each host they see an ordinary local iceoryx2 service.
//!
//! - [`export`], on the host that has the service: answers zenoh queries on
//!   `irle/<network>/evaluator/<name>/verdict` (or `.../simulator/solve` and
//!   `.../simulator/advantages`, each on a thread of its own) by calling the local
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
use irle_common::services;
#[cfg(feature = "engine")]
use irle_common::wire::{
    self, AdvantageRequest, AdvantageResponse, SolveRequest, SolveResponse, VerdictRequest,
    VerdictResponse,
};
#[cfg(feature = "engine")]
use std::sync::atomic::{AtomicBool, Ordering};

/// Exports (or, with `exporting` false, imports) the service `args` names until a termination
/// signal: an evaluator's `verdict`, or the simulator's `solve` and `advantages` (the pages of
/// advantage features that certify a vertex-free learner's stop exactly).
#[cfg(feature = "engine")]
pub fn run(args: &cli::BridgeArgs, exporting: bool) -> Result<(), Error> {
    let experiment = &args.service.experiment;
    let network = match &args.network {
        Some(name) => irle_common::cli::parse_experiment(name).map_err(Error::Usage)?,
        None => experiment.clone(),
    };
    if let Some(name) = &args.evaluator {
        irle_common::cli::parse_experiment(name)
            .map_err(|m| Error::Usage(format!("--evaluator: {m}")))?;
    }
    // A person may take minutes over there; a simulator's solve takes seconds at most.
    let timeout = if args.evaluator.is_some() {
        600.0
    } else {
        60.0
    };
    let how = Carry {
        exporting,
        person: args.evaluator.is_some(),
        timeout: seconds(args.answer_timeout.unwrap_or(timeout)),
        stop: &AtomicBool::new(false),
        session: &session::open_session(args)?,
        unserved: &export::awaited,
    };
    let Some(name) = &args.evaluator else {
        return carry_simulator(args, how, (experiment, &network));
    };
    let (local, key) = (
        services::verdict(experiment, name),
        services::verdict(&network, name),
    );
    let (node, peer) = (
        irle_ipc::open_node("irle-bridge")?,
        format!("evaluator {name:?}"),
    );
    how.carry::<VerdictRequest, VerdictResponse>(args, &node, (&local, &key), &peer)
}

/// `s` seconds, at least 0.1.
#[cfg(feature = "engine")]
fn seconds(s: f64) -> std::time::Duration {
    std::time::Duration::from_secs_f64(s.max(0.1))
}

/// A response type a bridge carries for requests of type `Req`.
#[cfg(feature = "engine")]
trait Carried<Req>:
    wire::Message + export::NotServed<Req> + std::fmt::Debug + irle_ipc::ZeroCopySend + 'static
{
}

#[cfg(feature = "engine")]
impl<Req, T> Carried<Req> for T where
    T: wire::Message + export::NotServed<Req> + std::fmt::Debug + irle_ipc::ZeroCopySend + 'static
{
}

/// How a bridge carries a service.
#[cfg(feature = "engine")]
#[derive(Clone, Copy)]
struct Carry<'a> {
    /// Export (else import).
    exporting: bool,
    /// An evaluator's service, whose person has no deadline from an exporting bridge either.
    person: bool,
    /// How long an importing bridge waits for one answer before asking again.
    timeout: std::time::Duration,
    /// Set to stop carrying.
    stop: &'a AtomicBool,
    /// The zenoh session, one per bridge (a second could not listen on the same endpoint).
    session: &'a zenoh::Session,
    /// (export) Whether the local service, with no server, is known not to be served here.
    unserved: &'a (dyn Fn(&irle_ipc::IpcNode) -> bool + Sync),
}

#[cfg(feature = "engine")]
impl Carry<'_> {
    /// Carries the service `local` here as `key` on the network (`peer` in messages) until a
    /// termination signal or `stop`.
    fn carry<Req, Resp>(
        self,
        args: &cli::BridgeArgs,
        node: &irle_ipc::IpcNode,
        names: (&str, &str),
        peer: &str,
    ) -> Result<(), Error>
    where
        Req: wire::Message + wire::Routed + std::fmt::Debug + irle_ipc::ZeroCopySend + 'static,
        Resp: Carried<Req>,
    {
        let at = (args, self.session);
        let answering = export::Answering {
            person: self.person,
            stop: self.stop,
            unserved: self.unserved,
        };
        match self.exporting {
            true => export::export::<Req, Resp>(at, node, names, peer, answering),
            false => import::import::<Req, Resp>(at, node, names, peer, (self.timeout, self.stop)),
        }
    }

    /// [`Carry::carry`] with a node of its own called `node`; then stops the other services.
    fn carry_on_node<Req, Resp>(
        self,
        args: &cli::BridgeArgs,
        node: &str,
        (local, key): (String, String),
        peer: &str,
    ) -> Result<(), Error>
    where
        Req: wire::Message + wire::Routed + std::fmt::Debug + irle_ipc::ZeroCopySend + 'static,
        Resp: Carried<Req>,
    {
        let served = irle_ipc::open_node(node)
            .map_err(Error::from)
            .and_then(|node| self.carry::<Req, Resp>(args, &node, (&local, &key), peer));
        self.stop.store(true, Ordering::Relaxed);
        served
    }
}

/// Waits until this host's `advantages` service `name` is served or `given_up` says so, for a
/// minute at most (creating a server takes milliseconds).
#[cfg(feature = "engine")]
fn until_served(args: &cli::BridgeArgs, name: &str, given_up: impl Fn() -> bool) {
    let limits = args.service.transport().limits;
    let minute = std::time::Duration::from_secs(60);
    let waited = irle_ipc::open_node("irle-bridge-start").and_then(|node| {
        irle_ipc::wait_until_served::<AdvantageRequest, AdvantageResponse>(
            &node, name, limits, minute, given_up,
        )
    });
    if let Err(error) = waited {
        tracing::warn!("cannot see whether {name} is served: {error}");
    }
}

/// Carries the simulator's `solve` and `advantages` services between `experiment` here and
/// `network`, each on a thread with a node of its own; when one ends (a signal, an error) the
/// other stops too, and the first error is returned.
#[cfg(feature = "engine")]
fn carry_simulator(
    args: &cli::BridgeArgs,
    how: Carry,
    (experiment, network): (&str, &str),
) -> Result<(), Error> {
    let solve = (services::solve(experiment), services::solve(network));
    let pages = (
        services::advantages(experiment),
        services::advantages(network),
    );
    let local_pages = pages.0.clone();
    // A simulator here that serves `solve` without `advantages` serves no advantages: its
    // learners on the other host are told so and certify on samples (`irle-simulator` serves
    // `advantages` first, so while it starts, `solve` is not served either).
    let (limits, local_solve) = (args.service.transport().limits, solve.0.clone());
    let solve_here = |node: &irle_ipc::IpcNode| {
        irle_ipc::is_served::<SolveRequest, SolveResponse>(node, &local_solve, limits)
            .unwrap_or(false)
    };
    let paged_how = Carry {
        unserved: &solve_here,
        ..how
    };
    std::thread::scope(|scope| {
        let paged = scope.spawn(|| {
            let peer = "the simulator's advantages service";
            paged_how.carry_on_node::<AdvantageRequest, AdvantageResponse>(
                args,
                "irle-bridge-advantages",
                pages,
                peer,
            )
        });
        // A learner looks for `advantages` once, at its first certificate, after solves: so an
        // importing bridge serves it before it serves `solve`, whatever the threads' order.
        if !how.exporting {
            until_served(args, &local_pages, || paged.is_finished());
        }
        let solved = how.carry_on_node::<SolveRequest, SolveResponse>(
            args,
            "irle-bridge",
            solve,
            "the simulator",
        );
        let paged = paged
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        solved.and(paged)
    })
}
