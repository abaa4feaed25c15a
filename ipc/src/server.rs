//! The server side of a request-response service: [`RpcServer`] with its wake-up events and
//! its serving loops, one for each way of answering (at once, in durable batches, deferred,
//! from a fair queue a person works through).

use crate::client::client_responses_event;
use crate::error::{Error, try_ipc};
use crate::node::{
    Factory, cleanup_dead_nodes, open_event, open_request_response, pause, terminating,
    wait_until_free,
};
use crate::settings::{ServerSettings, Transport};
use crate::wake_words::{self, End, WakeWords};
use crate::{Ipc, MAX_IN_FLIGHT, termination};
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use irle_common::services::{self, Limits};
use irle_common::wire::Routed;
use std::fmt::Debug;
use std::time::{Duration, Instant};

/// Opens the lanes of the service `name` (see `lanes`), `window` requests in flight per
/// client, and a server port of each; a lane that cannot be had is left out (its clients then
/// use `name` itself).
fn open_lanes<S: Service, Req, Resp>(
    node: &Node<S>,
    name: &str,
    limits: Limits,
    window: usize,
) -> Vec<ServedLane<S, Req, Resp>>
where
    Req: Debug + ZeroCopySend + Copy + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
{
    let (mut lanes, lane_limits) = (Vec::new(), crate::lanes::limits(limits));
    for index in 0..crate::lanes::count(limits) {
        let lane = crate::lanes::name(name, index);
        let opened = open_request_response::<S, Req, Resp>(node, &lane, lane_limits, window)
            .and_then(|factory| {
                let port = try_ipc!(
                    factory.server_builder().create(),
                    "creating a server of {lane}"
                );
                Ok((factory, port))
            });
        match opened {
            Ok(served) => lanes.push(served),
            Err(error) => tracing::debug!("{name}: lane {index} left out: {error}"),
        }
    }
    lanes
}

/// How often a serving loop tidies up after dead nodes and departed clients.
const TIDY_EVERY: Duration = Duration::from_secs(30);

/// How a serving loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServeEnd {
    /// SIGINT or SIGTERM.
    Signal,
    /// The tick callback asked to stop.
    Stopped,
}

/// A server port of a request-response service of irle's (no user headers).
type ServerPort<S, Req, Resp> = Server<S, Req, (), Resp, ()>;

/// A service (`name`'s or a lane's) and this server's port of it.
type ServedLane<S, Req, Resp> = (Factory<S, Req, Resp>, ServerPort<S, Req, Resp>);

/// A received request not yet answered.
type Active<S, Req, Resp> = ActiveRequest<S, Req, (), Resp, ()>;

/// The server side of a request-response service with its wake-up events.
pub struct RpcServer<
    Req: Debug + ZeroCopySend + Copy + Routed + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
    S: Service = Ipc,
