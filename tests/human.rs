//! A person as the evaluator: the terminal front end (`irle-evaluator --human`) driven by a
//! script that reads the screen and answers as the paper's w1 evaluator would.

use crate::harness::{
    Processes, check_learner_matches_in_process, in_process_result, learner_result, unique,
};
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::Duration;

const TIMEOUT: Duration = Duration::from_secs(120);
const W1: [f64; 3] = [-0.10, -0.15, -0.75];

/// Parses `[a, b, c]`.
fn vector(text: &str) -> Vec<f64> {
    text.trim()
        .trim_start_matches('[')
        .trim_end_matches(']')
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect()
}

/// Reads each screen, answers as w1 would; returns every screen it saw.
fn w1_person(evaluator: &mut std::process::Child) -> std::thread::JoinHandle<Vec<String>> {
    let (mut keyboard, screen) = (
        evaluator.stdin.take().unwrap(),
        evaluator.stdout.take().unwrap(),
    );
    std::thread::spawn(move || {
        let mut screens = Vec::new();
        let mut current = String::new();
        let mut exact: Option<(Vec<f64>, Vec<f64>)> = None;
        for line in BufReader::new(screen).lines() {
            let Ok(line) = line else { break };
            current.push_str(&line);
            current.push('\n');
            if let Some(rest) = line.trim().strip_prefix("exact mu: ") {
                let (a, b) = rest.split_once(" vs ").unwrap();
                exact = Some((vector(a), vector(b)));
            }
            if line.starts_with("Which do you prefer?") {
                let (a, b) = exact.take().expect("the screen shows both mu");
                let value = |mu: &[f64]| mu.iter().zip(W1).map(|(m, w)| m * w).sum::<f64>();
                let margin = value(&a) - value(&b);
                let answer = if margin.abs() < 1e-10 {
                    "="
                } else if margin > 0.0 {
                    "1"
                } else {
                    "2"
                };
                if writeln!(keyboard, "{answer}").is_err() {
                    break;
                }
                screens.push(std::mem::take(&mut current));
            }
        }
        screens
    })
}

fn learner(experiment: &str, robot: &str) -> Command {
    let name = format!("{robot}-human");
    crate::harness::learner(&crate::harness::learner_args(
        experiment, robot, "human", &name,
    ))
}

/// Two learners ask one person concurrently; both end where the linear w1 evaluator leads.
#[test]
fn a_scripted_person_at_the_terminal_gives_the_linear_evaluators_result() {
    let experiment = unique("human");
    let mut processes = Processes::new("human");
    let simulator = crate::harness::simulator_args(&experiment);
    processes.start(
        "simulator",
        &mut crate::harness::server("irle-simulator", &simulator),
    );
    let human = irle_evaluator::cli::Args {
        human: true,
        ..crate::harness::evaluator_args(&experiment)
    };
    let evaluator = processes.start(
        "person",
        crate::harness::typed("irle-evaluator", &human)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped()),
    );
    let person = w1_person(evaluator);
    processes.start("puller", &mut learner(&experiment, "puller"));
    processes.start("crawler", &mut learner(&experiment, "crawler"));
    let mut questions = 0;
    for robot in ["puller", "crawler"] {
        let (status, stdout) = processes.wait_exit(robot, TIMEOUT);
        assert!(status.success(), "{}", processes.all_logs());
        check_learner_matches_in_process(&learner_result(&stdout), robot, "w1");
        questions += in_process_result(robot, "w1").1;
    }
    processes.kill("person");
    let screens = person.join().unwrap();
    assert_eq!(
        screens.len(),
        questions,
        "one screen per question of the two learners"
    );
    let first = &screens[0];
    for needle in [
        "Question 1 from learner",
        "Behaviour 1",
        "Behaviour 2",
        "floor  2",
        "walk",
        "door",
        "stair",
    ] {
        assert!(
            first.contains(needle),
            "{needle:?} not on the first screen:\n{first}"
        );
    }
}

