//! Crashes in the middle of `irle reproduce`: SIGKILL of the evaluator, the simulator, a
//! learner, or the launcher itself, at seeded random moments. The final tables must equal an
//! undisturbed run's, no question may reach an evaluator's judge twice (its answer log holds
//! each question once, and exactly as many as the undisturbed run asks), and nothing may be
//! left running.

use crate::harness::{self, Processes, TempDir, run_with_timeout, unique};
use irle_common::{SplitMix64, Weights};
use irle_evaluator::judge::Answerer;
use irle_launcher::cli::ReproduceArgs;
use std::collections::HashSet;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const TIMEOUT: Duration = Duration::from_secs(180);

/// Pids of running `binary` processes of `experiment` (found by their command lines).
fn pids_of(binary: &str, experiment: &str) -> Vec<i32> {
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(command) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = command
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let is_binary = args
            .first()
            .is_some_and(|a| Path::new(a).file_name().is_some_and(|f| f == binary));
        let zombie = std::fs::read_to_string(entry.path().join("stat")).is_ok_and(|stat| {
            stat.rsplit(')')
                .next()
                .is_some_and(|s| s.trim_start().starts_with('Z'))
        });
        // Every process started from typed arguments names its experiment this way.
        if is_binary && !zombie && args.contains(&format!("--experiment={experiment}")) {
            pids.push(pid);
        }
    }
    pids.sort();
    pids
}

/// Waits until no irle process of `experiment` runs, at most `timeout`.
fn wait_until_gone(experiment: &str, timeout: Duration) {
    let started = Instant::now();
    let left = || {
        ["irle", "irle-simulator", "irle-evaluator", "irle-learner"]
            .iter()
            .flat_map(|b| {
                pids_of(b, experiment)
                    .into_iter()
                    .map(move |p| format!("{b} {p}"))
            })
            .collect::<Vec<_>>()
    };
    while !left().is_empty() {
        assert!(
            started.elapsed() < timeout,
            "still running after {timeout:?}: {:?}",
            left()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn sigkill(pid: i32) {
    // SAFETY: kill(2) on a pid just read from /proc; at worst it has exited already.
    unsafe {
        libc::kill(pid, libc::SIGKILL);
    }
}

/// A question as the answer logs identify it: both mu (bit patterns) and the attempt.
type Question = (Vec<u64>, Vec<u64>, u32);

/// What a run left: its JSON and, per evaluator, the questions its judge answered.
struct RunRecord {
    json: serde_json::Value,
    judged: Vec<Vec<Question>>,
}

/// Reads a finished run's JSON and answer logs, checking no question was judged twice.
fn record_of(json: &Path, state_dir: &Path) -> RunRecord {
    let json = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let mut judged = Vec::new();
    for objective in ["w1", "w2"] {
        let log = state_dir.join(format!("evaluator-{objective}.log"));
        let mut seen = HashSet::new();
        let mut questions = Vec::new();
        for record in irle_evaluator::log::read_log(&log).unwrap() {
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let (a, b) = (bits(&record.first), bits(&record.second));
            assert!(
                !seen.contains(&(b.clone(), a.clone(), record.attempt))
                    && seen.insert((a.clone(), b.clone(), record.attempt)),
                "{objective}: question {} of {} was put to the judge twice",
                record.query_id,
                record.learner
            );
            questions.push((a, b, record.attempt));
        }
        questions.sort();
        judged.push(questions);
    }
    RunRecord { json, judged }
}

/// The undisturbed multi-process run (once per test binary), checked against the in-process
/// tables.
fn undisturbed() -> &'static RunRecord {
    static RECORD: std::sync::OnceLock<RunRecord> = std::sync::OnceLock::new();
    RECORD.get_or_init(|| {
        let experiment = unique("undisturbed");
        let dir = TempDir::new(&experiment);
        let (state_dir, json, single) = (
            dir.0.join("state"),
            dir.0.join("run.json"),
            dir.0.join("single.json"),
        );
        let output = run_with_timeout(&mut reproduce(&experiment, &state_dir, &json), TIMEOUT);
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        let mut args = harness::reproduce_args(harness::DEFAULT_EXPERIMENT);
        (args.in_process, args.json) = (true, Some(single.clone()));
        let output = run_with_timeout(&mut harness::reproduce(args), TIMEOUT);
        assert!(output.status.success());
        let record = record_of(&json, &state_dir);
        let single: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&single).unwrap()).unwrap();
        for table in ["table2", "table3", "table4"] {
            assert_eq!(record.json[table], single[table], "{table} differs");
        }
        record
    })
}

