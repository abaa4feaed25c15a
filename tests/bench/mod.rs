//! The benchmarks of `irle-bench`. Each prints its figures and the command that reproduces
//! them; the figures go into BENCHMARKS.md. Nothing here is asserted. Their command line is
//! typed ([`Cli`]), so the smoke runs of the test suite and the benchmarks' own child
//! processes are started from values, not flag strings.
//!
//! `cargo run --release -p irle-tests --bin irle-bench -- <ipc|learners|solver|lis|questions|features|noise|stress|e2e>`

pub mod features;
pub mod floor;
pub mod ipc;
pub mod learners;
pub mod lis;
pub mod noise;
pub mod questions;
pub mod shm_floor;
pub mod solver;
pub mod stress;

use anyhow::Result;
use clap::{Parser, Subcommand};
use irle_common::cli::CommandLine;

/// A count of at least 1 and at most `MOST` (a feature count: at most 64, as a message holds;
/// a gridworld's side: at most 1000, as `irle gridworld` takes).
fn at_most<const MOST: usize>(text: &str) -> Result<usize, String> {
    irle_common::cli::parse_count(text, MOST)
}

/// A whole number of at least 1.
fn positive<T>(text: &str) -> Result<T, String>
where
    T: std::str::FromStr<Err = std::num::ParseIntError> + PartialEq + From<u8>,
{
    match text.parse::<T>() {
        Ok(n) if n == T::from(0) => Err("0 is not a positive count".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(format!("{text:?} is not a whole number: {e}")),
    }
}

/// A probability in [0, 1].
fn probability(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(p) if (0.0..=1.0).contains(&p) => Ok(p),
        Ok(p) => Err(format!("{p} is not a probability in [0, 1]")),
        Err(e) => Err(format!("{text:?} is not a number: {e}")),
    }
}

/// irle's benchmarks; each compares against a baseline measured in the same run.
#[derive(Debug, Clone, PartialEq, Parser, serde::Serialize)]
#[command(name = "irle-bench")]
pub struct Cli {
    /// The benchmark.
    #[command(subcommand)]
    pub command: Command,
}

impl Cli {
    /// The flags that run `command` (for a child `irle-bench` or a smoke run).
    pub fn flags(command: Command) -> Vec<String> {
        Cli { command }
            .to_args()
            .expect("the benchmarks' arguments write as flags")
    }
}

/// The benchmarks, and the hidden child processes some of them start.
#[derive(Debug, Clone, PartialEq, Subcommand, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Command {
    /// Verdict round trips over irle's iceoryx2 services vs a blocking Unix socket.
    Ipc(ipc::IpcArgs),
    /// Many real learners on one evaluator and one simulator: do all complete, in what time.
    Learners(learners::LearnersArgs),
    /// The exact RL-solver on gridworlds of 10^3 to 10^6 states vs plain value iteration.
    Solver(solver::SolverArgs),
    /// Vertex enumeration (LIS-solver) vs brute force.
    Lis(lis::LisArgs),
    /// Questions per strategy: the six rescue scenarios and random MDPs.
    Questions(questions::QuestionsArgs),
    /// Many features (k up to 16) without vertices: questions per rule on random MDPs.
    Features(features::FeaturesArgs),
    /// A noisy evaluator: optimal policies recovered with and without majority voting.
    Noise(noise::NoiseArgs),
    /// Lost wake-ups: round trips of many learners paused at random (sleeps, SIGSTOP/SIGCONT).
    Stress(stress::StressArgs),
    /// Wall time of `irle reproduce`, in-process and across processes, by stage.
    E2e(E2eArgs),
    #[command(hide = true)]
    IpcClient(ipc::ClientArgs),
    #[command(hide = true)]
    UdsServer(ipc::UdsServerArgs),
    #[command(hide = true)]
    UdsClient(ipc::ClientArgs),
    #[command(hide = true)]
    ShmServer(shm_floor::ShmServerArgs),
    #[command(hide = true)]
    ShmClient(ipc::ClientArgs),
    #[command(hide = true)]
    SolverOne(solver::OneArgs),
    #[command(hide = true)]
    SolverFile(solver::FileArgs),
}

