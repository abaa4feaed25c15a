//! Request-response and publish-subscribe over iceoryx2, shared by every irle process.
//!
//! Request-response has no wake-up of its own, so each service comes with event services (see
//! [`crate::services`]): clients notify `<name>/requests` after sending; each client listens on
//! its own `<name>/responses/<token>`, its token travelling in every request (`Routed`), and the
//! server notifies only the clients whose requests it answered. Both sides block (a `WaitSet`,
//! epoll, for the server), so an idle process uses no CPU; every wait is bounded and says what
//! it is waiting for. Generic over the iceoryx2 service flavour: `ipc::Service` between
//! processes ([`Ipc`], the default), `local::Service` in this module's tests.

use crate::Error;
use crate::services::{self, Limits};
use crate::wire::Routed;
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
/// The marker of types iceoryx2 may share between processes (irle's messages are).
pub use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use iceoryx2::service::port_factory::request_response::PortFactory as RequestResponseFactory;
use std::fmt::Debug;
use std::time::{Duration, Instant};

mod half_created;
mod termination;
mod wake_words;

/// The environment variable that, set to `off`, gives clients no wake words (on by default).
pub use wake_words::SWITCH as WAKE_WORDS_SWITCH;

use wake_words::{End, WakeWords};

/// The iceoryx2 service flavour irle uses between processes.
pub type Ipc = ipc::Service;

/// A process's iceoryx2 node: one per process, opened with [`open_node`].
pub type IpcNode = Node<Ipc>;

// Failures of the transport are `Error`s: `Transport`, `Timeout`, `Interrupted`, `InUse`.

fn transport(operation: impl Into<String>) -> impl FnOnce(&dyn Debug) -> Error {
    let operation = operation.into();
    move |detail| Error::Transport {
        operation,
        detail: format!("{detail:?}"),
    }
}

macro_rules! try_ipc {
    ($expr:expr, $($what:tt)+) => {
        $expr.map_err(|e| transport(format!($($what)+))(&e))?
    };
}

/// How long to wait for a peer, how often to say so, and how long to poll before blocking.
#[derive(Debug, Clone, Copy)]
pub struct WaitSettings {
    /// Give up after this long.
    pub timeout: Duration,
    /// Print a "still waiting" line this often.
    pub report_every: Duration,
    /// After sending (or answering), poll this long, yielding the CPU, before blocking; an
    /// idle process blocks, so it uses no CPU. Default 50 µs, or `IRLE_CLIENT_SPIN_US`.
    pub spin: Duration,
    /// Block at most this long at a time before looking again (for a lost server, a signal,
    /// the deadline); no wake-up is lost, so this is not what bounds an answer's latency.
    pub slice: Duration,
}

impl Default for WaitSettings {
    fn default() -> Self {
        Self {
            timeout: Duration::from_secs(600),
            report_every: Duration::from_secs(5),
            spin: duration_from_env(
                "IRLE_CLIENT_SPIN_US",
                Duration::from_micros,
                Duration::from_micros(50),
            ),
            slice: Duration::from_millis(200),
        }
    }
}

/// A duration from the environment variable `name`, a whole number read by `unit` (e.g.
/// `Duration::from_millis`); `default` when it is unset or not a number.
pub fn duration_from_env(name: &str, unit: fn(u64) -> Duration, default: Duration) -> Duration {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .map_or(default, unit)
}

/// Creates a node named `name` and removes the resources of dead nodes left by crashes.
pub fn open_node(name: &str) -> Result<IpcNode, Error> {
    // iceoryx2 warns on stderr that it uses its default configuration; irle means to.
    set_log_level(LogLevel::Error);
    termination::install();
    let node_name = try_ipc!(NodeName::new(name), "naming node {name:?}");
    // Creating a node cleans up dead ones, which an empty segment would make hang.
    half_created::sweep_empty_segments();
    let node = try_ipc!(
        NodeBuilder::new().name(&node_name).create::<Ipc>(),
        "creating node {name:?}"
    );
    cleanup_dead_nodes(&node);
    Ok(node)
}

/// Removes the resources of dead nodes (after what would make iceoryx2's cleanup hang).
fn cleanup_dead_nodes<S: Service>(node: &Node<S>) -> iceoryx2::node::CleanupState {
    half_created::sweep_empty_segments();
    node.try_cleanup_dead_nodes()
}

fn service_name(name: &str) -> Result<ServiceName, Error> {
    Ok(try_ipc!(ServiceName::new(name), "naming service {name:?}"))
}

/// Runs `open` (an iceoryx2 `open_or_create` of the service `name`); if that fails, removes
/// what dead processes left of the service (a process may have died while creating it) and
/// runs `open` once more.
fn open_repairing<S: Service, T, E: Debug>(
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
    open().map_err(|e| transport(format!("{what} {name}"))(&e))
}

type Factory<S, Req, Resp> = RequestResponseFactory<S, Req, (), Resp, ()>;

fn open_request_response<S: Service, Req, Resp>(
    node: &Node<S>,
    name: &str,
    limits: Limits,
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
            node.service_builder(&service)
                .request_response::<Req, Resp>()
                .max_clients(limits.max_clients)
                // One server at a time (`wait_until_free`); a slot more would cost every
                // response its channels (see MAX_IN_FLIGHT).
                .max_servers(1)
                .max_nodes(limits.max_nodes)
                .max_active_requests_per_client(MAX_IN_FLIGHT)
                .max_response_buffer_size(MAX_IN_FLIGHT)
                .open_or_create()
        },
    )
}

