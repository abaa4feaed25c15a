//! `import`, on the host that has the learners: serves the service locally and forwards each
//! request as a zenoh query, many in flight; no replies (the remote is unavailable) and
//! timeouts (hung or cut off) are told apart, said in plain words, and asked again with
//! backoff.

use crate::Error;
use crate::cli::BridgeArgs;
use crate::status::Mirror;
use irle_common::wire::{Message, Routed, message_bytes, message_from_bytes};
use irle_ipc::{IpcNode, RpcServer, ZeroCopySend};
use std::collections::HashMap;
use std::fmt::Debug;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::query::{ConsolidationMode, Reply};

/// Prints a line about one kind of trouble at most every few seconds.
struct Reporter {
    last: HashMap<&'static str, Instant>,
}

impl Reporter {
    fn say(&mut self, kind: &'static str, message: impl FnOnce() -> String) {
        let due = self
            .last
            .get(kind)
            .is_none_or(|t| t.elapsed() >= Duration::from_secs(5));
        if due {
            tracing::warn!("{}", message());
            self.last.insert(kind, Instant::now());
        }
    }
}
/// One request on its way to the other host.
struct InFlight {
    request: Vec<u8>,
    replies: Option<FifoChannelHandler<Reply>>,
    next_try: Instant,
    backoff: Duration,
}

impl InFlight {
    /// Asks again after the backoff, which doubles up to 2 s.
    fn retry(&mut self) {
        self.replies = None;
        self.next_try = Instant::now() + self.backoff;
        self.backoff = (self.backoff * 2).min(Duration::from_secs(2));
    }
}

/// Serves the local service `local` by forwarding each request as a zenoh query on `key`
/// (`peer` in messages), many in flight, each answered within `timeout` or asked again, until a
/// termination signal or `stop`. A person answering on the other host is declared here too, and
/// a late answer from servers that are working there is said to be that, not a hang.
pub fn import<Req, Resp>(
    (args, session): (&BridgeArgs, &zenoh::Session),
    node: &IpcNode,
    (local, key): (&str, &str),
    peer: &str,
    (timeout, stop): (Duration, &AtomicBool),
) -> Result<(), Error>
where
    Req: Message + Routed + Debug + ZeroCopySend + 'static,
    Resp: Message + Debug + ZeroCopySend + 'static,
{
    let mut transport = args.service.transport();
    transport.server.lane_window = Some(crate::WINDOW);
    let server = RpcServer::<Req, Resp>::create(node, local, &transport)?;
    tracing::info!("serving {local} from {key} on the other host");
    let mut reporter = Reporter {
        last: HashMap::new(),
    };
    let mirror = Mirror::start(session, key, local, transport.limits);
    server.serve_deferred(
        node,
        |request| InFlight {
            request: message_bytes(request).to_vec(),
            replies: None,
            next_try: Instant::now(),
            backoff: Duration::from_millis(50),
        },
        |flight| {
            if flight.replies.is_none() {
                if Instant::now() < flight.next_try {
                    return None;
                }
                match session
                    .get(key)
                    .payload(flight.request.clone())
                    .timeout(timeout)
                    .consolidation(ConsolidationMode::None)
                    .wait()
                {
                    Ok(replies) => flight.replies = Some(replies),
                    Err(error) => {
                        reporter.say("get", || {
                            format!("cannot ask {peer} on the other host: {error}; retrying")
                        });
                        flight.retry();
                        return None;
                    }
                }
            }
            let replies = flight.replies.as_ref()?;
            let trouble = match replies.try_recv() {
                Ok(None) => return None,
                Ok(Some(reply)) => match reply.result() {
                    Ok(sample) => {
                        let bytes = sample.payload().to_bytes();
                        match message_from_bytes::<Resp>(&bytes) {
                            Some(response) => return Some(response),
                            None => Trouble::Malformed(bytes.len()),
                        }
                    }
                    Err(error) => {
                        let text =
                            String::from_utf8_lossy(&error.payload().to_bytes()).into_owned();
                        match text == "Timeout" {
                            true if mirror.person() => Trouble::PersonAnswering,
                            true if mirror.working() => Trouble::Working,
                            true => Trouble::Timeout,
                            false => Trouble::Remote(text),
                        }
                    }
                },
                // The query ended with no reply at all: nobody serves it over there now.
                Err(_) => Trouble::Unavailable,
            };
            trouble.report(&mut reporter, peer, timeout);
            flight.retry();
            None
        },
        || !stop.load(Ordering::Relaxed),
    )?;
    tracing::info!("stopped");
    Ok(())
}

/// Why a request is asked again.
enum Trouble {
    /// A reply of this many bytes that is not a response.
    Malformed(usize),
    /// No reply within the timeout while a person answers there: no trouble, just a person.
    PersonAnswering,
    /// No reply within the timeout while the servers there work: a long computation.
    Working,
    /// No reply within the timeout: hung, or the link cut.
    Timeout,
    /// The other host's error.
    Remote(String),
    /// No replies at all: nothing serves it there now.
    Unavailable,
}

impl Trouble {
    /// Says it in plain words (a person taking their time at info level, the rest as warnings).
    fn report(self, reporter: &mut Reporter, peer: &str, timeout: Duration) {
        match self {
            Trouble::Malformed(bytes) => reporter.say("malformed", || {
                format!("{peer} on the other host sent {bytes} bytes, not a response; asking again")
            }),
            Trouble::PersonAnswering => tracing::info!(
                "a person is answering {peer} on the other host (no answer within {timeout:?}); still waiting"
            ),
            Trouble::Working => tracing::info!(
                "{peer} on the other host is working (no answer within {timeout:?}); still waiting"
            ),
            Trouble::Timeout => reporter.say("timeout", || {
                format!("no answer from {peer} on the other host within {timeout:?}: it is hung or the link is cut; asking again")
            }),
            Trouble::Remote(text) => reporter.say("remote", || format!("{peer} on the other host: {text}; asking again")),
            Trouble::Unavailable => reporter.say("unavailable", || {
                format!("{peer} is unavailable on the other host (no replies); retrying")
            }),
        }
    }
}
