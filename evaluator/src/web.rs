//! A person in a browser as the judge: `irle-evaluator --web` serves a page on 127.0.0.1
//! showing the two behaviours side by side (animated paths on the building), feature bars,
//! three answer buttons with keyboard shortcuts, the queue of waiting questions across
//! learners, and the answers so far. Answers go back over the same `verdict` service.
//!
//! The page polls `GET /api/state` and answers with `POST /api/answer` (`{"serial": n,
//! "answer": "1" | "2" | "="}`, JSON only, so another site's form cannot answer for the person).

use crate::Error;
use crate::judge::{Judge, Waiting};
use irle_common::Verdict;
use irle_common::wire::VerdictQuestion;
use irle_simulator::Building;
use irle_simulator::render::{self, Behaviour};
use serde::Serialize;
use std::io::Read;
use std::net::SocketAddr;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// The page, with its script and style inline.
const PAGE: &str = include_str!("web/index.html");

/// How often a waiting judge checks whether to stop.
const POLL: Duration = Duration::from_millis(200);

/// The question on the page.
#[derive(Debug, Clone, Serialize)]
struct Shown {
    serial: u64,
    learner: String,
    robot: String,
    /// How far the learner is: questions answered, and a bound on those to come.
    progress: String,
    first_svg: Option<String>,
    second_svg: Option<String>,
    features: Vec<String>,
    first: Vec<f64>,
    second: Vec<f64>,
}

/// One answer given on the page.
#[derive(Debug, Clone, Serialize)]
struct Answered {
    serial: u64,
    learner: String,
    robot: String,
    answer: &'static str,
}

/// What the page shows, shared by the judge and the HTTP thread.
#[derive(Debug, Default, Serialize)]
struct Board {
    question: Option<Shown>,
    waiting: Vec<WaitingEntry>,
    history: Vec<Answered>,
    #[serde(skip)]
    answer: Option<(u64, Verdict)>,
    #[serde(skip)]
    serial: u64,
}

#[derive(Debug, Clone, Serialize)]
struct WaitingEntry {
    learner: String,
    robot: String,
    /// Whole seconds it has waited.
    waited_s: u64,
}

type Shared = Arc<(Mutex<Board>, Condvar)>;

fn lock(shared: &Shared) -> MutexGuard<'_, Board> {
    // A poisoned board is still a consistent value (every update is one assignment).
    shared.0.lock().unwrap_or_else(|p| p.into_inner())
}

/// The browser front end for a person.
pub struct WebJudge<'a> {
    shared: Shared,
    building: Building,
    n_features: usize,
    address: SocketAddr,
    stop: Box<dyn FnMut() -> bool + 'a>,
}

impl<'a> WebJudge<'a> {
    /// Serves the page on 127.0.0.1:`port` (0: any free port); `stop` is asked while waiting
    /// for an answer whether to give up.
    pub fn serve(
        port: u16,
        building: Building,
        stop: Box<dyn FnMut() -> bool + 'a>,
    ) -> Result<Self, Error> {
        let server = tiny_http::Server::http(("127.0.0.1", port))
            .map_err(|e| Error::Judge(format!("cannot serve the page on 127.0.0.1:{port}: {e}")))?;
        let address = server
            .server_addr()
            .to_ip()
            .ok_or_else(|| Error::Judge("the page's address is not an IP address".into()))?;
        let shared: Shared = Arc::default();
        let for_http = shared.clone();
        std::thread::spawn(move || {
            for request in server.incoming_requests() {
                respond(&for_http, request, address);
            }
        });
        let n_features = building.robots().first().map_or(0, |(_, m)| m.n_features());
        Ok(Self {
            shared,
            building,
            n_features,
            address,
            stop,
        })
    }

    /// Where the page is.
    pub fn url(&self) -> String {
        format!("http://{}/", self.address)
    }

    fn shown(&self, serial: u64, question: &VerdictQuestion) -> Shown {
        let (first, second) = &question.actions;
        let mdp = self.building.robot(&question.robot).ok();
        let svg = |actions: &[u16], label: &str| {
            let mdp = mdp?;
            let start = render::telling_start(&self.building, mdp, first, second);
            let behaviour = Behaviour::new(&self.building, mdp, actions)?;
            Some(behaviour.svg(
                start,
                &format!("{label}: {} ({})", question.robot, question.learner),
            ))
        };
        Shown {
            serial,
            learner: question.learner.clone(),
            robot: question.robot.clone(),
            progress: question.progress.to_string(),
            first_svg: svg(first, "behaviour 1"),
            second_svg: svg(second, "behaviour 2"),
            features: mdp.map(|m| m.feature_names().to_vec()).unwrap_or_else(|| {
                (1..=question.first.len())
                    .map(|i| format!("feature {i}"))
                    .collect()
            }),
            first: question.first.as_slice().to_vec(),
            second: question.second.as_slice().to_vec(),
        }
    }
}

impl Judge for WebJudge<'_> {
    fn n_features(&self) -> Option<usize> {
        Some(self.n_features)
    }

    fn waiting(&mut self, waiting: &[Waiting]) {
        lock(&self.shared).waiting = entries(waiting);
    }

    fn judge(&mut self, question: &VerdictQuestion) -> Result<Verdict, Error> {
        self.answer_on_page(question, None)
    }

    /// The queue on the page follows every learner that starts waiting while the person
    /// thinks, with how long each has waited.
    fn judge_watching(
        &mut self,
        question: &VerdictQuestion,
        waiting: &mut dyn FnMut() -> Vec<Waiting>,
    ) -> Result<Verdict, Error> {
        self.answer_on_page(question, Some(waiting))
    }
}