/// The same tables as the undisturbed run, and the judges asked exactly its questions, each once.
fn check_run(json: &Path, state_dir: &Path) {
    let reference = undisturbed();
    let run = record_of(json, state_dir);
    for table in ["table2", "table3", "table4"] {
        assert_eq!(run.json[table], reference.json[table], "{table} differs");
    }
    for (objective, (ours, theirs)) in ["w1", "w2"]
        .iter()
        .zip(run.judged.iter().zip(&reference.judged))
    {
        assert_eq!(
            ours.len(),
            theirs.len(),
            "evaluator {objective}: {} questions judged, the undisturbed run judges {}",
            ours.len(),
            theirs.len()
        );
        assert!(
            ours == theirs,
            "evaluator {objective} was asked other questions"
        );
    }
}

/// `irle reproduce` of `experiment` with evaluators at a person's pace, its state kept in
/// `state_dir` (10 restarts a process), its JSON written to `json`.
fn reproduce_paced(experiment: &str, state_dir: &Path, json: &Path) -> ReproduceArgs {
    let mut args = harness::reproduce_args(experiment);
    args.evaluators.think_ms = 30;
    args.durability.keep_state = true;
    args.durability.max_restarts = 10;
    args.durability.state_dir = Some(state_dir.to_path_buf());
    args.json = Some(json.to_path_buf());
    args
}

/// The command of [`reproduce_paced`], resuming the state if `resume`.
fn reproduce_with(experiment: &str, state_dir: &Path, json: &Path, resume: bool) -> Command {
    let mut args = reproduce_paced(experiment, state_dir, json);
    args.durability.resume = resume;
    let mut command = harness::reproduce(args);
    command.stdout(Stdio::null());
    command
}

/// The command of [`reproduce_paced`].
fn reproduce(experiment: &str, state_dir: &Path, json: &Path) -> Command {
    reproduce_with(experiment, state_dir, json, false)
}

#[test]
fn sigkills_of_the_evaluator_simulator_and_learners_change_nothing() {
    let seed = 0x1a2b_3c4d;
    let mut rng = SplitMix64::new(seed);
    let experiment = unique("faults");
    let dir = TempDir::new(&experiment);
    let (state_dir, json) = (dir.0.join("state"), dir.0.join("run.json"));
    let mut processes = Processes::new("faults");
    processes.start("irle", &mut reproduce(&experiment, &state_dir, &json));
    let mut killed = Vec::new();
    for target in [
        "irle-evaluator",
        "irle-simulator",
        "irle-learner",
        "irle-evaluator",
        "irle-learner",
    ] {
        std::thread::sleep(Duration::from_millis(150 + rng.below(250) as u64));
        let pids = pids_of(target, &experiment);
        if pids.is_empty() {
            continue;
        }
        let pid = pids[rng.below(pids.len())];
        sigkill(pid);
        killed.push(format!("{target} {pid}"));
    }
    let (status, _) = processes.wait_exit("irle", TIMEOUT);
    let log = processes.log("irle");
    assert!(
        status.success(),
        "seed {seed:#x}, killed {killed:?}:\n{log}"
    );
    assert!(
        killed.len() >= 3 && log.matches("restarting it").count() >= 3,
        "seed {seed:#x}: the run ended before the crashes (killed {killed:?}):\n{log}"
    );
    check_run(&json, &state_dir);
    wait_until_gone(&experiment, Duration::from_secs(10));
}

