//! The multi-process launcher: starts the simulator, evaluators and learners an experiment
//! needs (reusing services that are already served), follows the learners over `progress`,
//! and stops what it started.

use crate::Error;
use irle_bridge::cli::{Args as BridgeCli, BridgeArgs, Mode as BridgeMode};
use irle_common::cli::CommandLine;
use irle_common::services;
use irle_common::telemetry::TracePart;
use irle_common::wire::{
    Progress, ProgressReport, ProgressState, SolveRequest, SolveResponse, VerdictRequest,
    VerdictResponse,
};
use irle_evaluator::cli::Args as EvaluatorArgs;
use irle_ipc::ServiceArgs;
use irle_ipc::{self as ipc, IpcNode, ProgressSubscriber};
use irle_learner::cli::Args as LearnerArgs;
use irle_simulator::cli::Args as SimulatorArgs;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A process that belongs to a run, for `--json`'s `processes`.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessInfo {
    /// simulator, evaluator or learner.
    pub role: String,
    /// Its service name part (robot-objective for learners).
    pub name: String,
    /// Its process id; `None` for an external service this launcher did not start.
    pub pid: Option<u32>,
    /// Whether the launcher started it (false: an already running service was used).
    pub started: bool,
}

/// An evaluator the experiment needs: its name and the arguments that start one if none is
/// served (its `service`, `name` and `log` are set by the launcher).
#[derive(Debug, Clone)]
pub struct EvaluatorSpec {
    /// The name it serves under.
    pub name: String,
    /// The `irle-evaluator` arguments that make it (e.g. `objective`).
    pub args: EvaluatorArgs,
}

/// One learner to run.
#[derive(Debug, Clone)]
pub struct LearnerSpec {
    /// Its name (unique within the experiment).
    pub name: String,
    /// Its `irle-learner` arguments: robot, evaluator, strategy, sign, features (its `service`,
    /// `name`, `state`, `resume`, `prior` and `linger` are set by the launcher).
    pub args: LearnerArgs,
    /// Learners whose answers this one starts from (a shared answer pool), in order: it starts
    /// when they have finished, with their saved answers as prior constraints.
    pub after: Vec<String>,
}

/// Where a launch keeps what survives a crash, and how hard it tries to finish.
#[derive(Debug, Clone)]
pub struct Durability {
    /// Learners' state files and started evaluators' answer logs go here (owner-only).
    pub state_dir: PathBuf,
    /// Continue from what `state_dir` holds (without it, a non-empty `state_dir` is refused).
    pub resume: bool,
    /// Keep `state_dir` after a successful run (by default its files are removed).
    pub keep: bool,
    /// Restarts allowed per process that dies before the experiment is over.
    pub max_restarts: u32,
}

impl Durability {
    /// The state file of learner `name`.
    pub fn learner_state(&self, name: &str) -> PathBuf {
        self.state_dir.join(format!("learner-{name}.state"))
    }

    /// The answer log of evaluator `name`.
    pub fn evaluator_log(&self, name: &str) -> PathBuf {
        self.state_dir.join(format!("evaluator-{name}.log"))
    }

    /// The default state directory of `experiment`: `$XDG_STATE_HOME/irle/<experiment>`, else
    /// `~/.local/state/irle/<experiment>`, else under the temporary directory.
    pub fn default_dir(experiment: &str) -> PathBuf {
        let base = std::env::var_os("XDG_STATE_HOME")
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
            .or_else(|| {
                std::env::var_os("HOME")
                    .filter(|v| !v.is_empty())
                    .map(|home| PathBuf::from(home).join(".local/state"))
            })
            .unwrap_or_else(|| std::env::temp_dir().join(format!("irle-state-{}", uid())));
        base.join("irle").join(experiment)
    }
}

fn uid() -> u32 {
    // SAFETY: getuid(2) cannot fail and has no preconditions.
    unsafe { libc::getuid() }
}

/// An exclusive lock on an experiment name, held for the launch (released when the process ends,
/// however it ends).
pub struct ExperimentLock {
    _file: std::fs::File,
}

impl ExperimentLock {
    /// Takes the lock of `experiment`, or says who holds it.
    pub fn acquire(experiment: &str) -> Result<Self, Error> {
        use std::os::fd::AsRawFd;
        use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
        let dir = std::env::temp_dir().join(format!("irle-locks-{}", uid()));
        let state = |path: &Path| {
            let path = path.to_path_buf();
            move |source| Error::State { path, source }
        };
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(&dir)
            .map_err(state(&dir))?;
        let lock = dir.join(format!("{experiment}.lock"));
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .mode(0o600)
            .open(&lock)
            .map_err(state(&lock))?;
        // SAFETY: flock(2) on a descriptor this function owns.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            return Err(Error::InUse {
                experiment: experiment.to_string(),
                lock,
            });
        }
        Ok(Self { _file: file })
    }
}