/// The queue as the page shows it.
fn entries(waiting: &[Waiting]) -> Vec<WaitingEntry> {
    waiting
        .iter()
        .map(|w| WaitingEntry {
            learner: w.learner.clone(),
            robot: w.robot.clone(),
            waited_s: w.waited.as_secs(),
        })
        .collect()
}

impl WebJudge<'_> {
    /// Shows `question` and waits for the person's answer, refreshing the queue from `waiting`
    /// (if given) as it waits.
    fn answer_on_page(
        &mut self,
        question: &VerdictQuestion,
        mut waiting: Option<&mut dyn FnMut() -> Vec<Waiting>>,
    ) -> Result<Verdict, Error> {
        let serial = {
            let mut board = lock(&self.shared);
            board.serial += 1;
            board.answer = None;
            let serial = board.serial;
            board.question = Some(self.shown(serial, question));
            serial
        };
        loop {
            let board = lock(&self.shared);
            let (mut board, _) = self
                .shared
                .1
                .wait_timeout(board, POLL)
                .unwrap_or_else(|p| p.into_inner());
            if let Some((answered, verdict)) = board.answer
                && answered == serial
            {
                board.question = None;
                board.answer = None;
                board.history.push(Answered {
                    serial,
                    learner: question.learner.clone(),
                    robot: question.robot.clone(),
                    answer: match verdict {
                        Verdict::PreferFirst => "behaviour 1",
                        Verdict::PreferSecond => "behaviour 2",
                        Verdict::Indifferent => "equally good",
                    },
                });
                return Ok(verdict);
            }
            drop(board);
            if let Some(waiting) = waiting.as_mut() {
                let now = entries(&waiting());
                lock(&self.shared).waiting = now;
            }
            if (self.stop)() {
                lock(&self.shared).question = None;
                return Err(Error::Stopped);
            }
        }
    }
}

/// Answers one HTTP request; failures to reply (a closed tab) are ignored.
fn respond(shared: &Shared, mut request: tiny_http::Request, address: SocketAddr) {
    let header = |name: &str, value: &str| {
        tiny_http::Header::from_bytes(name.as_bytes(), value.as_bytes()).ok()
    };
    let reply = |request: tiny_http::Request, code: u16, kind: &str, body: String| {
        let mut response = tiny_http::Response::from_string(body).with_status_code(code);
        if let Some(h) = header("Content-Type", kind) {
            response = response.with_header(h);
        }
        if let Some(h) = header("Cache-Control", "no-store") {
            response = response.with_header(h);
        }
        let _ = request.respond(response);
    };
    // Only this machine's names: a page elsewhere cannot reach us by rebinding a DNS name.
    let host_ok = request.headers().iter().any(|h| {
        h.field.equiv("Host") && {
            let host = h.value.as_str();
            host == address.to_string() || host == format!("localhost:{}", address.port())
        }
    });
    if !host_ok {
        return reply(request, 403, "text/plain", "forbidden host\n".into());
    }
    let url = request.url().to_string();
    match (request.method(), url.as_str()) {
        (tiny_http::Method::Get, "/") => {
            reply(request, 200, "text/html; charset=utf-8", PAGE.into())
        }
        (tiny_http::Method::Get, "/api/state") => {
            let body = serde_json::to_string(&*lock(shared)).unwrap_or_else(|_| "{}".into());
            reply(request, 200, "application/json", body)
        }
        (tiny_http::Method::Post, "/api/answer") => {
            let json = request.headers().iter().any(|h| {
                h.field.equiv("Content-Type") && h.value.as_str().starts_with("application/json")
            });
            let mut body = String::new();
            if !json
                || request
                    .as_reader()
                    .take(4096)
                    .read_to_string(&mut body)
                    .is_err()
            {
                return reply(request, 415, "text/plain", "send JSON\n".into());
            }
            match parse_answer(&body) {
                Ok((serial, verdict)) => {
                    let mut board = lock(shared);
                    let current = board.question.as_ref().map(|q| q.serial);
                    if current != Some(serial) {
                        drop(board);
                        return reply(
                            request,
                            409,
                            "text/plain",
                            "that question is no longer open\n".into(),
                        );
                    }
                    board.answer = Some((serial, verdict));
                    drop(board);
                    shared.1.notify_all();
                    reply(request, 200, "application/json", "{\"ok\":true}".into())
                }
                Err(message) => reply(request, 400, "text/plain", format!("{message}\n")),
            }
        }
        _ => reply(request, 404, "text/plain", "not found\n".into()),
    }
}

/// `{"serial": n, "answer": "1" | "2" | "="}`.
fn parse_answer(body: &str) -> Result<(u64, Verdict), String> {
    let value: serde_json::Value =
        serde_json::from_str(body).map_err(|e| format!("not JSON: {e}"))?;
    let serial = value["serial"].as_u64().ok_or("no serial")?;
    let verdict = match value["answer"].as_str() {
        Some("1") => Verdict::PreferFirst,
        Some("2") => Verdict::PreferSecond,
        Some("=") => Verdict::Indifferent,
        _ => return Err("answer must be \"1\", \"2\" or \"=\"".into()),
    };
    Ok((serial, verdict))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_are_parsed_strictly() {
        assert_eq!(
            parse_answer(r#"{"serial": 3, "answer": "2"}"#),
            Ok((3, Verdict::PreferSecond))
        );
        assert_eq!(
            parse_answer(r#"{"serial": 1, "answer": "="}"#),
            Ok((1, Verdict::Indifferent))
        );
        assert!(parse_answer(r#"{"serial": 1, "answer": "yes"}"#).is_err());
        assert!(parse_answer(r#"{"answer": "1"}"#).is_err());
        assert!(parse_answer("1").is_err());
    }
}