fn open_event<S: Service>(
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
fn wait_until_free<S: Service>(
    node: &Node<S>,
    name: &str,
    held: impl Fn() -> bool,
) -> Result<(), Error> {
    let started = Instant::now();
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
    let factory = open_request_response::<Ipc, Req, Resp>(node, name, limits)?;
    Ok(factory.dynamic_config().number_of_servers() > 0)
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

/// How a serving loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServeEnd {
    /// SIGINT or SIGTERM.
    Signal,
    /// The tick callback asked to stop.
    Stopped,
}

/// A received request not yet answered.
type Active<S, Req, Resp> = ActiveRequest<S, Req, (), Resp, ()>;

/// The server side of a request-response service with its wake-up events.
pub struct RpcServer<
    Req: Debug + ZeroCopySend + Copy + Routed + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
    S: Service = Ipc,
> {
    name: String,
    server: Server<S, Req, (), Resp, ()>,
    requests: Listener<S>,
    /// The shared `<name>/responses`, for clients without a token.
    responses: Notifier<S>,
    /// Each client's own `<name>/responses/<token>`, opened on first use.
    client_notifiers: std::cell::RefCell<std::collections::HashMap<u64, Notifier<S>>>,
    /// Each client's wake words (`None`: it has none, so it is always notified).
    wake_words: std::cell::RefCell<std::collections::HashMap<u64, Option<WakeWords>>>,
    /// Whether the serving loop says in the wake words when it sleeps (only `serve` and
    /// `serve_batches` do; the other loops leave "asleep", so clients always notify).
    says_when_asleep: std::cell::Cell<bool>,
    limits: Limits,
    /// How long to poll for the next request after answering, before blocking.
    spin: Duration,
    /// Kept so the services stay open while the server lives.
    _factory: Factory<S, Req, Resp>,
}

impl<
    Req: Debug + ZeroCopySend + Copy + Routed + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
    S: Service,
> Drop for RpcServer<Req, Resp, S>
{
    fn drop(&mut self) {
        // Clients wait on their wake-up events again (and notify) once this server is gone.
        for words in self.wake_words.borrow().values().flatten() {
            words.declare_waker(false);
            words.set(End::Server, true);
        }
    }
}

impl<
    Req: Debug + ZeroCopySend + Copy + Routed + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
    S: Service,
> RpcServer<Req, Resp, S>
where
    Listener<S>: SynchronousMultiplexing,
{
    /// Opens (or creates) the service `name` and its events, and becomes a server of it.
    pub fn create(node: &Node<S>, name: &str, limits: Limits) -> Result<Self, Error> {
        let factory = open_request_response::<S, Req, Resp>(node, name, limits)?;
        wait_until_free(node, name, || {
            factory.dynamic_config().number_of_servers() > 0
        })?;
        let server = try_ipc!(
            factory.server_builder().create(),
            "creating a server of {name}"
        );
        let requests = try_ipc!(
            open_event(node, &services::requests_event(name), limits)?
                .listener_builder()
                .create(),
            "listening on {name}/requests"
        );
        let responses = try_ipc!(
            open_event(node, &services::responses_event(name), limits)?
                .notifier_builder()
                .create(),
            "notifying {name}/responses"
        );
        // A server that died may have left "awake" and its pid in its clients' words: say
        // "asleep" and "nobody wakes you by futex". They are not kept: each client is taken
        // up at its first answer, which also notifies its event (it may be waiting there).
        for (_, words) in wake_words::open_all(name) {
            words.declare_waker(false);
            words.set(End::Server, true);
        }
        Ok(Self {
            name: name.to_string(),
            server,
            requests,
            responses,
            client_notifiers: Default::default(),
            wake_words: Default::default(),
            says_when_asleep: std::cell::Cell::new(false),
            limits,
            spin: duration_from_env(
                "IRLE_SERVER_SPIN_US",
                Duration::from_micros,
                Duration::from_micros(100),
            ),
            _factory: factory,
        })
    }

    /// Wakes the clients that sent the answered requests and sleep: each on its own event, so
    /// the others sleep on; a client that is awake (its wake word says so) sees its answer
    /// without a notification.
    fn wake(&self, node: &Node<S>, tokens: &[u64]) -> Result<(), Error> {
        let mut notifiers = self.client_notifiers.borrow_mut();
        for token in tokens {
            if *token == 0 {
                try_ipc!(self.responses.notify(), "notifying {}/responses", self.name);
                continue;
            }
            if !self.needs_event(*token) {
                continue;
            }
            if !notifiers.contains_key(token) {
                let name = client_responses_event(&self.name, *token);
                let notifier = try_ipc!(
                    open_event(node, &name, self.limits)?
                        .notifier_builder()
                        .create(),
                    "notifying {name}"
                );
                notifiers.insert(*token, notifier);
            }
            if let Some(notifier) = notifiers.get(token)
                && notifier.notify().is_err()
            {
                // The client is gone; forget its notifier and words.
                notifiers.remove(token);
                self.wake_words.borrow_mut().remove(token);
            }
        }
        Ok(())
    }

    /// Wakes the client with wake-up token `token` through its wake words if it sleeps, and
    /// says whether its wake-up event must be notified too: when it has no words, or when it
    /// is seen for the first time (it may be waiting on the event, not yet knowing that this
    /// server wakes by futex).
    fn needs_event(&self, token: u64) -> bool {
        let mut known = self.wake_words.borrow_mut();
        let first = !known.contains_key(&token);
        let words = known.entry(token).or_insert_with(|| {
            let words = WakeWords::open(&self.name, token);
            if let Some(words) = &words {
                words.declare_waker(true);
                if self.says_when_asleep.get() {
                    words.set(End::Server, false);
                }
            }
            words
        });
        match words {
            Some(words) => words.wake(End::Client) && first,
            None => true,
        }
    }

    /// Tells every known client whether the server sleeps (before its last look at the queue
    /// when it is about to block, or once it is awake again).
    fn say_asleep(&self, asleep: bool) {
        for words in self.wake_words.borrow().values().flatten() {
            words.set(End::Server, asleep);
        }
    }

    /// Forgets the wake words of clients that have left.
    fn forget_departed(&self) {
        self.wake_words
            .borrow_mut()
            .retain(|_, words| words.as_ref().is_none_or(WakeWords::exists));
    }

    /// Blocks until a request is announced or `tick_every` passes; false on SIGINT/SIGTERM.
    fn await_requests(&self, waitset: &WaitSet<S>, tick_every: Duration) -> Result<bool, Error> {
        let outcome = try_ipc!(
            waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, tick_every),
            "waiting on {}",
            self.name
        );
        match outcome {
            iceoryx2::waitset::WaitSetRunResult::TerminationRequest => {
                termination::remember();
                return Ok(false);
            }
            // Any signal cuts the wait short (SIGCONT after Ctrl-Z too): only SIGINT/SIGTERM stop.
            iceoryx2::waitset::WaitSetRunResult::Interrupt if terminating() => return Ok(false),
            _ => {}
        }
        try_ipc!(
            self.requests.try_wait(|_| {}),
            "draining {}/requests",
            self.name
        );
        Ok(true)
    }

    /// Takes every request waiting now, answers them with one call of `handle`, sends the
    /// responses and wakes their clients; returns how many were answered.
    fn answer_waiting(
        &self,
        node: &Node<S>,
        handle: &mut impl FnMut(&[&Req]) -> Vec<Resp>,
    ) -> Result<usize, Error> {
        let mut received: Vec<Active<S, Req, Resp>> = Vec::new();
        while let Some(active) = try_ipc!(self.server.receive(), "receiving on {}", self.name) {
            received.push(active);
        }
        if received.is_empty() {
            return Ok(0);
        }
        let requests: Vec<&Req> = received.iter().map(|a| a.payload()).collect();
        let responses = handle(&requests);
        if responses.len() != received.len() {
            return Err(Error::Transport {
                operation: format!("answering on {}", self.name),
                detail: format!(
                    "{} responses for {} requests",
                    responses.len(),
                    received.len()
                ),
            });
        }
        let (answered, mut wake) = (received.len(), Vec::new());
        for (active, response) in received.into_iter().zip(responses) {
            let token = active.payload().reply_to();
            if !wake.contains(&token) {
                wake.push(token);
            }
            // A client that vanished after asking is no reason to stop serving the others.
            if let Err(error) = active.send_copy(response) {
                tracing::warn!("could not answer a request on {}: {error:?}", self.name);
            }
        }
        self.wake(node, &wake)?;
        Ok(answered)
    }

    /// The same server, polling `spin` for the next request after answering before it blocks.
    pub fn with_spin(mut self, spin: Duration) -> Self {
        self.spin = spin;
        self
    }

    /// Answers requests with `handle` until a signal arrives or `tick` (called at least every
    /// `tick_every`) returns false; each response is sent as soon as it is ready.
    pub fn serve(
        &self,
        node: &Node<S>,
        mut handle: impl FnMut(&Req) -> Resp,
        tick_every: Duration,
        tick: impl FnMut() -> bool,
    ) -> Result<ServeEnd, Error> {
        self.serve_loop(
            node,
            || self.answer_each(node, &mut handle),
            tick_every,
            tick,
        )
    }

    /// Answers requests until a signal arrives or `tick` (called at least every `tick_every`)
    /// returns false: every request waiting at a wake-up is handed to `handle` together, and
    /// its responses (one per request, in order) are sent only once it returns, so a handler
    /// can make a whole batch of answers durable with one write before any of them is sent.
    pub fn serve_batches(
        &self,
        node: &Node<S>,
        mut handle: impl FnMut(&[&Req]) -> Vec<Resp>,
        tick_every: Duration,
        tick: impl FnMut() -> bool,
    ) -> Result<ServeEnd, Error> {
        self.serve_loop(
            node,
            || self.answer_waiting(node, &mut handle),
            tick_every,
            tick,
        )
    }

    /// The serving loop: `answer` takes what is waiting (returning how many it answered),
    /// then the loop polls briefly, ticks, and blocks until the next request.
    fn serve_loop(
        &self,
        node: &Node<S>,
        mut answer: impl FnMut() -> Result<usize, Error>,
        tick_every: Duration,
        mut tick: impl FnMut() -> bool,
    ) -> Result<ServeEnd, Error> {
        let waitset = try_ipc!(WaitSetBuilder::new().create::<S>(), "creating a waitset");
        let _requests_guard = try_ipc!(
            waitset.attach_notification(&self.requests),
            "attaching {}/requests",
            self.name
        );
        let mut last_tick = Instant::now();
        let mut last_cleanup = Instant::now();
        self.says_when_asleep.set(true);
        let end = loop {
            // Another thread of this process may have met SIGINT/SIGTERM and woken this one.
            if terminating() {
                break Ok(ServeEnd::Signal);
            }
            match answer() {
                Ok(0) => {}
                // Busy clients ask again at once: poll briefly before blocking.
                Ok(_) => match self.poll_for_requests() {
                    Ok(true) => continue,
                    Ok(false) => {}
                    Err(error) => break Err(error),
                },
                Err(error) => break Err(error),
            }
            if last_tick.elapsed() >= tick_every {
                last_tick = Instant::now();
                // Hygiene only (clients clean up when they wait): rarely, so idle costs nothing.
                if last_cleanup.elapsed() >= Duration::from_secs(30) {
                    last_cleanup = Instant::now();
                    cleanup_dead_nodes(node);
                    self.forget_departed();
                }
                if !tick() {
                    break Ok(ServeEnd::Stopped);
                }
            }
            match self.sleep_until_requests(&waitset, tick_every, &mut answer) {
                Ok(true) => {}
                Ok(false) => break Ok(ServeEnd::Signal),
                Err(error) => break Err(error),
            }
        };
        // Nobody polls any more: clients notify again.
        self.says_when_asleep.set(false);
        self.say_asleep(true);
        end
    }

    /// Polls for `spin`, yielding the CPU; whether a request came.
    fn poll_for_requests(&self) -> Result<bool, Error> {
        let spin_until = Instant::now() + self.spin;
        while Instant::now() < spin_until {
            if try_ipc!(self.server.has_requests(), "polling {}", self.name) {
                return Ok(true);
            }
            std::thread::yield_now();
        }
        Ok(false)
    }

    /// Blocks until a request is announced or `tick_every` passes, having said "asleep"
    /// before a last `answer` of what waits, so that a client that sends from then on
    /// notifies (see `wake_words`); false on SIGINT/SIGTERM.
    fn sleep_until_requests(
        &self,
        waitset: &WaitSet<S>,
        tick_every: Duration,
        answer: &mut impl FnMut() -> Result<usize, Error>,
    ) -> Result<bool, Error> {
        self.say_asleep(true);
        // The last look takes what came, as any other look does (a mere peek at the queue
        // may miss a request on a connection the server has not taken up yet).
        let awake = match answer() {
            Ok(0) => self.await_requests(waitset, tick_every),
            Ok(_) => Ok(true),
            Err(error) => Err(error),
        };
        self.say_asleep(false);
        awake
    }

    /// Answers each request waiting now as it is taken, sending its response at once; wakes
    /// the clients answered; returns how many were answered.
    fn answer_each(
        &self,
        node: &Node<S>,
        handle: &mut impl FnMut(&Req) -> Resp,
    ) -> Result<usize, Error> {
        let (mut answered, mut wake) = (0usize, Vec::new());
        while let Some(active) = try_ipc!(self.server.receive(), "receiving on {}", self.name) {
            let response = handle(active.payload());
            let token = active.payload().reply_to();
            if !wake.contains(&token) {
                wake.push(token);
            }
            // A client that vanished after asking is no reason to stop serving the others.
            if let Err(error) = active.send_copy(response) {
                tracing::warn!("could not answer a request on {}: {error:?}", self.name);
            }
            answered += 1;
        }
        if answered > 0 {
            self.wake(node, &wake)?;
        }
        Ok(answered)
    }
}