/// SIGKILL of the launcher mid-run, then at once (its children still ending) a run without
/// `--resume` is refused and one with it finishes: the same tables, nothing judged twice.
#[test]
fn a_killed_launcher_is_resumed_without_asking_anything_twice() {
    let seed = 0x5eed_0002;
    let mut rng = SplitMix64::new(seed);
    let experiment = unique("relaunch");
    let dir = TempDir::new(&experiment);
    let (state_dir, json) = (dir.0.join("state"), dir.0.join("run.json"));
    let mut processes = Processes::new("relaunch");
    processes.start("first", &mut reproduce(&experiment, &state_dir, &json));
    // Killed mid-run: once some answer is saved, a little later.
    wait_for_a_saved_answer(&processes, &state_dir);
    std::thread::sleep(Duration::from_millis(rng.below(400) as u64));
    processes.kill("first");
    // No waiting for its children (they get SIGTERM on the parent's death and are ending):
    // the next launcher waits for what they still hold, with a message, and starts anew.
    assert!(
        !json.exists(),
        "the first run finished before it was killed"
    );

    let refused = run_with_timeout(&mut reproduce(&experiment, &state_dir, &json), TIMEOUT);
    let message = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success() && message.contains("--resume"),
        "an unfinished run was not protected: {message}"
    );
    resume_and_check(&experiment, &state_dir, &json);
}

/// Ctrl-C (SIGINT) of the launcher mid-run is a stop, not a failure: the launcher names the
/// state directory that keeps the answers and `--resume`, no learner says it failed, and the
/// resumed run finishes with the same tables, nothing judged twice.
#[test]
fn an_interrupted_launcher_says_where_the_answers_are_kept_and_resumes() {
    let experiment = unique("interrupt");
    let dir = TempDir::new(&experiment);
    let (state_dir, json) = (dir.0.join("state"), dir.0.join("run.json"));
    let mut processes = Processes::new("interrupt");
    processes.start("first", &mut reproduce(&experiment, &state_dir, &json));
    wait_for_a_saved_answer(&processes, &state_dir);
    processes.signal("first", libc::SIGINT);
    let (status, _) = processes.wait_exit("first", TIMEOUT);
    let log = processes.log("first");
    assert!(
        !status.success() && !json.exists(),
        "not interrupted:\n{log}"
    );
    let kept = format!("the answers so far are kept in {}", state_dir.display());
    assert!(log.contains(&kept) && log.contains("--resume"), "{log}");
    let failed = |line: &&str| line.starts_with("irle-learner:") && line.contains("failed");
    assert!(
        !log.lines().any(|line| failed(&line)),
        "an interruption is not a failure:\n{log}"
    );
    resume_and_check(&experiment, &state_dir, &json);
}

/// A run whose results cannot be delivered (its standard output closed before the tables)
/// keeps its saved answers though it was not told to: `--resume` then gives the tables without
/// asking anything again.
#[test]
fn a_run_whose_results_cannot_be_written_keeps_its_answers() {
    let experiment = unique("unwritten");
    let dir = TempDir::new(&experiment);
    let (state_dir, json) = (dir.0.join("state"), dir.0.join("run.json"));
    let mut args = reproduce_paced(&experiment, &state_dir, &json);
    args.durability.keep_state = false;
    let mut command = harness::reproduce(args);
    command.stdout(Stdio::piped());
    let mut processes = Processes::new("unwritten");
    drop(processes.start("closed", &mut command).stdout.take());
    let (status, _) = processes.wait_exit("closed", TIMEOUT);
    let log = processes.log("closed");
    assert!(!status.success() && log.contains("Broken pipe"), "{log}");
    assert_eq!(
        saved_states(&state_dir),
        6,
        "the answers were removed:\n{log}"
    );
    resume_and_check(&experiment, &state_dir, &json);
}

/// `--resume` of a state directory that is missing (a mistyped `--state-dir`) or holds nothing
/// saved exits 2 with a message naming the directory, and starts nothing (a new run would put
/// every question to the person again).
#[test]
fn resuming_nothing_is_an_error_naming_the_directory() {
    let experiment = unique("nothing");
    let dir = TempDir::new(&experiment);
    let (missing, empty) = (dir.0.join("missing"), dir.0.join("empty"));
    std::fs::create_dir_all(&empty).unwrap();
    for state_dir in [&missing, &empty] {
        let json = dir.0.join("run.json");
        let output = run_with_timeout(
            &mut reproduce_with(&experiment, state_dir, &json, true),
            TIMEOUT,
        );
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.contains(&state_dir.display().to_string())
                && stderr.contains("nothing was started"),
            "{stderr}"
        );
        assert!(!json.exists(), "a run was started: {stderr}");
    }
    assert!(!missing.exists(), "the missing directory was created");
}