/// What to launch.
#[derive(Debug, Clone)]
pub struct LaunchPlan {
    /// Experiment name, limits and wait timeout, passed to every child.
    pub service: ServiceArgs,
    /// Where the irle binaries are.
    pub bin_dir: PathBuf,
    /// The `irle-simulator` arguments (e.g. `building`; its `service` is set by the launcher).
    pub simulator: SimulatorArgs,
    /// The evaluators.
    pub evaluators: Vec<EvaluatorSpec>,
    /// The learners.
    pub learners: Vec<LearnerSpec>,
    /// Where the children write their traces.
    pub trace_dir: PathBuf,
    /// State files, answer logs and restarts; `None`: a crash of any process ends the launch.
    pub durability: Option<Durability>,
    /// Evaluators on other hosts, reached through `irle-bridge import` processes started first.
    pub remote_evaluators: Vec<RemoteService>,
    /// The simulator on another host, likewise (its `name` is unused).
    pub remote_simulator: Option<RemoteService>,
}

/// A service (an evaluator, the simulator) served on another host, reached over zenoh.
#[derive(Debug, Clone)]
pub struct RemoteService {
    /// The evaluator's name (unused for the simulator).
    pub name: String,
    /// The zenoh endpoint of its exporting bridge (e.g. tcp/10.0.0.2:17447).
    pub endpoint: String,
    /// The experiment's name on the network.
    pub network: String,
    /// Mutual TLS with this directory's certificates (`irle-bridge --tls`), if given.
    pub tls: Option<PathBuf>,
}

/// The outcome of a launch: each learner's final report, in plan order, and the processes.
#[derive(Debug)]
pub struct LaunchOutcome {
    /// Final progress reports, in the plan's learner order.
    pub results: Vec<ProgressReport>,
    /// Every process that took part.
    pub processes: Vec<ProcessInfo>,
    /// The trace each started process wrote (complete once they have exited).
    pub traces: Vec<TracePart>,
    /// The saved answers, to remove once the results are written (`None`: kept, or none).
    pub finished_state: Option<FinishedState>,
}

/// A finished run's state files and answer logs that need not be kept (no `--keep-state`);
/// [`FinishedState::remove`] removes them once the run's results are written, so a run whose
/// results could not be written keeps its answers.
#[derive(Debug)]
#[must_use = "the saved answers stay until `remove` is called"]
pub struct FinishedState {
    dir: PathBuf,
    files: Vec<PathBuf>,
}

impl FinishedState {
    /// The state of `plan`'s learners and evaluators.
    fn of(durability: &Durability, plan: &LaunchPlan) -> Self {
        let learners = plan
            .learners
            .iter()
            .map(|l| durability.learner_state(&l.name));
        let logs = plan
            .evaluators
            .iter()
            .map(|e| durability.evaluator_log(&e.name));
        Self {
            dir: durability.state_dir.clone(),
            files: learners.chain(logs).collect(),
        }
    }

    /// Removes the state files and answer logs (and the directory, if that leaves it empty).
    pub fn remove(self) {
        for file in &self.files {
            let _ = std::fs::remove_file(file);
        }
        let _ = std::fs::remove_dir(&self.dir);
    }
}

/// A child program with its typed arguments: what it takes to start it, or start it again.
#[derive(Debug, Clone)]
enum Program {
    Simulator(SimulatorArgs),
    Evaluator(EvaluatorArgs),
    Learner(LearnerArgs),
    Bridge(BridgeArgs),
}

impl Program {
    /// The binary's file name.
    fn binary(&self) -> &'static str {
        match self {
            Program::Simulator(_) => "irle-simulator",
            Program::Evaluator(_) => "irle-evaluator",
            Program::Learner(_) => "irle-learner",
            Program::Bridge(_) => "irle-bridge",
        }
    }

    /// Its command line, with `service` and a trace file set.
    fn argv(&self, service: &ServiceArgs, trace: &Path) -> Result<Vec<String>, Error> {
        let service = ServiceArgs {
            trace: Some(trace.to_path_buf()),
            ..service.clone()
        };
        Ok(match self.clone() {
            Program::Simulator(args) => SimulatorArgs { service, ..args }.to_args()?,
            Program::Evaluator(args) => EvaluatorArgs { service, ..args }.to_args()?,
            Program::Learner(args) => LearnerArgs { service, ..args }.to_args()?,
            Program::Bridge(args) => BridgeCli {
                mode: BridgeMode::Import(BridgeArgs { service, ..args }),
            }
            .to_args()?,
        })
    }
}

/// One process the launcher started, with what it needs to start it again.
struct Started {
    info: ProcessInfo,
    child: Child,
    program: Program,
    restarts: u32,
    /// The child's standard error, passed through to ours; it keeps the last line.
    stderr: Option<PassThrough>,
}

/// A thread that copies a child's standard error to ours, line by line, and keeps the last
/// line: what the child said before it ended, for the launcher's own message.
struct PassThrough {
    last: std::sync::Arc<std::sync::Mutex<String>>,
    thread: std::thread::JoinHandle<()>,
}

