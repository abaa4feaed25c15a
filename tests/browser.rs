//! The browser evaluator (`irle-evaluator --web`) end to end in a real headless Chromium
//! driven over WebDriver (Debian's `chromium` and `chromium-driver`): the test reads each
//! question off the page (with how far its `split` learner is), clicks the answer the paper's w1
//! evaluator would give, and checks the learner ends where the linear evaluator leads; and the
//! report of `irle reproduce --report` with every picture in it, each checked for labels on top
//! of each other. Screenshots go to `target/screenshots/`.
//!
//! Without Chromium the test says so and passes, unless `IRLE_REQUIRE_BROWSER` is set (as
//! `.ci/run` sets it), where a missing browser fails it.

use crate::harness::{
    Processes, TempDir, binary, check_learner_matches_with, free_port, in_process_result_with,
    learner_result, unique,
};
use base64::Engine;
use irle_learner::strategy::Strategy;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const TIMEOUT: Duration = Duration::from_secs(120);
const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
const W1: [f64; 3] = [-0.10, -0.15, -0.75];
/// The W3C WebDriver key of an element reference.
const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

/// A WebDriver session, deleted on drop.
struct Browser {
    base: String,
    session: String,
}

impl Browser {
    fn post(&self, path: &str, body: Value) -> Value {
        let url = format!("{}/session/{}{path}", self.base, self.session);
        let mut response = ureq::post(&url)
            .send_json(body)
            .unwrap_or_else(|e| panic!("WebDriver POST {path}: {e}"));
        response.body_mut().read_json::<Value>().unwrap()["value"].clone()
    }

    fn get(&self, path: &str) -> Value {
        let url = format!("{}/session/{}{path}", self.base, self.session);
        let mut response = ureq::get(&url)
            .call()
            .unwrap_or_else(|e| panic!("WebDriver GET {path}: {e}"));
        response.body_mut().read_json::<Value>().unwrap()["value"].clone()
    }

    fn script(&self, source: &str) -> Value {
        self.post("/execute/sync", json!({"script": source, "args": []}))
    }

    fn click(&self, css: &str) {
        let element = self.post("/element", json!({"using": "css selector", "value": css}));
        let id = element[ELEMENT]
            .as_str()
            .unwrap_or_else(|| panic!("no element {css}: {element}"))
            .to_string();
        self.post(&format!("/element/{id}/click"), json!({}));
    }

    fn screenshot(&self, path: &Path) {
        let png = base64::engine::general_purpose::STANDARD
            .decode(self.get("/screenshot").as_str().unwrap())
            .unwrap();
        std::fs::write(path, png).unwrap();
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = ureq::delete(&format!("{}/session/{}", self.base, self.session)).call();
    }
}

