//! Shared helpers: finding the workspace's binaries, starting them from typed command lines,
//! and running them with a timeout.

use irle_common::cli::CommandLine;
use irle_ipc::ServiceArgs;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The path of a workspace binary, next to this test executable's `deps/` directory.
///
/// Cargo only sets `CARGO_BIN_EXE_*` for binaries of the package under test, so the README's
/// test command builds the binaries first and the tests look for them here.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary knows its own path");
    let dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("test binary lives in target/<profile>/deps");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: run `cargo build --release --workspace` before the tests",
        path.display()
    );
    path
}

/// Set (as `.ci/run` sets it), the browser test fails instead of skipping without Chromium.
pub const REQUIRE_BROWSER: &str = "IRLE_REQUIRE_BROWSER";

/// Set (as `.ci/run` sets it), the solver benchmark's smoke run must run its scipy baseline.
pub const REQUIRE_SCIPY: &str = "IRLE_REQUIRE_SCIPY";

/// Whether the environment variable `switch` (one of the `REQUIRE_*` above) is set.
pub fn required(switch: &str) -> bool {
    std::env::var_os(switch).is_some()
}

/// A command running the workspace binary `name` with the flags that parse into `args`.
pub fn typed(name: &str, args: &impl CommandLine) -> Command {
    let mut command = Command::new(binary(name));
    command.args(args.to_args().expect("typed arguments write as flags"));
    command
}

/// The flags every process of a test shares: its experiment, the rest at the defaults.
pub fn service(experiment: &str) -> ServiceArgs {
    ServiceArgs {
        experiment: experiment.to_string(),
        ..ServiceArgs::default()
    }
}

/// An `irle-simulator` of `experiment` serving the embedded building.
pub fn simulator_args(experiment: &str) -> irle_simulator::cli::Args {
    irle_simulator::cli::Args {
        service: service(experiment),
        building: None,
        mdp: Vec::new(),
    }
}

/// An `irle-evaluator` of `experiment` with every flag at its default (no judge chosen yet).
pub fn evaluator_args(experiment: &str) -> irle_evaluator::cli::Args {
    let mut args: irle_evaluator::cli::Args = clap::Parser::parse_from(["irle-evaluator"]);
    args.service = service(experiment);
    args
}

/// An `irle-evaluator` of `experiment` judging as the building's objective `objective`.
pub fn objective_args(experiment: &str, objective: &str) -> irle_evaluator::cli::Args {
    irle_evaluator::cli::Args {
        objective: Some(objective.to_string()),
        ..evaluator_args(experiment)
    }
}

/// An `irle-evaluator` of `experiment` judging with `weights`.
pub fn weights_args(experiment: &str, weights: &[f64]) -> irle_evaluator::cli::Args {
    let text: Vec<String> = weights.iter().map(f64::to_string).collect();
    irle_evaluator::cli::Args {
        weights: Some(text.join(",")),
        ..evaluator_args(experiment)
    }
}

/// An `irle-learner` called `name` of `experiment` learning `robot` from `evaluator`, that
/// waits a minute at most for a peer and does not linger.
pub fn learner_args(
    experiment: &str,
    robot: &str,
    evaluator: &str,
    name: &str,
) -> irle_learner::cli::Args {
    let mut args = irle_learner::cli::Args::new(robot, evaluator);
    args.service = ServiceArgs {
        wait_timeout: 60,
        ..service(experiment)
    };
    args.name = Some(name.to_string());
    args.linger = 0.0;
    args
}

/// The command of the learner `args`, its result line on a pipe.
pub fn learner(args: &irle_learner::cli::Args) -> Command {
    let mut command = typed("irle-learner", args);
    command.stdout(Stdio::piped());
    command
}

/// The command of a server (simulator, evaluator) `name` with `args`, its stdout dropped.
pub fn server(name: &str, args: &impl CommandLine) -> Command {
    let mut command = typed(name, args);
    command.stdout(Stdio::null());
    command
}

/// `irle reproduce` of `experiment` with every other flag at its default.
pub fn reproduce_args(experiment: &str) -> irle_launcher::cli::ReproduceArgs {
    let irle_launcher::cli::Args { command } = clap::Parser::parse_from(["irle", "reproduce"]);
    let irle_launcher::cli::Command::Reproduce(mut args) = command else {
        unreachable!("irle reproduce parses as reproduce");
    };
    args.service = service(experiment);
    *args
}

/// The experiment name a process has without `--experiment`.
pub const DEFAULT_EXPERIMENT: &str = irle_ipc::settings::DEFAULT_EXPERIMENT;

