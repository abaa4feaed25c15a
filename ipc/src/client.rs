//! The client side of a request-response service: [`RpcClient`], which sends a wave of
//! requests, polls briefly for the answers, then blocks on its own wake-up event (or on the
//! futex of its sleep words), asks again what a vanished server lost, and bounds every wait.

use crate::error::{Error, try_ipc};
use crate::lanes;
use crate::node::{
    Factory, cleanup_dead_nodes, is_declared, open_event, open_existing_request_response,
    open_request_response, pause,
};
use crate::settings::{Transport, WaitSettings};
use crate::wake_words::{End, WakeWords};
use crate::{Ipc, MAX_IN_FLIGHT, monitors, termination, work};
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use irle_common::services::{self, Limits};
use irle_common::wire::Routed;
use std::cell::{Cell, RefCell};
use std::fmt::Debug;
use std::time::{Duration, Instant};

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
    /// The service `name` itself, whose server is asked when this client's lane is not served.
    main: Factory<S, Req, Resp>,
    /// Where this client asks now: its lane (see `lanes`) when that is served, else `name`.
    port: RefCell<Port<S, Req, Resp>>,
    /// The lane this client takes when it is served.
    lane: String,
    /// When this client, asking on `name`, last looked whether its lane is served.
    lane_looked: Cell<Instant>,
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
    /// How every call waits.
    settings: WaitSettings,
    /// The limits the services are opened with.
    limits: Limits,
    /// What recent answers took, for deciding whether to poll for the next one.
    answer_time: AnswerTime,
}

impl<
    Req: Debug + ZeroCopySend + Copy + Routed + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
    S: Service,