impl PassThrough {
    fn start(stderr: std::process::ChildStderr) -> Self {
        use std::io::{BufRead, Write};
        let last = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let kept = last.clone();
        let thread = std::thread::spawn(move || {
            for line in std::io::BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                // The child's own log lines, as it wrote them: not the launcher's to filter.
                let _ = writeln!(std::io::stderr().lock(), "{line}");
                if let Ok(mut last) = kept.lock() {
                    *last = line;
                }
            }
        });
        Self { last, thread }
    }

    /// The child's last line, once it has ended (waiting up to a second for the pipe to close).
    fn last_line(self) -> String {
        let waited = Instant::now();
        while !self.thread.is_finished() && waited.elapsed() < Duration::from_secs(1) {
            std::thread::sleep(Duration::from_millis(5));
        }
        self.last.lock().map(|l| l.clone()).unwrap_or_default()
    }
}

/// Children the launcher started; terminated (SIGTERM, then SIGKILL) when dropped.
struct Children {
    running: Vec<Started>,
    /// Where the binaries are.
    bin_dir: PathBuf,
    /// What every child joins.
    service: ServiceArgs,
    /// Where each child writes its trace.
    trace_dir: PathBuf,
    /// The traces the children write, for merging.
    traces: Vec<TracePart>,
}

impl Children {
    fn new(plan: &LaunchPlan) -> Self {
        Self {
            running: Vec::new(),
            bin_dir: plan.bin_dir.clone(),
            service: plan.service.clone(),
            trace_dir: plan.trace_dir.clone(),
            traces: Vec::new(),
        }
    }

    /// Starts `program` (with a trace file); it gets SIGTERM if the launcher dies.
    fn start(
        &mut self,
        program: &Program,
        info: &ProcessInfo,
        restarts: u32,
    ) -> Result<Child, Error> {
        use std::os::unix::process::CommandExt;
        let suffix = if restarts == 0 {
            String::new()
        } else {
            format!("-restart{restarts}")
        };
        let trace = self
            .trace_dir
            .join(format!("{}-{}{suffix}.json", info.role, info.name));
        let binary = self.bin_dir.join(program.binary());
        let mut command = Command::new(&binary);
        command
            .args(program.argv(&self.service, &trace)?)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        // SAFETY: prctl(2) is async-signal-safe; the closure allocates nothing.
        unsafe {
            command.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let child = command
            .spawn()
            .map_err(|source| Error::Spawn { binary, source })?;
        self.traces.push(TracePart {
            path: trace,
            label: format!("{} {}{suffix}", info.role, info.name),
        });
        Ok(child)
    }

    /// Starts `program` as the process `name` of `role`; returns its index.
    fn spawn(&mut self, program: Program, role: &str, name: &str) -> Result<usize, Error> {
        let mut info = ProcessInfo {
            role: role.into(),
            name: name.into(),
            pid: None,
            started: true,
        };
        let mut child = self.start(&program, &info, 0)?;
        info.pid = Some(child.id());
        let stderr = child.stderr.take().map(PassThrough::start);
        self.running.push(Started {
            info,
            child,
            program,
            restarts: 0,
            stderr,
        });
        Ok(self.running.len() - 1)
    }

    /// Starts child `index` again (it has exited); a learner resumes if it saved a state.
    fn restart(&mut self, index: usize) -> Result<(), Error> {
        let started = &mut self.running[index];
        if let Program::Learner(args) = &mut started.program {
            args.resume = args.state.as_deref().is_some_and(Path::exists);
        }
        let (program, info) = (started.program.clone(), started.info.clone());
        let restarts = started.restarts + 1;
        let mut child = self.start(&program, &info, restarts)?;
        let started = &mut self.running[index];
        started.info.pid = Some(child.id());
        started.stderr = child.stderr.take().map(PassThrough::start);
        started.child = child;
        started.restarts = restarts;
        Ok(())
    }

    /// How child `index` ended, if it has: its exit status and its last line.
    fn exited(&mut self, index: usize) -> Option<Exit> {
        let started = &mut self.running[index];
        let status = started.child.try_wait().ok().flatten()?;
        let said = started
            .stderr
            .take()
            .map(PassThrough::last_line)
            .unwrap_or_default();
        let permanent = status.code() == Some(i32::from(irle_common::cli::EXIT_PERMANENT));
        let how = match (said.is_empty(), permanent) {
            (true, _) => status.to_string(),
            (false, false) => format!("{status}; it said: {said}"),
            (false, true) => format!("{status}, which a restart cannot change; it said: {said}"),
        };
        Some(Exit { how, permanent })
    }

    /// Asks one child to finish and waits up to `grace` before killing it.
    fn stop(child: &mut Child, grace: Duration) {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        // SAFETY: kill(2) with a pid we spawned and still own (not yet reaped).
        unsafe {
            libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
        }
        let started = Instant::now();
        while started.elapsed() < grace {
            if let Ok(Some(_)) = child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = child.kill();
        let _ = child.wait();
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        // Learners first, then the services they use.
        for started in self.running.iter_mut().rev() {
            Self::stop(&mut started.child, Duration::from_secs(3));
        }
        // Let their last lines through before the launcher's own.
        for started in &mut self.running {
            if let Some(stderr) = started.stderr.take() {
                stderr.last_line();
            }
        }
    }
}

/// Makes an existing state directory owner-only if others could read or enter it, saying so.
fn tighten(dir: &Path) -> Result<(), Error> {
    use std::os::unix::fs::PermissionsExt;
    let state = |source| Error::State {
        path: dir.to_path_buf(),
        source,
    };
    let mode = std::fs::metadata(dir).map_err(state)?.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        tracing::warn!(
            "{} was open to others (mode {mode:o}); made it owner-only (700)",
            dir.display()
        );
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700)).map_err(state)?;
    }
    Ok(())
}