/// `irle experiment FILE` as `experiment`, its JSON file, report directory and durability
/// flags set by `set`.
pub fn experiment_command(
    file: impl Into<PathBuf>,
    experiment: &str,
    set: impl FnOnce(
        &mut Option<PathBuf>,
        &mut Option<PathBuf>,
        &mut irle_launcher::cli::DurabilityArgs,
    ),
) -> irle_launcher::cli::Command {
    let path = file.into();
    let parsed: irle_launcher::cli::Args = clap::Parser::parse_from([
        std::ffi::OsString::from("irle"),
        "experiment".into(),
        path.into(),
    ]);
    let irle_launcher::cli::Command::Experiment {
        file,
        mut json,
        mut report,
        mut durability,
        ..
    } = parsed.command
    else {
        unreachable!("irle experiment parses as experiment");
    };
    set(&mut json, &mut report, &mut durability);
    irle_launcher::cli::Command::Experiment {
        file,
        service: service(experiment),
        json,
        report,
        durability,
    }
}

/// The `irle` command with `flags`.
pub fn irle_with(flags: Vec<String>) -> Command {
    let mut command = Command::new(binary("irle"));
    command.args(flags);
    command
}

/// The `irle` command running `command`.
pub fn irle(command: irle_launcher::cli::Command) -> Command {
    typed("irle", &irle_launcher::cli::Args { command })
}

/// The `irle` command running `irle reproduce` with `args`.
pub fn reproduce(args: irle_launcher::cli::ReproduceArgs) -> Command {
    irle(irle_launcher::cli::Command::Reproduce(Box::new(args)))
}

