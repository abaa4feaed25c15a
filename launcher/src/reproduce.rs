//! The launcher's two entry points as library code: the paper's experiment across processes,
//! and any launch plan, each with the per-stage latency summary from the processes' traces.

use crate::Error;
use crate::experiment::{self, LearnedCell, Tables};
use crate::launcher::{self, EvaluatorSpec, LaunchOutcome, LaunchPlan, LearnerSpec};
use clap::Parser;
use irle_common::telemetry::{self, StageLatency, TracePart};
use irle_common::wire::{ProgressReport, ProgressState};
use irle_evaluator::cli::Args as EvaluatorArgs;
use irle_ipc::ServiceArgs;
use irle_learner::WeightSign;
use irle_learner::cli::Args as LearnerArgs;
use irle_learner::strategy::Strategy;
use irle_simulator::Building;
use irle_simulator::cli::Args as SimulatorArgs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A private temporary directory for the children's traces, removed on drop.
pub struct TraceDir(pub PathBuf);

impl TraceDir {
    /// A new directory for experiment `experiment`, owner-only (0700 whatever the umask), under
    /// `$XDG_RUNTIME_DIR` if set, else the temporary directory; its name ends in an
    /// unpredictable suffix, and an existing directory is never reused. Directories that
    /// launchers killed before they could remove them are swept first.
    pub fn create(experiment: &str) -> std::io::Result<Self> {
        let base = std::env::var_os("XDG_RUNTIME_DIR")
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
            .unwrap_or_else(std::env::temp_dir);
        let swept = sweep(&base);
        if swept > 0 {
            tracing::info!(
                "removed {} left by launchers that were killed",
                irle_common::cli::count(swept, "trace directory")
            );
        }
        Self::create_in(&base, experiment)
    }

    /// [`TraceDir::create`] under `base`, recording this launcher's pid inside.
    fn create_in(base: &Path, experiment: &str) -> std::io::Result<Self> {
        use std::os::unix::fs::{DirBuilderExt, PermissionsExt};
        let clock = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let mut rng = irle_common::SplitMix64::new(clock ^ (u64::from(std::process::id()) << 32));
        for _ in 0..16 {
            let path = base.join(format!("irle-traces-{experiment}-{:016x}", rng.next_u64()));
            match std::fs::DirBuilder::new().mode(0o700).create(&path) {
                Ok(()) => {
                    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o700))?;
                    let directory = Self(path);
                    std::fs::write(directory.0.join(OWNER), std::process::id().to_string())?;
                    return Ok(directory);
                }
                Err(error) if error.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(error) => return Err(error),
            }
        }
        Err(std::io::Error::new(
            std::io::ErrorKind::AlreadyExists,
            format!("no unused trace directory name under {}", base.display()),
        ))
    }
}

/// The file in a trace directory that holds its launcher's pid.
const OWNER: &str = "launcher.pid";

/// Removes this user's trace directories under `base` whose launcher is gone (its pid names
/// no process); directories of running launchers, of other users and without a readable pid
/// are left alone. Returns how many were removed.
fn sweep(base: &Path) -> usize {
    use std::os::unix::fs::MetadataExt;
    let Ok(entries) = std::fs::read_dir(base) else {
        return 0;
    };
    // SAFETY: geteuid has no preconditions and cannot fail.
    let me = unsafe { libc::geteuid() };
    let mut removed = 0;
    for entry in entries.flatten() {
        let path = entry.path();
        let ours = entry
            .file_name()
            .to_string_lossy()
            .starts_with("irle-traces-")
            && std::fs::symlink_metadata(&path).is_ok_and(|m| m.is_dir() && m.uid() == me);
        let pid = std::fs::read_to_string(path.join(OWNER))
            .ok()
            .and_then(|text| text.trim().parse::<i32>().ok())
            .filter(|pid| *pid > 0);
        if let (true, Some(pid)) = (ours, pid)
            && !process_exists(pid)
            && std::fs::remove_dir_all(&path).is_ok()
        {
            removed += 1;
        }
    }
    removed
}

/// Whether a process with this pid exists (signal 0 probes without sending anything).
fn process_exists(pid: i32) -> bool {
    // SAFETY: kill with signal 0 only checks that the process exists and may be signalled.
    let result = unsafe { libc::kill(pid, 0) };
    result == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
}