impl<
    Req: Debug + ZeroCopySend + Copy + Routed + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
    S: Service,
> RpcServer<Req, Resp, S>
where
    Listener<S>: SynchronousMultiplexing,
{
    /// Serves requests whose answers come later (a bridge to another host), many in flight:
    /// `begin` starts work on each request as it arrives; `progress` is polled for every
    /// pending one and returns its response once there is one.
    pub fn serve_deferred<T>(
        &self,
        node: &Node<S>,
        mut begin: impl FnMut(&Req) -> T,
        mut progress: impl FnMut(&mut T) -> Option<Resp>,
        tick_every: Duration,
    ) -> Result<ServeEnd, Error> {
        let waitset = try_ipc!(WaitSetBuilder::new().create::<S>(), "creating a waitset");
        let _requests_guard = try_ipc!(
            waitset.attach_notification(&self.requests),
            "attaching {}/requests",
            self.name
        );
        let mut pending: Vec<(Active<S, Req, Resp>, T)> = Vec::new();
        let mut last_cleanup = Instant::now();
        let mut idle_polls = 0usize;
        loop {
            while let Some(active) = try_ipc!(self.server.receive(), "receiving on {}", self.name) {
                let work = begin(active.payload());
                pending.push((active, work));
            }
            let mut wake = Vec::new();
            let mut index = 0;
            while index < pending.len() {
                let Some(response) = progress(&mut pending[index].1) else {
                    index += 1;
                    continue;
                };
                let (active, _) = pending.swap_remove(index);
                let token = active.payload().reply_to();
                if let Err(error) = active.send_copy(response) {
                    tracing::warn!("could not answer a request on {}: {error:?}", self.name);
                }
                if !wake.contains(&token) {
                    wake.push(token);
                }
            }
            if !wake.is_empty() {
                self.wake(node, &wake)?;
            }
            if last_cleanup.elapsed() >= Duration::from_secs(30) {
                last_cleanup = Instant::now();
                cleanup_dead_nodes(node);
            }
            if !pending.is_empty() {
                // Answers arrive from elsewhere: poll, yielding at first, then asleep for longer
                // the longer nothing comes (a person may take minutes), watching for signals.
                idle_polls = if wake.is_empty() { idle_polls + 1 } else { 0 };
                let nap = match idle_polls {
                    0..=300 => Duration::ZERO,
                    301..=3000 => Duration::from_micros(50),
                    _ => Duration::from_millis(1),
                };
                if nap.is_zero() {
                    std::thread::yield_now();
                    if idle_polls.is_multiple_of(64) && !pause(node, Duration::ZERO) {
                        return Ok(ServeEnd::Signal);
                    }
                } else if !pause(node, nap) {
                    return Ok(ServeEnd::Signal);
                }
                continue;
            }
            idle_polls = 0;
            if !self.await_requests(&waitset, tick_every)? {
                return Ok(ServeEnd::Signal);
            }
        }
    }

    /// Answers one request at a time from a queue of every pending request, the next chosen
    /// by `pick` (an index into the waiting requests), for a slow `handle` (a person) that
    /// should see what waits. `handle` gets the request and a function that receives what has
    /// arrived since and returns every request still waiting, with how long each has waited;
    /// `None` stops serving, leaving the request unanswered (its client asks again elsewhere).
    pub fn serve_queued(
        &self,
        node: &Node<S>,
        mut pick: impl FnMut(&[&Req]) -> usize,
        mut handle: impl FnMut(&Req, &mut dyn FnMut() -> Vec<(Req, Duration)>) -> Option<Resp>,
        tick_every: Duration,
    ) -> Result<ServeEnd, Error> {
        let waitset = try_ipc!(WaitSetBuilder::new().create::<S>(), "creating a waitset");
        let _requests_guard = try_ipc!(
            waitset.attach_notification(&self.requests),
            "attaching {}/requests",
            self.name
        );
        let mut queue: Vec<(Active<S, Req, Resp>, Instant)> = Vec::new();
        let mut last_cleanup = Instant::now();
        loop {
            while let Some(active) = try_ipc!(self.server.receive(), "receiving on {}", self.name) {
                queue.push((active, Instant::now()));
            }
            if !queue.is_empty() {
                let waiting: Vec<&Req> = queue.iter().map(|(a, _)| a.payload()).collect();
                let index = pick(&waiting).min(queue.len() - 1);
                let (active, _) = queue.remove(index);
                let mut backlog = || self.backlog(&mut queue);
                let Some(response) = handle(active.payload(), &mut backlog) else {
                    return Ok(ServeEnd::Stopped);
                };
                let token = active.payload().reply_to();
                if let Err(error) = active.send_copy(response) {
                    tracing::warn!("could not answer a request on {}: {error:?}", self.name);
                }
                self.wake(node, &[token])?;
                continue;
            }
            if last_cleanup.elapsed() >= Duration::from_secs(30) {
                last_cleanup = Instant::now();
                cleanup_dead_nodes(node);
            }
            if !self.await_requests(&waitset, tick_every)? {
                return Ok(ServeEnd::Signal);
            }
        }
    }

    /// Receives what has arrived into `queue` and returns a copy of every waiting request
    /// with how long it has waited; a failure to receive is logged and leaves the queue as is.
    fn backlog(&self, queue: &mut Vec<(Active<S, Req, Resp>, Instant)>) -> Vec<(Req, Duration)> {
        loop {
            match self.server.receive() {
                Ok(Some(active)) => queue.push((active, Instant::now())),
                Ok(None) => break,
                Err(error) => {
                    tracing::warn!("receiving on {}: {error:?}", self.name);
                    break;
                }
            }
        }
        queue
            .iter()
            .map(|(active, since)| (*active.payload(), since.elapsed()))
            .collect()
    }
}

