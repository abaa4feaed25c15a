//! What the service on the other host is doing, so that this host neither gives up on a person
//! nor calls a computation a hang. The exporting bridge says on `<key>/person` whether a person
//! answers its local service (its evaluator declares one) and whether the service's servers are
//! working (their processes use CPU). The importing bridge asks every second and declares the
//! same on its host while it holds, so learners wait for a person, or for servers that work,
//! as they would on one host; when an answer is late it says which it is.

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

/// After this many looks without a word from the other host (the link cut, its bridge gone),
/// its servers are no longer said to work here, so learners' deadlines count again; a person
/// is still waited for.
const SILENT_LOOKS: u32 = 10;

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

/// The other host's word on its service, declared on this host while it holds.
pub struct Mirror {
    /// Whether the other host last said that a person answers.
    person: Arc<AtomicBool>,
    /// Whether the other host last said that its servers are working.
    working: Arc<AtomicBool>,
    _looker: Looker,
}

impl Mirror {
    /// Mirrors the other host's `<key>/person` as `<local>/person` (a person answers) and
    /// `<local>/working` (its servers work) here.
    pub fn start(session: &zenoh::Session, key: &str, local: &str, limits: Limits) -> Self {
        let (person, working) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicBool::new(false)),
        );
        let key = services::person_answers(key);
        let mut declared = [
            Held {
                name: services::person_answers(local),
                said: Said::PERSON,
                declaration: None,
            },
            Held {
                name: services::works_elsewhere(local),
                said: Said::WORKING,
                declaration: None,
            },
        ];
        let (session, said_person, said_working) =
            (session.clone(), person.clone(), working.clone());
        let mut silent = 0;
        let looker = Looker::start("irle-bridge-person", move |node| {
            let said = match ask(&session, &key) {
                Some(said) => {
                    silent = 0;
                    said
                }
                None => {
                    silent += 1;
                    if silent < SILENT_LOOKS || !declared[1].held() {
                        return;
                    }
                    tracing::info!(
                        "no word from the other host for {SILENT_LOOKS} s: its servers are no longer said to work here"
                    );
                    [declared[0].held(), false]
                }
            };
            for (held, on) in declared.iter_mut().zip(said) {
                held.hold(on, node, limits);
            }
            said_person.store(declared[0].held(), Ordering::SeqCst);
            said_working.store(declared[1].held(), Ordering::SeqCst);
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
/// link cut, the bridge there restarting), which keeps what was said last for a while
/// ([`SILENT_LOOKS`]) and a person's word for good.
fn ask(session: &zenoh::Session, key: &str) -> Option<[bool; 2]> {
    let replies = session.get(key).timeout(LOOK_EVERY).wait().ok()?;
    let reply = replies.recv().ok()?;
    let sample = reply.result().ok()?;
    let bytes = sample.payload().to_bytes();
    Some([bytes.first() == Some(&1), bytes.get(1) == Some(&1)])
}

/// One fact of the other host's, declared here (an event service held) while it holds.
struct Held {
    /// The event service declared.
    name: String,
    said: Said,
    declaration: Option<Declaration>,
}

/// What is said as a fact starts and stops holding.
struct Said {
    on: &'static str,
    off: &'static str,
    /// Whether at info level (a person, seldom), else at debug (work, on each long request).
    loud: bool,
}

impl Said {
    const PERSON: Said = Said {
        on: "a person answers on the other host: no deadline here either",
        off: "no person answers on the other host any more",
        loud: true,
    };
    const WORKING: Said = Said {
        on: "the servers on the other host are working: no deadline here while they are",
        off: "the servers on the other host are not working any more",
        loud: false,
    };

    fn say(&self, line: &str) {
        match self.loud {
            true => tracing::info!("{line}"),
            false => tracing::debug!("{line}"),
        }
    }
}

impl Held {
    fn held(&self) -> bool {
        self.declaration.is_some()
    }

    /// Declares (or stops declaring) the fact here, as the other host says it holds (`on`).
    fn hold(&mut self, on: bool, node: &IpcNode, limits: Limits) {
        match (on, self.held()) {
            (true, false) => match irle_ipc::declare(node, &self.name, limits) {
                Ok(declaration) => {
                    self.said.say(self.said.on);
                    self.declaration = Some(declaration);
                }
                Err(error) => tracing::warn!("cannot declare {}: {error}", self.name),
            },
            (false, true) => {
                self.said.say(self.said.off);
                self.declaration = None;
            }
            _ => {}
        }
    }
}
