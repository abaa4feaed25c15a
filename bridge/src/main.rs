//! `irle-bridge`: carries one irle service between hosts over zenoh, so learners on one machine
//! can ask an evaluator (often a person) or a simulator on another. Learners, evaluators and
//! the simulator are unchanged: on each host they see an ordinary local iceoryx2 service.
//!
//! - `export`, on the host that has the service: answers zenoh queries on
//!   `irle/<network>/evaluator/<name>/verdict` (or `.../simulator/solve`) by calling the local
//!   service; repeated requests (a retry after a lost reply) are answered from a cache, so no
//!   question reaches the evaluator twice.
//! - `import`, on the host that has the learners: serves the same service locally and forwards
//!   each request as a zenoh query, many in flight; no replies (the remote is unavailable) and
//!   timeouts (hung or cut off) are told apart, said in plain words, and retried with backoff.
//!
//! Networking is explicit and quiet: peer mode, listening only on `--listen` endpoints (none by
//! default), connecting only to `--connect` endpoints, multicast and gossip scouting off, a lease
//! of `--lease` seconds. Messages travel as their fixed `#[repr(C)]` bytes and are validated on
//! receipt like any other.

mod bench;

use anyhow::{Context, Result, anyhow, bail};
use clap::Parser;
use irle_bridge::cli::{Args, BridgeArgs, Mode};
use irle_common::services;
use irle_common::wire::{
    Message, Routed, SolveRequest, SolveResponse, VerdictRequest, VerdictResponse, message_bytes,
    message_from_bytes,
};
use irle_ipc::{self as ipc, IpcNode, RpcClient, RpcServer};
use std::collections::HashMap;
use std::fmt::Debug;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::query::{ConsolidationMode, Reply};

/// A quiet zenoh configuration: peer mode, listening and connecting only on the endpoints
/// given, multicast and gossip scouting off, and the `extra` settings.
fn quiet_config(
    listen: &[String],
    connect: &[String],
    extra: &[(&str, String)],
) -> Result<zenoh::Config> {
    let list =
        |endpoints: &[String]| serde_json::to_string(endpoints).unwrap_or_else(|_| "[]".into());
    let mut config = zenoh::Config::default();
    let quiet = [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", list(listen)),
        ("connect/endpoints", list(connect)),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
    ];
    for (key, value) in quiet.iter().chain(extra) {
        config
            .insert_json5(key, value)
            .map_err(|e| anyhow!("zenoh setting {key} = {value}: {e}"))?;
    }
    Ok(config)
}

/// The files of `--tls DIR`, in the order zenoh's settings need them.
const TLS_FILES: [&str; 3] = ["ca.pem", "cert.pem", "key.pem"];

/// The zenoh settings of mutual TLS from `dir` (checked: the files are there, readable, PEM),
/// after checking every endpoint is a `tls/` one; without `dir`, that none is.
fn tls_settings(dir: Option<&Path>, endpoints: &[String]) -> Result<Vec<(&'static str, String)>> {
    let Some(dir) = dir else {
        if let Some(endpoint) = endpoints.iter().find(|e| e.starts_with("tls/")) {
            bail!("{endpoint} is a TLS endpoint: give --tls DIR with ca.pem, cert.pem and key.pem");
        }
        for endpoint in endpoints.iter().filter(|e| !is_loopback(e)) {
            tracing::warn!(
                "{endpoint} is plain TCP: anyone who reaches it can ask or answer; use --tls DIR between hosts"
            );
        }
        return Ok(Vec::new());
    };
    if let Some(endpoint) = endpoints.iter().find(|e| !e.starts_with("tls/")) {
        bail!("with --tls every endpoint is tls/HOST:PORT, not {endpoint}");
    }
    let mut paths = Vec::new();
    for name in TLS_FILES {
        let path = dir.join(name);
        let text = irle_common::files::read_text_limited(&path, 1 << 20, "a PEM file")
            .with_context(|| format!("--tls {}: cannot read {name}", dir.display()))?;
        if !text.contains("-----BEGIN ") {
            bail!("--tls {}: {name} is not a PEM file", dir.display());
        }
        paths.push(serde_json::to_string(&path.display().to_string())?);
    }
    let [ca, cert, key] = [&paths[0], &paths[1], &paths[2]];
    Ok(vec![
        ("transport/link/tls/root_ca_certificate", ca.clone()),
        ("transport/link/tls/listen_certificate", cert.clone()),
        ("transport/link/tls/listen_private_key", key.clone()),
        ("transport/link/tls/connect_certificate", cert.clone()),
        ("transport/link/tls/connect_private_key", key.clone()),
        ("transport/link/tls/enable_mtls", "true".into()),
        ("transport/link/tls/verify_name_on_connect", "true".into()),
    ])
}

