//! No deadline on a person across hosts: the exporting bridge says on `<key>/person` whether its
//! evaluator declares that a person answers, and the importing bridge declares the same on its
//! host while that holds, so learners there wait for the person as they would on one host.

use crate::Error;
use irle_common::services::{self, Limits};
use irle_ipc::{Declaration, IpcNode};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::query::Queryable;

/// How often the importing bridge asks again.
const LOOK_EVERY: Duration = Duration::from_secs(1);

/// Serves `<key>/person` (one byte: 1 if a person answers the local service `local`, else 0)
/// for as long as the returned queryable is kept. Answered on zenoh's own thread, so it is
/// answered while the bridge waits for the person.
pub fn answer_on(session: &zenoh::Session, key: &str, local: &str) -> Result<Queryable<()>, Error> {
    let declared = services::person_answers(local);
    let person_key = services::person_answers(key);
    session
        .declare_queryable(&person_key)
        .callback(move |query| {
            let answer = u8::from(irle_ipc::is_declared(&declared));
            if let Err(error) = query.reply(query.key_expr().clone(), vec![answer]).wait() {
                tracing::debug!("cannot say whether a person answers: {error}");
            }
        })
        .wait()
        .map_err(|e| Error::Zenoh(format!("cannot serve {person_key}: {e}")))
}

/// The other host's word on whether a person answers, declared on this host while it holds,
/// by a thread that asks every second; stopped and joined on drop.
pub struct Mirror {
    /// Whether the other host last said that a person answers.
    person: Arc<AtomicBool>,
    /// Set to end the thread.
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Mirror {
    /// Mirrors the other host's `<key>/person` as `<local>/person` here.
    pub fn start(session: &zenoh::Session, key: &str, local: &str, limits: Limits) -> Self {
        let (person, stop) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicBool::new(false)),
        );
        let (key, local) = (
            services::person_answers(key),
            services::person_answers(local),
        );
        let (session, said, stopping) = (session.clone(), person.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let node = match irle_ipc::open_node("irle-bridge-person") {
                Ok(node) => node,
                Err(error) => {
                    tracing::warn!("cannot mirror {key}: {error}");
                    return;
                }
            };
            let mut declared = None;
            while !stopping.load(Ordering::SeqCst) {
                let asked = Instant::now();
                if let Some(person) = ask(&session, &key) {
                    hold(&mut declared, person, &node, &local, limits);
                    said.store(declared.is_some(), Ordering::SeqCst);
                }
                std::thread::sleep(LOOK_EVERY.saturating_sub(asked.elapsed()));
            }
        });
        Self {
            person,
            stop,
            thread: Some(thread),
        }
    }

    /// Whether the other host last said that a person answers.
    pub fn person(&self) -> bool {
        self.person.load(Ordering::SeqCst)
    }
}

impl Drop for Mirror {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// What the other host says on `key`: whether a person answers; `None` without a word (the
/// link cut, the bridge there restarting), which keeps what was said last.
fn ask(session: &zenoh::Session, key: &str) -> Option<bool> {
    let replies = session.get(key).timeout(LOOK_EVERY).wait().ok()?;
    let reply = replies.recv().ok()?;
    let sample = reply.result().ok()?;
    Some(sample.payload().to_bytes().first() == Some(&1))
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