/// Prepares the state directory: created owner-only; refused if it holds an unfinished run
/// and `resume` is off, or holds none (or is missing) and `resume` is on.
fn prepare_state_dir(durability: &Durability) -> Result<(), Error> {
    use std::os::unix::fs::DirBuilderExt;
    let dir = &durability.state_dir;
    if durability.resume && !dir.is_dir() {
        return Err(Error::NothingToResume {
            dir: dir.clone(),
            why: "it does not exist",
        });
    }
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .map_err(|source| Error::State {
            path: dir.clone(),
            source,
        })?;
    tighten(dir)?;
    let holds_state = holds_state(dir).map_err(|source| Error::State {
        path: dir.clone(),
        source,
    })?;
    if holds_state && !durability.resume {
        return Err(Error::Unfinished { dir: dir.clone() });
    }
    if !holds_state && durability.resume {
        return Err(Error::NothingToResume {
            dir: dir.clone(),
            why: "it has no state file and no answer log",
        });
    }
    Ok(())
}

/// On `--resume`, refuses before anything starts a learner whose saved state records other
/// settings (strategy, sign, seed, features, evaluator) than the plan gives it; a damaged or
/// unreadable state is left to the learner, which sets it aside and says so.
pub fn check_saved_setups(plan: &LaunchPlan, durability: &Durability) -> Result<(), Error> {
    if !durability.resume {
        return Ok(());
    }
    for learner in &plan.learners {
        let state = durability.learner_state(&learner.name);
        let current = learner.args.fresh_state(&learner.name);
        if let Ok(saved) = irle_learner::state::load(&state)
            && !saved.same_setup(&current)
        {
            return Err(Error::ResumeMismatch {
                state,
                saved: saved.setup(),
                current: current.setup(),
            });
        }
    }
    Ok(())
}

/// Whether the state directory `dir` holds a learner's state file or an answer log.
fn holds_state(dir: &Path) -> std::io::Result<bool> {
    Ok(std::fs::read_dir(dir)?.flatten().any(|entry| {
        let name = entry.file_name().to_string_lossy().into_owned();
        name.ends_with(".state") || name.ends_with(".log")
    }))
}

/// Checks a plan before anything is started: names unique, every learner's settings able to
/// run on its signs, every learner's `after` known, sharing only with a state directory, the
/// bridge built where a remote service needs it.
pub fn validate(plan: &LaunchPlan) -> Result<(), Error> {
    let plan_error = |message: String| Err(Error::Plan(message));
    for (i, learner) in plan.learners.iter().enumerate() {
        if plan.learners[..i].iter().any(|l| l.name == learner.name) {
            return plan_error(format!("two learners are called {:?}", learner.name));
        }
        for earlier in &learner.after {
            if !plan.learners[..i].iter().any(|l| l.name == *earlier) {
                return plan_error(format!(
                    "learner {} starts from the answers of {earlier}, which the plan does not start before it",
                    learner.name
                ));
            }
        }
        if let Err(error) = learner.args.check_settings() {
            return Err(Error::Usage(format!("learner {}: {error}", learner.name)));
        }
        if !learner.after.is_empty() && plan.durability.is_none() {
            return plan_error("sharing answers between learners needs a state directory".into());
        }
    }
    for (i, evaluator) in plan.evaluators.iter().enumerate() {
        let local_twice = plan.evaluators[..i]
            .iter()
            .any(|e| e.name == evaluator.name);
        if local_twice {
            return plan_error(format!("two evaluators are called {:?}", evaluator.name));
        }
    }
    check_limits(plan)?;
    check_text(plan)?;
    let remote = !plan.remote_evaluators.is_empty() || plan.remote_simulator.is_some();
    let bridge = plan.bin_dir.join("irle-bridge");
    if remote && !bridge.exists() {
        return plan_error(format!(
            "a remote service needs {}: build it with `cargo build --release --workspace`",
            bridge.display()
        ));
    }
    Ok(())
}