impl Drop for TraceDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Merges the traces (into `output` if given) and summarises latency per stage.
pub fn summarise(
    traces: &[TracePart],
    output: Option<&Path>,
) -> std::io::Result<Vec<StageLatency>> {
    Ok(telemetry::latency_summary(&telemetry::merge_traces(
        traces, output,
    )?))
}

/// The learners' progress for a person watching: on a terminal one live line per learner,
/// redrawn in place; elsewhere (a log file, CI) a plain line per report.
pub struct ProgressView {
    learners: Vec<String>,
    lines: Vec<String>,
    terminal: bool,
    drawn: bool,
}

impl ProgressView {
    /// A view of `learners` on standard error (live if it is a terminal).
    pub fn new(learners: Vec<String>) -> Self {
        use std::io::IsTerminal;
        let terminal = std::io::stderr().is_terminal();
        Self::with_terminal(learners, terminal)
    }

    /// A view that is live (`terminal`) or plain, whatever standard error is.
    pub fn with_terminal(learners: Vec<String>, terminal: bool) -> Self {
        let lines = learners
            .iter()
            .map(|l| format!("{l:<16} waiting to start"))
            .collect();
        Self {
            learners,
            lines,
            terminal,
            drawn: false,
        }
    }

    /// One learner's line for `report`.
    pub fn line(report: &ProgressReport) -> String {
        let state = match report.state {
            ProgressState::Done => "done",
            ProgressState::Failed => "FAILED",
            ProgressState::Running => "learning",
        };
        format!(
            "{:<16} {state:<9} iteration {:>3}  questions {:>4}  consistent-set vertices {:>3}",
            report.learner, report.iteration, report.n_queries, report.n_vertices
        )
    }

    /// Takes a report: redraws the block on a terminal, else prints its line.
    pub fn update(&mut self, report: &ProgressReport) {
        let line = Self::line(report);
        if !self.terminal {
            tracing::info!("{line}");
            return;
        }
        if let Some(i) = self.learners.iter().position(|l| *l == report.learner) {
            self.lines[i] = line;
        }
        let mut block = String::new();
        if self.drawn {
            block.push_str(&format!("\x1b[{}A", self.lines.len()));
        }
        for line in &self.lines {
            block.push_str("\x1b[2K");
            block.push_str(line);
            block.push('\n');
        }
        // A live display, not a log: it goes to the terminal whatever RUST_LOG says.
        let mut terminal = std::io::stderr().lock();
        let _ = terminal
            .write_all(block.as_bytes())
            .and_then(|()| terminal.flush());
        self.drawn = true;
    }
}

/// How the paper's experiment is run across processes, beyond the building.
#[derive(Debug, Clone)]
pub struct PaperOptions {
    /// Every learner's query strategy.
    pub strategy: Strategy,
    /// The sign of the objectives' weights.
    pub sign: WeightSign,
    /// The seed of every learner's draws (`None`: each strategy's own).
    pub seed: Option<u64>,
    /// The evaluators' probability of a wrong answer (0: honest).
    pub noise: f64,
    /// The seed of the evaluators' wrong answers.
    pub noise_seed: u64,
    /// Milliseconds each evaluator thinks before an answer.
    pub think_ms: u64,
    /// Each learner asks until one verdict leads by this many answers (1: once).
    pub confirm: u32,
    /// Answers each learner may overrule.
    pub tolerate: usize,
    /// Where learners write their pictures, if anywhere.
    pub plots: Option<PathBuf>,
    /// Each learner starts from the answers its objective's evaluator gave the learners of
    /// the robots before it (in building order), which then run first.
    pub share_answers: bool,
}

impl Default for PaperOptions {
    fn default() -> Self {
        Self {
            strategy: Strategy::Paper,
            sign: WeightSign::NEGATIVE,
            seed: None,
            noise: 0.0,
            noise_seed: 1,
            think_ms: 0,
            confirm: 1,
            tolerate: 0,
            plots: None,
            share_answers: false,
        }
    }
}

