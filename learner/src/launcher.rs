//! The multi-process launcher: starts the simulator, evaluators and learners an experiment
//! needs (reusing services that are already served), follows the learners over `progress`,
//! and stops what it started.

use irle_common::cli::ServiceArgs;
use irle_common::ipc::{self, IpcError, IpcNode, ProgressSubscriber};
use irle_common::services;
use irle_common::telemetry::TracePart;
use irle_common::wire::{
    Progress, ProgressReport, SolveRequest, SolveResponse, VerdictRequest, VerdictResponse,
    progress_state,
};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Failures of a launch.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// A binary could not be started.
    #[error(
        "cannot start {binary}: {source} (the irle binaries are built together by `cargo build --release --workspace`)"
    )]
    Spawn {
        /// The binary's path.
        binary: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// The transport failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A learner reported failure or died without a result.
    #[error("learner {learner} failed: {message}")]
    Learner {
        /// The learner's name.
        learner: String,
        /// What it said, or how it ended.
        message: String,
    },
    /// A process the experiment needs exited early.
    #[error("{role} {name} exited early ({status}); see its messages above")]
    Exited {
        /// simulator or evaluator.
        role: String,
        /// Its name.
        name: String,
        /// Its exit status.
        status: String,
    },
    /// The whole experiment took longer than allowed.
    #[error("the experiment did not finish within {0:?}")]
    Timeout(Duration),
    /// SIGINT or SIGTERM.
    #[error("interrupted by a termination signal")]
    Interrupted,
    /// Another launcher runs an experiment of this name.
    #[error(
        "experiment {experiment:?} is already running (another irle holds {lock}); pick another --experiment or wait for it"
    )]
    InUse {
        /// The experiment name.
        experiment: String,
        /// The lock file.
        lock: PathBuf,
    },
    /// The state directory holds an unfinished run and --resume was not given.
    #[error(
        "{dir} holds the saved state of an unfinished run of this experiment; pass --resume to continue it, or remove the directory to start over"
    )]
    Unfinished {
        /// The state directory.
        dir: PathBuf,
    },
    /// A learner waits for one the plan does not have, or sharing without a state directory.
    #[error("bad launch plan: {0}")]
    Plan(String),
    /// The state directory or lock could not be used.
    #[error("{path}: {source}")]
    State {
        /// The file or directory.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
}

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

/// An evaluator the experiment needs: its name and the flags that start one if none is served.
#[derive(Debug, Clone)]
pub struct EvaluatorSpec {
    /// The name it serves under.
    pub name: String,
    /// The `irle-evaluator` flags that make it (e.g. `--objective w1`).
    pub args: Vec<String>,
}