#[test]
fn a_second_launcher_of_a_running_experiment_is_refused() {
    let experiment = unique("twice");
    let dir = TempDir::new(&experiment);
    let mut processes = Processes::new("twice");
    processes.start(
        "first",
        &mut reproduce(&experiment, &dir.0.join("state"), &dir.0.join("run.json")),
    );
    processes.wait_for_log("first", "serving", TIMEOUT);
    let second = run_with_timeout(
        &mut reproduce(&experiment, &dir.0.join("other"), &dir.0.join("other.json")),
        TIMEOUT,
    );
    let message = String::from_utf8_lossy(&second.stderr);
    assert!(
        !second.status.success() && message.contains("is already running"),
        "{message}"
    );
    let (status, _) = processes.wait_exit("first", TIMEOUT);
    assert!(status.success(), "{}", processes.log("first"));
}

/// `--resume` of a state file of another learner's setup is refused before anything starts
/// (exit 2), naming the file and both setups.
#[test]
fn a_resume_of_another_setups_state_starts_nothing() {
    let experiment = unique("setup");
    let dir = TempDir::new(&experiment);
    let state_dir = dir.0.join("state");
    std::fs::create_dir_all(&state_dir).unwrap();
    let other = irle_learner::state::LearnerState {
        version: irle_learner::state::STATE_VERSION,
        learner: "walker-w1".into(),
        robot: "crawler".into(),
        evaluator: "w1".into(),
        strategy: "paper".into(),
        n_features: 3,
        sign: Some("negative".into()),
        queries: Vec::new(),
        judge: None,
        seed: None,
    };
    irle_learner::state::save(&state_dir.join("learner-walker-w1.state"), &other).unwrap();
    let output = run_with_timeout(
        &mut reproduce_with(&experiment, &state_dir, &dir.0.join("run.json"), true),
        TIMEOUT,
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    let last = stderr.lines().last().unwrap_or("");
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        last.contains("saved for learner walker-w1 (robot crawler")
            && last.contains("nothing was started"),
        "the last line does not say why: {last}"
    );
    assert!(!stderr.contains("serving"), "something started: {stderr}");
}