/// Refuses a plan that cannot be written as its processes' command lines (a path that is not
/// UTF-8: irle passes paths to its processes as text), naming the path, before anything starts.
fn check_text(plan: &LaunchPlan) -> Result<(), Error> {
    let flags = |who: &str, words: Result<Vec<String>, irle_common::Error>| {
        words
            .map(|_| ())
            .map_err(|e| Error::Plan(format!("the command line of {who}: {e}")))
    };
    flags("the simulator", plan.simulator.to_args())?;
    for e in &plan.evaluators {
        flags(&format!("evaluator {}", e.name), e.args.to_args())?;
    }
    for l in &plan.learners {
        flags(&format!("learner {}", l.name), l.args.to_args())?;
    }
    let state_dir = plan.durability.as_ref().map(|d| d.state_dir.as_path());
    let paths = [
        ("the state directory", state_dir),
        ("the trace directory", Some(&*plan.trace_dir)),
    ];
    for (what, path) in paths {
        if let Some(path) = path.filter(|p| p.to_str().is_none()) {
            return Err(Error::Plan(format!(
                "{what} {} is not UTF-8, and irle passes paths to its processes as text",
                path.display()
            )));
        }
    }
    Ok(())
}

/// Refuses a plan whose learners the services' limits cannot hold, saying which flags would.
fn check_limits(plan: &LaunchPlan) -> Result<(), Error> {
    let (clients, nodes) = (plan.service.max_clients, plan.service.max_nodes);
    let learners = plan.learners.len();
    // Every process of the experiment may open a service: the learners, the evaluators, the
    // simulator, this launcher, and a bridge per remote service.
    let remote = plan.remote_evaluators.len() + usize::from(plan.remote_simulator.is_some());
    let processes = learners + plan.evaluators.len() + 2 + remote;
    let problem = if learners > clients {
        format!("{learners} learners ask the simulator, but --max-clients is {clients}")
    } else if processes > nodes {
        format!("{processes} processes open the simulator's service, but --max-nodes is {nodes}")
    } else {
        return Ok(());
    };
    let enough = services::Limits::for_learners(learners);
    let (most_clients, most_nodes) = (
        irle_ipc::settings::MAX_CLIENTS,
        irle_ipc::settings::MAX_NODES,
    );
    if enough.max_clients > most_clients || processes > most_nodes {
        return Err(Error::Plan(format!(
            "{problem}, and a service takes at most {most_clients} clients and {most_nodes} \
             processes: split the learners into experiments of at most {most_clients}"
        )));
    }
    Err(Error::Plan(format!(
        "{problem}: pass --max-clients {} --max-nodes {} (the same to every process of this \
         experiment that you start yourself)",
        enough.max_clients.max(clients),
        enough.max_nodes.max(nodes).max(processes)
    )))
}

/// Runs the plan: starts what is missing, waits for every learner's final report (restarting
/// what dies, within the plan's durability), stops everything it started.
pub fn launch(
    node: &IpcNode,
    plan: &LaunchPlan,
    on_progress: impl FnMut(&ProgressReport),
) -> Result<LaunchOutcome, Error> {
    validate(plan)?;
    let _lock = ExperimentLock::acquire(&plan.service.experiment)?;
    if let Some(durability) = &plan.durability {
        prepare_state_dir(durability)?;
        check_saved_setups(plan, durability)?;
    }
    run_plan(node, plan, on_progress).map_err(|error| match (&error, &plan.durability) {
        // A stop asked for, or time run out: the same command resumes it (a failure might not).
        (Error::Interrupted | Error::Timeout(_), Some(d))
            if holds_state(&d.state_dir).unwrap_or(false) =>
        {
            Error::Resumable {
                reason: Box::new(error),
                dir: d.state_dir.clone(),
            }
        }
        _ => error,
    })
}

/// [`launch`] once the plan is checked and the state directory ready.
fn run_plan(
    node: &IpcNode,
    plan: &LaunchPlan,
    on_progress: impl FnMut(&ProgressReport),
) -> Result<LaunchOutcome, Error> {
    let mut children = Children::new(plan);
    let mut services = start_remote_services(node, plan, &mut children)?;
    let (started, external) = start_local_services(node, plan, &mut children)?;
    services.extend(started);
    say_unplanned_evaluators(node, plan)?;
    let results = follow_learners(node, plan, &mut children, &services, on_progress)?;
    let mut processes: Vec<ProcessInfo> = children
        .running
        .iter()
        .map(|started| started.info.clone())
        .collect();
    processes.extend(external);
    let traces = std::mem::take(&mut children.traces);
    drop(children);
    let finished_state = plan
        .durability
        .as_ref()
        .filter(|d| !d.keep)
        .map(|d| FinishedState::of(d, plan));
    Ok(LaunchOutcome {
        results,
        processes,
        traces,
        finished_state,
    })
}

