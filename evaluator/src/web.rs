//! A person in a browser as the judge: `irle-evaluator --web` serves a page on 127.0.0.1
//! showing the two behaviours side by side (animated paths on the building), feature bars,
//! three answer buttons with keyboard shortcuts, the queue of waiting questions across
//! learners, and the answers so far. Answers go back over the same `verdict` service.
//!
//! The page polls `GET /api/state` and answers with `POST /api/answer` (`{"serial": n,
//! "answer": "1" | "2" | "="}`). Only the person with the printed URL may do either, as with
//! Jupyter: each start makes a random 128-bit token, printed in the URL (`/?token=...`); the page
//! sends it with every request (`X-Irle-Token`), and a request without it, from a foreign
//! `Origin` or `Host`, or (for an answer) whose content type is not exactly JSON is refused.

use crate::Error;
use crate::judge::{Judge, Waiting};
use crate::scene::{self, Differences, Scene, Seen};
use irle_common::Verdict;
use irle_common::wire::VerdictQuestion;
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
    /// Why the last answer was not saved (shown until the next answer), if it was not.
    notice: Option<String>,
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
    scene: Scene,
    n_features: Option<usize>,
    address: SocketAddr,
    token: Token,
    stop: Box<dyn FnMut() -> bool + 'a>,
}

impl<'a> WebJudge<'a> {
    /// Serves the page on 127.0.0.1:`port` (0: any free port), showing behaviours as `scene`
    /// knows them, taking questions of `n_features` features (`None`: any); `stop` is asked
    /// while waiting for an answer whether to give up.
    pub fn serve(
        port: u16,
        scene: Scene,
        n_features: Option<usize>,
        stop: Box<dyn FnMut() -> bool + 'a>,
    ) -> Result<Self, Error> {
        let server = tiny_http::Server::http(("127.0.0.1", port)).map_err(|e| {
            Error::Judge(format!(
                "cannot serve the page on 127.0.0.1:{port}: {e} (--port P serves it on another \
                     port; 0 takes any free one)"
            ))
        })?;
        let address = server
            .server_addr()
            .to_ip()
            .ok_or_else(|| Error::Judge("the page's address is not an IP address".into()))?;
        let token = Token::new()?;
        let shared: Shared = Arc::default();
        let for_http = shared.clone();
        let gate = Gate {
            address,
            token: token.clone(),
        };
        std::thread::spawn(move || {
            for request in server.incoming_requests() {
                respond(&for_http, request, &gate);
            }
        });
        Ok(Self {
            shared,
            scene,
            n_features,
            address,
            token,
            stop,
        })
    }

    /// Where the page is, with its token: the one address that opens it.
    pub fn url(&self) -> String {
        format!("http://{}/?token={}", self.address, self.token.0)
    }

    fn shown(&self, serial: u64, question: &VerdictQuestion) -> Shown {
        let (first, second) = &question.actions;
        let title = |label: &str| format!("{label}: {} ({})", question.robot, question.learner);
        let (first_svg, second_svg) = match self.scene.robot(&question.robot) {
            Seen::Drawn(building, mdp) => {
                let start = render::telling_start(building, mdp, first, second);
                let svg = |actions: &[u16], label: &str| {
                    Some(Behaviour::new(building, mdp, actions)?.svg(start, &title(label)))
                };
                (svg(first, "behaviour 1"), svg(second, "behaviour 2"))
            }
            Seen::Listed(mdp) => match scene::differences(mdp, first, second) {
                Some(found) => (
                    Some(moves_html(&found, 1, &title("behaviour 1"))),
                    Some(moves_html(&found, 2, &title("behaviour 2"))),
                ),
                None => (None, None),
            },
            Seen::Unknown => (None, None),
        };
        Shown {
            serial,
            learner: question.learner.clone(),
            robot: question.robot.clone(),
            progress: question.progress.to_string(),
            first_svg,
            second_svg,
            features: self
                .scene
                .feature_names(&question.robot, question.first.len()),
            first: question.first.as_slice().to_vec(),
            second: question.second.as_slice().to_vec(),
        }
    }
}

/// Behaviour `which` (1 or 2) of a model of one's own as an HTML table of its actions in the
/// states where the two behaviours differ.
fn moves_html(found: &Differences, which: usize, title: &str) -> String {
    if found.total == 0 {
        return format!(
            "<p>{}: the same action in every state</p>",
            render::escape(title)
        );
    }
    let mut html = format!(
        "<table class=\"moves\"><caption>{}</caption><tr><th>state</th><th>action</th></tr>",
        render::escape(title)
    );
    for row in &found.shown {
        let (state, action) = (render::escape(&row[0]), render::escape(&row[which]));
        html.push_str(&format!("<tr><td>{state}</td><td>{action}</td></tr>"));
    }
    html.push_str("</table>");
    let hidden = found.total - found.shown.len();
    if hidden > 0 {
        let more = irle_common::cli::count(hidden, "more state");
        html.push_str(&format!("<p>and {more} where they differ</p>"));
    }
    html
}