/// Whether an endpoint's host is this host's loopback.
fn is_loopback(endpoint: &str) -> bool {
    let host = endpoint.split_once('/').map_or(endpoint, |(_, rest)| rest);
    ["127.", "[::1]", "localhost"]
        .iter()
        .any(|prefix| host.starts_with(prefix))
}

/// The zenoh session of these flags: quiet (see [`quiet_config`]), with the lease, retries and
/// (with `--tls`) mutual TLS.
fn open_session(args: &BridgeArgs) -> Result<zenoh::Session> {
    if !(0.5..=60.0).contains(&args.lease) {
        bail!("--lease {} must be between 0.5 and 60 seconds", args.lease);
    }
    let endpoints: Vec<String> = args.listen.iter().chain(&args.connect).cloned().collect();
    let tls = tls_settings(args.tls.as_deref(), &endpoints).map_err(irle_common::cli::permanent)?;
    let settings = [
        (
            "transport/link/tx/lease",
            format!("{}", (args.lease * 1000.0) as u64),
        ),
        (
            "connect/retry",
            "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}".into(),
        ),
    ];
    let settings: Vec<(&str, String)> = settings.into_iter().chain(tls).collect();
    let config = quiet_config(&args.listen, &args.connect, &settings)?;
    zenoh::open(config)
        .wait()
        .map_err(|e| anyhow!("cannot open the zenoh session: {e}"))
}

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

/// The request as a cache key: its bytes with the transport's wake-up token cleared.
fn cache_key<Req: Message + Routed>(request: &Req) -> Vec<u8> {
    let mut keyed = *request;
    keyed.set_reply_to(0);
    message_bytes(&keyed).to_vec()
}

/// Cached answers kept for repeated requests.
const CACHE: usize = 65_536;
/// Requests passed to the local service at once.
const BATCH: usize = 16;

fn export<Req, Resp>(
    args: &BridgeArgs,
    node: &IpcNode,
    local: &str,
    key: &str,
    peer: &str,
) -> Result<()>
where
    Req: Message + Routed + Debug + ipc::ZeroCopySend + 'static,
    Resp: Message + Debug + ipc::ZeroCopySend + 'static,
{
    let session = open_session(args)?;
    let client = RpcClient::<Req, Resp>::create(node, local, peer, &args.service.transport())?
        .with_label("import");
    let queryable = session
        .declare_queryable(key)
        .wait()
        .map_err(|e| anyhow!("cannot serve {key} on zenoh: {e}"))?;
    tracing::info!("exporting {local} as {key}");
    let mut answered: HashMap<Vec<u8>, Vec<u8>> = HashMap::new();
    while ipc::pause(node, Duration::ZERO) {
        let Ok(Some(first)) = queryable.recv_timeout(Duration::from_millis(200)) else {
            continue;
        };
        let mut batch = vec![first];
        while batch.len() < BATCH {
            match queryable.try_recv() {
                Ok(Some(query)) => batch.push(query),
                _ => break,
            }
        }
        let mut to_ask = Vec::new();
        for query in batch {
            let bytes = query
                .payload()
                .map(|p| p.to_bytes().into_owned())
                .unwrap_or_default();
            let Some(request) = message_from_bytes::<Req>(&bytes) else {
                let message = format!(
                    "a request of {} bytes; {peer} takes {}",
                    bytes.len(),
                    std::mem::size_of::<Req>()
                );
                tracing::warn!("refused {message}");
                let _ = query.reply_err(message).wait();
                continue;
            };
            let cache = cache_key(&request);
            if let Some(reply) = answered.get(&cache) {
                let _ = query.reply(query.key_expr().clone(), reply.clone()).wait();
                continue;
            }
            to_ask.push((query, request, cache));
        }
        if to_ask.is_empty() {
            continue;
        }
        let requests: Vec<Req> = to_ask.iter().map(|(_, r, _)| *r).collect();
        match client.call_many(node, &requests) {
            Ok(responses) => {
                if answered.len() + responses.len() > CACHE {
                    answered.clear();
                }
                for ((query, _, cache), response) in to_ask.into_iter().zip(responses) {
                    let reply = message_bytes(&response).to_vec();
                    answered.insert(cache, reply.clone());
                    let _ = query.reply(query.key_expr().clone(), reply).wait();
                }
            }
            Err(error) => {
                tracing::warn!("{peer} could not answer: {error}");
                for (query, _, _) in to_ask {
                    let _ = query
                        .reply_err(format!("{peer} could not answer: {error}"))
                        .wait();
                }
            }
        }
    }
    tracing::info!("stopped");
    Ok(())
}