/// Runs a command to completion, killing it if it takes longer than `timeout`.
pub fn run_with_timeout(command: &mut Command, timeout: Duration) -> Output {
    let mut child = command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts");
    let started = Instant::now();
    loop {
        match child.try_wait().expect("the child can be waited for") {
            Some(_) => {
                return child
                    .wait_with_output()
                    .expect("the child's output can be read");
            }
            None if started.elapsed() > timeout => {
                let _ = child.kill();
                let output = child
                    .wait_with_output()
                    .expect("the killed child can be reaped");
                panic!(
                    "{command:?} did not finish within {timeout:?}; stderr: {}",
                    String::from_utf8_lossy(&output.stderr)
                );
            }
            None => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

/// A TCP port on 127.0.0.1 free a moment ago.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("the loopback interface has a free port")
}

/// A fresh directory under the system temp dir, unique to this test, removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    /// Creates `irle-test-<name>-<pid>`.
    pub fn new(name: &str) -> Self {
        let path = std::env::temp_dir().join(format!("irle-test-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("the temp dir can be created");
        Self(path)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A name unique to this test process and call, for experiments and temp files.
pub fn unique(name: &str) -> String {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    format!(
        "t{}-{}-{name}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    )
}

/// Processes a test started: stopped (SIGTERM, then SIGKILL) when dropped; their stderr goes
/// to files so a failing test can show it.
pub struct Processes {
    dir: TempDir,
    children: Vec<(String, std::process::Child)>,
}

impl Processes {
    /// An empty set whose logs live in a fresh temp dir.
    pub fn new(name: &str) -> Self {
        Self {
            dir: TempDir::new(&unique(name)),
            children: Vec::new(),
        }
    }

    /// The path of a process's stderr log.
    pub fn log_path(&self, label: &str) -> PathBuf {
        self.dir.0.join(format!("{label}.stderr"))
    }

    /// Starts `command` under `label`, stderr to its log; stdout/stdin as the command says.
    pub fn start(&mut self, label: &str, command: &mut Command) -> &mut std::process::Child {
        let log = std::fs::File::create(self.log_path(label)).expect("the log file can be created");
        let child = command
            .stderr(Stdio::from(log))
            .spawn()
            .unwrap_or_else(|e| panic!("{label} does not start: {e}"));
        self.children.push((label.to_string(), child));
        &mut self.children.last_mut().expect("just pushed").1
    }

    /// The stderr written so far by `label`.
    pub fn log(&self, label: &str) -> String {
        std::fs::read_to_string(self.log_path(label)).unwrap_or_default()
    }

    /// Waits until `label`'s stderr contains `needle`, at most `timeout`.
    pub fn wait_for_log(&self, label: &str, needle: &str, timeout: Duration) {
        let started = Instant::now();
        while !self.log(label).contains(needle) {
            assert!(
                started.elapsed() < timeout,
                "{label} did not print {needle:?} within {timeout:?}; it printed:\n{}",
                self.log(label)
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for `label` to exit, at most `timeout`, and returns its stdout if it was piped.
    pub fn wait_exit(
        &mut self,
        label: &str,
        timeout: Duration,
    ) -> (std::process::ExitStatus, String) {
        let index = self
            .children
            .iter()
            .position(|(l, _)| l == label)
            .expect("a started label");
        let started = Instant::now();
        loop {
            let child = &mut self.children[index].1;
            if let Some(status) = child.try_wait().expect("the child can be waited for") {
                let mut stdout = String::new();
                if let Some(mut pipe) = child.stdout.take() {
                    use std::io::Read;
                    let _ = pipe.read_to_string(&mut stdout);
                }
                return (status, stdout);
            }
            assert!(
                started.elapsed() < timeout,
                "{label} did not exit within {timeout:?}; it printed:\n{}",
                self.log(label)
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Whether `label` has exited (without waiting).
    pub fn try_exit(&mut self, label: &str) -> std::io::Result<Option<std::process::ExitStatus>> {
        match self.children.iter_mut().find(|(l, _)| l == label) {
            Some((_, child)) => child.try_wait(),
            None => Ok(None),
        }
    }

    /// Sends `signal` to `label` (e.g. SIGSTOP, SIGCONT).
    pub fn signal(&mut self, label: &str, signal: i32) {
        if let Some((_, child)) = self.children.iter_mut().find(|(l, _)| l == label)
            && let Ok(None) = child.try_wait()
        {
            // SAFETY: kill(2) on a child this test spawned and has not reaped.
            unsafe {
                libc::kill(child.id() as libc::pid_t, signal);
            }
        }
    }

    /// Kills `label` with SIGKILL (a crash) and reaps it.
    pub fn kill(&mut self, label: &str) {
        if let Some((_, child)) = self.children.iter_mut().find(|(l, _)| l == label) {
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// Every log, labelled, for a failure message.
    pub fn all_logs(&self) -> String {
        self.children
            .iter()
            .map(|(label, _)| format!("--- {label}\n{}", self.log(label)))
            .collect()
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        for (_, child) in &mut self.children {
            if let Ok(None) = child.try_wait() {
                // SAFETY: kill(2) on a child this test spawned and has not reaped.
                unsafe {
                    libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
                }
            }
        }
        let started = Instant::now();
        for (_, child) in &mut self.children {
            while let Ok(None) = child.try_wait() {
                if started.elapsed() > Duration::from_secs(5) {
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
}

/// The JSON line an `irle-learner` prints last.
pub fn learner_result(stdout: &str) -> serde_json::Value {
    serde_json::from_str(stdout.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("learner printed no result ({e}): {stdout:?}"))
}

/// Starts a simulator and an `irle-evaluator --web` (named `web`, any free port) for
/// `experiment`; the page's address.
pub fn start_web_evaluator(processes: &mut Processes, experiment: &str) -> String {
    processes.start(
        "simulator",
        &mut server("irle-simulator", &simulator_args(experiment)),
    );
    let web = irle_evaluator::cli::Args {
        web: true,
        port: 0,
        ..evaluator_args(experiment)
    };
    processes.start("evaluator", &mut server("irle-evaluator", &web));
    processes.wait_for_log(
        "evaluator",
        "answer in a browser at",
        Duration::from_secs(120),
    );
    processes
        .log("evaluator")
        .lines()
        .find_map(|l| {
            l.split("answer in a browser at ")
                .nth(1)
                .map(str::to_string)
        })
        .expect("the evaluator names its page")
}

/// The page's base address (ending in `/`) and its token, from the URL the evaluator printed.
pub fn page_parts(page: &str) -> (String, String) {
    let (base, token) = page
        .split_once("?token=")
        .expect("the printed URL carries the page's token");
    (base.to_string(), token.to_string())
}

/// The page's state (`GET /api/state` with its token), from its base address and token.
pub fn page_state(base: &str, token: &str) -> serde_json::Value {
    ureq::get(&format!("{base}api/state"))
        .header("X-Irle-Token", token)
        .call()
        .expect("the page answers its token")
        .body_mut()
        .read_json()
        .expect("the state is JSON")
}

/// What the same learner computes in one process (paper strategy).
pub fn in_process_result(robot: &str, objective: &str) -> (Vec<f64>, usize) {
    in_process_result_with(robot, objective, irle_learner::strategy::Strategy::Paper)
}

/// What the same learner computes in one process with `strategy`.
pub fn in_process_result_with(
    robot: &str,
    objective: &str,
    strategy: irle_learner::strategy::Strategy,
) -> (Vec<f64>, usize) {
    let building = irle_simulator::Building::embedded_default().unwrap();
    let r = building
        .robots()
        .iter()
        .position(|(id, _)| id.as_str() == robot)
        .unwrap();
    let o = building
        .objectives()
        .iter()
        .position(|(id, _)| id.as_str() == objective)
        .unwrap();
    let learning = irle_launcher::experiment::Learning::of(strategy);
    let report = irle_launcher::experiment::learn_in_process(&building, r, o, &learning).unwrap();
    (report.weights.as_slice().to_vec(), report.queries.len())
}

/// A learner's result equals the in-process run of the same robot and objective (paper strategy).
pub fn check_learner_matches_in_process(result: &serde_json::Value, robot: &str, objective: &str) {
    check_learner_matches_with(
        result,
        robot,
        objective,
        irle_learner::strategy::Strategy::Paper,
    );
}

/// A learner's result equals the in-process run of the same robot, objective and strategy.
pub fn check_learner_matches_with(
    result: &serde_json::Value,
    robot: &str,
    objective: &str,
    strategy: irle_learner::strategy::Strategy,
) {
    let (weights, queries) = in_process_result_with(robot, objective, strategy);
    assert_eq!(result["state"], "done", "{result}");
    let got: Vec<f64> = result["weights"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(
        got, weights,
        "{robot} {objective}: weights differ from the in-process run"
    );
    assert_eq!(
        result["queries"].as_u64(),
        Some(queries as u64),
        "{robot} {objective}"
    );
}