/// Says, once for each, which evaluators the learners ask that the plan does not start and
/// nothing serves yet: the learners wait for them (a person's or a program's own), but a name
/// mistyped in a file would otherwise wait in silence for --wait-timeout.
fn say_unplanned_evaluators(node: &IpcNode, plan: &LaunchPlan) -> Result<(), Error> {
    let planned = |name: &str| {
        plan.evaluators.iter().any(|e| e.name == name)
            || plan.remote_evaluators.iter().any(|r| r.name == name)
    };
    let defined: Vec<&str> = plan.evaluators.iter().map(|e| e.name.as_str()).collect();
    let mut said: Vec<&str> = Vec::new();
    for learner in &plan.learners {
        let name = learner.args.evaluator.as_str();
        if planned(name) || said.contains(&name) || is_served(node, plan, Some(name))? {
            continue;
        }
        said.push(name);
        tracing::warn!(
            "learner {} asks evaluator {name:?}, which this run does not start ({}) and nothing \
             serves yet: the learner waits for it; start it yourself (irle-evaluator \
             --experiment {} --name {name} ...), or correct the name",
            learner.name,
            match defined.is_empty() {
                true => "it starts none".to_string(),
                false => format!("it starts {}", defined.join(", ")),
            },
            plan.service.experiment
        );
    }
    Ok(())
}

/// Starts an `irle-bridge import` per remote service and waits until each serves locally;
/// returns their indices.
fn start_remote_services(
    node: &IpcNode,
    plan: &LaunchPlan,
    children: &mut Children,
) -> Result<Vec<usize>, Error> {
    let remotes = plan
        .remote_evaluators
        .iter()
        .map(|r| (true, r))
        .chain(plan.remote_simulator.iter().map(|r| (false, r)));
    let mut started = Vec::new();
    for (is_evaluator, remote) in remotes {
        let name = if is_evaluator {
            remote.name.as_str()
        } else {
            "simulator"
        };
        let evaluator = is_evaluator.then(|| remote.name.clone());
        let mut args = BridgeArgs::carrying(evaluator, &remote.network, &remote.endpoint);
        args.tls = remote.tls.clone();
        let index = children.spawn(Program::Bridge(args), "bridge", name)?;
        started.push(index);
        wait_until_served(node, plan, children, index, is_evaluator.then_some(name))?;
        let what = if is_evaluator {
            format!("evaluator {name:?}")
        } else {
            "the simulator".into()
        };
        tracing::info!(
            "{what} is on another host, reached through {}",
            remote.endpoint
        );
    }
    Ok(started)
}

/// Waits (up to 30 s) until the bridge `index` serves evaluator `evaluator`'s verdict service,
/// or the simulator's solve service if `None`.
fn wait_until_served(
    node: &IpcNode,
    plan: &LaunchPlan,
    children: &mut Children,
    index: usize,
    evaluator: Option<&str>,
) -> Result<(), Error> {
    let waiting = Instant::now();
    while !is_served(node, plan, evaluator)? {
        if let Some(status) = children.exited(index) {
            let info = &children.running[index].info;
            return Err(Error::Exited {
                role: info.role.clone(),
                name: info.name.clone(),
                status: status.how,
            });
        }
        if waiting.elapsed() > Duration::from_secs(30)
            || !ipc::pause(node, Duration::from_millis(20))
        {
            return Err(Error::Timeout(waiting.elapsed()));
        }
    }
    Ok(())
}

/// Whether evaluator `evaluator`'s verdict service (the simulator's solve service if `None`)
/// is served.
fn is_served(node: &IpcNode, plan: &LaunchPlan, evaluator: Option<&str>) -> Result<bool, Error> {
    let (experiment, limits) = (&plan.service.experiment, plan.service.limits());
    Ok(match evaluator {
        Some(name) => ipc::is_served::<VerdictRequest, VerdictResponse>(
            node,
            &services::verdict(experiment, name),
            limits,
        )?,
        None => ipc::is_served::<SolveRequest, SolveResponse>(
            node,
            &services::solve(experiment),
            limits,
        )?,
    })
}

/// How long a service found served must stay served to be used as it is: one held by a
/// process that is ending (a child of a launcher killed a moment ago ends within a second) is
/// started anew instead.
const SETTLE: Duration = Duration::from_millis(1500);

/// The plan's services (`None`: the simulator, `Some(name)`: an evaluator) that are served and
/// stay served for [`SETTLE`]; one that goes away meanwhile is said and left out.
fn settled_services<'p>(
    node: &IpcNode,
    plan: &'p LaunchPlan,
) -> Result<Vec<Option<&'p str>>, Error> {
    let wanted = std::iter::once(None).chain(plan.evaluators.iter().map(|e| Some(e.name.as_str())));
    let mut served = Vec::new();
    for service in wanted {
        if is_served(node, plan, service)? {
            served.push(service);
        }
    }
    let started = Instant::now();
    while !served.is_empty() && started.elapsed() < SETTLE {
        if !ipc::pause(node, Duration::from_millis(50)) {
            return Err(Error::Interrupted);
        }
        let mut still = Vec::new();
        for service in served {
            if is_served(node, plan, service)? {
                still.push(service);
            } else {
                tracing::info!(
                    "{} was held by a process that has now ended (a run stopped a moment ago); starting it anew",
                    service.map_or("the simulator".to_string(), |e| format!("evaluator {e:?}"))
                );
            }
        }
        served = still;
    }
    Ok(served)
}