/// The client side of a request-response service with its wake-up events.
pub struct RpcClient<
    Req: Debug + ZeroCopySend + Copy + Routed + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
    S: Service = Ipc,
> {
    name: String,
    /// Who answers, in words, for messages ("evaluator w1").
    peer: String,
    /// Who waits, in words, at the start of messages ("irle-learner crawler-w1").
    label: String,
    factory: Factory<S, Req, Resp>,
    client: Client<S, Req, (), Resp, ()>,
    requests: Notifier<S>,
    /// This client's own wake-up event, `<name>/responses/<token>`.
    responses: Listener<S>,
    /// Carried in every request so the server wakes only this client.
    token: u64,
    /// Whether this client and its server sleep (`None`: no shared memory for them, so each
    /// side always notifies the other).
    words: Option<WakeWords>,
    /// Kept so this client's wake-up event service stays open.
    _responses_service: iceoryx2::service::port_factory::event::PortFactory<S>,
    /// The service whose existence says a person answers (then no timeout while the server
    /// lives), if this client honours one.
    person: Option<String>,
}

impl<
    Req: Debug + ZeroCopySend + Copy + Routed + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
    S: Service,
> RpcClient<Req, Resp, S>
where
    Listener<S>: SynchronousMultiplexing,
{
    /// Opens (or creates) the service `name`; `peer` names the server in messages.
    pub fn create(node: &Node<S>, name: &str, peer: &str, limits: Limits) -> Result<Self, Error> {
        let factory = open_request_response::<S, Req, Resp>(node, name, limits)?;
        let client = try_ipc!(
            factory.client_builder().create(),
            "creating a client of {name}"
        );
        let requests = try_ipc!(
            open_event(node, &services::requests_event(name), limits)?
                .notifier_builder()
                .create(),
            "notifying {name}/requests"
        );
        let token = new_token();
        let responses_name = client_responses_event(name, token);
        let responses_service = open_event(node, &responses_name, limits)?;
        let responses = try_ipc!(
            responses_service.listener_builder().create(),
            "listening on {responses_name}"
        );
        Ok(Self {
            name: name.to_string(),
            peer: peer.to_string(),
            label: "client".to_string(),
            factory,
            client,
            requests,
            responses,
            token,
            words: WakeWords::create(name, token),
            _responses_service: responses_service,
            person: None,
        })
    }

    /// The same client, waiting for an answer as long as its server lives (no timeout) while
    /// the server declares that a person answers ([`services::person_answers`]).
    pub fn patient_with_people(mut self) -> Self {
        self.person = Some(services::person_answers(&self.name));
        self
    }

    /// Whether the server declares that a person answers, so there is no deadline.
    fn person_answers(&self) -> bool {
        self.person.as_deref().is_some_and(is_declared)
    }

    /// The same client, its log lines naming it `label` (e.g. the learner "crawler-w1").
    pub fn with_label(mut self, label: &str) -> Self {
        self.label = label.to_string();
        self
    }

    /// Sends `request` and waits for its response; see [`RpcClient::call_many`].
    pub fn call(
        &self,
        node: &Node<S>,
        request: Req,
        settings: &WaitSettings,
    ) -> Result<Resp, Error> {
        let mut responses = self.call_many(node, &[request], settings)?;
        responses.pop().ok_or_else(|| Error::Transport {
            operation: format!("calling {}", self.name),
            detail: "no response".into(),
        })
    }

    /// Sends every request (up to [`MAX_IN_FLIGHT`] at once), notifies the server once per wave,
    /// and returns the responses in request order. Waits for a server first if there is none;
    /// requests lost with a server that went away are sent again when one is back. After
    /// sending it polls for a short spin (`settings.spin`), then blocks on the wake-up event.
    pub fn call_many(
        &self,
        node: &Node<S>,
        requests: &[Req],
        settings: &WaitSettings,
    ) -> Result<Vec<Resp>, Error> {
        let mut clock = WaitClock::new(settings);
        let mut responses: Vec<Option<Resp>> = vec![None; requests.len()];
        while responses.iter().any(Option::is_none) {
            self.wait_for_server(node, &mut clock)?;
            let mut pending = Vec::new();
            for (index, request) in requests
                .iter()
                .enumerate()
                .filter(|(i, _)| responses[*i].is_none())
                .take(MAX_IN_FLIGHT)
            {
                let mut request = *request;
                request.set_reply_to(self.token);
                pending.push((
                    index,
                    try_ipc!(self.client.send_copy(request), "sending on {}", self.name),
                ));
            }
            // A server that polls sees the requests without a notification (see `wake_words`).
            if self.words.as_ref().is_none_or(|w| w.asleep(End::Server)) {
                try_ipc!(self.requests.notify(), "notifying {}/requests", self.name);
            }
            self.collect(node, &pending, &mut responses, &mut clock)?;
        }
        Ok(responses.into_iter().flatten().collect())
    }

    /// Returns once the service has a server, waiting (bounded) if it has none.
    fn wait_for_server(&self, node: &Node<S>, clock: &mut WaitClock) -> Result<(), Error> {
        if self.factory.dynamic_config().number_of_servers() > 0 {
            return Ok(());
        }
        let _span =
            tracing::info_span!("waiting_for_server", service = self.name.as_str()).entered();
        tracing::info!(
            "{}: waiting for {} to appear ({})",
            self.label,
            self.peer,
            self.name
        );
        while self.factory.dynamic_config().number_of_servers() == 0 {
            cleanup_dead_nodes(node);
            self.wait(node, &format!("{} to appear", self.peer), clock)?;
        }
        // A server that is back is a sign of life: the wait for it is not charged to the answer.
        clock.progress = Instant::now();
        Ok(())
    }

    /// Takes the answers to a wave of `pending` requests into `responses`, until every one is
    /// answered or their server went away (the unanswered ones are then sent again).
    fn collect(
        &self,
        node: &Node<S>,
        pending: &[(usize, PendingResponse<S, Req, Resp>)],
        responses: &mut [Option<Resp>],
        clock: &mut WaitClock,
    ) -> Result<(), Error> {
        let spin_until = Instant::now() + clock.settings.spin;
        let answered = |responses: &[Option<Resp>]| {
            pending.iter().all(|(index, _)| responses[*index].is_some())
        };
        loop {
            for (index, response) in pending {
                if responses[*index].is_none()
                    && let Some(answer) = try_ipc!(response.receive(), "receiving on {}", self.name)
                {
                    responses[*index] = Some(*answer.payload());
                    // An answer is progress: the deadline counts from the last one.
                    clock.progress = Instant::now();
                }
            }
            if answered(responses) {
                return Ok(());
            }
            if self.lost_any(node, pending, responses, clock)? {
                tracing::warn!(
                    "{}: {} went away before answering; asking again when it is back",
                    self.label,
                    self.peer
                );
                return Ok(());
            }
            if answered(responses) {
                return Ok(());
            }
            if Instant::now() < spin_until {
                std::thread::yield_now();
            } else {
                self.sleep_until_answered(node, pending, clock)?;
            }
        }
    }

    /// Blocks for a bounded slice (see [`RpcClient::wait`]) unless an answer has come, having
    /// said "asleep" before the last look, so that the server notifies (see `wake_words`).
    fn sleep_until_answered(
        &self,
        node: &Node<S>,
        pending: &[(usize, PendingResponse<S, Req, Resp>)],
        clock: &mut WaitClock,
    ) -> Result<(), Error> {
        if let Some(words) = &self.words {
            words.set(End::Client, true);
        }
        let waited = if pending.iter().any(|(_, response)| response.has_response()) {
            Ok(())
        } else {
            let futex = self.words.as_ref().filter(|words| words.has_waker());
            let slice = clock.settings.slice;
            self.wait_on(
                node,
                &format!("an answer from {}", self.peer),
                clock,
                futex,
                slice,
            )
        };
        if let Some(words) = &self.words {
            words.set(End::Client, false);
        }
        waited
    }

    /// Whether a pending request was lost with its server. A request is lost only if its
    /// server is gone and no answer came before; an answered request also reads as
    /// disconnected once the server is done with it, so its answer is taken here.
    fn lost_any(
        &self,
        node: &Node<S>,
        pending: &[(usize, PendingResponse<S, Req, Resp>)],
        responses: &mut [Option<Resp>],
        clock: &mut WaitClock,
    ) -> Result<bool, Error> {
        if clock.checked.elapsed() >= Duration::from_secs(1) {
            // Dead servers are only noticed once someone cleans up after them.
            clock.checked = Instant::now();
            cleanup_dead_nodes(node);
        }
        let mut lost = false;
        for (index, response) in pending {
            if responses[*index].is_none() && !response.is_connected() {
                match try_ipc!(response.receive(), "receiving on {}", self.name) {
                    Some(answer) => responses[*index] = Some(*answer.payload()),
                    None => lost = true,
                }
            }
        }
        Ok(lost || self.factory.dynamic_config().number_of_servers() == 0)
    }

    /// Blocks on the wake-up event for a bounded slice, saying what it waits for now and then;
    /// an error once the call's time is up or a termination signal came.
    fn wait(&self, node: &Node<S>, what: &str, clock: &mut WaitClock) -> Result<(), Error> {
        // Nothing announces a server that appears: look often, whatever the slice.
        let slice = clock.settings.slice.min(Duration::from_millis(200));
        self.wait_on(node, what, clock, None, slice)
    }

    /// [`RpcClient::wait`] for at most `slice`, blocking on the futex of `futex` (words whose
    /// server wakes them so) instead of the wake-up event when given.
    fn wait_on(
        &self,
        node: &Node<S>,
        what: &str,
        clock: &mut WaitClock,
        futex: Option<&WakeWords>,
        slice: Duration,
    ) -> Result<(), Error> {
        let (since, total) = (clock.progress.elapsed(), clock.started.elapsed());
        let served = self.factory.dynamic_config().number_of_servers() > 0;
        let over = since > clock.settings.timeout;
        let report = clock.reported.elapsed() >= clock.settings.report_every;
        // No deadline on a person: while the server lives and says a person answers, wait.
        let person = (over || report) && served && self.person_answers();
        if over && !person {
            return Err(Error::Timeout {
                what: format!("{what} ({})", self.name),
                waited: since,
                total,
            });
        }
        if report {
            clock.reported = Instant::now();
            if person {
                tracing::info!(
                    "{}: a person is answering at {}; waiting as long as it runs ({:.0} s so far)",
                    self.label,
                    self.peer,
                    since.as_secs_f64()
                );
            } else {
                tracing::info!(
                    "{}: still waiting for {what} after {:.0} s ({})",
                    self.label,
                    since.as_secs_f64(),
                    self.name
                );
            }
        }
        if let Some(words) = futex {
            // Returns when woken, at once if already woken, on a signal, or after the slice.
            words.sleep(End::Client, slice);
        } else {
            self.await_event(slice)?;
        }
        if !pause(node, Duration::ZERO) {
            return Err(Error::Interrupted(what.to_string()));
        }
        Ok(())
    }

    /// Blocks on this client's wake-up event for at most `slice`.
    fn await_event(&self, slice: Duration) -> Result<(), Error> {
        match self.responses.timed_wait(|_| {}, slice) {
            // A signal cut the wait short (SIGCONT after Ctrl-Z too): only SIGINT/SIGTERM stop.
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(error) => {
                return Err(transport(format!("waiting on {}/responses", self.name))(
                    &error,
                ));
            }
        }
        Ok(())
    }
}

