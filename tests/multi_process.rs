//! The product as users run it: separate processes over iceoryx2.
//! Every test has its own experiment name, so tests run in parallel without crossing.

use crate::harness::{
    self, Processes, TempDir, check_learner_matches_in_process, learner_args, learner_result,
    objective_args, reproduce, reproduce_args, run_with_timeout, simulator_args, unique,
};
use irle_simulator::{Building, ExactSolver};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::Duration;

const TIMEOUT: Duration = Duration::from_secs(120);

fn learner(experiment: &str, robot: &str, evaluator: &str, name: &str) -> Command {
    harness::learner(&learner_args(experiment, robot, evaluator, name))
}

/// A `--stdin` evaluator of 3 features called `name`, its input on a pipe.
fn stdin_evaluator(experiment: &str, name: &str) -> Command {
    stdin_evaluator_with(stdin_evaluator_args(experiment, name))
}

/// The arguments of [`stdin_evaluator`].
fn stdin_evaluator_args(experiment: &str, name: &str) -> irle_evaluator::cli::Args {
    irle_evaluator::cli::Args {
        stdin: true,
        features: Some(3),
        name: Some(name.into()),
        ..harness::evaluator_args(experiment)
    }
}

/// The `--stdin` evaluator of `args`, its standard input a pipe.
fn stdin_evaluator_with(args: irle_evaluator::cli::Args) -> Command {
    let mut command = harness::typed("irle-evaluator", &args);
    command.stdin(Stdio::piped());
    command
}

/// The simulator of `experiment`, serving the embedded building.
fn simulator(experiment: &str) -> Command {
    harness::server("irle-simulator", &simulator_args(experiment))
}

/// The evaluator of `experiment` judging as the building's objective `objective`.
fn objective(experiment: &str, objective: &str) -> Command {
    harness::server("irle-evaluator", &objective_args(experiment, objective))
}

#[test]
fn reproduce_across_processes_equals_in_process_and_leaves_nothing_behind() {
    let dir = TempDir::new(&unique("reproduce"));
    let experiment = unique("paper");
    let (multi, single) = (dir.0.join("multi.json"), dir.0.join("single.json"));
    let trace = dir.0.join("trace.json");
    let mut args = reproduce_args(&experiment);
    args.json = Some(multi.clone());
    args.service.trace = Some(trace.clone());
    let output = run_with_timeout(&mut reproduce(args), TIMEOUT);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    check_trace_follows_queries(&trace);
    let mut args = reproduce_args(harness::DEFAULT_EXPERIMENT);
    (args.in_process, args.json) = (true, Some(single.clone()));
    let reference = run_with_timeout(&mut reproduce(args), TIMEOUT);
    assert!(reference.status.success());
    // The tables must be identical; the latency summary after them naturally differs.
    let tables = |stdout: &[u8]| {
        String::from_utf8_lossy(stdout)
            .split("Latency by stage")
            .next()
            .unwrap_or_default()
            .to_string()
    };
    assert_eq!(
        tables(&output.stdout),
        tables(&reference.stdout),
        "the printed tables differ"
    );
    let multi: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&multi).unwrap()).unwrap();
    let single: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&single).unwrap()).unwrap();
    for table in ["table2", "table3", "table4"] {
        assert_eq!(multi[table], single[table], "{table} differs");
    }
    let processes = multi["processes"].as_array().unwrap();
    assert_eq!(processes.len(), 9, "{processes:?}");
    let mut pids: Vec<u64> = processes
        .iter()
        .map(|p| p["pid"].as_u64().unwrap())
        .collect();
    pids.sort();
    pids.dedup();
    assert_eq!(pids.len(), 9, "pids are not distinct");
    let roles = |role: &str| processes.iter().filter(|p| p["role"] == role).count();
    assert_eq!(
        (roles("simulator"), roles("evaluator"), roles("learner")),
        (1, 2, 6)
    );
    for pid in pids {
        assert!(
            !std::path::Path::new(&format!("/proc/{pid}")).exists() || is_zombie_free(pid),
            "process {pid} is still running"
        );
    }
    for service in [
        irle_common::services::solve(&experiment),
        irle_common::services::verdict(&experiment, "w1"),
    ] {
        assert!(
            !irle_ipc::request_response_exists(&service).unwrap(),
            "{service} was left behind"
        );
    }
}

/// The merged trace has a named track for each of the 9 processes, and every question can be
/// followed by a flow from the learner's request to the evaluator's decision.
fn check_trace_follows_queries(path: &std::path::Path) {
    let events: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let tracks = events
        .iter()
        .filter(|e| e["ph"] == "M" && e["name"] == "process_name")
        .count();
    assert_eq!(tracks, 9, "one track per process");
    let requests = events
        .iter()
        .filter(|e| e["name"] == "verdict_request")
        .count();
    let decisions = events
        .iter()
        .filter(|e| e["name"] == "evaluator_decide")
        .count();
    let flow_starts = events.iter().filter(|e| e["ph"] == "s").count();
    assert!(
        requests > 0 && decisions > 0 && flow_starts == decisions,
        "{requests} requests, {decisions} decisions, {flow_starts} flows"
    );
    for stage in ["iteration", "lis_solve", "solve_request", "simulator_solve"] {
        assert!(
            events.iter().any(|e| e["name"] == stage),
            "no {stage} span in the trace"
        );
    }
}

/// A pid may have been reused by an unrelated process; only an irle binary counts as left over.
fn is_zombie_free(pid: u64) -> bool {
    let command = std::fs::read_to_string(format!("/proc/{pid}/cmdline")).unwrap_or_default();
    !command.contains("irle-")
}