/// Starts the simulator and the evaluators that are not served yet; returns the indices of
/// those started and the external services used instead.
fn start_local_services(
    node: &IpcNode,
    plan: &LaunchPlan,
    children: &mut Children,
) -> Result<(Vec<usize>, Vec<ProcessInfo>), Error> {
    let (mut started, mut external) = (Vec::new(), Vec::new());
    let external_info = |role: &str, name: &str| ProcessInfo {
        role: role.into(),
        name: name.into(),
        pid: None,
        started: false,
    };
    let served = settled_services(node, plan)?;
    if served.contains(&None) {
        external.push(external_info("simulator", "simulator"));
    } else {
        let program = Program::Simulator(plan.simulator.clone());
        started.push(children.spawn(program, "simulator", "simulator")?);
    }
    for evaluator in &plan.evaluators {
        if served.contains(&Some(evaluator.name.as_str())) {
            tracing::info!(
                "using the evaluator {:?} that is already served",
                evaluator.name
            );
            external.push(external_info("evaluator", &evaluator.name));
            continue;
        }
        let mut args = evaluator.args.clone();
        args.name = Some(evaluator.name.clone());
        // Answers that cost something (a person's, a paced judge's) are logged; a pure judge
        // is simply asked again.
        if args.answerer().is_costly()
            && let Some(d) = &plan.durability
        {
            let log = d.evaluator_log(&evaluator.name);
            check_log_present(plan, d, &evaluator.name, &log)?;
            args.log = Some(log);
        }
        started.push(children.spawn(Program::Evaluator(args), "evaluator", &evaluator.name)?);
    }
    Ok((started, external))
}

/// On `--resume`, refuses to start evaluator `name` on a new log at `log` when a learner's
/// state says answers were given (or is damaged, so may hold some): the log that would answer
/// them again is missing, and a person would be asked again.
fn check_log_present(
    plan: &LaunchPlan,
    d: &Durability,
    name: &str,
    log: &Path,
) -> Result<(), Error> {
    if !d.resume || log.exists() {
        return Ok(());
    }
    for learner in plan.learners.iter().filter(|l| l.args.evaluator == name) {
        let state = d.learner_state(&learner.name);
        if !state.exists() {
            continue;
        }
        let held = match irle_learner::state::load(&state) {
            Ok(saved) if saved.queries.is_empty() => continue,
            Ok(saved) => irle_common::cli::count(saved.queries.len(), "answer"),
            Err(_) => "answers (it is damaged)".to_string(),
        };
        return Err(Error::MissingLog {
            log: log.to_path_buf(),
            state,
            held,
        });
    }
    Ok(())
}

/// The arguments learner `learner` is started with: its spec's, with name, linger and (with
/// durability) its state file, resume and the state files of the learners it starts from.
fn learner_args(plan: &LaunchPlan, learner: &LearnerSpec) -> LearnerArgs {
    let mut args = learner.args.clone();
    args.name = Some(learner.name.clone());
    args.linger = 60.0;
    if let Some(durability) = &plan.durability {
        let state = durability.learner_state(&learner.name);
        args.resume = durability.resume && state.exists();
        args.state = Some(state);
        args.prior = learner
            .after
            .iter()
            .map(|earlier| durability.learner_state(earlier))
            .collect();
    }
    args
}

/// Where the learners stand while the launcher follows them.
struct Following<'p> {
    plan: &'p LaunchPlan,
    /// Each learner's child, once started.
    index: Vec<Option<usize>>,
    /// Each learner's final report, once done.
    results: Vec<Option<ProgressReport>>,
}

impl Following<'_> {
    /// Whether every learner `learner` starts from has finished.
    fn ready(&self, learner: &LearnerSpec) -> bool {
        learner.after.iter().all(|earlier| {
            self.plan
                .learners
                .iter()
                .position(|l| l.name == *earlier)
                .is_some_and(|j| self.results[j].is_some())
        })
    }
}

