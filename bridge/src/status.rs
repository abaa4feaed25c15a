//! What the service on the other host is doing, so that this host neither gives up on a person
//! nor calls a computation a hang. The exporting bridge says on `<key>/person` whether a person
//! answers its local service (its evaluator declares one) and whether the service's servers are
//! working (their processes use CPU). The importing bridge asks every second; while a person
//! answers there it declares the same on its host, so learners wait for the person as they
//! would on one host, and when an answer is late it says which it is.

use crate::Error;
use irle_common::services::{self, Limits};
use irle_ipc::{Declaration, IpcNode, WorkWatch, ZeroCopySend};
use std::fmt::Debug;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::query::Queryable;

/// How often each side looks.
const LOOK_EVERY: Duration = Duration::from_secs(1);

/// A thread that looks every second until dropped, then is stopped and joined.
struct Looker {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Looker {
    /// Runs `look` every [`LOOK_EVERY`] on a thread of its own, with a node named `name`.
    fn start(name: &'static str, mut look: impl FnMut(&IpcNode) + Send + 'static) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let stopping = stop.clone();
        let thread = std::thread::spawn(move || {
            let node = match irle_ipc::open_node(name) {
                Ok(node) => node,
                Err(error) => {
                    tracing::warn!("{name} cannot look: {error}");
                    return;
                }
            };
            while !stopping.load(Ordering::SeqCst) {
                let looked = Instant::now();
                look(&node);
                std::thread::sleep(LOOK_EVERY.saturating_sub(looked.elapsed()));
            }
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Looker {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The exporting side's word on its local service, served for as long as it is kept.
pub struct Status {
    _queryable: Queryable<()>,
    _looker: Looker,
}

impl Status {
    /// Serves `<key>/person` for the local service `local`: two bytes, 1 if a person answers
    /// it, then 1 if its servers are working. Answered on zenoh's own thread, so it is answered
    /// while the bridge waits for the answer; the servers' CPU is looked at every second.
    pub fn serve<Req, Resp>(
        session: &zenoh::Session,
        key: &str,
        local: &str,
        limits: Limits,
    ) -> Result<Self, Error>
    where
        Req: Debug + ZeroCopySend + Copy + 'static,
        Resp: Debug + ZeroCopySend + Copy + 'static,
    {
        let working = Arc::new(AtomicBool::new(false));
        let (declared, status_key) = (
            services::person_answers(local),
            services::person_answers(key),
        );
        let said = working.clone();
        let queryable = session
            .declare_queryable(&status_key)
            .callback(move |query| {
                let answer = vec![
                    u8::from(irle_ipc::is_declared(&declared)),
                    u8::from(said.load(Ordering::SeqCst)),
                ];
                if let Err(error) = query.reply(query.key_expr().clone(), answer).wait() {
                    tracing::debug!("cannot say what the service does: {error}");
                }
            })
            .wait()
            .map_err(|e| Error::Zenoh(format!("cannot serve {status_key}: {e}")))?;
        let local = local.to_string();
        let mut watch: Option<WorkWatch<Req, Resp>> = None;
        let looker = Looker::start("irle-bridge-work", move |node| {
            if watch.is_none() {
                watch = WorkWatch::open(node, &local, limits);
            }
            let now = watch.as_mut().is_some_and(WorkWatch::working);
            working.store(now, Ordering::SeqCst);
        });
        Ok(Self {
            _queryable: queryable,
            _looker: looker,
        })
    }
}

/// The other host's word on its service, a person declared on this host while one answers
/// there.
pub struct Mirror {
    /// Whether the other host last said that a person answers.
    person: Arc<AtomicBool>,
    /// Whether the other host last said that its servers are working.
    working: Arc<AtomicBool>,
    _looker: Looker,
}

impl Mirror {
    /// Mirrors the other host's `<key>/person` as `<local>/person` here.
    pub fn start(session: &zenoh::Session, key: &str, local: &str, limits: Limits) -> Self {
        let (person, working) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicBool::new(false)),
        );
        let (key, local) = (
            services::person_answers(key),
            services::person_answers(local),
        );
        let (session, said_person, said_working) =
            (session.clone(), person.clone(), working.clone());
        let mut declared = None;
        let looker = Looker::start("irle-bridge-person", move |node| {
            if let Some((person, working)) = ask(&session, &key) {
                hold(&mut declared, person, node, &local, limits);
                said_person.store(declared.is_some(), Ordering::SeqCst);
                said_working.store(working, Ordering::SeqCst);
            }
        });
        Self {
            person,
            working,
            _looker: looker,
        }
    }

    /// Whether the other host last said that a person answers.
    pub fn person(&self) -> bool {
        self.person.load(Ordering::SeqCst)
    }

    /// Whether the other host last said that its servers are working.
    pub fn working(&self) -> bool {
        self.working.load(Ordering::SeqCst)
    }
}

/// What the other host says on `key`: whether a person answers, and whether its servers work
/// (a bridge from before the second byte says only the first); `None` without a word (the
/// link cut, the bridge there restarting), which keeps what was said last.
fn ask(session: &zenoh::Session, key: &str) -> Option<(bool, bool)> {
    let replies = session.get(key).timeout(LOOK_EVERY).wait().ok()?;
    let reply = replies.recv().ok()?;
    let sample = reply.result().ok()?;
    let bytes = sample.payload().to_bytes();
    Some((bytes.first() == Some(&1), bytes.get(1) == Some(&1)))
}

/// Declares (or stops declaring) `local` here: that a person answers.
fn hold(
    declared: &mut Option<Declaration>,
    person: bool,
    node: &IpcNode,
    local: &str,
    limits: Limits,
) {
    match (person, declared.is_some()) {
        (true, false) => match irle_ipc::declare(node, local, limits) {
            Ok(declaration) => {
                tracing::info!("a person answers on the other host: no deadline here either");
                *declared = Some(declaration);
            }
            Err(error) => tracing::warn!("cannot declare {local}: {error}"),
        },
        (false, true) => {
            tracing::info!("no person answers on the other host any more");
            *declared = None;
        }
        _ => {}
    }
}