/// A sent request whose response has not been taken yet.
type PendingResponse<S, Req, Resp> =
    iceoryx2::pending_response::PendingResponse<S, Req, (), Resp, ()>;

/// The clocks of one call: since it started, since its last answer or sign of life, since it
/// last said it waits, since it last looked for dead servers.
struct WaitClock<'s> {
    settings: &'s WaitSettings,
    started: Instant,
    /// The last answer or sign of life; the timeout counts from here.
    progress: Instant,
    reported: Instant,
    checked: Instant,
}

impl<'s> WaitClock<'s> {
    fn new(settings: &'s WaitSettings) -> Self {
        let now = Instant::now();
        Self {
            settings,
            started: now,
            progress: now,
            reported: now,
            checked: now,
        }
    }
}

/// The event service on which the server wakes the client with wake-up token `token`.
pub fn client_responses_event(service: &str, token: u64) -> String {
    format!("{}/{token:016x}", services::responses_event(service))
}

/// A wake-up token unique to this client port on this host.
fn new_token() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(1);
    ((std::process::id() as u64) << 24) | NEXT.fetch_add(1, Ordering::Relaxed)
}

/// Requests a client keeps in flight at once (the services' `max_active_requests_per_client`).
/// Few on purpose: on each response it sends, iceoryx2 0.10's server looks twice at this many
/// channels of every connected client (`retrieve_returned_chunks`). At 64 learners, 8 in
/// flight cost the evaluator 16-21 µs of CPU per verdict and 4 cost 11-13 µs (BENCHMARKS §1).
pub const MAX_IN_FLIGHT: usize = 4;