/// Starts each learner once the learners it starts from are done, follows their progress, and
/// restarts what dies, until every learner has reported its result (in plan order).
fn follow_learners(
    node: &IpcNode,
    plan: &LaunchPlan,
    children: &mut Children,
    services: &[usize],
    mut on_progress: impl FnMut(&ProgressReport),
) -> Result<Vec<ProgressReport>, Error> {
    // Subscribe before any learner starts, so no report is missed, and after the learners of
    // an earlier run (a launcher killed a moment ago) are gone, so none of theirs is taken.
    let subscribers = plan
        .learners
        .iter()
        .map(|l| {
            let name = services::progress(&plan.service.experiment, &l.name);
            ProgressSubscriber::<Progress>::create_fresh(node, &name, plan.service.limits())
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut following = Following {
        plan,
        index: vec![None; plan.learners.len()],
        results: vec![None; plan.learners.len()],
    };
    let (timeout, started) = (plan.service.transport().wait.timeout, Instant::now());
    while following.results.iter().any(Option::is_none) {
        if started.elapsed() > timeout {
            return Err(Error::Timeout(timeout));
        }
        start_ready_learners(&mut following, children)?;
        if !ipc::pause(node, Duration::from_millis(20)) {
            return Err(Error::Interrupted);
        }
        let mut step = || {
            for (i, subscriber) in subscribers.iter().enumerate() {
                receive_progress(&mut following, children, i, subscriber, &mut on_progress)?;
            }
            // A child that ended because this process was asked to stop is not restarted.
            if !ipc::pause(node, Duration::ZERO) {
                return Err(Error::Interrupted);
            }
            restart_dead_learners(&following, children)?;
            restart_dead_services(plan, children, services)
        };
        step().map_err(|error| stop_or(node, error))?;
    }
    Ok(following.results.into_iter().flatten().collect())
}

/// Starts the learners that are ready and not started yet.
fn start_ready_learners(following: &mut Following, children: &mut Children) -> Result<(), Error> {
    let plan = following.plan;
    for (i, learner) in plan.learners.iter().enumerate() {
        if following.index[i].is_none() && following.ready(learner) {
            let program = Program::Learner(learner_args(plan, learner));
            following.index[i] = Some(children.spawn(program, "learner", &learner.name)?);
        }
    }
    Ok(())
}

/// `error`, or [`Error::Interrupted`] if this process has been asked to stop: the signal
/// that stops the launcher (Ctrl-C, a closing terminal) reaches its children too, and a learner
/// may report its interruption before the launcher's own wait has seen the signal.
fn stop_or(node: &IpcNode, error: Error) -> Error {
    if ipc::pause(node, Duration::ZERO) {
        error
    } else {
        Error::Interrupted
    }
}

/// Takes learner `i`'s progress messages: the final report is kept (and its process let go), a
/// failure ends the launch, a malformed message is logged and skipped.
fn receive_progress(
    following: &mut Following,
    children: &mut Children,
    i: usize,
    subscriber: &ProgressSubscriber<Progress>,
    on_progress: &mut impl FnMut(&ProgressReport),
) -> Result<(), Error> {
    while let Some(message) = subscriber.receive()? {
        let report = match message.decode() {
            Ok(report) => report,
            Err(error) => {
                let learner = &following.plan.learners[i].name;
                tracing::warn!("ignored a malformed progress message from {learner}: {error}");
                continue;
            }
        };
        on_progress(&report);
        match report.state {
            ProgressState::Done => {
                if let Some(index) = following.index[i] {
                    Children::stop(&mut children.running[index].child, Duration::from_secs(3));
                }
                following.results[i] = Some(report);
            }
            ProgressState::Failed => {
                return Err(Error::Learner {
                    learner: report.learner,
                    message: report.message,
                });
            }
            ProgressState::Running => {}
        }
    }
    Ok(())
}

/// How a child ended.
struct Exit {
    /// Its exit status and last line, for messages.
    how: String,
    /// Whether it failed for a reason a restart cannot change ([`irle_common::cli::EXIT_PERMANENT`]).
    permanent: bool,
}

/// Restarts each learner that exited without a result (from its saved state), within the
/// plan's restarts; without durability, or for a permanent failure, such an exit ends the launch.
fn restart_dead_learners(following: &Following, children: &mut Children) -> Result<(), Error> {
    for (i, index) in following.index.iter().enumerate() {
        let Some(index) = *index else { continue };
        if following.results[i].is_some() {
            continue;
        }
        let Some(Exit {
            how: status,
            permanent,
        }) = children.exited(index)
        else {
            continue;
        };
        let restarts = children.running[index].restarts;
        let name = &following.plan.learners[i].name;
        match &following.plan.durability {
            Some(d) if restarts < d.max_restarts && !permanent => {
                let resume = if d.learner_state(name).exists() {
                    " from its saved state"
                } else {
                    ""
                };
                tracing::warn!(
                    "learner {name} exited ({status}) without a result; restarting it{resume} (restart {} of {})",
                    restarts + 1,
                    d.max_restarts
                );
                children.restart(index)?;
            }
            _ => {
                return Err(Error::Learner {
                    learner: name.clone(),
                    message: format!("exited ({status}) without a result"),
                });
            }
        }
    }
    Ok(())
}

/// Restarts each service (simulator, evaluator, bridge) that exited, within the plan's
/// restarts; without durability, or for a permanent failure, such an exit ends the launch.
fn restart_dead_services(
    plan: &LaunchPlan,
    children: &mut Children,
    services: &[usize],
) -> Result<(), Error> {
    for &index in services {
        let Some(Exit {
            how: status,
            permanent,
        }) = children.exited(index)
        else {
            continue;
        };
        let Started { info, restarts, .. } = &children.running[index];
        match &plan.durability {
            Some(d) if *restarts < d.max_restarts && !permanent => {
                tracing::warn!(
                    "{} {} exited ({status}); restarting it (restart {} of {})",
                    info.role,
                    info.name,
                    restarts + 1,
                    d.max_restarts
                );
                children.restart(index)?;
            }
            _ => {
                return Err(Error::Exited {
                    role: info.role.clone(),
                    name: info.name.clone(),
                    status: status.to_string(),
                });
            }
        }
    }
    Ok(())
}