> RpcClient<Req, Resp, S>
where
    Listener<S>: SynchronousMultiplexing,
{
    /// Opens (or creates) the service `name`; `peer` names the server in messages, and the
    /// transport's wait settings say how every call of this client waits.
    pub fn create(
        node: &Node<S>,
        name: &str,
        peer: &str,
        transport: &Transport,
    ) -> Result<Self, Error> {
        let (limits, settings) = (transport.limits, transport.wait);
        let main = open_request_response::<S, Req, Resp>(node, name, limits, MAX_IN_FLIGHT)?;
        let requests = try_ipc!(
            open_event(node, &services::requests_event(name), limits)?
                .notifier_builder()
                .create(),
            "notifying {name}/requests"
        );
        let token = new_token();
        let lane = lanes::name(name, lanes::of_token(token, lanes::count(limits)));
        let port = match Port::open_lane(node, &lane, limits) {
            Some(port) => port,
            None => Port::create(&main, name)?,
        };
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
            main,
            port: RefCell::new(port),
            lane,
            lane_looked: Cell::new(Instant::now()),
            limits,
            answer_time: AnswerTime::default(),
            requests,
            responses,
            token,
            words: if settings.wake_words {
                WakeWords::create(name, token)
            } else {
                None
            },
            settings,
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

    /// Whether a server declares that it works elsewhere: a bridge for the servers it stands
    /// for on another host, or a judge waiting on work outside its processes (counted only
    /// while a server serves: a killed server's word may linger).
    fn works_elsewhere(&self) -> bool {
        self.servers() > 0 && is_declared(&services::works_elsewhere(&self.name))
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
    pub fn call(&self, node: &Node<S>, request: Req) -> Result<Resp, Error> {
        let mut responses = self.call_many(node, &[request])?;
        responses.pop().ok_or_else(|| Error::Contract {
            operation: format!("calling {}", self.name),
            detail: "no response".into(),
        })
    }

    /// Sends every request and returns the responses in request order; see
    /// [`RpcClient::call_each`].
    pub fn call_many(&self, node: &Node<S>, requests: &[Req]) -> Result<Vec<Resp>, Error> {
        let mut responses: Vec<Option<Resp>> = vec![None; requests.len()];
        self.call_each(node, requests, |index, response| {
            responses[index] = Some(*response)
        })?;
        Ok(responses.into_iter().flatten().collect())
    }

    /// Sends every request (as many at once as the service allows: [`MAX_IN_FLIGHT`], or more
    /// on a bridge's lane), notifies the server once per wave, and gives each response to
    /// `each` with its request's index as soon as it comes (a bridge passes it on at once).
    /// Waits for a server first if there is none; requests lost with a server that went away
    /// are sent again when one is back. After sending it polls for a short spin
    /// (`settings.spin`), then blocks on the wake-up event.
    pub fn call_each(
        &self,
        node: &Node<S>,
        requests: &[Req],
        mut each: impl FnMut(usize, &Resp),
    ) -> Result<(), Error> {
        let mut clock = WaitClock::new(&self.settings);
        let mut responses: Vec<Option<Resp>> = vec![None; requests.len()];
        while responses.iter().any(Option::is_none) {
            self.wait_for_server(node, &mut clock)?;
            let port = self.port.borrow();
            let mut pending = Vec::with_capacity(requests.len().min(port.window));
            for (index, request) in requests
                .iter()
                .enumerate()
                .filter(|(i, _)| responses[*i].is_none())
                .take(port.window)
            {
                let mut request = *request;
                request.set_reply_to(self.token);
                pending.push((
                    index,
                    try_ipc!(port.client.send_copy(request), "sending on {}", port.name),
                ));
            }
            // A server that polls sees the requests without a notification (see `wake_words`).
            if self.words.as_ref().is_none_or(|w| w.asleep(End::Server)) {
                try_ipc!(self.requests.notify(), "notifying {}/requests", self.name);
            }
            drop(port);
            let mut answers = Answers {
                responses: &mut responses,
                each: &mut each,
            };
            self.collect(node, &pending, &mut answers, &mut clock)?;
        }
        Ok(())
    }

    /// How long to poll for an answer before blocking: `limit`, unless recent answers took
    /// many times longer. Then the server has many requests before this one (many learners),
    /// and a poller would only take the CPU from it; else polling is the cheaper wait, since
    /// a wake-up onto an idle core costs tens of microseconds on a virtual machine
    /// (BENCHMARKS.md §1).
    fn spin(&self, limit: Duration) -> Duration {
        if self.answer_time.typical() > limit * SPIN_WORTH {
            Duration::ZERO
        } else {
            limit
        }
    }

    /// The service this client asks on now (its lane's or `name`).
    #[cfg(test)]
    pub(crate) fn asking_on(&self) -> String {
        self.port.borrow().name.clone()
    }

    /// Whether the service has a server now (a dead one left registered counts, until the
    /// next call finds it dead).
    pub fn has_server(&self) -> bool {
        self.servers() > 0 || self.main.dynamic_config().number_of_servers() > 0
    }

    /// How many servers the service this client asks on has now.
    fn servers(&self) -> usize {
        self.port
            .borrow()
            .factory
            .dynamic_config()
            .number_of_servers()
    }

    /// Whether a server of the service this client asks on belongs to a dead node.
    fn a_server_died(&self, node: &Node<S>) -> bool {
        let mut died = false;
        self.port
            .borrow()
            .factory
            .dynamic_config()
            .list_servers(|server| {
                died = monitors::is_node_dead::<S>(node.config(), &server.node_id);
                match died {
                    true => CallbackProgression::Stop,
                    false => CallbackProgression::Continue,
                }
            });
        died
    }

    /// Whether a server of the service this client asks on is paused (its process stopped).
    fn a_server_is_paused(&self) -> bool {
        let mut paused = false;
        self.port
            .borrow()
            .factory
            .dynamic_config()
            .list_servers(|server| {
                paused = monitors::is_node_paused::<S>(&server.node_id);
                match paused {
                    true => CallbackProgression::Stop,
                    false => CallbackProgression::Continue,
                }
            });
        paused
    }

    /// Moves this client to where it should ask (between calls): to its lane when that is
    /// served (looked at now and then while asking on `name`), else to `name` while that is
    /// served; stays put when neither is. Whether it asks where a server is now.
    fn settle(&self, node: &Node<S>) -> Result<bool, Error> {
        let (on_lane, served) = {
            let port = self.port.borrow();
            (port.name == self.lane, port.served())
        };
        let look = !on_lane && self.lane_looked.get().elapsed() >= Duration::from_secs(1);
        if served && !look {
            return Ok(true);
        }
        self.lane_looked.set(Instant::now());
        if !on_lane && let Some(lane) = Port::open_lane(node, &self.lane, self.limits) {
            tracing::debug!("{}: asking on {} from now on", self.label, self.lane);
            *self.port.borrow_mut() = lane;
        } else if on_lane && !served && self.main.dynamic_config().number_of_servers() > 0 {
            tracing::debug!(
                "{}: {} is not served; asking on {}",
                self.label,
                self.lane,
                self.name
            );
            *self.port.borrow_mut() = Port::create(&self.main, &self.name)?;
        }
        Ok(self.servers() > 0)
    }

    /// Returns once the service has a server, waiting (bounded) if it has none.
    fn wait_for_server(&self, node: &Node<S>, clock: &mut WaitClock) -> Result<(), Error> {
        if self.settle(node)? {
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
        loop {
            // A dead server left registered would read as served; once a second, since a
            // look at every node costs each waiting client the number of nodes.
            if clock.look_for_the_dead() {
                cleanup_dead_nodes(node);
            }
            self.wait(node, &|| format!("{} to appear", self.peer), clock)?;
            if self.settle(node)? {
                break;
            }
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
        answers: &mut Answers<'_, Resp>,
        clock: &mut WaitClock,
    ) -> Result<(), Error> {
        let sent = Instant::now();
        let spin_until = sent + self.spin(clock.settings.spin);
        let answered = |responses: &[Option<Resp>]| {
            pending.iter().all(|(index, _)| responses[*index].is_some())
        };
        // Whether this call has blocked and come back unanswered: only then can its server be
        // gone (a server that is there answers; one that went away leaves its clients asleep
        // until their slice ends), so only then is it looked for.
        let mut slept = false;
        loop {
            for (index, response) in pending {
                if answers.responses[*index].is_none()
                    && let Some(answer) = try_ipc!(response.receive(), "receiving on {}", self.name)
                {
                    answers.take(*index, answer.payload());
                    // An answer is progress: the deadline counts from the last one.
                    clock.progress = Instant::now();
                }
            }
            if answered(answers.responses) {
                self.answer_time.record(sent.elapsed(), clock.settings.spin);
                return Ok(());
            }
            if slept && self.lost_any(node, pending, answers, clock)? {
                tracing::warn!(
                    "{}: {} went away before answering; asking again when it is back",
                    self.label,
                    self.peer
                );
                return Ok(());
            }
            if answered(answers.responses) {
                return Ok(());
            }
            if Instant::now() < spin_until {
                std::thread::yield_now();
            } else {
                self.sleep_until_answered(node, pending, clock)?;
                slept = true;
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
                &|| format!("an answer from {}", self.peer),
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
        answers: &mut Answers<'_, Resp>,
        clock: &mut WaitClock,
    ) -> Result<bool, Error> {
        // Dead servers are only noticed once someone cleans up after them: looked for among
        // this service's servers alone, since a look at every node costs each waiting client
        // the number of nodes (see `monitors`).
        if clock.look_for_the_dead() && self.a_server_died(node) {
            cleanup_dead_nodes(node);
        }
        let mut lost = false;
        for (index, response) in pending {
            if answers.responses[*index].is_none() && !response.is_connected() {
                match try_ipc!(response.receive(), "receiving on {}", self.name) {
                    Some(answer) => answers.take(*index, answer.payload()),
                    None => lost = true,
                }
            }
        }
        Ok(lost || self.servers() == 0)
    }

    /// Blocks on the wake-up event for a bounded slice, saying what it waits for now and then;
    /// an error once the call's time is up or a termination signal came.
    fn wait(
        &self,
        node: &Node<S>,
        what: &dyn Fn() -> String,
        clock: &mut WaitClock,
    ) -> Result<(), Error> {
        // Nothing announces a server that appears: look often, whatever the slice.
        let slice = clock.settings.slice.min(Duration::from_millis(200));
        self.wait_on(node, what, clock, None, slice)
    }

    /// [`RpcClient::wait`] for at most `slice`, blocking on the futex of `futex` (words whose
    /// server wakes them so) instead of the wake-up event when given.
    fn wait_on(
        &self,
        node: &Node<S>,
        what: &dyn Fn() -> String,
        clock: &mut WaitClock,
        futex: Option<&WakeWords>,
        slice: Duration,
    ) -> Result<(), Error> {
        self.check_deadline(what, clock, Instant::now())?;
        if let Some(words) = futex {
            // Returns when woken, at once if already woken, on a signal, or after the slice.
            words.sleep(End::Client, slice);
        } else {
            self.await_event(slice)?;
        }
        if !pause(node, Duration::ZERO) {
            return Err(Error::Interrupted(what()));
        }
        Ok(())
    }

    /// Gives up once the call has waited its timeout since the last answer, sign of life or
    /// pause, but not on a paused server (Ctrl-Z in its terminal: not hung), a person's, or one
    /// whose process is working; says now and then what it waits for. A server seen paused is
    /// looked at every slice until it goes on, so the whole timeout is left from then.
    fn check_deadline(
        &self,
        what: &dyn Fn() -> String,
        clock: &mut WaitClock,
        now: Instant,
    ) -> Result<(), Error> {
        clock.after_a_pause(now);
        let from = clock.deadline_from();
        let over = now.saturating_duration_since(from) > clock.settings.timeout;
        // The servers' CPU time is first looked at a look's length before the deadline, so
        // whether they work is known when it passes.
        let near = clock.settings.timeout.saturating_sub(WORK_LOOK);
        if now.saturating_duration_since(from) > near && !clock.looked() {
            clock.cpu_look = self.look_at_work(from, now);
        }
        let report = clock.report_due(now);
        if !over && !report && !clock.server_paused {
            return Ok(());
        }
        let paused = self.a_server_is_paused();
        let newly_paused = paused && !clock.server_paused;
        clock.server_paused = paused;
        if paused {
            clock.progress = now;
        }
        let since = now.saturating_duration_since(clock.progress);
        // No deadline on a person: while the server lives and says a person answers, wait.
        let person = !paused && self.servers() > 0 && self.person_answers();
        if over && !paused && !person {
            return self.unless_working(what, clock, now, since);
        }
        // A pause is said as soon as it is seen.
        if report || newly_paused {
            clock.reported = now;
            self.say_what_waits(what, clock, paused, person, since);
        }
        Ok(())
    }

    /// Says what this call waits for, and for how long since its last answer or sign of life.
    fn say_what_waits(
        &self,
        what: &dyn Fn() -> String,
        clock: &WaitClock,
        paused: bool,
        person: bool,
        since: Duration,
    ) {
        let (label, peer, waited) = (&self.label, &self.peer, since.as_secs_f64());
        let working = clock.worked.is_some_and(|worked| worked > clock.progress);
        match (paused, person, working) {
            (true, _, _) => tracing::info!(
                "{label}: {peer} is paused (its process is stopped); waiting for it to go on"
            ),
            (false, true, _) => tracing::info!(
                "{label}: a person is answering at {peer}; waiting as long as it runs ({waited:.0} s so far)"
            ),
            (false, false, true) => tracing::info!(
                "{label}: {peer} is working, no answer yet ({waited:.0} s so far; {})",
                self.name
            ),
            (false, false, false) => tracing::info!(
                "{label}: still waiting for {} after {waited:.0} s ({})",
                what(),
                self.name
            ),
        }
    }

    /// Past the deadline: gives up unless the servers are working, which puts the deadline
    /// off by a timeout; `since` is the time since the last answer or sign of life.
    fn unless_working(
        &self,
        what: &dyn Fn() -> String,
        clock: &mut WaitClock,
        now: Instant,
        since: Duration,
    ) -> Result<(), Error> {
        match self.servers_work(clock, now) {
            Work::Undecided => Ok(()),
            Work::Working(share) => {
                clock.worked = Some(now);
                tracing::info!(
                    "{}: {} has not answered for {:.0} s, but it is working (its processes used {:.0}% of a CPU meanwhile); waiting on",
                    self.label,
                    self.peer,
                    since.as_secs_f64(),
                    share * 100.0
                );
                Ok(())
            }
            Work::Idle if self.works_elsewhere() => {
                clock.worked = Some(now);
                tracing::info!(
                    "{}: {} has not answered for {:.0} s, but it declares it is working elsewhere (on another host behind a bridge, or on work outside its processes); waiting on",
                    self.label,
                    self.peer,
                    since.as_secs_f64(),
                );
                Ok(())
            }
            Work::Idle => Err(Error::Timeout {
                what: format!("{} ({})", what(), self.name),
                waited: since,
                total: now.saturating_duration_since(clock.started),
            }),
        }
    }

    /// Whether the servers' processes have been working since the deadline first passed (or
    /// since they were last seen working): a server busy on a long request for this client or
    /// another (a big model's solve, a judge that computes) is not hung. Told after a look of
    /// at least [`WORK_LOOK`], by the CPU time the servers' processes used meanwhile.
    fn servers_work(&self, clock: &mut WaitClock, now: Instant) -> Work {
        let Some(look) = self.look_at_work(clock.deadline_from(), now) else {
            return Work::Idle;
        };
        let Some(last) = clock.cpu_look.filter(|_| clock.looked()) else {
            clock.cpu_look = Some(look);
            return Work::Undecided;
        };
        let looked = now.saturating_duration_since(last.at);
        if looked < WORK_LOOK {
            return Work::Undecided;
        }
        let share = (look.cpu - last.cpu) / looked.as_secs_f64();
        if share < work::WORKING_SHARE {
            return Work::Idle;
        }
        // The next look counts from now, the deadline's start this one sets.
        clock.cpu_look = Some(CpuLook { from: now, ..look });
        Work::Working(share)
    }

    /// The servers' CPU time now, against the deadline's start `from`; `None` when none can
    /// be read.
    fn look_at_work(&self, from: Instant, now: Instant) -> Option<CpuLook> {
        let cpu = self.servers_cpu_seconds()?;
        Some(CpuLook { cpu, at: now, from })
    }

    /// The CPU time the processes of this service's servers have used, summed; `None` when
    /// there is no server or none can be read.
    fn servers_cpu_seconds(&self) -> Option<f64> {
        work::servers_cpu_seconds(&self.port.borrow().factory)
    }

    /// Blocks on this client's wake-up event for at most `slice`.
    fn await_event(&self, slice: Duration) -> Result<(), Error> {
        match self.responses.timed_wait(|_| {}, slice) {
            // A signal cut the wait short (SIGCONT after Ctrl-Z too): only SIGINT/SIGTERM stop.
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(error) => {
                return Err(crate::error::transport(format!(
                    "waiting on {}/responses",
                    self.name
                ))(error));
            }
        }
        Ok(())
    }
}

/// How many times the spin a typical answer may take for polling to be worth it.
const SPIN_WORTH: u32 = 4;

/// An average of how long this client's recent calls waited for their answers (an
/// exponentially weighted mean over about the last 8), starting at zero.
#[derive(Default)]
struct AnswerTime {
    nanos: Cell<u64>,
}

impl AnswerTime {
    /// Adds one call's wait, counted as at most twice what polling is worth, so that a long
    /// one (a person's) is soon forgotten.
    fn record(&self, waited: Duration, spin: Duration) {
        let cap = spin * (2 * SPIN_WORTH);
        let new = u64::try_from(waited.min(cap).as_nanos()).unwrap_or(u64::MAX);
        let old = self.nanos.get();
        self.nanos.set((old - old / 8).saturating_add(new / 8));
    }

    /// The recent typical wait.
    fn typical(&self) -> Duration {
        Duration::from_nanos(self.nanos.get())
    }
}

/// The responses of one call so far, and who is given each as it comes.
struct Answers<'a, Resp> {
    responses: &'a mut [Option<Resp>],
    each: &'a mut dyn FnMut(usize, &Resp),
}

impl<Resp: Copy> Answers<'_, Resp> {
    /// Keeps the response to request `index` and gives it on.
    fn take(&mut self, index: usize, response: &Resp) {
        self.responses[index] = Some(*response);
        (self.each)(index, response);
    }
}

/// A client port of one service (`name` itself or a lane of it).
struct Port<S: Service, Req: Debug + ZeroCopySend + Copy, Resp: Debug + ZeroCopySend + Copy> {
    name: String,
    factory: Factory<S, Req, Resp>,
    client: Client<S, Req, (), Resp, ()>,
    /// Requests it keeps in flight at once: what its service allows (a lane may allow more).
    window: usize,
}

impl<
    S: Service,
    Req: Debug + ZeroCopySend + Copy + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
> Port<S, Req, Resp>
{
    /// A client port of the service `factory` opened as `name`.
    fn create(factory: &Factory<S, Req, Resp>, name: &str) -> Result<Self, Error> {
        let client = try_ipc!(
            factory.client_builder().create(),
            "creating a client of {name}"
        );
        let window = factory
            .static_config()
            .max_active_requests_per_client()
            .max(1);
        Ok(Self {
            name: name.to_string(),
            factory: factory.clone(),
            client,
            window,
        })
    }

    /// A client port of the lane `lane` if it exists, is served and has room (a lane is only
    /// ever created by its server, never by a client).
    fn open_lane(node: &Node<S>, lane: &str, limits: Limits) -> Option<Self> {
        let factory =
            open_existing_request_response::<S, Req, Resp>(node, lane, lanes::limits(limits))?;
        if factory.dynamic_config().number_of_servers() == 0 {
            return None;
        }
        Self::create(&factory, lane).ok()
    }

    /// Whether the service has a server now.
    fn served(&self) -> bool {
        self.factory.dynamic_config().number_of_servers() > 0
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
    /// The last answer or sign of life, or the end of a pause; the timeout counts from here.
    progress: Instant,
    reported: Instant,
    /// When this call last looked for dead nodes (at most once a second).
    checked: Instant,
    /// The process's count of continues after a pause when this call last looked.
    continued: usize,
    /// Whether a server was paused when this call last looked.
    server_paused: bool,
    /// When the servers were last seen working, which puts the deadline off (see
    /// [`WaitClock::deadline_from`]).
    worked: Option<Instant>,
    /// The servers' CPU time near the deadline, or when they were last seen working.
    cpu_look: Option<CpuLook>,
}

/// The servers' CPU time at one look, and the deadline's start it was taken against.
#[derive(Clone, Copy)]
struct CpuLook {
    cpu: f64,
    at: Instant,
    from: Instant,
}

/// What the servers' processes did while a call waited past its deadline.
enum Work {
    /// Too soon to tell: looked less than [`WORK_LOOK`] ago, or not yet.
    Undecided,
    /// Working: they used this share of a CPU since the last look.
    Working(f64),
    /// Not working, or not to be seen: the call gives up.
    Idle,
}

/// The least time over which the servers' CPU time is compared.
const WORK_LOOK: Duration = Duration::from_secs(1);

impl<'s> WaitClock<'s> {
    fn new(settings: &'s WaitSettings) -> Self {
        let now = Instant::now();
        Self {
            settings,
            started: now,
            progress: now,
            reported: now,
            checked: now,
            continued: termination::continued(),
            server_paused: false,
            worked: None,
            cpu_look: None,
        }
    }

    /// Counts the time from now if this process has been continued after a pause since it
    /// last looked: the time it was stopped (Ctrl-Z, and its peers with it) is not waiting.
    fn after_a_pause(&mut self, now: Instant) {
        let continued = termination::continued();
        if continued != self.continued {
            self.continued = continued;
            (self.progress, self.reported) = (now, now);
        }
    }

    /// Where the timeout counts from: the last answer, sign of life or pause, or the last time
    /// the servers were seen working, whichever is later.
    fn deadline_from(&self) -> Instant {
        self.worked
            .map_or(self.progress, |worked| worked.max(self.progress))
    }

    /// Whether it is time to say what the call waits for: every so often while nothing comes,
    /// not while answers come (each is progress), and every so often while a server is paused.
    fn report_due(&self, now: Instant) -> bool {
        let quiet = match self.server_paused {
            true => self.reported,
            false => self.reported.max(self.progress),
        };
        now.saturating_duration_since(quiet) >= self.settings.report_every
    }

    /// Whether the servers' CPU time has been looked at since the deadline's start (see
    /// [`RpcClient::servers_work`]).
    fn looked(&self) -> bool {
        self.cpu_look
            .is_some_and(|look| look.from == self.deadline_from())
    }

    /// Whether a second has passed since this call last looked for dead nodes; if so, the
    /// look is counted as taken now.
    fn look_for_the_dead(&mut self) -> bool {
        let due = self.checked.elapsed() >= Duration::from_secs(1);
        if due {
            self.checked = Instant::now();
        }
        due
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wait_says_what_it_waits_for_only_after_a_quiet_spell() {
        let settings = WaitSettings::default();
        let every = settings.report_every;
        let mut clock = WaitClock::new(&settings);
        let now = clock.started + every * 3;
        (clock.reported, clock.progress) = (clock.started, now - every / 2);
        assert!(!clock.report_due(now), "an answer came lately");
        clock.progress = now - every;
        assert!(clock.report_due(now), "nothing came for a whole spell");
        // A paused server resets the progress at every look, and is said all the same.
        (clock.server_paused, clock.progress) = (true, now);
        assert!(clock.report_due(now));
        clock.reported = now - every / 2;
        assert!(!clock.report_due(now), "said lately");
    }

    #[test]
    fn the_deadline_counts_from_the_later_of_the_last_answer_and_the_last_work_seen() {
        let settings = WaitSettings::default();
        let mut clock = WaitClock::new(&settings);
        let start = clock.progress;
        assert_eq!(clock.deadline_from(), start);
        clock.worked = Some(start + Duration::from_secs(9));
        assert_eq!(clock.deadline_from(), start + Duration::from_secs(9));
        clock.cpu_look = Some(CpuLook {
            cpu: 1.0,
            at: start,
            from: start + Duration::from_secs(9),
        });
        assert!(clock.looked(), "the look was taken against this deadline");
        clock.progress = start + Duration::from_secs(12);
        assert_eq!(
            clock.deadline_from(),
            clock.progress,
            "an answer came since"
        );
        assert!(
            !clock.looked(),
            "a look against an earlier deadline is not used"
        );
    }
}