/// The web page's queue shows the learners that start waiting while the person is still
/// thinking about another learner's question, with how long each has waited.
#[test]
fn the_web_queue_shows_newcomers_while_a_question_is_open() {
    let experiment = unique("web-queue");
    let mut processes = Processes::new("web-queue");
    let page = crate::harness::start_web_evaluator(&mut processes, &experiment);
    let (base, token) = crate::harness::page_parts(&page);
    let state = || crate::harness::page_state(&base, &token);
    let web_learner = |robot: &str| {
        let mut args =
            crate::harness::learner_args(&experiment, robot, "web", &format!("{robot}-web"));
        args.service.wait_timeout = irle_ipc::settings::DEFAULT_WAIT_TIMEOUT;
        let mut command = crate::harness::typed("irle-learner", &args);
        command.stdout(Stdio::null());
        command
    };
    let until = |what: &str, done: &dyn Fn(&serde_json::Value) -> bool| {
        let started = std::time::Instant::now();
        loop {
            let now = state();
            if done(&now) {
                return now;
            }
            assert!(started.elapsed() < TIMEOUT, "never {what}: {now}");
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    processes.start("walker", &mut web_learner("walker"));
    until("a question from the walker", &|s| {
        s["question"]["learner"] == "walker-web"
    });
    processes.start("puller", &mut web_learner("puller"));
    processes.start("crawler", &mut web_learner("crawler"));
    let now = until("the puller and the crawler in the queue", &|s| {
        s["waiting"].as_array().is_some_and(|w| {
            ["puller-web", "crawler-web"]
                .iter()
                .all(|name| w.iter().any(|e| e["learner"] == *name))
        })
    });
    // Nobody answered: the walker's question is still the open one.
    assert_eq!(now["question"]["learner"], "walker-web", "{now}");
    let entry = now["waiting"]
        .as_array()
        .and_then(|w| w.iter().find(|e| e["learner"] == "puller-web"))
        .cloned()
        .unwrap();
    assert!(entry["waited_s"].as_u64().is_some(), "{entry}");
    assert_eq!(entry["robot"], "puller");
}

/// One raw HTTP/1.1 request to the page at `base` (`http://HOST:PORT/`): its status code.
fn status_of(base: &str, method: &str, path: &str, headers: &[(&str, &str)], body: &str) -> u16 {
    let host = base.trim_start_matches("http://").trim_end_matches('/');
    let mut stream = std::net::TcpStream::connect(host).expect("the page listens");
    stream.set_read_timeout(Some(TIMEOUT)).unwrap();
    let mut request = format!("{method} {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n");
    for (name, value) in headers {
        request.push_str(&format!("{name}: {value}\r\n"));
    }
    request.push_str(&format!("Content-Length: {}\r\n\r\n{body}", body.len()));
    stream.write_all(request.as_bytes()).unwrap();
    let mut response = String::new();
    let _ = std::io::Read::read_to_string(&mut stream, &mut response);
    let status = response.split_whitespace().nth(1).unwrap_or("");
    status
        .parse()
        .unwrap_or_else(|_| panic!("no status: {response}"))
}

/// With a question open, only the page's own requests are let in: they carry the token of the
/// printed URL, come from its origin (or none), and answer in JSON. Others are refused (4xx)
/// and answer nothing.
#[test]
fn the_page_lets_in_only_its_token_its_origin_and_json() {
    let experiment = unique("web-token");
    let mut processes = Processes::new("web-token");
    let page = crate::harness::start_web_evaluator(&mut processes, &experiment);
    let (base, token) = crate::harness::page_parts(&page);
    let mut args = crate::harness::learner_args(&experiment, "walker", "web", "walker-web");
    args.service.wait_timeout = irle_ipc::settings::DEFAULT_WAIT_TIMEOUT;
    let mut learner = crate::harness::typed("irle-learner", &args);
    processes.start("walker", learner.stdout(Stdio::null()));
    let state = || crate::harness::page_state(&base, &token);
    let started = std::time::Instant::now();
    let serial = loop {
        if let Some(serial) = state()["question"]["serial"].as_u64() {
            break serial;
        }
        assert!(started.elapsed() < TIMEOUT, "no question opened");
        std::thread::sleep(Duration::from_millis(50));
    };
    let answer = format!(r#"{{"serial":{serial},"answer":"1"}}"#);
    let (json, with_token) = (
        ("Content-Type", "application/json"),
        ("X-Irle-Token", token.as_str()),
    );
    let wrong = ("X-Irle-Token", "00000000000000000000000000000000");
    let ask = |method, path: &str, headers: &[(&str, &str)], body| {
        status_of(&base, method, path, headers, body)
    };
    assert_eq!(
        ask("GET", "/api/state", &[], ""),
        403,
        "state without the token"
    );
    assert_eq!(ask("GET", "/api/state", &[wrong], ""), 403, "a wrong token");
    assert_eq!(ask("GET", "/", &[], ""), 403, "the page without the token");
    assert_eq!(ask("GET", &format!("/?token={token}"), &[], ""), 200);
    assert_eq!(ask("POST", "/api/answer", &[json], &answer), 403);
    let foreign = ("Origin", "http://evil.example");
    assert_eq!(
        ask("POST", "/api/answer", &[json, with_token, foreign], &answer),
        403,
        "a foreign origin"
    );
    for kind in ["application/jsonfoo", "text/plain"] {
        let typed = ("Content-Type", kind);
        assert_eq!(
            ask("POST", "/api/answer", &[typed, with_token], &answer),
            415,
            "{kind}"
        );
    }
    let now = state();
    assert_eq!(now["question"]["serial"].as_u64(), Some(serial), "{now}");
    assert_eq!(now["history"].as_array().map(Vec::len), Some(0), "{now}");
    // The page's own answer: its origin, its token, JSON.
    let origin = format!(
        "http://{}",
        base.trim_start_matches("http://").trim_end_matches('/')
    );
    assert_eq!(
        ask(
            "POST",
            "/api/answer",
            &[json, with_token, ("Origin", &origin)],
            &answer
        ),
        200
    );
}

/// A person whose input closes while a question is shown (Ctrl-D) ends the evaluator, the
/// question unanswered, rather than failing it and every question after it: the learner waits,
/// and when the person is back (a new evaluator under the name) it asks again and ends where
/// the linear w1 evaluator leads. At the terminal (`--human`) and on a pipe (`--stdin`).
#[test]
fn a_closed_input_ends_the_evaluator_and_the_learner_waits_for_the_person() {
    let w1_stream = |child: &mut std::process::Child| {
        let never = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        crate::multi_process::scripted_person(child, never, Duration::ZERO)
    };
    let cases: [(&str, FrontEnd, &str, Person); 2] = [
        (
            "Which do you prefer?",
            |args| args.human = true,
            "the person's input closed",
            w1_person,
        ),
        (
            "{",
            |args| args.stdin = true,
            "standard input closed",
            w1_stream,
        ),
    ];
    for (prompt, front_end, said, answer_as_w1) in cases {
        let experiment = unique("closed");
        let mut evaluator = crate::harness::evaluator_args(&experiment);
        front_end(&mut evaluator);
        evaluator.name = Some("human".into());
        closed_then_back(&experiment, &evaluator, prompt, said, answer_as_w1);
    }
}

/// What makes an evaluator's arguments one front end (`--human`, `--stdin`).
type FrontEnd = fn(&mut irle_evaluator::cli::Args);

/// Someone who answers at an evaluator's input; the thread returns the questions it saw.
type Person = fn(&mut std::process::Child) -> std::thread::JoinHandle<Vec<String>>;

/// One case of [`a_closed_input_ends_the_evaluator_and_the_learner_waits_for_the_person`]:
/// the input of the evaluator of `args` closes once a line starting with `prompt` is shown; it
/// must end saying `said`, and `back` then answers the learner's question again.
fn closed_then_back(
    experiment: &str,
    args: &irle_evaluator::cli::Args,
    prompt: &str,
    said: &str,
    back: Person,
) {
    let mut processes = Processes::new("closed");
    let simulator = crate::harness::simulator_args(experiment);
    processes.start(
        "simulator",
        &mut crate::harness::server("irle-simulator", &simulator),
    );
    let person = || {
        let mut command = crate::harness::typed("irle-evaluator", args);
        command.stdin(Stdio::piped()).stdout(Stdio::piped());
        command
    };
    let gone = processes.start("gone", &mut person());
    let (keyboard, screen) = (gone.stdin.take().unwrap(), gone.stdout.take().unwrap());
    processes.start("puller", &mut learner(experiment, "puller"));
    let (shown, seen) = std::sync::mpsc::channel();
    let prompt = prompt.to_string();
    std::thread::spawn(move || {
        let lines = BufReader::new(screen).lines().map_while(Result::ok);
        for line in lines.filter(|line| line.starts_with(&prompt)) {
            let _ = shown.send(line);
        }
    });
    let asked = seen.recv_timeout(TIMEOUT);
    assert!(asked.is_ok(), "no question shown: {}", processes.all_logs());
    drop(keyboard);
    let (status, _) = processes.wait_exit("gone", TIMEOUT);
    let log = processes.log("gone");
    assert!(status.success() && log.contains(said), "{log}");
    processes.wait_for_log("puller", "went away before answering", TIMEOUT);
    let answers = back(processes.start("back", &mut person()));
    let (status, stdout) = processes.wait_exit("puller", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    check_learner_matches_in_process(&learner_result(&stdout), "puller", "w1");
    processes.kill("back");
    assert!(!answers.join().unwrap().is_empty());
}
