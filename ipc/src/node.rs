//! A process's node and its services: opening them (repairing what crashed processes left),
//! refusing a name a live process holds, declaring facts by holding a service, and pausing
//! until a termination signal.

use crate::error::{self, Error, try_ipc};
use crate::{Ipc, IpcNode, bus_error, descriptors, half_created, monitors, termination};
use iceoryx2::node::CleanupState;
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use iceoryx2::service::port_factory::request_response::PortFactory as RequestResponseFactory;
use irle_common::services::{self, Limits};
use std::fmt::Debug;
use std::time::{Duration, Instant};

/// Creates a node named `name` and removes the resources of dead nodes left by crashes.
pub fn open_node(name: &str) -> Result<IpcNode, Error> {
    // iceoryx2 warns on stderr that it uses its default configuration; irle means to.
    set_log_level(LogLevel::Error);
    termination::install();
    bus_error::install();
    descriptors::raise_limit();
    let node_name = try_ipc!(NodeName::new(name), "naming node {name:?}");
    // Litter of crashed processes (which the cleanup below also sweeps before it runs).
    half_created::sweep_on_start();
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(&node_config())
        .create::<Ipc>()
        .map_err(|source| {
            // SAFETY: geteuid(2) cannot fail.
            other_users_directory(iceoryx2_root(), unsafe { libc::geteuid() })
                .unwrap_or_else(|| error::transport(format!("creating node {name:?}"))(source))
        })?;
    cleanup_dead_nodes(&node);
    Ok(node)
}

/// Why a node could not be made, if it is that iceoryx2's directory is another user's (on a
/// machine shared by several users, the first one's): iceoryx2 says only `InternalError`.
/// `root` is iceoryx2's directory and `uid` this process's user (root enters any directory).
fn other_users_directory(root: std::path::PathBuf, uid: u32) -> Option<Error> {
    use std::os::unix::fs::MetadataExt;
    let owner = std::fs::metadata(&root).ok()?.uid();
    (owner != uid && uid != 0).then_some(Error::OtherUsersDirectory { root, owner, uid })
}

/// iceoryx2's directory (its `global.root-path`), where every node and service has files.
pub(crate) fn iceoryx2_root() -> std::path::PathBuf {
    std::path::PathBuf::from(Config::global_config().global.root_path().to_string())
}

/// iceoryx2's global configuration, but for the cleanups of dead nodes that a node runs when
/// it is created or dropped and when it opens a service: each reads the details of every node
/// (of the service's, on opening) before asking their monitors (see `monitors`), so n
/// processes starting, opening and ending cost n² parses. irle cleans up by
/// [`cleanup_dead_nodes`] instead: after creating the node, when opening a service fails or a
/// name is held, and in every wait that finds its server dead; a node dropped leaves the dead
/// to the next process that looks.
fn node_config() -> Config {
    let mut config = Config::global_config().clone();
    config.global.node.cleanup_dead_nodes_on_creation = false;
    config.global.node.cleanup_dead_nodes_on_destruction = false;
    config.global.service.cleanup_dead_nodes_on_open = false;
    config
}

/// Removes the resources of dead nodes (after what would make iceoryx2's cleanup hang), if
/// their monitors say any node is dead: iceoryx2's cleanup reads every node's details first.
pub(crate) fn cleanup_dead_nodes<S: Service>(node: &Node<S>) -> CleanupState {
    if !monitors::any_dead::<S>(node.config()) {
        return CleanupState {
            cleanups: 0,
            failed_cleanups: 0,
        };
    }
    half_created::sweep_empty_segments();
    node.try_cleanup_dead_nodes()
}

pub(crate) fn service_name(name: &str) -> Result<ServiceName, Error> {
    Ok(try_ipc!(ServiceName::new(name), "naming service {name:?}"))
}

/// Runs `open` (an iceoryx2 `open_or_create` of the service `name`); if that fails, removes
/// what dead processes left of the service (a process may have died while creating it) and
/// runs `open` once more.
pub(crate) fn open_repairing<S: Service, T, E: std::error::Error + Send + Sync + 'static>(
    node: &Node<S>,
    name: &str,
    pattern: MessagingPattern,
    what: &str,
    mut open: impl FnMut() -> Result<T, E>,
) -> Result<T, Error> {
    let first = match open() {
        Ok(factory) => return Ok(factory),
        Err(error) => error,
    };
    // A dead creator's unlocked but incomplete service is iceoryx2's to remove; a locked one
    // is irle's (see `half_created`); either may also have been removed by another process
    // since. Then once more, whatever was found: a second failure costs one more wait.
    cleanup_dead_nodes(node);
    half_created::repair::<S>(&service_name(name)?, pattern, |wait| pause(node, wait));
    tracing::debug!("{what} {name} failed ({first:?}); trying once more");
    open().map_err(crate::error::transport(format!("{what} {name}")))
}