/// The launch plan of the paper's experiment: 1 simulator, 1 evaluator per objective, 1 learner
/// per (robot, objective).
pub fn paper_plan(
    building: &Building,
    building_path: Option<&Path>,
    service: &ServiceArgs,
    options: &PaperOptions,
    trace_dir: PathBuf,
) -> LaunchPlan {
    let building_path = building_path.map(Path::to_path_buf);
    let evaluators = building
        .objectives()
        .iter()
        .map(|(id, _)| {
            let mut args = EvaluatorArgs::parse_from(["irle-evaluator"]);
            args.objective = Some(id.to_string());
            args.building = building_path.clone();
            args.noise = options.noise;
            args.seed = options.noise_seed;
            args.think_ms = options.think_ms;
            EvaluatorSpec {
                name: id.to_string(),
                args,
            }
        })
        .collect();
    let mut learners = Vec::new();
    for (r, (robot, mdp)) in building.robots().iter().enumerate() {
        for (objective, _) in building.objectives() {
            let after = if options.share_answers {
                building.robots()[..r]
                    .iter()
                    .map(|(earlier, _)| format!("{earlier}-{objective}"))
                    .collect()
            } else {
                Vec::new()
            };
            let mut args = LearnerArgs::new(robot.as_str(), objective.as_str());
            args.strategy = options.strategy;
            args.sign = options.sign.clone();
            args.seed = options.seed;
            args.features = mdp.n_features();
            args.confirm = options.confirm;
            args.tolerate = options.tolerate;
            if let Some(dir) = &options.plots {
                args.plots = Some(dir.clone());
                args.feature_names = mdp.feature_names().to_vec();
            }
            learners.push(LearnerSpec {
                name: format!("{robot}-{objective}"),
                args,
                after,
            });
        }
    }
    let mut simulator = SimulatorArgs::parse_from(["irle-simulator"]);
    simulator.building = building_path;
    LaunchPlan {
        service: service.clone(),
        bin_dir: irle_common::cli::sibling_dir(),
        simulator,
        evaluators,
        learners,
        trace_dir,
        durability: None,
        remote_evaluators: Vec::new(),
        remote_simulator: None,
    }
}