/// The publishing side of a learner's `progress` service.
pub struct ProgressPublisher<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<Ipc, T, ()>,
    factory: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
}

fn open_publish_subscribe<T: Debug + ZeroCopySend + Copy + 'static>(
    node: &IpcNode,
    name: &str,
    limits: Limits,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>, Error> {
    let service = service_name(name)?;
    open_repairing(
        node,
        name,
        MessagingPattern::PublishSubscribe,
        "opening publish-subscribe service",
        || {
            node.service_builder(&service)
                .publish_subscribe::<T>()
                .max_publishers(2)
                .max_subscribers(limits.max_clients)
                .max_nodes(limits.max_nodes)
                .history_size(1)
                .subscriber_max_buffer_size(16)
                .open_or_create()
        },
    )
}

impl<T: Debug + ZeroCopySend + Copy + 'static> ProgressPublisher<T> {
    /// Opens (or creates) the service `name` and becomes its publisher.
    pub fn create(node: &IpcNode, name: &str, limits: Limits) -> Result<Self, Error> {
        let factory = open_publish_subscribe::<T>(node, name, limits)?;
        wait_until_free(node, name, || {
            factory.dynamic_config().number_of_publishers() > 0
        })?;
        let publisher = try_ipc!(
            factory.publisher_builder().create(),
            "creating a publisher of {name}"
        );
        Ok(Self { publisher, factory })
    }

    /// Publishes one message to every subscriber.
    pub fn publish(&self, message: T) -> Result<(), Error> {
        try_ipc!(self.publisher.send_copy(message), "publishing");
        Ok(())
    }

    /// How many subscribers are connected.
    pub fn subscribers(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }
}