/// One learner to run.
#[derive(Debug, Clone)]
pub struct LearnerSpec {
    /// Its name (unique within the experiment).
    pub name: String,
    /// The robot it learns for.
    pub robot: String,
    /// The evaluator it asks.
    pub evaluator: String,
    /// Extra `irle-learner` flags (strategy, sign, features).
    pub args: Vec<String>,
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
    pub fn acquire(experiment: &str) -> Result<Self, LaunchError> {
        use std::os::fd::AsRawFd;
        use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
        let dir = std::env::temp_dir().join(format!("irle-locks-{}", uid()));
        let state = |path: &Path| {
            let path = path.to_path_buf();
            move |source| LaunchError::State { path, source }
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
            return Err(LaunchError::InUse {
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
    /// The `irle-simulator` flags (e.g. `--building FILE`).
    pub simulator_args: Vec<String>,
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
}

/// The outcome of a launch: each learner's final report, in plan order, and the processes.
#[derive(Debug, Clone)]
pub struct LaunchOutcome {
    /// Final progress reports, in the plan's learner order.
    pub results: Vec<ProgressReport>,
    /// Every process that took part.
    pub processes: Vec<ProcessInfo>,
    /// The trace each started process wrote (complete once they have exited).
    pub traces: Vec<TracePart>,
}

/// One process the launcher started, with what it needs to start it again.
struct Started {
    info: ProcessInfo,
    child: Child,
    binary: PathBuf,
    args: Vec<String>,
    restarts: u32,
}

/// Children the launcher started; terminated (SIGTERM, then SIGKILL) when dropped.
struct Children {
    running: Vec<Started>,
    /// Where each child writes its trace.
    trace_dir: PathBuf,
    /// The traces the children write, for merging.
    traces: Vec<TracePart>,
}

impl Children {
    /// Starts `binary` with `args` (and a trace file); it gets SIGTERM if the launcher dies.
    fn start(
        &mut self,
        binary: &Path,
        args: &[String],
        info: &ProcessInfo,
        restarts: u32,
    ) -> Result<Child, LaunchError> {
        use std::os::unix::process::CommandExt;
        let suffix = if restarts == 0 {
            String::new()
        } else {
            format!("-restart{restarts}")
        };
        let trace = self
            .trace_dir
            .join(format!("{}-{}{suffix}.json", info.role, info.name));
        let mut command = Command::new(binary);
        command
            .args(args)
            .arg("--trace")
            .arg(&trace)
            .stdin(Stdio::null())
            .stdout(Stdio::null());
        // SAFETY: prctl(2) is async-signal-safe; the closure allocates nothing.
        unsafe {
            command.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let child = command.spawn().map_err(|source| LaunchError::Spawn {
            binary: binary.to_path_buf(),
            source,
        })?;
        self.traces.push(TracePart {
            path: trace,
            label: format!("{} {}{suffix}", info.role, info.name),
        });
        Ok(child)
    }

    fn spawn(
        &mut self,
        binary: &Path,
        args: &[String],
        role: &str,
        name: &str,
    ) -> Result<usize, LaunchError> {
        let mut info = ProcessInfo {
            role: role.into(),
            name: name.into(),
            pid: None,
            started: true,
        };
        let child = self.start(binary, args, &info, 0)?;
        info.pid = Some(child.id());
        self.running.push(Started {
            info,
            child,
            binary: binary.to_path_buf(),
            args: args.to_vec(),
            restarts: 0,
        });
        Ok(self.running.len() - 1)
    }

    /// Starts child `index` again (it has exited), with `extra` flags added.
    fn restart(&mut self, index: usize, extra: &[String]) -> Result<(), LaunchError> {
        let (binary, mut args, info, restarts) = {
            let started = &self.running[index];
            (
                started.binary.clone(),
                started.args.clone(),
                started.info.clone(),
                started.restarts + 1,
            )
        };
        for flag in extra {
            if !args.contains(flag) {
                args.push(flag.clone());
            }
        }
        let child = self.start(&binary, &args, &info, restarts)?;
        let started = &mut self.running[index];
        started.info.pid = Some(child.id());
        started.child = child;
        started.restarts = restarts;
        Ok(())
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
    }
}

/// Prepares the state directory: created owner-only; refused if it holds an unfinished run
/// and `resume` is off.
fn prepare_state_dir(durability: &Durability) -> Result<(), LaunchError> {
    use std::os::unix::fs::DirBuilderExt;
    let dir = &durability.state_dir;
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .map_err(|source| LaunchError::State {
            path: dir.clone(),
            source,
        })?;
    let holds_state = std::fs::read_dir(dir)
        .map_err(|source| LaunchError::State {
            path: dir.clone(),
            source,
        })?
        .flatten()
        .any(|entry| {
            let name = entry.file_name().to_string_lossy().into_owned();
            name.ends_with(".state") || name.ends_with(".log")
        });
    if holds_state && !durability.resume {
        return Err(LaunchError::Unfinished { dir: dir.clone() });
    }
    Ok(())
}

/// Removes the state files and answer logs of a finished run (and the directory, if empty).
fn remove_state(durability: &Durability, plan: &LaunchPlan) {
    for learner in &plan.learners {
        let _ = std::fs::remove_file(durability.learner_state(&learner.name));
    }
    for evaluator in &plan.evaluators {
        let _ = std::fs::remove_file(durability.evaluator_log(&evaluator.name));
    }
    let _ = std::fs::remove_dir(&durability.state_dir);
}

/// Runs the plan: starts what is missing, waits for every learner's final report (restarting
/// what dies, within the plan's durability), stops everything it started.
pub fn launch(
    node: &IpcNode,
    plan: &LaunchPlan,
    mut on_progress: impl FnMut(&ProgressReport),
) -> Result<LaunchOutcome, LaunchError> {
    let experiment = &plan.service.experiment;
    let _lock = ExperimentLock::acquire(experiment)?;
    let durability = plan.durability.as_ref();
    if let Some(durability) = durability {
        prepare_state_dir(durability)?;
    }
    let limits = plan.service.limits();
    let common_args = plan.service.to_args();
    let mut children = Children {
        running: Vec::new(),
        trace_dir: plan.trace_dir.clone(),
        traces: Vec::new(),
    };
    let mut external = Vec::new();
    let with_common =
        |args: &[String]| -> Vec<String> { common_args.iter().chain(args).cloned().collect() };
    let path_arg = |flag: &str, path: PathBuf| [flag.to_string(), path.display().to_string()];

    let mut services_started = Vec::new();
    let remotes = plan
        .remote_evaluators
        .iter()
        .map(|r| (Some(r), r))
        .chain(plan.remote_simulator.iter().map(|r| (None, r)));
    for (evaluator, remote) in remotes {
        let binary = plan.bin_dir.join("irle-bridge");
        if !binary.exists() {
            return Err(LaunchError::Plan(format!(
                "a remote service needs {}: build it with `cargo build --release --workspace --features irle-learner/bridge`",
                binary.display()
            )));
        }
        let mut args = vec!["import".to_string()];
        args.extend(with_common(&[]));
        args.extend(
            ["--network", &remote.network, "--connect", &remote.endpoint].map(String::from),
        );
        let (name, served) = match evaluator {
            Some(e) => {
                args.extend(["--evaluator".to_string(), e.name.clone()]);
                (e.name.clone(), services::verdict(experiment, &e.name))
            }
            None => {
                args.push("--simulator".into());
                ("simulator".to_string(), services::solve(experiment))
            }
        };
        let index = children.spawn(&binary, &args, "bridge", &name)?;
        services_started.push(index);
        let waiting = Instant::now();
        loop {
            let up = match evaluator {
                Some(_) => {
                    ipc::is_served::<VerdictRequest, VerdictResponse>(node, &served, limits)?
                }
                None => ipc::is_served::<SolveRequest, SolveResponse>(node, &served, limits)?,
            };
            if up {
                break;
            }
            if let Ok(Some(status)) = children.running[index].child.try_wait() {
                return Err(LaunchError::Exited {
                    role: "bridge".into(),
                    name,
                    status: status.to_string(),
                });
            }
            if waiting.elapsed() > Duration::from_secs(30)
                || !ipc::pause(node, Duration::from_millis(20))
            {
                return Err(LaunchError::Timeout(waiting.elapsed()));
            }
        }
        eprintln!(
            "irle: {} is on another host, reached through {}",
            if evaluator.is_some() {
                format!("evaluator {name:?}")
            } else {
                "the simulator".into()
            },
            remote.endpoint
        );
    }
    if ipc::is_served::<SolveRequest, SolveResponse>(node, &services::solve(experiment), limits)? {
        external.push(ProcessInfo {
            role: "simulator".into(),
            name: "simulator".into(),
            pid: None,
            started: false,
        });
    } else {
        services_started.push(children.spawn(
            &plan.bin_dir.join("irle-simulator"),
            &with_common(&plan.simulator_args),
            "simulator",
            "simulator",
        )?);
    }
    for evaluator in &plan.evaluators {
        if ipc::is_served::<VerdictRequest, VerdictResponse>(
            node,
            &services::verdict(experiment, &evaluator.name),
            limits,
        )? {
            eprintln!(
                "irle: using the evaluator {:?} that is already served",
                evaluator.name
            );
            external.push(ProcessInfo {
                role: "evaluator".into(),
                name: evaluator.name.clone(),
                pid: None,
                started: false,
            });
        } else {
            let mut args = with_common(&evaluator.args);
            args.extend(["--name".to_string(), evaluator.name.clone()]);
            if let Some(durability) = durability {
                args.extend(path_arg("--log", durability.evaluator_log(&evaluator.name)));
            }
            services_started.push(children.spawn(
                &plan.bin_dir.join("irle-evaluator"),
                &args,
                "evaluator",
                &evaluator.name,
            )?);
        }
    }

    // Subscribe before any learner starts, so no report is missed.
    let subscribers = plan
        .learners
        .iter()
        .map(|l| {
            ProgressSubscriber::<Progress>::create(
                node,
                &services::progress(experiment, &l.name),
                limits,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    for learner in &plan.learners {
        for earlier in &learner.after {
            if !plan.learners.iter().any(|l| l.name == *earlier) {
                return Err(LaunchError::Plan(format!(
                    "learner {} starts from the answers of {earlier}, which the plan does not have",
                    learner.name
                )));
            }
        }
        if !learner.after.is_empty() && durability.is_none() {
            return Err(LaunchError::Plan(
                "sharing answers between learners needs a state directory".into(),
            ));
        }
    }
    let learner_args = |learner: &LearnerSpec| -> Vec<String> {
        let mut args = with_common(&learner.args);
        args.extend(
            [
                "--robot",
                &learner.robot,
                "--evaluator",
                &learner.evaluator,
                "--name",
                &learner.name,
                "--linger",
                "60",
            ]
            .map(String::from),
        );
        if let Some(durability) = durability {
            let state = durability.learner_state(&learner.name);
            let resume = durability.resume && state.exists();
            args.extend(path_arg("--state", state));
            if resume {
                args.push("--resume".into());
            }
            for earlier in &learner.after {
                args.extend(path_arg("--prior", durability.learner_state(earlier)));
            }
        }
        args
    };
    // A learner starts once every learner it starts from has finished.
    let mut learner_index: Vec<Option<usize>> = vec![None; plan.learners.len()];

    let timeout = plan.service.wait().timeout;
    let started = Instant::now();
    let mut results: Vec<Option<ProgressReport>> = vec![None; plan.learners.len()];
    while results.iter().any(Option::is_none) {
        if started.elapsed() > timeout {
            return Err(LaunchError::Timeout(timeout));
        }
        for (i, learner) in plan.learners.iter().enumerate() {
            let ready = learner.after.iter().all(|earlier| {
                plan.learners
                    .iter()
                    .position(|l| l.name == *earlier)
                    .is_some_and(|j| results[j].is_some())
            });
            if learner_index[i].is_none() && ready {
                learner_index[i] = Some(children.spawn(
                    &plan.bin_dir.join("irle-learner"),
                    &learner_args(learner),
                    "learner",
                    &learner.name,
                )?);
            }
        }
        if !ipc::pause(node, Duration::from_millis(20)) {
            return Err(LaunchError::Interrupted);
        }
        for (i, subscriber) in subscribers.iter().enumerate() {
            while let Some(message) = subscriber.receive()? {
                let report = match message.decode() {
                    Ok(report) => report,
                    Err(error) => {
                        eprintln!(
                            "irle: ignored a malformed progress message from {}: {error}",
                            plan.learners[i].name
                        );
                        continue;
                    }
                };
                on_progress(&report);
                match report.state {
                    progress_state::DONE => {
                        if let Some(index) = learner_index[i] {
                            Children::stop(
                                &mut children.running[index].child,
                                Duration::from_secs(3),
                            );
                        }
                        results[i] = Some(report);
                    }
                    progress_state::FAILED => {
                        return Err(LaunchError::Learner {
                            learner: report.learner,
                            message: report.message,
                        });
                    }
                    _ => {}
                }
            }
        }
        for (i, index) in learner_index.iter().enumerate() {
            let Some(index) = index else { continue };
            if results[i].is_some() {
                continue;
            }
            let Ok(Some(status)) = children.running[*index].child.try_wait() else {
                continue;
            };
            let name = &plan.learners[i].name;
            let restarts = children.running[*index].restarts;
            match durability {
                Some(d) if restarts < d.max_restarts => {
                    let state = d.learner_state(name);
                    let resume = state.exists();
                    eprintln!(
                        "irle: learner {name} exited ({status}) without a result; restarting it{} (restart {} of {})",
                        if resume { " from its saved state" } else { "" },
                        restarts + 1,
                        d.max_restarts
                    );
                    let extra: Vec<String> = if resume {
                        vec!["--resume".into()]
                    } else {
                        Vec::new()
                    };
                    children.restart(*index, &extra)?;
                }
                _ => {
                    return Err(LaunchError::Learner {
                        learner: name.clone(),
                        message: format!("exited ({status}) without a result"),
                    });
                }
            }
        }
        for index in &services_started {
            let Ok(Some(status)) = children.running[*index].child.try_wait() else {
                continue;
            };
            let Started { info, restarts, .. } = &children.running[*index];
            match durability {
                Some(d) if *restarts < d.max_restarts => {
                    eprintln!(
                        "irle: {} {} exited ({status}); restarting it (restart {} of {})",
                        info.role,
                        info.name,
                        restarts + 1,
                        d.max_restarts
                    );
                    children.restart(*index, &[])?;
                }
                _ => {
                    return Err(LaunchError::Exited {
                        role: info.role.clone(),
                        name: info.name.clone(),
                        status: status.to_string(),
                    });
                }
            }
        }
    }
    let mut processes: Vec<ProcessInfo> = children
        .running
        .iter()
        .map(|started| started.info.clone())
        .collect();
    processes.extend(external);
    let traces = std::mem::take(&mut children.traces);
    drop(children);
    if let Some(durability) = durability
        && !durability.keep
    {
        remove_state(durability, plan);
    }
    Ok(LaunchOutcome {
        results: results.into_iter().flatten().collect(),
        processes,
        traces,
    })
}

/// The directory holding this executable, where the sibling irle binaries live.
pub fn sibling_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
}