#[test]
fn an_evaluator_that_is_already_served_is_used_not_replaced() {
    let experiment = unique("external");
    let mut processes = Processes::new("external");
    processes.start("w1", &mut objective(&experiment, "w1"));
    processes.wait_for_log("w1", "serving", TIMEOUT);
    let dir = TempDir::new(&unique("external-json"));
    let json = dir.0.join("out.json");
    let mut args = reproduce_args(&experiment);
    args.json = Some(json.clone());
    let output = run_with_timeout(&mut reproduce(args), TIMEOUT);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let document: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let w1 = document["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["role"] == "evaluator" && p["name"] == "w1")
        .cloned()
        .unwrap();
    assert_eq!(w1["started"], false, "{w1}");
    // The external evaluator is still serving: the launcher did not stop what it did not start.
    assert!(
        processes.log("w1").contains("serving") && !processes.log("w1").contains("stopped"),
        "{}",
        processes.all_logs()
    );
}

/// A learner of an experiment file that names an evaluator the file does not define waits for
/// it, and the launcher says so once (a mistyped name would otherwise wait in silence); once
/// that evaluator is served, the run finishes.
#[test]
fn an_evaluator_the_file_does_not_start_is_named_and_waited_for() {
    let experiment = unique("unplanned");
    let dir = TempDir::new(&experiment);
    let file = dir.0.join("late.toml");
    let text = "[[evaluators]]\nname = \"w1\"\nobjective = \"w1\"\n\n\
                [[learners]]\nrobot = \"walker\"\nevaluator = \"w1\"\n\n\
                [[learners]]\nrobot = \"crawler\"\nevaluator = \"late\"\n";
    std::fs::write(&file, text).unwrap();
    let mut processes = Processes::new("unplanned");
    let command = harness::experiment_command(&file, &experiment, |_, _, _| {});
    processes.start("irle", &mut harness::irle(command));
    let said = "learner crawler-late asks evaluator \"late\", which this run does not start \
                (it starts w1)";
    processes.wait_for_log("irle", said, TIMEOUT);
    let mut late = objective_args(&experiment, "w1");
    late.name = Some("late".into());
    processes.start("late", &mut harness::server("irle-evaluator", &late));
    let (status, _) = processes.wait_exit("irle", TIMEOUT);
    let log = processes.log("irle");
    assert!(status.success(), "{log}");
    assert_eq!(log.matches(said).count(), 1, "{log}");
    assert!(
        log.contains("crawler-late") && log.contains("done"),
        "{log}"
    );
}

#[test]
fn sixteen_learners_share_one_evaluator_without_lost_or_misrouted_verdicts() {
    let experiment = unique("sixteen");
    let mut processes = Processes::new("sixteen");
    processes.start("simulator", &mut simulator(&experiment));
    processes.start("evaluator", &mut objective(&experiment, "w1"));
    let robots = ["walker", "puller", "crawler"];
    for i in 0..16 {
        let robot = robots[i % 3];
        processes.start(
            &format!("learner-{i}"),
            &mut learner(&experiment, robot, "w1", &format!("{robot}-{i}")),
        );
    }
    for i in 0..16 {
        let (status, stdout) = processes.wait_exit(&format!("learner-{i}"), TIMEOUT);
        assert!(
            status.success(),
            "learner {i} failed:\n{}",
            processes.all_logs()
        );
        check_learner_matches_in_process(&learner_result(&stdout), robots[i % 3], "w1");
    }
}

#[test]
fn a_learner_started_before_its_evaluator_waits_says_so_and_proceeds() {
    let experiment = unique("late");
    let mut processes = Processes::new("late");
    processes.start("simulator", &mut simulator(&experiment));
    processes.start(
        "learner",
        &mut learner(&experiment, "puller", "w2", "puller-w2"),
    );
    processes.wait_for_log("learner", "waiting for evaluator \"w2\"", TIMEOUT);
    processes.start("evaluator", &mut objective(&experiment, "w2"));
    let (status, stdout) = processes.wait_exit("learner", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    check_learner_matches_in_process(&learner_result(&stdout), "puller", "w2");
}

#[test]
fn the_stdin_evaluator_takes_verdicts_from_a_script() {
    let experiment = unique("stdin");
    let mut processes = Processes::new("stdin");
    processes.start("simulator", &mut simulator(&experiment));
    let evaluator = processes.start(
        "evaluator",
        stdin_evaluator(&experiment, "person").stdout(Stdio::piped()),
    );
    // The script answers as the paper's w1 evaluator would.
    let never = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let script = scripted_person(evaluator, never, Duration::ZERO);
    processes.start(
        "learner",
        &mut learner(&experiment, "crawler", "person", "crawler-person"),
    );
    let (status, stdout) = processes.wait_exit("learner", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    check_learner_matches_in_process(&learner_result(&stdout), "crawler", "w1");
    drop(processes);
    assert!(!script.join().unwrap().is_empty());
}

/// No deadline on a person: a learner whose `--wait-timeout` is 1 s waits for a stdin evaluator
/// (a person behind a terminal) that takes 6 s to answer, and says a person is answering; the
/// same learner gives up on a program as slow (`--think-ms`), saying how long it waited.
#[test]
fn a_person_slower_than_the_wait_timeout_is_waited_for_and_a_slow_program_is_not() {
    let experiment = unique("slow-person");
    let mut processes = Processes::new("slow-person");
    processes.start("simulator", &mut simulator(&experiment));
    let evaluator = processes.start(
        "person",
        stdin_evaluator(&experiment, "person").stdout(Stdio::piped()),
    );
    let never = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let script = scripted_person(evaluator, never, Duration::from_secs(6));
    let slow = irle_evaluator::cli::Args {
        think_ms: 4000,
        name: Some("slow".into()),
        ..harness::weights_args(&experiment, &[-0.10, -0.15, -0.75])
    };
    processes.start("program", &mut harness::server("irle-evaluator", &slow));
    let learner = &mut impatient_walker(&experiment, "person", "walker-person", 1);
    processes.start("learner", learner);
    let hasty = &mut impatient_walker(&experiment, "slow", "walker-slow", 1);
    processes.start("hasty", hasty);
    finds_the_walkers_w1_policy(&mut processes, "learner");
    assert!(
        processes.log("learner").contains("a person is answering"),
        "{}",
        processes.log("learner")
    );
    let (status, _) = processes.wait_exit("hasty", TIMEOUT);
    let said = processes.log("hasty");
    assert!(!status.success(), "{said}");
    assert!(said.contains("no answer or sign of life for 1."), "{said}");
    drop(processes);
    assert!(!script.join().unwrap().is_empty());
}

/// A `split` learner of the walker, asking `evaluator`, that waits at most `wait_timeout` s for
/// an answer from a server it does not see working.
pub(crate) fn impatient_walker(
    experiment: &str,
    evaluator: &str,
    name: &str,
    wait_timeout: u64,
) -> Command {
    let mut args = learner_args(experiment, "walker", evaluator, name);
    args.strategy = irle_learner::Strategy::Split;
    args.service.wait_timeout = wait_timeout;
    harness::learner(&args)
}

/// Waits for the learner started as `label` to end, and checks that it found the walker's
/// policy of objective w1 with `split`.
pub(crate) fn finds_the_walkers_w1_policy(processes: &mut Processes, label: &str) {
    let (status, stdout) = processes.wait_exit(label, TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    crate::harness::check_learner_matches_with(
        &learner_result(&stdout),
        "walker",
        "w1",
        irle_learner::strategy::Strategy::Split,
    );
}

/// A judge that computes over its first question (a rollout, a simulation), 1.5 s of CPU in its
/// own process and then 3 s in a child process it waits for, is waited for by a learner whose
/// `--wait-timeout` is 1 s, since its processes are seen working; the idle program of the test
/// above, which sleeps as long, is not.
#[test]
fn a_judge_that_computes_longer_than_the_wait_timeout_is_waited_for() {
    let python = crate::python::venv_with_iceoryx2();
    let experiment = unique("busy-judge");
    let mut processes = Processes::new("busy-judge");
    processes.start("simulator", &mut simulator(&experiment));
    let first = crate::python::FirstQuestion {
        own_cpu: 1.5,
        in_child: 3.0,
        ..Default::default()
    };
    let judge = &mut crate::python::slow_judge(&python, (&experiment, "busy"), first);
    processes.start("judge", judge);
    processes.wait_for_log("judge", "serving", TIMEOUT);
    let learner = &mut impatient_walker(&experiment, "busy", "walker-busy", 1);
    processes.start("learner", learner);
    finds_the_walkers_w1_policy(&mut processes, "learner");
    let said = processes.log("learner");
    assert!(said.contains("but it is working"), "{said}");
    assert!(
        processes.log("judge").contains("computed"),
        "{}",
        processes.all_logs()
    );
}

/// A judge that waits 3 s on work outside its processes (asleep, as on a GPU server or the
/// network) is waited for by a learner whose `--wait-timeout` is 1 s when it serves with
/// `declare_working`, and given up on by the same learner when it does not.
#[test]
fn a_judge_that_declares_it_works_elsewhere_is_waited_for_and_an_idle_one_is_not() {
    use crate::python::{FirstQuestion, slow_judge};
    let python = crate::python::venv_with_iceoryx2();
    let experiment = unique("waiting-judge");
    let mut processes = Processes::new("waiting-judge");
    processes.start("simulator", &mut simulator(&experiment));
    for (name, declare_working) in [("declared", true), ("idle", false)] {
        let first = FirstQuestion {
            asleep: 3.0,
            declare_working,
            ..FirstQuestion::default()
        };
        let judge = &mut slow_judge(&python, (&experiment, name), first);
        processes.start(name, judge);
        processes.wait_for_log(name, "serving", TIMEOUT);
    }
    let patient = &mut impatient_walker(&experiment, "declared", "walker-declared", 1);
    processes.start("learner", patient);
    let hasty = &mut impatient_walker(&experiment, "idle", "walker-idle", 1);
    processes.start("hasty", hasty);
    finds_the_walkers_w1_policy(&mut processes, "learner");
    let said = processes.log("learner");
    assert!(said.contains("declares it is working elsewhere"), "{said}");
    let (status, _) = processes.wait_exit("hasty", TIMEOUT);
    let said = processes.log("hasty");
    assert!(!status.success(), "{said}");
    assert!(said.contains("no answer or sign of life for 1."), "{said}");
}

#[test]
fn a_python_evaluator_drives_a_learner_to_the_optimal_policy() {
    let python = crate::python::venv_with_iceoryx2();
    let experiment = unique("python");
    let weights = [-0.10, -0.30, -0.60];
    let mut processes = Processes::new("python");
    processes.start("simulator", &mut simulator(&experiment));
    // Only the installed package: `python -m irle_evaluator` is its linear evaluator, in a
    // process group of its own, as a shell's job (not orphaned, so Ctrl-Z stops it).
    let mut command = crate::python::linear_evaluator(&python, &experiment, "py", &weights);
    // SAFETY: signal(2) in the child before exec. SIGHUP's default action, as a terminal's job
    // has it: the suite itself may run under nohup, whose ignoring its children inherit.
    unsafe {
        command.pre_exec(|| {
            libc::signal(libc::SIGHUP, libc::SIG_DFL);
            Ok(())
        });
    }
    let pid = processes.start("python", command.process_group(0)).id();
    processes.wait_for_log("python", "serving", TIMEOUT);
    // Ctrl-Z pauses it and `fg` continues it, serving; before, iceoryx2's handling of SIGTSTP
    // ended it.
    processes.signal("python", libc::SIGTSTP);
    wait_until_stopped(&[pid], &processes);
    processes.signal("python", libc::SIGCONT);
    processes.start(
        "learner",
        &mut learner(&experiment, "crawler", "py", "crawler-py"),
    );
    let (status, stdout) = processes.wait_exit("learner", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    let result = learner_result(&stdout);
    let learned: Vec<f64> = result["weights"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let building = Building::embedded_default().unwrap();
    let crawler = building.robot("crawler").unwrap();
    let objective = irle_common::Weights::new(weights.to_vec()).unwrap();
    let optimal = ExactSolver::new(crawler).solve(&objective).unwrap().eval;
    let learned_mu = ExactSolver::new(crawler)
        .solve(&irle_common::Weights::new(learned).unwrap())
        .unwrap()
        .mu;
    assert!(
        (objective.evaluate(&learned_mu) - optimal).abs() < 1e-9,
        "the learned weights' policy is not optimal for the Python evaluator"
    );
    // The package's `serve` returns cleanly on a hang-up (its terminal closing), as on SIGINT
    // and SIGTERM; before, SIGHUP killed it.
    processes.signal("python", libc::SIGHUP);
    let (status, _) = processes.wait_exit("python", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    assert!(
        processes
            .log("python")
            .contains("python evaluator: stopped")
    );
}

/// `irle experiment FILE --json --report` under a unique experiment name (from `label`): the
/// JSON document, and the report's page with the files beside it.
fn run_experiment_file(file: &str, label: &str) -> (serde_json::Value, String, Vec<String>) {
    let experiment = unique(label);
    let dir = TempDir::new(&unique(label));
    let (json, report) = (dir.0.join("out.json"), dir.0.join("report"));
    let command = harness::experiment_command(file, &experiment, |json_file, report_dir, _| {
        *json_file = Some(json.clone());
        *report_dir = Some(report.clone());
    });
    let output = run_with_timeout(&mut harness::irle(command), TIMEOUT);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    let page = std::fs::read_to_string(report.join("index.html")).unwrap();
    let files = std::fs::read_dir(&report)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let document = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    (document, page, files)
}

#[test]
fn an_experiment_file_runs_its_learners_as_processes() {
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/examples/experiment.toml"
    );
    let (document, page, files) = run_experiment_file(file, "file");
    let learners = document["learners"].as_array().unwrap();
    assert_eq!(learners.len(), 4);
    // Each row says how its learner asked: split by default, the file's sign, its own seed.
    let first = &learners[0];
    assert_eq!(first["strategy"], "split", "{first}");
    assert_eq!(first["sign"], "negative", "{first}");
    assert!(first["seed"].is_null(), "{first}");
    // The report shows each learner's pictures, which its process drew beside the page.
    for learner in learners {
        let picture = format!("{}-regret.svg", learner["name"].as_str().unwrap());
        assert!(files.contains(&picture), "{picture} not in {files:?}");
        assert!(page.contains(&format!("src='{picture}'")), "{page}");
    }
    assert!(
        page.contains("evaluator_decide"),
        "no latency table: {page}"
    );
    let mut careful = learners[0].clone();
    careful["state"] = "done".into();
    // Experiment files default to the split strategy.
    crate::harness::check_learner_matches_with(
        &careful,
        "crawler",
        "w1",
        irle_learner::strategy::Strategy::Split,
    );
    assert_eq!(
        document["processes"].as_array().unwrap().len(),
        7,
        "1 simulator, 2 evaluators, 4 learners"
    );
}

/// A stdin evaluator whose script answers as w1 would, `think` after each question, records
/// every question it is shown, and stops answering (without closing) once `stop` is set.
pub(crate) fn scripted_person(
    evaluator: &mut std::process::Child,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    think: Duration,
) -> std::thread::JoinHandle<Vec<String>> {
    let (mut to_evaluator, from_evaluator) = (
        evaluator.stdin.take().unwrap(),
        evaluator.stdout.take().unwrap(),
    );
    std::thread::spawn(move || {
        let w1 = [-0.10, -0.15, -0.75];
        let mut answered = Vec::new();
        for line in BufReader::new(from_evaluator).lines() {
            let Ok(line) = line else { break };
            if stop.load(std::sync::atomic::Ordering::SeqCst) {
                // Hold the question unanswered, like a person who walked away.
                std::thread::sleep(Duration::from_secs(3600));
            }
            let question: serde_json::Value =
                serde_json::from_str(&line).expect("one JSON line per question");
            std::thread::sleep(think);
            let value = |key: &str| -> f64 {
                question[key]
                    .as_array()
                    .unwrap()
                    .iter()
                    .zip(w1)
                    .map(|(m, w)| m.as_f64().unwrap() * w)
                    .sum()
            };
            let margin = value("first") - value("second");
            let answer = if margin.abs() < 1e-10 {
                "="
            } else if margin > 0.0 {
                "1"
            } else {
                "2"
            };
            if writeln!(to_evaluator, "{answer}").is_err() {
                break;
            }
            answered.push(format!("{}|{}", question["first"], question["second"]));
        }
        answered
    })
}

#[test]
fn a_killed_learner_resumes_from_its_state_without_asking_anything_twice() {
    let experiment = unique("resume");
    let mut processes = Processes::new("resume");
    let state = processes.log_path("learner").with_extension("state");
    processes.start("simulator", &mut simulator(&experiment));
    let stdin_evaluator = || {
        let mut command = stdin_evaluator(&experiment, "person");
        command.stdout(Stdio::piped());
        command
    };
    let durable_learner = |resume: bool| {
        let mut args = learner_args(&experiment, "puller", "person", "puller-person");
        (args.state, args.resume) = (Some(state.clone()), resume);
        harness::learner(&args)
    };
    // First session: the person answers until the state holds a few answers, then walks away.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let first_person = scripted_person(
        processes.start("person-1", &mut stdin_evaluator()),
        stop.clone(),
        Duration::ZERO,
    );
    processes.start("learner", &mut durable_learner(false));
    let started = std::time::Instant::now();
    let saved = loop {
        if let Ok(saved) = irle_learner::state::load(&state)
            && saved.queries.len() >= 5
        {
            stop.store(true, std::sync::atomic::Ordering::SeqCst);
            break saved.queries.len();
        }
        assert!(
            started.elapsed() < TIMEOUT,
            "no state saved:\n{}",
            processes.all_logs()
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    // Give the learner time to save an answer that was in flight, then kill it hard.
    std::thread::sleep(Duration::from_millis(300));
    processes.kill("learner");
    processes.kill("person-1");
    let in_state = irle_learner::state::load(&state).unwrap().queries.len();
    assert!(in_state >= saved);
    drop(first_person);
    // Second session: a fresh person answers everything; the learner resumes.
    let second_stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let second_person = scripted_person(
        processes.start("person-2", &mut stdin_evaluator()),
        second_stop,
        Duration::ZERO,
    );
    processes.start("learner-2", &mut durable_learner(true));
    let (status, stdout) = processes.wait_exit("learner-2", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    check_learner_matches_in_process(&learner_result(&stdout), "puller", "w1");
    processes.kill("person-2");
    let asked_again = second_person.join().unwrap();
    let recorded = irle_learner::state::load(&state).unwrap();
    let first_session: Vec<String> = recorded.queries[..in_state]
        .iter()
        .map(|q| {
            format!(
                "{}|{}",
                serde_json::json!(q.first_mu),
                serde_json::json!(q.second_mu)
            )
        })
        .collect();
    for question in &asked_again {
        assert!(
            !first_session.contains(question),
            "asked again after resuming: {question}"
        );
    }
    assert_eq!(
        in_state + asked_again.len(),
        recorded.queries.len(),
        "every answer is in the state exactly once"
    );
}

#[test]
fn a_restarted_evaluator_answers_repeated_questions_from_its_log() {
    let experiment = unique("log");
    let mut processes = Processes::new("log");
    let log = processes.log_path("answers").with_extension("log");
    processes.start("simulator", &mut simulator(&experiment));
    let evaluator = |processes: &mut Processes, label: &str| {
        processes.start(
            label,
            &mut harness::server(
                "irle-evaluator",
                &irle_evaluator::cli::Args {
                    log: Some(log.clone()),
                    ..objective_args(&experiment, "w1")
                },
            ),
        );
    };
    evaluator(&mut processes, "evaluator-1");
    processes.start(
        "learner-1",
        &mut learner(&experiment, "crawler", "w1", "crawler-1"),
    );
    let (status, stdout) = processes.wait_exit("learner-1", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    check_learner_matches_in_process(&learner_result(&stdout), "crawler", "w1");
    let size = std::fs::metadata(&log).unwrap().len();
    assert!(size > 0);
    // A crash, a restart on the same log, and the same learner asking everything again.
    processes.kill("evaluator-1");
    evaluator(&mut processes, "evaluator-2");
    processes.wait_for_log("evaluator-2", "16 answers replayed", TIMEOUT);
    processes.start(
        "learner-2",
        &mut learner(&experiment, "crawler", "w1", "crawler-2"),
    );
    let (status, stdout) = processes.wait_exit("learner-2", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    check_learner_matches_in_process(&learner_result(&stdout), "crawler", "w1");
    assert_eq!(
        std::fs::metadata(&log).unwrap().len(),
        size,
        "no question reached the judge again"
    );
}

/// A second process under a name already served (an evaluator, a learner) is refused at
/// start with a message naming the service; the first one is not disturbed.
#[test]
fn a_name_already_in_use_is_refused_at_start() {
    let experiment = unique("in-use");
    let mut processes = Processes::new("in-use");
    processes.start("first", &mut objective(&experiment, "w1"));
    processes.wait_for_log("first", "serving", TIMEOUT);
    let second = run_with_timeout(&mut objective(&experiment, "w1"), TIMEOUT);
    let message = String::from_utf8_lossy(&second.stderr);
    assert!(
        !second.status.success() && message.contains("already in use"),
        "{message}"
    );
    // Two learners of one name: the second is refused while the first (waiting for an
    // evaluator nobody serves yet) runs on.
    processes.start(
        "learner",
        &mut learner(&experiment, "puller", "nobody", "twin"),
    );
    processes.wait_for_log("learner", "waiting for", TIMEOUT);
    let twin = run_with_timeout(
        &mut learner(&experiment, "puller", "nobody", "twin"),
        TIMEOUT,
    );
    let message = String::from_utf8_lossy(&twin.stderr);
    assert!(
        !twin.status.success() && message.contains("already in use"),
        "{message}"
    );
    assert!(
        !processes.log("learner").contains("failed"),
        "{}",
        processes.all_logs()
    );
}

/// Security: the shared memory an evaluator maps is owner-only (but for iceoryx2's global node
/// counter, see RELIABILITY.md), and no irle process holds a network socket.
#[test]
fn shared_memory_is_owner_only_and_nothing_listens_on_the_network() {
    use std::os::unix::fs::PermissionsExt;
    let experiment = unique("security");
    let mut processes = Processes::new("security");
    let evaluator = processes
        .start("evaluator", &mut objective(&experiment, "w1"))
        .id();
    processes.wait_for_log("evaluator", "serving", TIMEOUT);
    let maps = std::fs::read_to_string(format!("/proc/{evaluator}/maps")).unwrap();
    let shared: Vec<&str> = maps
        .lines()
        .filter_map(|line| line.split_whitespace().nth(5))
        .filter(|path| path.starts_with("/dev/shm/"))
        .collect();
    assert!(!shared.is_empty(), "the evaluator maps no shared memory?");
    for path in shared {
        let mode = std::fs::metadata(path).unwrap().permissions().mode() & 0o777;
        assert!(
            mode & 0o077 == 0 || path.ends_with("global_mgmt"),
            "{path} is mode {mode:o}"
        );
    }
    let inet_inodes: std::collections::HashSet<String> = ["tcp", "tcp6", "udp", "udp6"]
        .iter()
        .flat_map(|table| {
            std::fs::read_to_string(format!("/proc/net/{table}"))
                .unwrap_or_default()
                .lines()
                .skip(1)
                .filter_map(|line| line.split_whitespace().nth(9).map(String::from))
                .collect::<Vec<_>>()
        })
        .collect();
    for entry in std::fs::read_dir(format!("/proc/{evaluator}/fd"))
        .unwrap()
        .flatten()
    {
        let target = std::fs::read_link(entry.path()).unwrap_or_default();
        let target = target.to_string_lossy();
        if let Some(inode) = target
            .strip_prefix("socket:[")
            .and_then(|s| s.strip_suffix(']'))
        {
            assert!(
                !inet_inodes.contains(inode),
                "the evaluator holds a network socket ({target})"
            );
        }
    }
}

/// `irle reproduce` of `experiment` as `configure` sets it, across processes and in one
/// process, both succeeding: their JSON documents (written in `dir`), in that order.
fn across_and_in_process(
    dir: &TempDir,
    experiment: &str,
    configure: impl Fn(&mut irle_launcher::cli::ReproduceArgs),
) -> (serde_json::Value, serde_json::Value) {
    let (multi, single) = (dir.0.join("multi.json"), dir.0.join("single.json"));
    for (path, in_process) in [(&multi, false), (&single, true)] {
        let mut args = reproduce_args(experiment);
        configure(&mut args);
        (args.json, args.in_process) = (Some(path.clone()), in_process);
        let output = run_with_timeout(&mut reproduce(args), TIMEOUT);
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let read = |path: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    (read(&multi), read(&single))
}

/// Without the signs (`--sign any`), the six learners across processes learn exactly what
/// they learn in one process, their weights reported with |w|_1 = 1; so do they from a
/// shared answer pool.
#[test]
fn unknown_signs_across_processes_equal_in_process() {
    let dir = TempDir::new(&unique("any"));
    for share in [false, true] {
        let (multi, single) = across_and_in_process(&dir, &unique("any"), |args| {
            (args.sign, args.strategy) =
                (irle_learner::WeightSign::ANY, irle_learner::Strategy::Split);
            args.share_answers = share;
        });
        for table in ["table2", "table3", "table4"] {
            assert_eq!(
                multi[table], single[table],
                "{table} differs (shared: {share})"
            );
        }
        for cell in multi["table3"]
            .as_object()
            .unwrap()
            .values()
            .flat_map(|r| r.as_object().unwrap().values())
        {
            let norm: f64 = cell["weights"]
                .as_array()
                .unwrap()
                .iter()
                .map(|w| w.as_f64().unwrap().abs())
                .sum();
            assert!((norm - 1.0).abs() < 1e-9, "|w|_1 = {norm} in {cell}");
            // The field's measures against the objective: the learned policy is optimal, and
            // the weights point into the objective's half of the sphere.
            let (alignment, regret) = (cell["alignment"].as_f64(), cell["regret"].as_f64());
            assert!(alignment.is_some_and(|a| a > 0.0), "{cell}");
            assert!(regret.is_some_and(|r| r.abs() < 1e-9), "{cell}");
        }
    }
}

/// The shared answer pool across processes: each robot's learner starts from the answers its
/// evaluator gave the robots before it; the tables equal the in-process pool's, with fewer
/// questions than without the pool.
#[test]
fn shared_answers_across_processes_equal_the_in_process_pool() {
    let dir = TempDir::new(&unique("shared"));
    let (multi, single) = across_and_in_process(&dir, &unique("shared"), |args| {
        (args.share_answers, args.strategy) = (true, irle_learner::Strategy::Split);
    });
    for table in ["table2", "table3", "table4"] {
        assert_eq!(multi[table], single[table], "{table} differs");
    }
    let questions = |json: &serde_json::Value| -> u64 {
        json["table3"]
            .as_object()
            .unwrap()
            .values()
            .flat_map(|r| r.as_object().unwrap().values())
            .map(|c| c["queries"].as_u64().unwrap())
            .sum()
    };
    let alone = irle_launcher::experiment::reproduce_in_process(
        &Building::embedded_default().unwrap(),
        &irle_launcher::experiment::Learning::of(irle_learner::Strategy::Split),
    )
    .unwrap();
    let without: usize = alone.learned.iter().flatten().map(|c| c.queries).sum();
    assert!(
        (questions(&multi) as usize) < without,
        "{} questions with the pool, {without} without",
        questions(&multi)
    );
}

/// A 36-state gridworld with 10 features saved as an MDP file in `dir`, and 10 hidden positive
/// weights: (the file, the model as loaded from it, the weights, the weights as a flag).
pub(crate) fn many_feature_model(
    dir: &TempDir,
) -> (std::path::PathBuf, irle_simulator::Mdp, Vec<f64>, String) {
    let path = dir.0.join("grid.toml");
    let grid = irle_simulator::gridworld::gridworld(6, 10, 0.9, 3).unwrap();
    std::fs::write(&path, grid.to_toml()).unwrap();
    let mdp = irle_simulator::Mdp::from_file(&path).unwrap();
    let raw: Vec<f64> = (1..=10)
        .map(|i| (i as f64 * 0.618).fract() + 0.05)
        .collect();
    let hidden: Vec<f64> = raw.iter().map(|w| w / raw.iter().sum::<f64>()).collect();
    let flag: Vec<String> = hidden.iter().map(|w| format!("{w:?}")).collect();
    (path, mdp, hidden, flag.join(","))
}

/// The simulator of `experiment` serving the MDP file of `model` (`NAME=FILE`).
pub(crate) fn grid_simulator(experiment: &str, model: &str) -> Command {
    let args = irle_simulator::cli::Args {
        mdp: vec![irle_simulator::cli::ModelArg::parse(model).unwrap()],
        ..simulator_args(experiment)
    };
    harness::server("irle-simulator", &args)
}

/// The evaluator `hidden` of `experiment` judging with the comma-separated `weights`.
pub(crate) fn hidden_args(experiment: &str, weights: &str) -> irle_evaluator::cli::Args {
    irle_evaluator::cli::Args {
        name: Some("hidden".into()),
        weights: Some(weights.to_string()),
        ..harness::evaluator_args(experiment)
    }
}

/// A vertex-free learner of `many_feature_model` with `rule` (10 features, so `--learner auto`
/// is vertex-free).
pub(crate) fn many_feature_learner(experiment: &str, rule: irle_learner::Strategy) -> Command {
    harness::learner(&many_feature_args(experiment, rule))
}

/// The arguments of [`many_feature_learner`].
fn many_feature_args(experiment: &str, rule: irle_learner::Strategy) -> irle_learner::cli::Args {
    let mut args = learner_args(experiment, "grid", "hidden", &format!("grid-{rule}"));
    (args.strategy, args.features) = (rule, 10);
    (args.sign, args.seed) = (irle_learner::WeightSign::POSITIVE, Some(7));
    args
}

/// The in-process vertex-free run (active or volume removal, samples seeded by `seed`) the
/// processes must reproduce.
pub(crate) fn many_feature_run(
    mdp: &irle_simulator::Mdp,
    hidden: &[f64],
    rule: irle_learner::Strategy,
    seed: u64,
) -> irle_learner::LearnerReport {
    let solver = irle_launcher::in_process::LocalSolver(ExactSolver::new(mdp));
    many_feature_learn(solver, hidden, rule, seed)
}

/// The in-process vertex-free run with `solver` (of `many_feature_model`).
pub(crate) fn many_feature_learn(
    solver: impl irle_learner::ports::RlSolver,
    hidden: &[f64],
    rule: irle_learner::Strategy,
    seed: u64,
) -> irle_learner::LearnerReport {
    use irle_launcher::in_process::LocalEvaluator;
    let settings = irle_learner::LearnerSettings {
        strategy: rule,
        backend: irle_learner::Backend::Samples,
        seed: Some(seed),
        ..Default::default()
    };
    let hidden = irle_common::Weights::new(hidden.to_vec()).unwrap();
    irle_launcher::experiment::learn(
        irle_learner::Problem::new(hidden.len(), irle_learner::WeightSign::POSITIVE),
        solver,
        LocalEvaluator(irle_evaluator::LinearEvaluator::new(hidden)),
        irle_learner::RunSettings::of(settings),
    )
    .unwrap()
}

/// The learned weights of a learner's result line.
pub(crate) fn result_weights(result: &serde_json::Value) -> Vec<f64> {
    result["weights"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

/// Many features across processes: a gridworld with 10 features saved as an MDP file and served
/// by `irle-simulator --mdp`, an evaluator with 10 hidden weights, and two learners
/// (`--strategy active` and `volume-removal`; above 8 features `--learner auto` is vertex-free).
/// Each result equals the in-process vertex-free run with the same seed, its stop certified
/// exactly from the advantage pages the simulator serves, and its policy is optimal for the
/// hidden weights.
#[test]
fn many_features_across_processes_equal_the_in_process_vertex_free_learner() {
    use irle_common::{Weights, dot};
    use irle_learner::Strategy;
    let (experiment, dir) = (unique("many"), TempDir::new("many"));
    let (path, mdp, hidden, weights) = many_feature_model(&dir);
    let mut processes = Processes::new("many");
    let model = format!("grid={}", path.display());
    processes.start("simulator", &mut grid_simulator(&experiment, &model));
    processes.start(
        "evaluator",
        &mut harness::server("irle-evaluator", &hidden_args(&experiment, &weights)),
    );
    let rules = [Strategy::Active, Strategy::VolumeRemoval];
    for rule in rules {
        let name = format!("grid-{}", rule.name());
        processes.start(&name, &mut many_feature_learner(&experiment, rule));
    }
    let best = ExactSolver::new(&mdp)
        .solve(&Weights::new(hidden.clone()).unwrap())
        .unwrap()
        .eval;
    for rule in rules {
        let (status, stdout) = processes.wait_exit(&format!("grid-{}", rule.name()), TIMEOUT);
        assert!(status.success(), "{}", processes.all_logs());
        let result = learner_result(&stdout);
        assert_eq!(result["vertex_free"], true, "{result}");
        assert_eq!(result["certified"], true, "{result}");
        let alone = many_feature_run(&mdp, &hidden, rule, 7);
        let got = result_weights(&result);
        assert_eq!(got, alone.weights.as_slice(), "{rule:?}: {result}");
        assert_eq!(result["queries"].as_u64(), Some(alone.queries.len() as u64));
        let learned = ExactSolver::new(&mdp)
            .solve(&Weights::new(got).unwrap())
            .unwrap();
        let regret = best - dot(&hidden, learned.mu.as_slice());
        assert!(
            regret <= 1e-9 * best.abs().max(1.0),
            "{rule:?}: regret {regret}"
        );
    }
}

/// A vertex-free learner killed mid-run resumes from its state (`--state`, `--resume`): the
/// second session's evaluator is asked none of the first session's questions, every answer is
/// in the state exactly once, and the result equals the undisturbed in-process run.
#[test]
fn a_killed_vertex_free_learner_resumes_without_asking_anything_twice() {
    let (experiment, dir) = (unique("many-resume"), TempDir::new("many-resume"));
    let (path, mdp, hidden, weights) = many_feature_model(&dir);
    let mut processes = Processes::new("many-resume");
    let state = dir.0.join("learner.state");
    let logs = [dir.0.join("answers-1.log"), dir.0.join("answers-2.log")];
    let model = format!("grid={}", path.display());
    processes.start("simulator", &mut grid_simulator(&experiment, &model));
    let evaluator = |log: &std::path::Path, think_ms: u64| {
        let args = irle_evaluator::cli::Args {
            think_ms,
            log: Some(log.to_path_buf()),
            ..hidden_args(&experiment, &weights)
        };
        harness::server("irle-evaluator", &args)
    };
    let durable = |resume: bool| {
        let mut args = many_feature_args(&experiment, irle_learner::Strategy::Active);
        (args.state, args.resume) = (Some(state.clone()), resume);
        harness::learner(&args)
    };
    processes.start("evaluator-1", &mut evaluator(&logs[0], 20));
    processes.start("learner-1", &mut durable(false));
    let started = std::time::Instant::now();
    while irle_learner::state::load(&state).map_or(0, |s| s.queries.len()) < 5 {
        assert!(
            started.elapsed() < TIMEOUT,
            "no state saved:\n{}",
            processes.all_logs()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // Freeze the evaluator, let an answer in flight be saved, then kill both hard.
    processes.signal("evaluator-1", libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(300));
    processes.kill("learner-1");
    processes.kill("evaluator-1");
    let in_state = irle_learner::state::load(&state).unwrap().queries.len();
    processes.start("evaluator-2", &mut evaluator(&logs[1], 0));
    processes.start("learner-2", &mut durable(true));
    let (status, stdout) = processes.wait_exit("learner-2", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    let result = learner_result(&stdout);
    let alone = many_feature_run(&mdp, &hidden, irle_learner::Strategy::Active, 7);
    assert_eq!(
        result_weights(&result),
        alone.weights.as_slice(),
        "{result}"
    );
    assert_eq!(result["queries"].as_u64(), Some(alone.queries.len() as u64));
    let asked = |log: &std::path::Path| -> Vec<(Vec<f64>, Vec<f64>)> {
        irle_evaluator::log::read_log(log)
            .unwrap()
            .into_iter()
            .map(|q| (q.first, q.second))
            .collect()
    };
    let (first, second) = (asked(&logs[0]), asked(&logs[1]));
    assert!(first.len() >= in_state && in_state >= 5);
    assert!(
        second.iter().all(|q| !first.contains(q)),
        "a question was asked again"
    );
    assert_eq!(
        first.len() + second.len(),
        irle_learner::state::load(&state).unwrap().queries.len(),
        "every answer is in the state exactly once"
    );
}

/// The documented many-feature experiment file (`[[models]]`, `sign`) runs through the
/// launcher: its two vertex-free learners end where the in-process runs of the same model,
/// weights and (default) seed end.
#[test]
fn the_many_features_example_runs_through_the_launcher() {
    use irle_learner::Strategy;
    let examples = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/examples");
    let file = format!("{examples}/many-features.toml");
    let (document, _, files) = run_experiment_file(&file, "many-file");
    let example: toml::Value = toml::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    let hidden: Vec<f64> = example["evaluators"][0]["weights"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_float().unwrap())
        .collect();
    let mdp = irle_simulator::Mdp::from_file(std::path::Path::new(&format!(
        "{examples}/grid-10-features.toml"
    )))
    .unwrap();
    let learners = document["learners"].as_array().unwrap();
    for (result, rule) in learners
        .iter()
        .zip([Strategy::Active, Strategy::VolumeRemoval])
    {
        let alone = many_feature_run(&mdp, &hidden, rule, 1);
        assert_eq!(result_weights(result), alone.weights.as_slice(), "{result}");
        assert_eq!(result["queries"].as_u64(), Some(alone.queries.len() as u64));
        // Vertex-free learners draw their regret found at the samples for the report.
        let picture = format!("{}-regret.svg", result["name"].as_str().unwrap_or("?"));
        assert!(files.contains(&picture), "{picture} not in {files:?}");
    }
    assert_eq!(learners.len(), 2);
}

/// Ctrl-Z and `fg` (SIGSTOP, SIGCONT) of the simulator, the evaluator and the learner, again
/// and again mid-run, end none of them: the learner finishes with the in-process result and
/// both services are still serving afterwards.
#[test]
fn a_pause_is_not_a_stop() {
    let experiment = unique("pause");
    let mut processes = Processes::new("pause");
    processes.start("simulator", &mut simulator(&experiment));
    processes.start(
        "evaluator",
        &mut harness::server(
            "irle-evaluator",
            &irle_evaluator::cli::Args {
                think_ms: 15,
                ..objective_args(&experiment, "w1")
            },
        ),
    );
    processes.start(
        "learner",
        &mut learner(&experiment, "puller", "w1", "puller-w1"),
    );
    processes.wait_for_log("evaluator", "serving", TIMEOUT);
    for _ in 0..5 {
        for label in ["evaluator", "simulator", "learner"] {
            std::thread::sleep(Duration::from_millis(40));
            processes.signal(label, libc::SIGSTOP);
            std::thread::sleep(Duration::from_millis(40));
            processes.signal(label, libc::SIGCONT);
        }
    }
    let (status, stdout) = processes.wait_exit("learner", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    check_learner_matches_in_process(&learner_result(&stdout), "puller", "w1");
    for service in ["simulator", "evaluator"] {
        assert!(
            matches!(processes.try_exit(service), Ok(None)),
            "{service} ended after a pause:\n{}",
            processes.all_logs()
        );
    }
}

/// Waits until every process of `pids` is stopped (state `T` in `/proc/<pid>/stat`).
fn wait_until_stopped(pids: &[u32], processes: &Processes) {
    let stopped = |pid: &u32| {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        // The state follows the command name, which is in parentheses.
        stat.rsplit_once(") ")
            .is_some_and(|(_, rest)| rest.starts_with('T'))
    };
    let started = std::time::Instant::now();
    while !pids.iter().all(stopped) {
        assert!(
            started.elapsed() < TIMEOUT,
            "not stopped:\n{}",
            processes.all_logs()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Ctrl-Z, as a terminal sends it (SIGTSTP to the job's process group), stops the simulator,
/// the evaluator and the learner; a pause longer than the learner's `--wait-timeout` is not
/// counted as waiting, and neither is a pause of the evaluator alone (Ctrl-Z in its own
/// terminal), so the learner finishes with the in-process result. Before, iceoryx2 caught
/// SIGTSTP, so Ctrl-Z stopped nothing; and a learner gave up on an evaluator paused for longer
/// than its timeout, or as soon as it was continued itself after such a pause.
#[test]
fn ctrl_z_stops_the_job_and_the_time_stopped_is_not_waiting() {
    let experiment = unique("ctrl-z");
    let mut processes = Processes::new("ctrl-z");
    // One process group, as a shell makes for a job; its parent (this test) is in another group
    // of the same session, so the group is not orphaned and SIGTSTP stops it.
    let mut first = simulator(&experiment);
    let group = processes.start("simulator", first.process_group(0)).id();
    let evaluator = irle_evaluator::cli::Args {
        think_ms: 100,
        ..objective_args(&experiment, "w1")
    };
    let mut evaluator = harness::server("irle-evaluator", &evaluator);
    let evaluator = processes
        .start("evaluator", evaluator.process_group(group as i32))
        .id();
    processes.wait_for_log("evaluator", "serving", TIMEOUT);
    let mut args = learner_args(&experiment, "puller", "w1", "puller-w1");
    args.service.wait_timeout = 3;
    let mut learner = harness::learner(&args);
    let pids = [
        group,
        evaluator,
        processes
            .start("learner", learner.process_group(group as i32))
            .id(),
    ];
    // Mid-run: its 28 questions take 100 ms each to answer.
    std::thread::sleep(Duration::from_millis(300));
    // SAFETY: kill(2) of the process group this test made.
    unsafe { libc::kill(-(group as i32), libc::SIGTSTP) };
    wait_until_stopped(&pids, &processes);
    std::thread::sleep(Duration::from_secs(5));
    // SAFETY: as above.
    unsafe { libc::kill(-(group as i32), libc::SIGCONT) };
    std::thread::sleep(Duration::from_millis(300));
    processes.signal("evaluator", libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(5));
    processes.signal("evaluator", libc::SIGCONT);
    let (status, stdout) = processes.wait_exit("learner", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    check_learner_matches_in_process(&learner_result(&stdout), "puller", "w1");
    let said = processes.log("learner");
    assert!(said.contains("\"w1\" is paused"), "{said}");
}

/// An evaluator replaced mid-run under its name by another judge (other weights) never ends
/// the run "done" on mixed answers: the learner stops at the first answer of the new judge
/// (exit 2, both judges named) and saves none of its answers; resumed against the new judge it
/// stops again; with the first judge back, it finishes as an undisturbed run does.
#[test]
fn a_judge_replaced_mid_run_is_never_taken_for_the_same_one() {
    let experiment = unique("judge");
    let mut processes = Processes::new("judge");
    let state = processes.log_path("learner").with_extension("state");
    processes.start("simulator", &mut simulator(&experiment));
    let paper_w1 = || {
        let mut args = harness::objective_args(&experiment, "w1");
        (args.name, args.think_ms) = (Some("w1".into()), 200);
        harness::server("irle-evaluator", &args)
    };
    let durable = |resume: bool| {
        let mut args = learner_args(&experiment, "puller", "w1", "puller-w1");
        (args.state, args.resume) = (Some(state.clone()), resume);
        harness::learner(&args)
    };
    let saved = || irle_learner::state::load(&state).ok();
    processes.start("w1", &mut paper_w1());
    processes.start("learner", &mut durable(false));
    let started = std::time::Instant::now();
    while saved().is_none_or(|s| s.queries.len() < 2) {
        assert!(started.elapsed() < TIMEOUT, "{}", processes.all_logs());
        std::thread::sleep(Duration::from_millis(5));
    }
    processes.kill("w1");
    let mut other = harness::weights_args(&experiment, &[-0.7, -0.2, -0.1]);
    other.name = Some("w1".into());
    processes.start("other", &mut harness::server("irle-evaluator", &other));
    let stopped = |label: &str, processes: &mut Processes| {
        let (status, _) = processes.wait_exit(label, TIMEOUT);
        let log = processes.log(label);
        assert_eq!(status.code(), Some(2), "{}", processes.all_logs());
        assert!(log.contains("is now another judge"), "{log}");
    };
    stopped("learner", &mut processes);
    let first = saved().expect("the state is kept");
    assert!(first.judge.is_some(), "the judge is recorded");
    processes.start("learner-2", &mut durable(true));
    stopped("learner-2", &mut processes);
    let second = saved().unwrap();
    assert_eq!((second.judge, second.queries), (first.judge, first.queries));
    processes.kill("other");
    processes.start("w1-again", &mut paper_w1());
    processes.start("learner-3", &mut durable(true));
    let (status, stdout) = processes.wait_exit("learner-3", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    check_learner_matches_in_process(&learner_result(&stdout), "puller", "w1");
}

/// Sets the largest file `pid` may write to `bytes` (as a full disk would stop its writes).
fn limit_file_size(pid: u32, bytes: u64) {
    let limit = libc::rlimit {
        rlim_cur: bytes,
        rlim_max: libc::RLIM_INFINITY,
    };
    // SAFETY: prlimit(2) on a child of this test, with a valid limit and no old value.
    let set = unsafe {
        libc::prlimit(
            pid as libc::pid_t,
            libc::RLIMIT_FSIZE,
            &limit,
            std::ptr::null_mut(),
        )
    };
    assert_eq!(set, 0, "prlimit: {}", std::io::Error::last_os_error());
}

/// A person's answer the answer log cannot take (its file size limit is reached, as on a full
/// disk) is reported to the person at once, naming the log, and the question is asked again;
/// the learner waits and does not fail. With room again, the run completes, every answer in
/// the log and nothing lost.
#[test]
fn an_answer_that_cannot_be_saved_is_reported_and_asked_again() {
    let experiment = unique("full");
    let mut processes = Processes::new("full");
    let log = processes.log_path("person").with_extension("answers");
    processes.start("simulator", &mut simulator(&experiment));
    let mut person = stdin_evaluator_with(irle_evaluator::cli::Args {
        log: Some(log.clone()),
        ..stdin_evaluator_args(&experiment, "person")
    });
    person.stdout(Stdio::piped());
    // A write beyond the limit then fails (EFBIG) instead of killing the process.
    // SAFETY: signal(2) in the child before exec; the disposition SIG_IGN survives exec.
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(&mut person, || {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
    let child = processes.start("person", &mut person);
    let pid = child.id();
    let (mut to_person, from_person) = (child.stdin.take().unwrap(), child.stdout.take().unwrap());
    processes.wait_for_log("person", "serving", TIMEOUT);
    // The log holds its header; no record fits any more.
    limit_file_size(pid, std::fs::metadata(&log).unwrap().len());
    let script = std::thread::spawn(move || {
        let mut notices = Vec::new();
        for line in BufReader::new(from_person).lines() {
            let Ok(line) = line else { break };
            let shown: serde_json::Value = serde_json::from_str(&line).unwrap();
            if let Some(notice) = shown["not_saved"].as_str() {
                notices.push(notice.to_string());
                limit_file_size(pid, libc::RLIM_INFINITY);
                continue;
            }
            let value = |key: &str| -> f64 {
                let mu = shown[key].as_array().unwrap().iter();
                mu.zip([-0.10, -0.15, -0.75])
                    .map(|(m, w)| m.as_f64().unwrap() * w)
                    .sum()
            };
            let answer = if value("first") >= value("second") {
                "1"
            } else {
                "2"
            };
            if writeln!(to_person, "{answer}").is_err() {
                break;
            }
        }
        notices
    });
    processes.start(
        "learner",
        &mut harness::learner(&learner_args(
            &experiment,
            "walker",
            "person",
            "walker-person",
        )),
    );
    let (status, stdout) = processes.wait_exit("learner", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    let result = learner_result(&stdout);
    processes.kill("person");
    let notices = script.join().unwrap();
    assert_eq!(notices.len(), 1, "{notices:?}");
    assert!(
        notices[0].starts_with("not saved: answer log ")
            && notices[0].contains(&log.display().to_string())
            && notices[0].ends_with("you will be asked again"),
        "{notices:?}"
    );
    let logged = irle_evaluator::log::read_log(&log).unwrap();
    assert_eq!(
        Some(logged.len() as u64),
        result["queries"].as_u64(),
        "{result}"
    );
}

/// SIGTERM ends a `--stdin` evaluator at once while a question waits for its answer on a
/// silent standard input; it reads nothing that was not there.
#[test]
fn sigterm_ends_a_stdin_evaluator_mid_question_at_once() {
    let experiment = unique("term");
    let mut processes = Processes::new("term");
    processes.start("simulator", &mut simulator(&experiment));
    let mut person = stdin_evaluator(&experiment, "person");
    person.stdout(Stdio::piped());
    let child = processes.start("person", &mut person);
    let (_to_person, from_person) = (child.stdin.take().unwrap(), child.stdout.take().unwrap());
    processes.start(
        "learner",
        &mut harness::learner(&learner_args(
            &experiment,
            "walker",
            "person",
            "walker-person",
        )),
    );
    let mut shown = String::new();
    BufReader::new(from_person).read_line(&mut shown).unwrap();
    assert!(shown.contains("\"query_id\""), "{shown}");
    processes.signal("person", libc::SIGTERM);
    let (status, _) = processes.wait_exit("person", Duration::from_secs(10));
    assert!(status.success(), "{}", processes.all_logs());
}

/// A model whose features do not tell the behaviours apart, learned with no sign known: the
/// learner certifies at once and reports weights 0 (W holds -w for each w), and says why, so a
/// user who chose such features learns what is wrong with them.
#[test]
fn weights_no_answer_can_orient_are_reported_as_0_and_said_why() {
    let experiment = unique("flat");
    let dir = TempDir::new(&experiment);
    let example = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/examples/two-states.toml"
    );
    let text = std::fs::read_to_string(example).unwrap();
    let flat = dir.0.join("flat.toml");
    std::fs::write(
        &flat,
        text.replace("features = [1.0]", "features = [0.0]")
            .replace("features = [0.5]", "features = [0.0]"),
    )
    .unwrap();
    let mut processes = Processes::new("flat");
    let model = format!("flat={}", flat.display());
    processes.start("simulator", &mut grid_simulator(&experiment, &model));
    processes.start(
        "hidden",
        &mut harness::server("irle-evaluator", &hidden_args(&experiment, "-1")),
    );
    let mut args = learner_args(&experiment, "flat", "hidden", "flat");
    (args.features, args.sign) = (1, irle_learner::WeightSign::parse("any").unwrap());
    args.strategy = irle_learner::Strategy::Split;
    processes.start("learner", &mut harness::learner(&args));
    let (status, stdout) = processes.wait_exit("learner", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    let result = learner_result(&stdout);
    assert_eq!(
        (result["weights"].clone(), result["queries"].clone()),
        (serde_json::json!([0.0]), serde_json::json!(0)),
        "{result}"
    );
    let log = processes.log("learner");
    assert!(
        log.contains("the weights are reported as 0") && log.contains("none could be asked"),
        "{log}"
    );
}

/// The simulator serves `advantages` before `solve`: a learner looks for `advantages` once,
/// after its first solves, so with the other order a learner that came early would stop on
/// samples where one that came later certifies exactly.
#[test]
fn the_simulator_serves_advantages_before_solve() {
    use irle_common::wire::{AdvantageRequest, AdvantageResponse, SolveRequest, SolveResponse};
    let experiment = unique("order");
    let mut processes = Processes::new("order");
    let node = irle_ipc::open_node("test-order").unwrap();
    let limits = harness::service(&experiment).transport().limits;
    let solve = irle_common::services::solve(&experiment);
    processes.start("simulator", &mut simulator(&experiment));
    let served = irle_ipc::wait_until_served::<SolveRequest, SolveResponse>(
        &node,
        &solve,
        limits,
        TIMEOUT,
        || false,
    );
    assert!(served.unwrap(), "{}", processes.all_logs());
    let advantages = irle_common::services::advantages(&experiment);
    let paged =
        irle_ipc::is_served::<AdvantageRequest, AdvantageResponse>(&node, &advantages, limits);
    assert!(paged.unwrap(), "solve was served before advantages");
}