/// The subscribing side of a `progress` service.
pub struct ProgressSubscriber<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<Ipc, T, ()>,
    _factory: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> ProgressSubscriber<T> {
    /// Opens (or creates) the service `name` and subscribes to it.
    pub fn create(node: &IpcNode, name: &str, limits: Limits) -> Result<Self, Error> {
        let factory = open_publish_subscribe::<T>(node, name, limits)?;
        let subscriber = try_ipc!(
            factory.subscriber_builder().create(),
            "subscribing to {name}"
        );
        Ok(Self {
            subscriber,
            _factory: factory,
        })
    }

    /// Subscribes to `name` once no publisher is left on it (waiting up to [`IN_USE_GRACE`]),
    /// so nothing a process of an earlier run says while it ends is taken for this run's.
    pub fn create_fresh(node: &IpcNode, name: &str, limits: Limits) -> Result<Self, Error> {
        let factory = open_publish_subscribe::<T>(node, name, limits)?;
        wait_until_free(node, name, || {
            factory.dynamic_config().number_of_publishers() > 0
        })?;
        Self::create(node, name, limits)
    }

    /// The next message, if one is waiting.
    pub fn receive(&self) -> Result<Option<T>, Error> {
        Ok(try_ipc!(self.subscriber.receive(), "receiving progress")
            .map(|sample| *sample.payload()))
    }
}