/// Where screenshots go: `target/screenshots/`.
fn screenshots() -> PathBuf {
    let dir = binary("irle")
        .parent()
        .and_then(Path::parent)
        .unwrap()
        .join("screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Whether the browser test can run; without Chromium it says so, or fails where
/// `IRLE_REQUIRE_BROWSER` asks for it.
fn browser_present() -> bool {
    if Path::new(CHROMIUM).exists() && Path::new(CHROMEDRIVER).exists() {
        return true;
    }
    assert!(
        !crate::harness::required(crate::harness::REQUIRE_BROWSER),
        "{} is set but {CHROMIUM} or {CHROMEDRIVER} is missing",
        crate::harness::REQUIRE_BROWSER
    );
    eprintln!("skipped: install Debian's chromium and chromium-driver to run the browser test");
    false
}

/// Starts chromedriver among `processes` and a headless Chromium session under it; the
/// profile directory lives as long as the returned guard.
fn start_browser(processes: &mut Processes) -> (Browser, TempDir) {
    let driver_port = free_port();
    processes.start(
        "chromedriver",
        Command::new(CHROMEDRIVER)
            .arg(format!("--port={driver_port}"))
            .stdout(Stdio::null()),
    );
    let base = format!("http://127.0.0.1:{driver_port}");
    let started = Instant::now();
    while ureq::get(&format!("{base}/status")).call().is_err() {
        assert!(started.elapsed() < TIMEOUT, "chromedriver did not start");
        std::thread::sleep(Duration::from_millis(50));
    }
    let profile = TempDir::new(&unique("chromium-profile"));
    let capabilities = json!({"capabilities": {"alwaysMatch": {
        "browserName": "chrome",
        "goog:chromeOptions": {"binary": CHROMIUM, "args": [
            "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--window-size=1500,1000", format!("--user-data-dir={}", profile.0.display()),
        ]}
    }}});
    let mut response = ureq::post(&format!("{base}/session"))
        .send_json(capabilities)
        .expect("chromium starts under chromedriver");
    let session = response.body_mut().read_json::<Value>().unwrap()["value"]["sessionId"]
        .as_str()
        .unwrap()
        .to_string();
    (Browser { base, session }, profile)
}

#[test]
fn a_person_clicking_in_the_browser_leads_a_learner_to_the_optimal_policy() {
    if !browser_present() {
        return;
    }
    let experiment = unique("web");
    let mut processes = Processes::new("web");
    let page = crate::harness::start_web_evaluator(&mut processes, &experiment);
    let (browser, _profile) = start_browser(&mut processes);
    browser.post("/url", json!({"url": page}));
    let mut args = crate::harness::learner_args(&experiment, "puller", "web", "puller-web");
    args.strategy = irle_learner::Strategy::Split;
    processes.start("learner", &mut crate::harness::learner(&args));
    let shots = screenshots();
    let (mut answered, mut last) = (0, None);
    let started = Instant::now();
    let stdout = loop {
        assert!(started.elapsed() < TIMEOUT, "{}", processes.all_logs());
        let question = browser.script(
            "const q = document.getElementById('question'); \
             return q.hidden ? null : [q.dataset.serial, q.dataset.first, q.dataset.second];",
        );
        if let Some(q) = question.as_array()
            && Some(q[0].clone()) != last
        {
            let mu = |v: &Value| -> Vec<f64> { serde_json::from_str(v.as_str().unwrap()).unwrap() };
            let value = |m: &[f64]| m.iter().zip(W1).map(|(a, w)| a * w).sum::<f64>();
            let margin = value(&mu(&q[1])) - value(&mu(&q[2]));
            if answered == 0 {
                browser.screenshot(&shots.join("web-evaluator-question.png"));
            }
            // The person sees how far the learner is: every answer so far is counted, and the
            // split strategy bounds the questions to come.
            let who = browser.script("return document.getElementById('who').textContent;");
            assert!(
                who.as_str()
                    .is_some_and(|w| w.contains(&format!("; {answered} answered, at most "))),
                "after {answered} answers the page says {who}"
            );
            let button = if margin.abs() < 1e-10 {
                "#answer-eq"
            } else if margin > 0.0 {
                "#answer-1"
            } else {
                "#answer-2"
            };
            browser.click(button);
            last = Some(q[0].clone());
            answered += 1;
        }
        if let Ok(Some(_)) = processes.try_exit("learner") {
            break processes.wait_exit("learner", TIMEOUT).1;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    // The history shows every answer.
    let started = Instant::now();
    while browser.script("return document.querySelectorAll('#history tr').length;")
        != json!(answered)
    {
        assert!(
            started.elapsed() < TIMEOUT,
            "the history never showed {answered} answers"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    browser.screenshot(&shots.join("web-evaluator-history.png"));
    check_learner_matches_with(&learner_result(&stdout), "puller", "w1", Strategy::Split);
    assert_eq!(
        answered,
        in_process_result_with("puller", "w1", Strategy::Split).1,
        "one click per question"
    );
}

/// Text boxes (on the screen, so rotated labels count as drawn) of every `<text>` on the page that overlap
/// another, as "a / b" pairs.
const OVERLAPPING_TEXT: &str = "
    const boxes = Array.from(document.querySelectorAll('text'))
        .filter(t => t.textContent.trim() !== '')
        .map(t => [t.textContent.trim(), t.getBoundingClientRect()]);
    const clash = [];
    for (let i = 0; i < boxes.length; i++) for (let j = i + 1; j < boxes.length; j++) {
        const [a, p] = boxes[i], [b, q] = boxes[j];
        const dx = Math.min(p.x + p.width, q.x + q.width) - Math.max(p.x, q.x);
        const dy = Math.min(p.y + p.height, q.y + q.height) - Math.max(p.y, q.y);
        if (dx > 1 && dy > 1) clash.push(a + ' / ' + b);
    }
    return clash;";

/// `irle reproduce --report DIR` writes a page that opens from disk with every picture drawn
/// and nothing fetched from the network; every picture opens on its own with no two labels on
/// top of each other. The report and each picture are saved as screenshots.
#[test]
fn the_report_and_every_picture_open_in_the_browser() {
    if !browser_present() {
        return;
    }
    let dir = TempDir::new(&unique("report"));
    let report = dir.0.join("report");
    let mut args = crate::harness::reproduce_args(crate::harness::DEFAULT_EXPERIMENT);
    (args.in_process, args.strategy) = (true, irle_learner::Strategy::Split);
    args.report = Some(report.clone());
    let output = crate::harness::run_with_timeout(&mut crate::harness::reproduce(args), TIMEOUT);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let mut processes = Processes::new("report");
    let (browser, _profile) = start_browser(&mut processes);
    let index = report.join("index.html");
    browser.post(
        "/url",
        json!({"url": format!("file://{}", index.display())}),
    );
    let images = browser.script(
        "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete && i.naturalWidth > 0]);",
    );
    let images = images.as_array().unwrap();
    // Table IV's heat map, and per learner (6) the regret plot and the simplex (k = 3).
    assert_eq!(images.len(), 1 + 6 * 2, "{images:?}");
    for image in images {
        assert_eq!(image[1], json!(true), "{image} did not load");
    }
    let fetched = browser.script(
        "return performance.getEntriesByType('resource').map(e => e.name).filter(n => !n.startsWith('file:'));",
    );
    assert_eq!(fetched, json!([]), "the report fetched from the network");
    let rows = browser.script("return document.querySelectorAll('table tr').length;");
    assert!(
        rows.as_u64().unwrap() > 20,
        "the report has {rows} table rows"
    );
    let shots = screenshots();
    let height = browser.script("return document.documentElement.scrollHeight;");
    let height = height.as_u64().unwrap_or(1000).min(16000);
    browser.post("/window/rect", json!({"width": 1500, "height": height}));
    browser.screenshot(&shots.join("report.png"));
    browser.post("/window/rect", json!({"width": 1200, "height": 900}));
    for image in images {
        let name = image[0].as_str().unwrap();
        browser.post(
            "/url",
            json!({"url": format!("file://{}", report.join(name).display())}),
        );
        assert_eq!(
            browser.script(OVERLAPPING_TEXT),
            json!([]),
            "labels overlap in {name}"
        );
        browser.screenshot(&shots.join(name.replace(".svg", ".png")));
    }
}