pub(crate) type Factory<S, Req, Resp> = RequestResponseFactory<S, Req, (), Resp, ()>;

/// Opens (or creates) the request-response service `name`; a service created here lets a
/// client keep `window` requests in flight (an existing one must allow at least that many).
pub(crate) fn open_request_response<S: Service, Req, Resp>(
    node: &Node<S>,
    name: &str,
    limits: Limits,
    window: usize,
) -> Result<Factory<S, Req, Resp>, Error>
where
    Req: Debug + ZeroCopySend + Copy + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
{
    let service = service_name(name)?;
    open_repairing(
        node,
        name,
        MessagingPattern::RequestResponse,
        "opening request-response service",
        || {
            request_response_builder::<S, Req, Resp>(node, &service, limits, window)
                .open_or_create()
        },
    )
}

/// The request-response service `name` if it exists and can be opened; never creates it.
pub(crate) fn open_existing_request_response<S: Service, Req, Resp>(
    node: &Node<S>,
    name: &str,
    limits: Limits,
) -> Option<Factory<S, Req, Resp>>
where
    Req: Debug + ZeroCopySend + Copy + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
{
    let service = service_name(name).ok()?;
    request_response_builder::<S, Req, Resp>(node, &service, limits, crate::MAX_IN_FLIGHT)
        .open()
        .ok()
}

/// The builder of a request-response service with irle's settings, `window` requests in
/// flight per client. Each request has one response, so the response buffer stays at the
/// documented services' size: a server's shared memory grows with window times buffer.
fn request_response_builder<S: Service, Req, Resp>(
    node: &Node<S>,
    service: &ServiceName,
    limits: Limits,
    window: usize,
) -> iceoryx2::service::builder::request_response::Builder<Req, (), Resp, (), S>
where
    Req: Debug + ZeroCopySend + Copy + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
{
    node.service_builder(service)
        .request_response::<Req, Resp>()
        .max_clients(limits.max_clients)
        // One server at a time (`wait_until_free`); a slot more would cost every
        // response its channels (see MAX_IN_FLIGHT).
        .max_servers(1)
        .max_nodes(limits.max_nodes)
        .max_active_requests_per_client(window)
        .max_response_buffer_size(crate::MAX_IN_FLIGHT)
}

