//! `export`, on the host that has the service: answers zenoh queries on the service's key by
//! calling the local iceoryx2 service; repeated requests (a retry after a lost reply) are
//! answered from a cache, so no question reaches the evaluator twice.

use crate::Error;
use crate::cli::BridgeArgs;
use irle_common::wire::{
    AdvantageRequest, AdvantageResponse, Message, Routed, SolveRequest, SolveResponse,
    VerdictRequest, VerdictResponse, message_bytes, message_from_bytes, status,
};
use irle_ipc::{IpcNode, RpcClient, ZeroCopySend};
use std::collections::HashMap;
use std::fmt::Debug;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use zenoh::Wait;

/// The request as a cache key: its bytes with the transport's wake-up token cleared.
fn cache_key<Req: Message + Routed>(request: &Req) -> Vec<u8> {
    let mut keyed = *request;
    keyed.set_reply_to(0);
    message_bytes(&keyed).to_vec()
}

/// Cached answers kept for repeated requests.
const CACHE: usize = 65_536;
/// Requests passed to the local service at once (a learner's window of 64 arrives as a few
/// batches; each is answered in microseconds by a simulator here).
const BATCH: usize = 16;

/// A response telling the asker of a `Req` that its service has no server on this host.
pub trait NotServed<Req> {
    /// The response to `request` with status [`status::NOT_SERVED`] and `message`.
    fn not_served(request: &Req, message: &str) -> Self;
}

impl NotServed<SolveRequest> for SolveResponse {
    fn not_served(request: &SolveRequest, message: &str) -> Self {
        SolveResponse::error(request.request_id, status::NOT_SERVED, message)
    }
}

impl NotServed<AdvantageRequest> for AdvantageResponse {
    fn not_served(request: &AdvantageRequest, message: &str) -> Self {
        AdvantageResponse::error(request.solve.request_id, status::NOT_SERVED, message)
    }
}

impl NotServed<VerdictRequest> for VerdictResponse {
    fn not_served(request: &VerdictRequest, message: &str) -> Self {
        let features = request.n_features as usize;
        VerdictResponse::error(request.query_id, status::NOT_SERVED, features, message)
    }
}

/// How an exporting bridge answers.
#[derive(Clone, Copy)]
pub struct Answering<'a> {
    /// A person answers the service here: no deadline from this bridge either.
    pub person: bool,
    /// Set to stop exporting.
    pub stop: &'a AtomicBool,
    /// Whether the local service, having no server, is known not to be served on this host
    /// (rather than not served yet); such requests get [`status::NOT_SERVED`] at once.
    pub unserved: &'a (dyn Fn(&IpcNode) -> bool + Sync),
}

/// Never known not to be served: requests wait for the local service to appear.
pub fn awaited(_: &IpcNode) -> bool {
    false
}

/// Replies to every request of `to_ask` that `peer` has no server on this host.
fn refuse_unserved<Req, Resp>(to_ask: Vec<(zenoh::query::Query, Req, Vec<u8>)>, peer: &str)
where
    Resp: Message + NotServed<Req>,
{
    let message = format!("{peer} is not served on the bridge's other host");
    tracing::info!("{message}: told the asking host so");
    for (query, request, _) in to_ask {
        let reply = message_bytes(&Resp::not_served(&request, &message)).to_vec();
        let _ = query.reply(query.key_expr().clone(), reply).wait();
    }
}

/// Asks the local service every request of `to_ask` and replies to each query as soon as its
/// answer comes (a person's first answer does not wait for the batch's last), caching it.
fn ask<Req, Resp>(
    client: &RpcClient<Req, Resp>,
    node: &IpcNode,
    to_ask: Vec<(zenoh::query::Query, Req, Vec<u8>)>,
    answered: &mut HashMap<Vec<u8>, Vec<u8>>,
    peer: &str,
) where
    Req: Message + Routed + Debug + ZeroCopySend + 'static,
    Resp: Message + Debug + ZeroCopySend + 'static,
{
    let requests: Vec<Req> = to_ask.iter().map(|(_, request, _)| *request).collect();
    let mut replied = vec![false; to_ask.len()];
    let outcome = client.call_each(node, &requests, |index, response| {
        let (query, _, cache) = &to_ask[index];
        let reply = message_bytes(response).to_vec();
        let _ = query.reply(query.key_expr().clone(), reply.clone()).wait();
        answered.insert(cache.clone(), reply);
        replied[index] = true;
    });
    if let Err(error) = outcome {
        tracing::warn!("{peer} could not answer: {error}");
        for ((query, _, _), _) in to_ask.iter().zip(&replied).filter(|(_, done)| !**done) {
            let _ = query
                .reply_err(format!("{peer} could not answer: {error}"))
                .wait();
        }
    }
}

/// Answers the zenoh queries on `key` by calling the local service `local` (`peer` in
/// messages), repeated requests from a cache, until a termination signal or `how.stop`. It
/// also says whether a person answers the service and whether its servers are working
/// ([`crate::status`]); for an evaluator (`how.person`) it has no deadline on a person either.
pub fn export<Req, Resp>(
    (args, session): (&BridgeArgs, &zenoh::Session),
    node: &IpcNode,
    (local, key): (&str, &str),
    peer: &str,
    how: Answering,
) -> Result<(), Error>
where
    Req: Message + Routed + Debug + ZeroCopySend + 'static,
    Resp: Message + NotServed<Req> + Debug + ZeroCopySend + 'static,
{
    let (person, stop) = (how.person, how.stop);
    let client = RpcClient::<Req, Resp>::create(node, local, peer, &args.service.transport())?
        .with_label("export");
    // A person answering here has no deadline from this bridge either.
    let client = if person {
        client.patient_with_people()
    } else {
        client
    };
    let queryable = session
        .declare_queryable(key)
        .wait()
        .map_err(|e| Error::Zenoh(format!("cannot serve {key}: {e}")))?;
    let _status = crate::status::Status::serve::<Req, Resp>(
        session,
        key,
        local,
        args.service.transport().limits,
    )?;
    tracing::info!("exporting {local} as {key}");
    let mut answered: HashMap<Vec<u8>, Vec<u8>> = HashMap::new();
    while irle_ipc::pause(node, Duration::ZERO) && !stop.load(Ordering::Relaxed) {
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
        if !client.has_server() && (how.unserved)(node) {
            refuse_unserved::<Req, Resp>(to_ask, peer);
            continue;
        }
        if answered.len() + to_ask.len() > CACHE {
            answered.clear();
        }
        ask(&client, node, to_ask, &mut answered, peer);
    }
    tracing::info!("stopped");
    Ok(())
}
