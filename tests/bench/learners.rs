//! Many real learners on one simulator and one evaluator: whether every one completes its
//! experiment, and how long the lot takes.

use anyhow::{Context, Result};
use irle_common::cli::CommandLine;
use irle_ipc::ServiceArgs;
use std::io::Read;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// Flags of `irle-bench learners`.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct LearnersArgs {
    /// Learner processes (`split`, the building's three robots in turn), all asking one
    /// evaluator (objective w1) and one simulator.
    #[arg(long, default_value_t = 256, value_parser = super::at_most::<4096>)]
    pub learners: usize,
    /// Give up after this many seconds, stopping what still runs.
    #[arg(long, default_value_t = 900)]
    pub timeout_s: u64,
}

/// How the learners of one run ended.
#[derive(Debug, Default)]
struct Outcome {
    done: usize,
    certified: usize,
    questions: usize,
    failed: usize,
}

/// Runs the learners and prints how many completed, and in what time.
pub fn run(args: &LearnersArgs) -> Result<()> {
    println!(
        "command: cargo run --release -p irle-tests --bin irle-bench -- learners --learners {} --timeout-s {}",
        args.learners, args.timeout_s
    );
    let limits = irle_common::services::Limits::for_learners(args.learners);
    let service = ServiceArgs {
        experiment: format!("bench-learners-{}", std::process::id()),
        max_clients: limits.max_clients,
        max_nodes: limits.max_nodes,
        wait_timeout: args.timeout_s,
        ..ServiceArgs::default()
    };
    let simulator = irle_simulator::cli::Args {
        service: service.clone(),
        building: None,
        mdp: Vec::new(),
    };
    let mut evaluator: irle_evaluator::cli::Args = clap::Parser::parse_from(["irle-evaluator"]);
    evaluator.service = service.clone();
    evaluator.objective = Some("w1".into());
    let mut servers = vec![
        server("irle-simulator", &simulator)?,
        server("irle-evaluator", &evaluator)?,
    ];
    let started = Instant::now();
    let before = super::ipc::cpu_us(libc::RUSAGE_CHILDREN);
    let outcome = run_learners(args, &service);
    let seconds = started.elapsed().as_secs_f64();
    let learners_cpu = super::ipc::cpu_us(libc::RUSAGE_CHILDREN) - before;
    for child in &mut servers {
        super::ipc::stop_child(child);
    }
    let servers_cpu = super::ipc::cpu_us(libc::RUSAGE_CHILDREN) - before - learners_cpu;
    let outcome = outcome?;
    println!(
        "{} learners on one evaluator: {} done ({} certified, {} questions in all), {} failed or stopped, in {seconds:.1} s",
        args.learners, outcome.done, outcome.certified, outcome.questions, outcome.failed
    );
    println!(
        "CPU (user + system): learners {:.2} s in all, {:.1} ms per learner; simulator and evaluator {:.2} s",
        learners_cpu / 1e6,
        learners_cpu / 1e3 / args.learners.max(1) as f64,
        servers_cpu / 1e6
    );
    Ok(())
}

/// Starts the server binary `name` with `args`, its output dropped.
fn server(name: &str, args: &impl CommandLine) -> Result<Child> {
    super::child_command(super::bin_dir().join(name))
        .args(args.to_args()?)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .with_context(|| format!("starting {name}"))
}

/// Starts every learner, waits for all (stopping what runs at the time limit), and reads
/// their result lines.
fn run_learners(args: &LearnersArgs, service: &ServiceArgs) -> Result<Outcome> {
    const ROBOTS: [&str; 3] = ["walker", "puller", "crawler"];
    let mut children = Vec::new();
    for index in 0..args.learners {
        let robot = ROBOTS[index % ROBOTS.len()];
        let mut learner = irle_learner::cli::Args::new(robot, "w1");
        learner.service = service.clone();
        learner.strategy = irle_learner::Strategy::Split;
        learner.name = Some(format!("{robot}-w1-{index}"));
        learner.linger = 0.0;
        let child = super::child_command(super::bin_dir().join("irle-learner"))
            .args(learner.to_args()?)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .context("starting irle-learner")?;
        children.push(child);
    }
    let deadline = Instant::now() + Duration::from_secs(args.timeout_s);
    let mut outcome = Outcome::default();
    for mut child in children {
        while child.try_wait()?.is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        if child.try_wait()?.is_none() {
            super::ipc::stop_child(&mut child);
        }
        let mut output = String::new();
        if let Some(mut stdout) = child.stdout.take() {
            stdout.read_to_string(&mut output)?;
        }
        tally(&mut outcome, &output, child.wait()?.success());
    }
    Ok(outcome)
}

/// Adds one learner's result (its last JSON line) to `outcome`.
fn tally(outcome: &mut Outcome, output: &str, succeeded: bool) {
    let last = output
        .lines()
        .filter_map(|line| serde_json::from_str::<serde_json::Value>(line).ok())
        .next_back();
    match last {
        Some(line) if succeeded && line["state"] == "done" => {
            outcome.done += 1;
            outcome.certified += usize::from(line["certified"] == true);
            outcome.questions += line["queries"].as_u64().unwrap_or(0) as usize;
        }
        _ => outcome.failed += 1,
    }
}
