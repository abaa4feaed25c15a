//! irle's transport runtime over iceoryx2: what every irle process uses to serve, ask and
//! publish, on top of iceoryx2's zero-copy services.
//!
//! iceoryx2 gives request-response and publish-subscribe over shared memory, but no wake-up
//! for request-response, no deadlines, and no repair of what a killed process leaves. This
//! crate adds them:
//!
//! - [`server`]: [`RpcServer`] and its serving loops (one answer at a time, batches made
//!   durable together, deferred answers for a bridge, a fair queue for a person);
//! - [`client`]: [`RpcClient`], which sends, polls briefly, then blocks on its own wake-up
//!   event (or futex), resends what a vanished server lost, and bounds every wait;
//! - [`progress`]: publishers and subscribers of a learner's `progress`;
//! - [`node`]: opening a process's node and its services, repairing what crashes left,
//!   refusing a name a live process holds, declaring that a person answers, [`pause`];
//! - [`settings`]: the flags every process shares and the typed settings they give;
//! - `lanes`: the services beside each service that irle's server also answers on, a few
//!   clients each, so that a response's cost does not grow with the clients;
//! - `wake_words`, `half_created`, `termination`: sleep words in `/dev/shm`, the sweeps of
//!   half-created services and orphaned node directories, and irle's SIGINT/SIGTERM/SIGHUP handler;
//! - `bus_error`: the line a process says as a full `/dev/shm` kills it (SIGBUS);
//! - `descriptors`: the open-files limit raised to the hard one, and failures that come of it
//!   named;
//! - `causes`: what irle finds to be the cause of a failure iceoryx2 names only `InternalError`;
//! - [`work`]: whether a service's servers are working (their processes' CPU time), for a client
//!   past its deadline and for a bridge that tells another host.
//!
//! The service names and message layouts it carries are `irle_common`'s
//! (`services`, `wire`); this crate knows nothing of what the messages mean.
#![warn(missing_docs)]

mod bus_error;
mod causes;
pub mod client;
mod descriptors;
mod error;
mod half_created;
mod lanes;
mod monitors;
pub mod node;
pub mod progress;
pub mod server;
pub mod settings;
mod termination;
mod wake_words;
pub mod work;

/// The marker of types iceoryx2 may share between processes (irle's messages are).
pub use iceoryx2::prelude::ZeroCopySend;

pub use client::RpcClient;
pub use error::Error;
pub use monitors::process_cpu_seconds;
pub use node::{
    Declaration, IN_USE_GRACE, declare, is_declared, is_served, open_node, pause,
    request_response_exists, wait_until_served, wake_server,
};
pub use progress::{ProgressPublisher, ProgressSubscriber};
pub use server::{RpcServer, ServeEnd};
pub use settings::{ServerSettings, ServiceArgs, Switch, Transport, WaitSettings};
pub use wake_words::{futex_wait, futex_wake};
pub use work::WorkWatch;

/// The iceoryx2 service flavour irle uses between processes.
pub type Ipc = iceoryx2::service::ipc::Service;

/// A process's iceoryx2 node: one per process, opened with [`open_node`].
pub type IpcNode = iceoryx2::node::Node<Ipc>;

/// Requests a client keeps in flight at once on a documented service (its
/// `max_active_requests_per_client`, which every process must agree on). Few on purpose: on
/// each response it sends, iceoryx2 0.10's server looks twice at this many channels of every
/// connected client (`retrieve_returned_chunks`, BENCHMARKS.md §1). A server's lanes may allow
/// more ([`ServerSettings::lane_window`]); a client keeps what the service it asks on allows.
pub const MAX_IN_FLIGHT: usize = 4;

#[cfg(test)]
mod tests;