/// Runs the paper's experiment across processes and assembles Tables II-IV from the learners'
/// final reports.
pub fn across_processes(
    building: &Building,
    plan: &LaunchPlan,
) -> Result<(Tables, LaunchOutcome), Error> {
    let node = irle_ipc::open_node("irle-launcher")?;
    let mut view = ProgressView::new(plan.learners.iter().map(|l| l.name.clone()).collect());
    let outcome = launcher::launch(&node, plan, |report| view.update(report))?;
    let n_objectives = building.objectives().len().max(1);
    let cells: Vec<LearnedCell> = outcome
        .results
        .iter()
        .map(|report| LearnedCell {
            weights: report.weights.clone(),
            queries: report.n_queries as usize,
            report: None,
        })
        .collect();
    let learned: Vec<Vec<LearnedCell>> = cells
        .chunks(n_objectives)
        .map(<[LearnedCell]>::to_vec)
        .collect();
    Ok((experiment::assemble(building, learned)?, outcome))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn trace_directories_are_private_new_and_removed() {
        // SAFETY: umask(2) only sets this process's file mode mask.
        let old = unsafe { libc::umask(0) };
        let (first, second) = (
            TraceDir::create("t").unwrap(),
            TraceDir::create("t").unwrap(),
        );
        // SAFETY: as above, restoring the mask.
        unsafe { libc::umask(old) };
        assert_ne!(first.0, second.0, "a name was reused");
        for dir in [&first, &second] {
            let mode = std::fs::metadata(&dir.0).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o700, "{} under umask 000", dir.0.display());
        }
        let path = first.0.clone();
        drop(first);
        assert!(!path.exists());
    }

    /// The paper's plan on the embedded building with `options` and the default services.
    fn default_plan(options: &PaperOptions) -> LaunchPlan {
        let building = Building::embedded_default().unwrap();
        paper_plan(
            &building,
            None,
            &ServiceArgs::default(),
            options,
            std::env::temp_dir(),
        )
    }

    /// `irle reproduce --seed` reaches every learner process's arguments.
    #[test]
    fn the_seed_reaches_every_learner() {
        let plan = default_plan(&PaperOptions {
            seed: Some(5),
            ..PaperOptions::default()
        });
        assert_eq!(plan.learners.len(), 6);
        assert!(plan.learners.iter().all(|l| l.args.seed == Some(5)));
    }

    /// `--resume` of a learner whose saved state records other settings is refused before
    /// anything starts, naming the file and both setups; the same settings, or no `--resume`,
    /// pass.
    #[test]
    fn a_resume_with_other_settings_than_the_saved_ones_is_refused_before_anything_starts() {
        use crate::launcher::{Durability, check_saved_setups};
        let dir = std::env::temp_dir().join(format!("irle-resume-setup-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut plan = default_plan(&PaperOptions::default());
        let durability = |resume| Durability {
            state_dir: dir.clone(),
            resume,
            keep: false,
            max_restarts: 0,
        };
        let learner = &plan.learners[0];
        let path = durability(true).learner_state(&learner.name);
        let saved = learner.args.fresh_state(&learner.name);
        irle_learner::state::save(&path, &saved).unwrap();
        assert!(check_saved_setups(&plan, &durability(true)).is_ok());
        plan.learners[0].args.strategy = irle_learner::Strategy::Active;
        assert!(check_saved_setups(&plan, &durability(false)).is_ok());
        let refused = check_saved_setups(&plan, &durability(true))
            .unwrap_err()
            .to_string();
        assert!(
            refused.contains(&path.display().to_string())
                && refused.contains("strategy paper")
                && refused.contains("strategy active")
                && refused.contains("nothing was started"),
            "{refused}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A plan whose paths cannot be written as its processes' flags is refused by `validate`,
    /// before anything starts, naming the path.
    #[test]
    fn a_path_that_is_not_utf8_is_refused_before_anything_starts() {
        use std::os::unix::ffi::OsStrExt;
        let building = Building::embedded_default().unwrap();
        let not_text = std::path::PathBuf::from(std::ffi::OsStr::from_bytes(b"/tmp/\xffdir"));
        let plan = |bad_state: bool, bad_building: bool| {
            let mut plan = paper_plan(
                &building,
                bad_building.then_some(not_text.as_path()),
                &ServiceArgs::default(),
                &PaperOptions::default(),
                std::env::temp_dir(),
            );
            plan.durability = Some(crate::launcher::Durability {
                state_dir: if bad_state {
                    not_text.clone()
                } else {
                    std::env::temp_dir()
                },
                resume: false,
                keep: false,
                max_restarts: 0,
            });
            crate::launcher::validate(&plan).map_err(|e| e.to_string())
        };
        assert_eq!(plan(false, false), Ok(()));
        let state = plan(true, false).unwrap_err();
        assert!(
            state.contains("the state directory /tmp/") && state.contains("is not UTF-8"),
            "{state}"
        );
        let building = plan(false, true).unwrap_err();
        assert!(
            building.contains("the command line of the simulator"),
            "{building}"
        );
    }

    /// A plan with a learner whose strategy cannot run on its signs (the paper's with an
    /// unknown sign) is refused by `validate` as a usage error, naming the learner; a strategy
    /// that can, passes.
    #[test]
    fn settings_that_cannot_run_on_their_signs_are_refused_before_anything_starts() {
        let mut plan = default_plan(&PaperOptions::default());
        assert!(crate::launcher::validate(&plan).is_ok());
        let last = plan.learners.len() - 1;
        plan.learners[last].args.sign = WeightSign::parse("any").unwrap();
        let refused = crate::launcher::validate(&plan).unwrap_err();
        let message = refused.to_string();
        assert!(matches!(refused, Error::Usage(_)), "{refused:?}");
        assert!(
            message.contains(&format!("learner {}:", plan.learners[last].name))
                && message.contains("--strategy split"),
            "{message}"
        );
        plan.learners[last].args.strategy = irle_learner::Strategy::Split;
        assert!(crate::launcher::validate(&plan).is_ok());
    }

    /// A directory whose launcher is gone is swept; a running launcher's is not.
    #[test]
    fn trace_directories_of_killed_launchers_are_swept() {
        let base = std::env::temp_dir().join(format!("irle-sweep-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        std::fs::create_dir_all(&base).unwrap();
        let live = TraceDir::create_in(&base, "live").unwrap();
        let stale = TraceDir::create_in(&base, "stale").unwrap();
        // A process that has exited: its pid names no process once it is reaped.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        std::fs::write(stale.0.join(OWNER), dead.to_string()).unwrap();
        let stale_path = stale.0.clone();
        std::mem::forget(stale);
        assert_eq!(sweep(&base), 1);
        assert!(!stale_path.exists());
        assert!(live.0.exists(), "a running launcher's directory was swept");
        drop(live);
        let _ = std::fs::remove_dir_all(&base);
    }
}