> {
    name: String,
    /// The server's services and its port of each: `name`'s first, then one per served lane
    /// (see `lanes`); the services are kept so that they stay open while it lives.
    ports: Vec<ServedLane<S, Req, Resp>>,
    /// The port whose requests are taken first next time, so that no lane waits on another.
    next_port: std::cell::Cell<usize>,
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
    /// How long to poll after answering, and how often to look around when idle.
    settings: ServerSettings,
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
    pub fn create(node: &Node<S>, name: &str, transport: &Transport) -> Result<Self, Error> {
        let (limits, settings) = (transport.limits, transport.server);
        let factory = open_request_response::<S, Req, Resp>(node, name, limits, MAX_IN_FLIGHT)?;
        wait_until_free(node, name, || {
            factory.dynamic_config().number_of_servers() > 0
        })?;
        let server = try_ipc!(
            factory.server_builder().create(),
            "creating a server of {name}"
        );
        let mut ports = vec![(factory, server)];
        if settings.lanes {
            let window = settings.lane_window.unwrap_or(0).max(MAX_IN_FLIGHT);
            ports.extend(open_lanes::<S, Req, Resp>(node, name, limits, window));
        }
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
            ports,
            next_port: std::cell::Cell::new(0),
            requests,
            responses,
            client_notifiers: Default::default(),
            wake_words: Default::default(),
            says_when_asleep: std::cell::Cell::new(false),
            limits,
            settings,
        })
    }

    /// Takes one waiting request from any port, the ports taken in turn; `None` if none waits.
    fn receive(&self) -> Result<Option<Active<S, Req, Resp>>, Error> {
        let (ports, first) = (self.ports.len(), self.next_port.get());
        for offset in 0..ports {
            let index = (first + offset) % ports;
            if !self.has_clients(index) {
                continue;
            }
            let received = try_ipc!(self.ports[index].1.receive(), "receiving on {}", self.name);
            if received.is_some() {
                self.next_port.set((index + 1) % ports);
                return Ok(received);
            }
        }
        Ok(None)
    }

    /// Whether a request waits on any port.
    fn has_requests(&self) -> Result<bool, Error> {
        for (index, (_, port)) in self.ports.iter().enumerate() {
            if self.has_clients(index) && try_ipc!(port.has_requests(), "polling {}", self.name) {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Whether port `index` has clients (a port without any is not looked at: every look at
    /// a port goes over all its client slots).
    fn has_clients(&self, index: usize) -> bool {
        self.ports[index].0.dynamic_config().number_of_clients() > 0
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

    /// Sends `response` to the client that asked `active` and adds its wake-up token to `wake`;
    /// a client that vanished after asking is logged, no reason to stop serving the others.
    fn reply(&self, active: Active<S, Req, Resp>, response: Resp, wake: &mut Vec<u64>) {
        let token = active.payload().reply_to();
        if let Err(error) = active.send_copy(response) {
            tracing::warn!("could not answer a request on {}: {error:?}", self.name);
        }
        if !wake.contains(&token) {
            wake.push(token);
        }
    }

    /// Every [`TIDY_EVERY`] since `last`: removes what dead nodes left and forgets the wake
    /// words of clients that have left. Hygiene only (clients clean up when they wait), so rare
    /// that an idle server costs nothing.
    fn tidy(&self, node: &Node<S>, last: &mut Instant) {
        if last.elapsed() >= TIDY_EVERY {
            *last = Instant::now();
            cleanup_dead_nodes(node);
            self.forget_departed();
        }
    }

    /// Forgets the wake words of clients that have left.
    fn forget_departed(&self) {
        self.wake_words
            .borrow_mut()
            .retain(|_, words| words.as_ref().is_none_or(WakeWords::exists));
    }

    /// Attaches the requests event to `waitset`, so that a request announced wakes it.
    fn attach_requests<'w>(
        &'w self,
        waitset: &'w WaitSet<S>,
    ) -> Result<iceoryx2::waitset::WaitSetGuard<'w, 'w, S>, Error> {
        Ok(try_ipc!(
            waitset.attach_notification(&self.requests),
            "attaching {}/requests",
            self.name
        ))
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
        while let Some(active) = self.receive()? {
            received.push(active);
        }
        if received.is_empty() {
            return Ok(0);
        }
        let requests: Vec<&Req> = received.iter().map(|a| a.payload()).collect();
        let responses = handle(&requests);
        if responses.len() != received.len() {
            return Err(Error::Contract {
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
            self.reply(active, response, &mut wake);
        }
        self.wake(node, &wake)?;
        Ok(answered)
    }

    /// Answers requests with `handle` until a signal arrives or `tick` (called at least every
    /// idle tick) returns false; each response is sent as soon as it is ready.
    pub fn serve(
        &self,
        node: &Node<S>,
        mut handle: impl FnMut(&Req) -> Resp,
        tick: impl FnMut() -> bool,
    ) -> Result<ServeEnd, Error> {
        self.serve_loop(node, || self.answer_each(node, &mut handle), tick)
    }

    /// Answers requests until a signal arrives or `tick` (called at least every idle tick)
    /// returns false: every request waiting at a wake-up is handed to `handle` together, and
    /// its responses (one per request, in order) are sent only once it returns, so a handler
    /// can make a whole batch of answers durable with one write before any of them is sent.
    pub fn serve_batches(
        &self,
        node: &Node<S>,
        mut handle: impl FnMut(&[&Req]) -> Vec<Resp>,
        tick: impl FnMut() -> bool,
    ) -> Result<ServeEnd, Error> {
        self.serve_loop(node, || self.answer_waiting(node, &mut handle), tick)
    }

    /// The serving loop: `answer` takes what is waiting (returning how many it answered),
    /// then the loop polls briefly, ticks, and blocks until the next request.
    fn serve_loop(
        &self,
        node: &Node<S>,
        mut answer: impl FnMut() -> Result<usize, Error>,
        mut tick: impl FnMut() -> bool,
    ) -> Result<ServeEnd, Error> {
        let tick_every = self.settings.idle_tick;
        let waitset = try_ipc!(WaitSetBuilder::new().create::<S>(), "creating a waitset");
        let _requests_guard = self.attach_requests(&waitset)?;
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
                self.tidy(node, &mut last_cleanup);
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
        let spin_until = Instant::now() + self.settings.spin;
        while Instant::now() < spin_until {
            if self.has_requests()? {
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
        while let Some(active) = self.receive()? {
            let response = handle(active.payload());
            self.reply(active, response, &mut wake);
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
    /// Serves requests whose answers come later (a bridge to another host), many in flight,
    /// until a signal arrives or `tick` (called at least every idle tick) returns false:
    /// `begin` starts work on each request as it arrives; `progress` is polled for every
    /// pending one and returns its response once there is one.
    pub fn serve_deferred<T>(
        &self,
        node: &Node<S>,
        mut begin: impl FnMut(&Req) -> T,
        mut progress: impl FnMut(&mut T) -> Option<Resp>,
        mut tick: impl FnMut() -> bool,
    ) -> Result<ServeEnd, Error> {
        let tick_every = self.settings.idle_tick;
        let waitset = try_ipc!(WaitSetBuilder::new().create::<S>(), "creating a waitset");
        let _requests_guard = self.attach_requests(&waitset)?;
        let mut pending: Vec<(Active<S, Req, Resp>, T)> = Vec::new();
        let mut last_cleanup = Instant::now();
        let mut idle_polls = 0usize;
        while tick() {
            while let Some(active) = self.receive()? {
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
                self.reply(active, response, &mut wake);
            }
            if !wake.is_empty() {
                self.wake(node, &wake)?;
            }
            self.tidy(node, &mut last_cleanup);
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
        Ok(ServeEnd::Stopped)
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
    ) -> Result<ServeEnd, Error> {
        let tick_every = self.settings.idle_tick;
        let waitset = try_ipc!(WaitSetBuilder::new().create::<S>(), "creating a waitset");
        let _requests_guard = self.attach_requests(&waitset)?;
        let mut queue: Vec<(Active<S, Req, Resp>, Instant)> = Vec::new();
        let mut last_cleanup = Instant::now();
        loop {
            while let Some(active) = self.receive()? {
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
                let mut wake = Vec::new();
                self.reply(active, response, &mut wake);
                self.wake(node, &wake)?;
                continue;
            }
            self.tidy(node, &mut last_cleanup);
            if !self.await_requests(&waitset, tick_every)? {
                return Ok(ServeEnd::Signal);
            }
        }
    }

    /// Receives what has arrived into `queue` and returns a copy of every waiting request
    /// with how long it has waited; a failure to receive is logged and leaves the queue as is.
    fn backlog(&self, queue: &mut Vec<(Active<S, Req, Resp>, Instant)>) -> Vec<(Req, Duration)> {
        loop {
            match self.receive() {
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
