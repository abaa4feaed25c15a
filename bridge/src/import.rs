//! `import`, on the host that has the learners: serves the service locally and forwards each
//! request as a zenoh query, many in flight; no replies (the remote is unavailable) and
//! timeouts (hung or cut off) are told apart, said in plain words, and asked again with
//! backoff.

use crate::Error;
use crate::cli::BridgeArgs;
use crate::session::open_session;
use irle_common::wire::{Message, Routed, message_bytes, message_from_bytes};
use irle_ipc::{IpcNode, RpcServer, ZeroCopySend};
use std::collections::HashMap;
use std::fmt::Debug;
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

/// Serves the local service `local` by forwarding each request as a zenoh query on `key`
/// (`peer` in messages), many in flight, each answered within `timeout` or asked again.
pub fn import<Req, Resp>(
    args: &BridgeArgs,
    node: &IpcNode,
    local: &str,
    key: &str,
    peer: &str,
    timeout: Duration,
) -> Result<(), Error>
where
    Req: Message + Routed + Debug + ZeroCopySend + 'static,
    Resp: Message + Debug + ZeroCopySend + 'static,
{
    let session = open_session(args)?;
    let server = RpcServer::<Req, Resp>::create(node, local, &args.service.transport())?;
    tracing::info!("serving {local} from {key} on the other host");
    let mut reporter = Reporter {
        last: HashMap::new(),
    };
    let retry = |flight: &mut InFlight| {
        flight.replies = None;
        flight.next_try = Instant::now() + flight.backoff;
        flight.backoff = (flight.backoff * 2).min(Duration::from_secs(2));
    };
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
                        reporter.say("get", || format!("cannot ask {peer} on the other host: {error}; retrying"));
                        retry(flight);
                        return None;
                    }
                }
            }
            let replies = flight.replies.as_ref()?;
            match replies.try_recv() {
                Ok(None) => None,
                Ok(Some(reply)) => match reply.result() {
                    Ok(sample) => {
                        let bytes = sample.payload().to_bytes();
                        match message_from_bytes::<Resp>(&bytes) {
                            Some(response) => Some(response),
                            None => {
                                reporter.say("malformed", || {
                                    format!("{peer} on the other host sent {} bytes, not a response; asking again", bytes.len())
                                });
                                retry(flight);
                                None
                            }
                        }
                    }
                    Err(error) => {
                        let text = String::from_utf8_lossy(&error.payload().to_bytes()).into_owned();
                        if text == "Timeout" {
                            reporter.say("timeout", || {
                                format!("no answer from {peer} on the other host within {timeout:?}: it is hung or the link is cut; asking again")
                            });
                        } else {
                            reporter.say("remote", || format!("{peer} on the other host: {text}; asking again"));
                        }
                        retry(flight);
                        None
                    }
                },
                Err(_) => {
                    // The query ended with no reply at all: nobody serves it over there now.
                    reporter.say("unavailable", || {
                        format!("{peer} is unavailable on the other host (no replies); retrying")
                    });
                    retry(flight);
                    None
                }
            }
        },
    )?;
    tracing::info!("stopped");
    Ok(())
}