impl Judge for WebJudge<'_> {
    fn n_features(&self) -> Option<usize> {
        self.n_features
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

    fn not_saved(&mut self, message: &str) {
        let mut board = lock(&self.shared);
        board.history.pop();
        board.notice = Some(message.to_string());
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
                board.notice = None;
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

/// A random secret of 128 bits, in hex.
#[derive(Debug, Clone)]
struct Token(String);

impl Token {
    /// A fresh token from the kernel's random source.
    fn new() -> Result<Self, Error> {
        let mut bytes = [0u8; 16];
        std::fs::File::open("/dev/urandom")
            .and_then(|mut f| f.read_exact(&mut bytes))
            .map_err(|e| {
                Error::Judge(format!("cannot make the page's token: /dev/urandom: {e}"))
            })?;
        Ok(Self(bytes.iter().map(|b| format!("{b:02x}")).collect()))
    }

    /// Whether `given` is this token (in time independent of where they differ).
    fn is(&self, given: &str) -> bool {
        let (a, b) = (self.0.as_bytes(), given.as_bytes());
        a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
    }
}

/// What a request must show to be let in: this page's address and its token.
struct Gate {
    address: SocketAddr,
    token: Token,
}

impl Gate {
    /// The names this page answers to (`Host`), and with a scheme the origins (`Origin`).
    fn hosts(&self) -> [String; 2] {
        [
            self.address.to_string(),
            format!("localhost:{}", self.address.port()),
        ]
    }

    /// Why `request` for `path` (with `query`) is refused, if it is: a foreign host or origin,
    /// no token or a wrong one.
    fn refusal(&self, request: &tiny_http::Request, path: &str, query: &str) -> Option<String> {
        let header = |name: &'static str| {
            request
                .headers()
                .iter()
                .find(|h| h.field.equiv(name))
                .map(|h| h.value.as_str().to_string())
        };
        let hosts = self.hosts();
        // Only this machine's names: a page elsewhere cannot reach us by rebinding a DNS name.
        if !header("Host").is_some_and(|h| hosts.contains(&h)) {
            return Some("forbidden host".into());
        }
        if let Some(origin) = header("Origin")
            && !hosts.iter().any(|h| origin == format!("http://{h}"))
        {
            return Some(format!("forbidden origin {origin:?}"));
        }
        let given = match path {
            "/" => query_token(query),
            _ => header("X-Irle-Token"),
        };
        match given {
            Some(token) if self.token.is(&token) => None,
            _ => Some("no token or a wrong one: open the address irle-evaluator printed".into()),
        }
    }
}

/// The `token` parameter of a URL's query.
fn query_token(query: &str) -> Option<String> {
    query
        .split('&')
        .find_map(|pair| pair.strip_prefix("token="))
        .map(str::to_string)
}

/// Whether a `Content-Type` is exactly JSON (parameters such as a charset allowed).
fn is_json(content_type: &str) -> bool {
    let kind = content_type.split(';').next().unwrap_or("");
    kind.trim().eq_ignore_ascii_case("application/json")
}

/// Answers one HTTP request; failures to reply (a closed tab) are ignored.
fn respond(shared: &Shared, mut request: tiny_http::Request, gate: &Gate) {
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
    let full = request.url().to_string();
    let (url, query) = full.split_once('?').unwrap_or((full.as_str(), ""));
    if let Some(why) = gate.refusal(&request, url, query) {
        tracing::warn!(url, "web page: refused a request: {why}");
        return reply(request, 403, "text/plain", format!("{why}\n"));
    }
    match (request.method(), url) {
        (tiny_http::Method::Get, "/") => {
            reply(request, 200, "text/html; charset=utf-8", PAGE.into())
        }
        (tiny_http::Method::Get, "/api/state") => {
            let body = serde_json::to_string(&*lock(shared)).unwrap_or_else(|_| "{}".into());
            reply(request, 200, "application/json", body)
        }
        (tiny_http::Method::Post, "/api/answer") => {
            let json = request
                .headers()
                .iter()
                .any(|h| h.field.equiv("Content-Type") && is_json(h.value.as_str()));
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
    fn a_model_of_ones_own_is_a_table_of_the_differing_states_escaped() {
        let row = |state: &str, a: &str, b: &str| [state.to_string(), a.into(), b.into()];
        let found = Differences {
            shown: vec![row("s<1>", "left", "down"), row("s2", "up", "right&")],
            total: 5,
        };
        let first = moves_html(&found, 1, "behaviour 1: lake (lake-env)");
        assert!(
            first.contains("<td>s&lt;1&gt;</td><td>left</td>"),
            "{first}"
        );
        assert!(first.contains("<td>s2</td><td>up</td>"), "{first}");
        assert!(first.contains("and 3 more states"), "{first}");
        let second = moves_html(&found, 2, "behaviour 2");
        assert!(second.contains("<td>right&amp;</td>"), "{second}");
        let none = Differences {
            shown: Vec::new(),
            total: 0,
        };
        assert!(moves_html(&none, 1, "b").contains("the same action in every state"));
    }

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

    #[test]
    fn only_json_is_json() {
        assert!(is_json("application/json"));
        assert!(is_json("application/json; charset=utf-8"));
        assert!(!is_json("application/jsonfoo"));
        assert!(!is_json("text/plain"));
        assert!(!is_json("application/x-www-form-urlencoded"));
    }

    #[test]
    fn tokens_are_random_and_compared_whole() {
        let (a, b) = (Token::new().unwrap(), Token::new().unwrap());
        assert_eq!(a.0.len(), 32, "128 bits in hex");
        assert_ne!(a.0, b.0);
        assert!(a.is(&a.0.clone()));
        assert!(!a.is(&b.0));
        assert!(!a.is(&a.0[..31]));
        assert!(!a.is(""));
        assert_eq!(query_token("a=1&token=xyz"), Some("xyz".into()));
        assert_eq!(query_token("tokens=xyz"), None);
    }
}