/// Runs the benchmark the command line names.
pub fn main() -> Result<()> {
    // `RUST_LOG=irle_simulator=debug` shows, e.g., the solver's work per evaluation.
    let _telemetry = irle_common::telemetry::init("irle-bench", None)?;
    match Cli::parse().command {
        Command::Ipc(args) => ipc::run(&args),
        Command::Learners(args) => learners::run(&args),
        Command::Solver(args) => solver::run(&args),
        Command::Lis(args) => lis::run(&args),
        Command::Questions(args) => questions::run(&args),
        Command::Features(args) => features::run(&args),
        Command::Noise(args) => noise::run(&args),
        Command::Stress(args) => stress::run(&args),
        Command::E2e(args) => e2e(&args),
        Command::IpcClient(args) => ipc::iceoryx2_client(&args),
        Command::UdsServer(args) => ipc::uds_server(&args),
        Command::UdsClient(args) => ipc::uds_client(&args),
        Command::ShmServer(args) => shm_floor::server(&args),
        Command::ShmClient(args) => ipc::shm_client(&args),
        Command::SolverOne(args) => solver::one(&args),
        Command::SolverFile(args) => solver::file(&args),
    }
}

/// A command for `program` whose process gets SIGTERM if this benchmark dies first (killed by
/// a test's time bound, say), so that no server outlives it holding the test's output pipe.
pub fn child_command(program: impl AsRef<std::ffi::OsStr>) -> std::process::Command {
    use std::os::unix::process::CommandExt;
    let mut command = std::process::Command::new(program);
    // SAFETY: prctl(2) is async-signal-safe, so it may run between fork and exec.
    unsafe {
        command.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    command
}

/// The directory of this executable, where the other irle binaries are.
pub fn bin_dir() -> std::path::PathBuf {
    irle_common::cli::sibling_dir()
}

/// Peak resident memory of this process, in MiB (VmHWM).
pub fn peak_memory_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

/// The flags of `irle reproduce` as `experiment` (in this process if `in_process`).
fn reproduce_flags(experiment: &str, in_process: bool) -> Vec<String> {
    let irle_launcher::cli::Args { command } = clap::Parser::parse_from(["irle", "reproduce"]);
    let irle_launcher::cli::Command::Reproduce(mut args) = command else {
        unreachable!("irle reproduce parses as reproduce");
    };
    args.service.experiment = experiment.to_string();
    args.in_process = in_process;
    irle_launcher::cli::Args {
        command: irle_launcher::cli::Command::Reproduce(args),
    }
    .to_args()
    .expect("irle's arguments write as flags")
}

/// Flags of `irle-bench e2e`.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct E2eArgs {
    /// Runs of each; the median is reported.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..))]
    pub runs: u32,
}

fn e2e(e2e: &E2eArgs) -> Result<()> {
    println!(
        "command: cargo run --release -p irle-tests --bin irle-bench -- e2e --runs {}",
        e2e.runs
    );
    let irle = bin_dir().join("irle");
    let experiment = format!("bench-e2e-{}", std::process::id());
    for (label, in_process) in [("in-process", true), ("9 processes", false)] {
        let args = reproduce_flags(&experiment, in_process);
        let mut times = Vec::new();
        let mut last = String::new();
        for _ in 0..e2e.runs {
            let started = std::time::Instant::now();
            let output = std::process::Command::new(&irle)
                .args(&args)
                .stderr(std::process::Stdio::null())
                .output()?;
            times.push(started.elapsed().as_secs_f64() * 1000.0);
            anyhow::ensure!(output.status.success(), "irle {args:?} failed");
            last = String::from_utf8_lossy(&output.stdout).to_string();
        }
        times.sort_by(f64::total_cmp);
        println!(
            "\nirle {}: wall time median {:.1} ms (min {:.1}, max {:.1}) over {} runs",
            args.join(" "),
            times[times.len() / 2],
            times[0],
            times[times.len() - 1],
            e2e.runs
        );
        println!("{label}: stages of the last run");
        print!("{}", last.split("Latency by stage").nth(1).unwrap_or("\n"));
    }
    Ok(())
}