/// A child that fails for a reason of its own (an evaluator given the answer log of another
/// judge) is named in the launcher's last line with what the child said, not only with its
/// exit status, and, since a restart cannot change it, is not restarted.
#[test]
fn a_failing_childs_own_message_reaches_the_launchers_last_line() {
    let experiment = unique("damaged");
    let dir = TempDir::new(&experiment);
    let state_dir = dir.0.join("state");
    std::fs::create_dir_all(&state_dir).unwrap();
    let another = irle_evaluator::LinearEvaluator::new(Weights::new(vec![-1.0, 0.0, 0.0]).unwrap());
    let log = state_dir.join("evaluator-w1.log");
    drop(irle_evaluator::log::LoggedJudge::open(another, &log, Answerer::Costly).unwrap());
    let output = run_with_timeout(
        &mut reproduce_with(&experiment, &state_dir, &dir.0.join("run.json"), true),
        TIMEOUT,
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    let last = stderr.lines().last().unwrap_or("");
    assert!(!output.status.success(), "{stderr}");
    assert!(
        last.contains("evaluator w1") && last.contains("holds the answers of judge"),
        "the last line does not say why: {last}"
    );
    // A restart cannot change a wrong file: the evaluator is not started again and again.
    assert!(
        last.contains("a restart cannot change"),
        "not named permanent: {last}"
    );
    assert!(
        !stderr.lines().any(|l| l.contains("restarting")),
        "a permanent failure was retried: {stderr}"
    );
    wait_until_gone(&experiment, Duration::from_secs(10));
}

/// Waits until some learner has saved an answer in `state_dir` (however loaded the machine).
fn wait_for_a_saved_answer(processes: &Processes, state_dir: &Path) {
    let started = Instant::now();
    while saved_states(state_dir) == 0 {
        assert!(started.elapsed() < TIMEOUT, "{}", processes.all_logs());
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Resumes the run saved in `state_dir` and checks it gives the undisturbed run's tables,
/// nothing judged twice; then waits for its processes to be gone.
fn resume_and_check(experiment: &str, state_dir: &Path, json: &Path) {
    let resumed = run_with_timeout(
        &mut reproduce_with(experiment, state_dir, json, true),
        TIMEOUT,
    );
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    check_run(json, state_dir);
    wait_until_gone(experiment, Duration::from_secs(10));
}

/// How many learner state files `state_dir` holds.
fn saved_states(state_dir: &Path) -> usize {
    std::fs::read_dir(state_dir).map_or(0, |entries| {
        entries
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().ends_with(".state"))
            .count()
    })
}

/// A finished run of `reproduce` under a unique experiment (from `label`) that keeps its
/// state: the directory holding it, the state directory and the JSON file.
fn finished_run(label: &str) -> (String, TempDir, std::path::PathBuf, std::path::PathBuf) {
    let experiment = unique(label);
    let dir = TempDir::new(&experiment);
    let (state_dir, json) = (dir.0.join("state"), dir.0.join("run.json"));
    let first = run_with_timeout(&mut reproduce(&experiment, &state_dir, &json), TIMEOUT);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    (experiment, dir, state_dir, json)
}

/// A bit flipped in a finished learner's state file (its last answer's verdict byte) is caught
/// on `--resume`: the file is kept aside and named, none of its answers is used, and the learner
/// starts over with its evaluator answering from its log: the same tables, nothing judged twice.
#[test]
fn a_damaged_learner_state_is_set_aside_and_recovered_from_the_evaluator_log() {
    let (experiment, _dir, state_dir, json) = finished_run("damaged-state");
    let state = state_dir.join("learner-puller-w1.state");
    let mut bytes = std::fs::read(&state).unwrap();
    // The payload ends with the last answer's verdict (bincode: one byte for an i8).
    *bytes.last_mut().unwrap() ^= 1;
    std::fs::write(&state, &bytes).unwrap();
    let resumed = run_with_timeout(
        &mut reproduce_with(&experiment, &state_dir, &json, true),
        TIMEOUT,
    );
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert!(resumed.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("{} is damaged", state.display())),
        "the damage was not reported: {stderr}"
    );
    assert_eq!(
        std::fs::read(state_dir.join("learner-puller-w1.state.damaged")).unwrap(),
        bytes,
        "the damaged file was not kept as it was"
    );
    check_run(&json, &state_dir);
    wait_until_gone(&experiment, Duration::from_secs(10));
}

/// An answer log deleted after answers were given is an error on `--resume`, not a new log
/// that would put the questions to the person again; nothing is started.
#[test]
fn a_missing_answer_log_with_answers_on_record_is_refused() {
    let (experiment, _dir, state_dir, json) = finished_run("missing-log");
    let log = state_dir.join("evaluator-w1.log");
    std::fs::remove_file(&log).unwrap();
    let resumed = run_with_timeout(
        &mut reproduce_with(&experiment, &state_dir, &json, true),
        TIMEOUT,
    );
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert!(!resumed.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("{} is missing", log.display()))
            && stderr.contains("answers of that evaluator"),
        "{stderr}"
    );
    assert!(!log.exists(), "a new log was created");
    wait_until_gone(&experiment, Duration::from_secs(10));
}

/// A simulator SIGKILLed again and again while it starts (so, now and then, while iceoryx2 is
/// creating one of its services) never keeps the next one from serving; what a killed creator
/// left half-created is removed, with a warning, by the next simulator.
#[test]
fn simulators_killed_while_they_create_their_services_never_block_the_next() {
    let seed = 0x5eed_0003;
    let mut rng = SplitMix64::new(seed);
    let experiment = unique("startkill");
    let mut processes = Processes::new("startkill");
    let simulator = || harness::server("irle-simulator", &harness::simulator_args(&experiment));
    // How long one takes to start serving here and now, so the kills fall across its start.
    let started = Instant::now();
    processes.start("first", &mut simulator());
    processes.wait_for_log("first", "serving", TIMEOUT);
    let start_up = started.elapsed();
    processes.kill("first");
    for round in 0..24 {
        let label = format!("killed-{round}");
        processes.start(&label, &mut simulator());
        let delay = start_up.mul_f64(rng.below(1200) as f64 / 1000.0);
        std::thread::sleep(delay);
        processes.kill(&label);
    }
    processes.start("last", &mut simulator());
    processes.wait_for_log("last", "serving", TIMEOUT);
    let repairs = processes.all_logs().matches("left half-created").count();
    eprintln!("seed {seed:#x}: start-up {start_up:?}; {repairs} half-created services repaired");
    processes.kill("last");
}