/// One request on its way to the other host.
struct InFlight {
    request: Vec<u8>,
    replies: Option<FifoChannelHandler<Reply>>,
    next_try: Instant,
    backoff: Duration,
}

fn import<Req, Resp>(
    args: &BridgeArgs,
    node: &IpcNode,
    local: &str,
    key: &str,
    peer: &str,
    timeout: Duration,
) -> Result<()>
where
    Req: Message + Routed + Debug + ipc::ZeroCopySend + 'static,
    Resp: Message + Debug + ipc::ZeroCopySend + 'static,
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

fn run(cli: Args) -> Result<()> {
    let trace = match &cli.mode {
        Mode::Export(args) | Mode::Import(args) => args.service.trace.as_deref(),
        Mode::Bench(_) | Mode::Echo(_) => None,
    };
    let _telemetry =
        irle_common::telemetry::init("irle-bridge", trace).context("cannot open the trace file")?;
    let (exporting, args) = match &cli.mode {
        Mode::Export(args) => (true, args),
        Mode::Import(args) => (false, args),
        Mode::Bench(args) => return bench::run(args),
        Mode::Echo(args) => return bench::echo(args),
    };
    let experiment = &args.service.experiment;
    let network = match &args.network {
        Some(name) => irle_common::cli::parse_experiment(name).map_err(anyhow::Error::msg)?,
        None => experiment.clone(),
    };
    let node = ipc::open_node("irle-bridge").context("cannot join iceoryx2")?;
    let seconds = |s: f64| Duration::from_secs_f64(s.max(0.1));
    match &args.evaluator {
        Some(name) => {
            irle_common::cli::parse_experiment(name)
                .map_err(anyhow::Error::msg)
                .context("--evaluator")?;
            let (local, key) = (
                services::verdict(experiment, name),
                services::verdict(&network, name),
            );
            let peer = format!("evaluator {name:?}");
            if exporting {
                export::<VerdictRequest, VerdictResponse>(args, &node, &local, &key, &peer)
            } else {
                let timeout = seconds(args.answer_timeout.unwrap_or(600.0));
                import::<VerdictRequest, VerdictResponse>(args, &node, &local, &key, &peer, timeout)
            }
        }
        None => {
            let (local, key) = (services::solve(experiment), services::solve(&network));
            if exporting {
                export::<SolveRequest, SolveResponse>(args, &node, &local, &key, "the simulator")
            } else {
                let timeout = seconds(args.answer_timeout.unwrap_or(60.0));
                import::<SolveRequest, SolveResponse>(
                    args,
                    &node,
                    &local,
                    &key,
                    "the simulator",
                    timeout,
                )
            }
        }
    }
}

fn main() -> ExitCode {
    irle_common::cli::exit_code("irle-bridge", run(Args::parse()))
}
