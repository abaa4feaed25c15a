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

/// Children the launcher started; terminated (SIGTERM, then SIGKILL) when dropped.
struct Children {
    running: Vec<(ProcessInfo, Child)>,
    /// Where each child writes its trace.
    trace_dir: PathBuf,
    /// The traces the children write, for merging.
    traces: Vec<TracePart>,
}

impl Children {
    fn spawn(
        &mut self,
        binary: &Path,
        args: &[String],
        role: &str,
        name: &str,
    ) -> Result<usize, LaunchError> {
        let trace = self.trace_dir.join(format!("{role}-{name}.json"));
        let child = Command::new(binary)
            .args(args)
            .arg("--trace")
            .arg(&trace)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .map_err(|source| LaunchError::Spawn {
                binary: binary.to_path_buf(),
                source,
            })?;
        self.traces.push(TracePart {
            path: trace,
            label: format!("{role} {name}"),
        });
        let info = ProcessInfo {
            role: role.into(),
            name: name.into(),
            pid: Some(child.id()),
            started: true,
        };
        self.running.push((info, child));
        Ok(self.running.len() - 1)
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
        for (_, child) in self.running.iter_mut().rev() {
            Self::stop(child, Duration::from_secs(3));
        }
    }
}

/// Runs the plan: starts what is missing, waits for every learner's final report, stops
/// everything it started.
pub fn launch(
    node: &IpcNode,
    plan: &LaunchPlan,
    mut on_progress: impl FnMut(&ProgressReport),
) -> Result<LaunchOutcome, LaunchError> {
    let experiment = &plan.service.experiment;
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

    let mut services_started = Vec::new();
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
    let mut learner_index = Vec::new();
    for learner in &plan.learners {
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
        learner_index.push(children.spawn(
            &plan.bin_dir.join("irle-learner"),
            &args,
            "learner",
            &learner.name,
        )?);
    }

    let timeout = plan.service.wait().timeout;
    let started = Instant::now();
    let mut results: Vec<Option<ProgressReport>> = vec![None; plan.learners.len()];
    while results.iter().any(Option::is_none) {
        if started.elapsed() > timeout {
            return Err(LaunchError::Timeout(timeout));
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
                        let (_, child) = &mut children.running[learner_index[i]];
                        Children::stop(child, Duration::from_secs(3));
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
            let (info, child) = &mut children.running[*index];
            if results[i].is_none()
                && let Ok(Some(status)) = child.try_wait()
            {
                return Err(LaunchError::Learner {
                    learner: info.name.clone(),
                    message: format!("exited ({status}) without a result"),
                });
            }
        }
        for index in &services_started {
            let (info, child) = &mut children.running[*index];
            if let Ok(Some(status)) = child.try_wait() {
                return Err(LaunchError::Exited {
                    role: info.role.clone(),
                    name: info.name.clone(),
                    status: status.to_string(),
                });
            }
        }
    }
    let mut processes: Vec<ProcessInfo> = children
        .running
        .iter()
        .map(|(info, _)| info.clone())
        .collect();
    processes.extend(external);
    let traces = std::mem::take(&mut children.traces);
    drop(children);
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