/// Whether SIGINT or SIGTERM has arrived (see [`termination`]).
fn terminating() -> bool {
    termination::requested()
}

/// Sleeps up to `duration` unless a termination signal arrives (or has arrived); false on
/// SIGINT or SIGTERM. Another signal (SIGCONT after a pause) may end the sleep early.
pub fn pause<S: Service>(node: &Node<S>, duration: Duration) -> bool {
    if terminating() {
        return false;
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
    //! `RpcServer` and `RpcClient` on iceoryx2's in-process `local::Service`: the same code as
    //! between processes, with threads instead of processes.
    use super::*;
    use crate::wire::{SolveRequest, SolveResponse};
    use crate::{FeatureExpectations, Weights};
    use std::sync::atomic::{AtomicBool, Ordering};

    type Local = iceoryx2::service::local::Service;

    fn local_node(name: &str) -> Node<Local> {
        NodeBuilder::new()
            .name(&NodeName::new(name).unwrap())
            .create::<Local>()
            .unwrap()
    }

    fn request(id: u64) -> SolveRequest {
        let weights = Weights::new(vec![id as f64, 1.0]).unwrap();
        SolveRequest::new(id, "learner", "walker", &weights).unwrap()
    }

    /// Answers with the request's first weight as Eval, until `stop` is set.
    fn serve_until(name: &str, stop: &AtomicBool, served: &AtomicBool) {
        let node = local_node("server");
        let server =
            RpcServer::<SolveRequest, SolveResponse, Local>::create(&node, name, Limits::default())
                .unwrap();
        served.store(true, Ordering::SeqCst);
        let mu = FeatureExpectations::new(vec![0.0, 0.0]).unwrap();
        server
            .serve(
                &node,
                |r| SolveResponse::ok(r.request_id, &[0], &mu, r.weights[0], 1, false),
                Duration::from_millis(5),
                || !stop.load(Ordering::SeqCst),
            )
            .unwrap();
    }

    fn quick() -> WaitSettings {
        WaitSettings {
            timeout: Duration::from_secs(60),
            ..WaitSettings::default()
        }
    }

    #[test]
    fn every_request_gets_its_own_answer_in_request_order() {
        let (stop, served) = (AtomicBool::new(false), AtomicBool::new(false));
        std::thread::scope(|scope| {
            scope.spawn(|| serve_until("test/rpc/order", &stop, &served));
            let node = local_node("client");
            let client = RpcClient::<SolveRequest, SolveResponse, Local>::create(
                &node,
                "test/rpc/order",
                "the test server",
                Limits::default(),
            )
            .unwrap();
            let requests: Vec<SolveRequest> = (1..=40).map(request).collect();
            let answers = client.call_many(&node, &requests, &quick());
            stop.store(true, Ordering::SeqCst);
            let answers = answers.unwrap();
            let ids: Vec<u64> = answers.iter().map(|a| a.request_id).collect();
            assert_eq!(ids, (1..=40).collect::<Vec<u64>>());
            assert!(answers.iter().all(|a| a.eval == a.request_id as f64));
            assert!(served.load(Ordering::SeqCst));
        });
    }

    #[test]
    fn a_second_server_of_a_served_name_is_refused() {
        let (stop, served) = (AtomicBool::new(false), AtomicBool::new(false));
        std::thread::scope(|scope| {
            scope.spawn(|| serve_until("test/rpc/twice", &stop, &served));
            let node = local_node("second");
            // The first server is up once the client's call is answered.
            let client = RpcClient::<SolveRequest, SolveResponse, Local>::create(
                &node,
                "test/rpc/twice",
                "the test server",
                Limits::default(),
            )
            .unwrap();
            let answered = client.call(&node, request(1), &quick());
            let second = RpcServer::<SolveRequest, SolveResponse, Local>::create(
                &node,
                "test/rpc/twice",
                Limits::default(),
            );
            stop.store(true, Ordering::SeqCst);
            assert_eq!(answered.unwrap().request_id, 1);
            assert!(matches!(second, Err(Error::InUse(_))), "{:?}", second.err());
        });
    }

    #[test]
    fn a_call_without_a_server_ends_with_a_timeout_that_names_the_service() {
        let node = local_node("alone");
        let client = RpcClient::<SolveRequest, SolveResponse, Local>::create(
            &node,
            "test/rpc/nobody",
            "nobody",
            Limits::default(),
        )
        .unwrap();
        let settings = WaitSettings {
            timeout: Duration::from_millis(50),
            ..WaitSettings::default()
        };
        match client.call(&node, request(1), &settings) {
            Err(Error::Timeout { what, .. }) => {
                assert!(
                    what.contains("nobody") && what.contains("test/rpc/nobody"),
                    "{what}"
                )
            }
            other => panic!("expected a timeout, got {other:?}"),
        }
    }
}