pub(crate) fn open_event<S: Service>(
    node: &Node<S>,
    name: &str,
    limits: Limits,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, Error> {
    let service = service_name(name)?;
    open_repairing(
        node,
        name,
        MessagingPattern::Event,
        "opening event service",
        || {
            node.service_builder(&service)
                .event()
                .max_listeners(limits.max_nodes)
                .max_notifiers(limits.max_nodes)
                .max_nodes(limits.max_nodes)
                .open_or_create()
        },
    )
}

/// How long a name held by another process is waited for before it counts as in use: the
/// children of a launcher killed a moment ago end within a second.
pub const IN_USE_GRACE: Duration = Duration::from_secs(3);

/// Returns once `held()` is false (dead nodes cleaned up first), waiting up to
/// [`IN_USE_GRACE`] and saying so; [`Error::InUse`] if `name` stays held.
pub(crate) fn wait_until_free<S: Service>(
    node: &Node<S>,
    name: &str,
    held: impl Fn() -> bool,
) -> Result<(), Error> {
    let started = Instant::now();
    // A dead holder is let go by a cleanup; a name nobody holds needs none.
    if !held() {
        return Ok(());
    }
    cleanup_dead_nodes(node);
    if !held() {
        return Ok(());
    }
    tracing::info!(
        "{name} is held by another process; waiting up to {} s for it to end (a run stopped a moment ago?)",
        IN_USE_GRACE.as_secs()
    );
    while started.elapsed() < IN_USE_GRACE {
        if !pause(node, Duration::from_millis(50)) {
            return Err(Error::Interrupted(format!("{name} to be free")));
        }
        cleanup_dead_nodes(node);
        if !held() {
            tracing::info!(
                "{name} is free after {:.1} s",
                started.elapsed().as_secs_f64()
            );
            return Ok(());
        }
    }
    Err(Error::InUse(name.to_string()))
}

/// What a process declares while it lives by holding an event service it opened; others see
/// it with [`is_declared`].
pub struct Declaration(
    #[allow(dead_code)] iceoryx2::service::port_factory::event::PortFactory<Ipc>,
);

/// Declares `name` (an event service) for as long as the returned value is kept.
pub fn declare(node: &IpcNode, name: &str, limits: Limits) -> Result<Declaration, Error> {
    Ok(Declaration(open_event(node, name, limits)?))
}

/// Whether some process declares `name` (see [`declare`]).
pub fn is_declared(name: &str) -> bool {
    let Ok(name) = service_name(name) else {
        return false;
    };
    Ipc::does_exist(&name, Config::global_config(), MessagingPattern::Event).unwrap_or(false)
}

/// Whether the request-response service `name` has any resources on this host.
pub fn request_response_exists(name: &str) -> Result<bool, Error> {
    set_log_level(LogLevel::Error);
    Ok(try_ipc!(
        Ipc::does_exist(
            &service_name(name)?,
            Config::global_config(),
            MessagingPattern::RequestResponse
        ),
        "looking up {name}"
    ))
}

/// Whether some process serves the request-response service `name` right now.
pub fn is_served<Req, Resp>(node: &IpcNode, name: &str, limits: Limits) -> Result<bool, Error>
where
    Req: Debug + ZeroCopySend + Copy + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
{
    cleanup_dead_nodes(node);
    // A service that cannot be looked up may be half-created: the open below repairs it (or
    // says why it cannot be opened).
    let exists = Ipc::does_exist(
        &service_name(name)?,
        Config::global_config(),
        MessagingPattern::RequestResponse,
    )
    .unwrap_or(true);
    if !exists {
        return Ok(false);
    }
    let factory =
        open_request_response::<Ipc, Req, Resp>(node, name, limits, crate::MAX_IN_FLIGHT)?;
    Ok(factory.dynamic_config().number_of_servers() > 0)
}

/// Waits until the request-response service `name` is served, `given_up` says so or `within`
/// has passed; whether it is served.
pub fn wait_until_served<Req, Resp>(
    node: &IpcNode,
    name: &str,
    limits: Limits,
    within: std::time::Duration,
    given_up: impl Fn() -> bool,
) -> Result<bool, Error>
where
    Req: Debug + ZeroCopySend + Copy + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
{
    let started = std::time::Instant::now();
    loop {
        if is_served::<Req, Resp>(node, name, limits)? {
            return Ok(true);
        }
        if given_up() || started.elapsed() >= within {
            return Ok(false);
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

/// Wakes the server of the request-response service `name` as a request would (for a
/// thread that stops and has a sibling server in the same process to stop too).
pub fn wake_server(node: &IpcNode, name: &str, limits: Limits) -> Result<(), Error> {
    let event = services::requests_event(name);
    let notifier = try_ipc!(
        open_event(node, &event, limits)?
            .notifier_builder()
            .create(),
        "notifying {event}"
    );
    try_ipc!(notifier.notify(), "notifying {event}");
    Ok(())
}

/// Whether SIGINT or SIGTERM has arrived (see [`termination`]).
pub(crate) fn terminating() -> bool {
    termination::requested()
}

/// Sleeps up to `duration` unless a termination signal arrives (or has arrived); false on
/// SIGINT or SIGTERM. Another signal (SIGCONT after a pause) may end the sleep early.
pub fn pause<S: Service>(node: &Node<S>, duration: Duration) -> bool {
    if terminating() {
        return false;
    }
    if duration.is_zero() {
        // `terminating` has asked iceoryx2's record too: no sleep (a system call) is needed.
        return true;
    }
    match node.wait(duration) {
        Ok(()) => true,
        Err(NodeWaitFailure::TerminationRequest) => {
            termination::remember();
            false
        }
        Err(NodeWaitFailure::Interrupt) => !terminating(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_directory_of_another_user_is_named_as_the_reason_no_node_can_be_made() {
        use std::os::unix::fs::MetadataExt;
        let dir = std::env::temp_dir();
        let owner = std::fs::metadata(&dir).unwrap().uid();
        let other = owner.wrapping_add(1).max(1);
        let error = other_users_directory(dir.clone(), other).map(|e| e.to_string());
        let text = error.unwrap_or_default();
        assert!(
            text.contains(&format!("belongs to another user (uid {owner})")),
            "{text}"
        );
        assert!(
            text.contains(&format!("root-path = \"/tmp/iceoryx2-{other}/\"")),
            "{text}"
        );
        assert!(
            text.contains(&format!("prefix = \"iox2_{other}_\"")),
            "{text}"
        );
        assert!(other_users_directory(dir.clone(), owner).is_none());
        assert!(
            other_users_directory(dir.clone(), 0).is_none(),
            "root enters any directory"
        );
        assert!(other_users_directory(dir.join("no-such-directory-here"), other).is_none());
    }
}
