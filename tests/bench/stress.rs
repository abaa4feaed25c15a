//! Lost wake-ups: many learners' round trips against one `irle-evaluator` while clients pause
//! at random (seeded sleeps between calls, SIGSTOP/SIGCONT from here). Both sides block for a
//! long slice (a minute) before they look again, so a wake-up that is lost shows as a stalled
//! round trip (until the slice ends, or until that learner's next SIGCONT ends its wait), not
//! as one covered by a short timeout; the run fails if any round trip takes `--stall-ms`, or
//! if the whole run outlives `--timeout-s`.

use anyhow::{Context, Result, bail, ensure};
use hdrhistogram::Histogram;
use irle_common::SplitMix64;
use irle_common::cli::CommandLine;
use irle_common::services::Limits;
use irle_ipc::Switch;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Flags of `irle-bench stress`.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct StressArgs {
    /// Learner processes asking concurrently.
    #[arg(long, default_value_t = 16, value_parser = super::at_most::<4096>)]
    pub learners: usize,
    /// Round trips in all, shared evenly among the learners.
    #[arg(long, default_value_t = 1_000_000, value_parser = super::positive::<usize>)]
    pub round_trips: usize,
    /// Seed of the pauses (each learner's sleeps and the SIGSTOP/SIGCONT schedule).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Fail (and stop everything) if the run is not over after this many seconds.
    #[arg(long, default_value_t = 900)]
    pub timeout_s: u64,
    /// Give the learners no wake words (`IRLE_WAKE_WORDS=off`), so every wake-up goes through
    /// iceoryx2's events.
    #[arg(long)]
    pub no_wake_words: bool,
    /// Fail if a round trip takes this long: a pause lasts at most 20 ms, and a wake-up that
    /// is lost is found again only when that learner is next stopped and continued (SIGCONT
    /// ends its wait) or after the minute-long slice.
    #[arg(long, default_value_t = 1500)]
    pub stall_ms: u64,
}

/// How long either side blocks before it looks again on its own.
const SLICE: Duration = Duration::from_secs(60);

pub fn run(args: &StressArgs) -> Result<()> {
    ensure!(args.learners > 0, "--learners must be at least 1");
    println!(
        "command: cargo run --release -p irle-tests --bin irle-bench -- stress --learners {} --round-trips {} --seed {} --timeout-s {} --stall-ms {}{}",
        args.learners,
        args.round_trips,
        args.seed,
        args.timeout_s,
        args.stall_ms,
        if args.no_wake_words {
            " --no-wake-words"
        } else {
            ""
        }
    );
    let experiment = format!("bench-stress-{}", std::process::id());
    let out = std::env::temp_dir().join(&experiment);
    std::fs::create_dir_all(&out)?;
    let mut evaluator = None;
    let outcome = drive(args, &experiment, &out, &mut evaluator);
    if let Some(evaluator) = &mut evaluator {
        super::ipc::stop_child(evaluator);
    }
    match outcome {
        Ok(()) => {
            let _ = std::fs::remove_dir_all(&out);
            Ok(())
        }
        // The learners' logs stay for whoever looks into it.
        Err(error) => Err(error.context(format!("the learners' logs are in {}", out.display()))),
    }
}

/// Starts the evaluator of the run.
fn start_evaluator(experiment: &str, limits: Limits) -> Result<Child> {
    let slice = SLICE.as_millis() as u64;
    let mut args = super::ipc::bench_evaluator(experiment, "-0.3,-0.2,-0.1", Some(slice));
    (args.service.max_clients, args.service.max_nodes) = (limits.max_clients, limits.max_nodes);
    super::child_command(super::bin_dir().join("irle-evaluator"))
        .args(args.to_args()?)
        .stderr(Stdio::null())
        .spawn()
        .context("starting irle-evaluator")
}

/// Starts the learners, then (once they wait for it) the evaluator, so that it meets
/// learners already there, as after a restart; pauses the learners at random until they are
/// done, and reports.
fn drive(
    args: &StressArgs,
    experiment: &str,
    out: &std::path::Path,
    evaluator: &mut Option<Child>,
) -> Result<()> {
    let per_learner = args.round_trips.div_ceil(args.learners).max(1);
    let limits = irle_common::services::Limits::for_learners(args.learners);
    let mut children = Vec::new();
    for i in 0..args.learners {
        let path = out.join(format!("client-{i}.json"));
        let wake_words = !args.no_wake_words;
        let who = (args.seed, i, limits);
        let mut child = learner_command(experiment, per_learner, who, wake_words, &path)?;
        children.push((child.spawn().context("starting a learner")?, path));
    }
    std::thread::sleep(Duration::from_secs(1));
    *evaluator = Some(start_evaluator(experiment, limits)?);
    let started = Instant::now();
    let mut rng = SplitMix64::new(args.seed);
    let mut stops = 0usize;
    let bound = Duration::from_secs(args.timeout_s);
    loop {
        // Only learners not yet reaped are signalled: a reaped one's pid may be another's now.
        let running: Vec<usize> = (0..children.len())
            .filter(|&i| matches!(children[i].0.try_wait(), Ok(None)))
            .collect();
        if running.is_empty() {
            break;
        }
        if started.elapsed() > bound {
            for &i in &running {
                super::ipc::stop_child(&mut children[i].0);
            }
            bail!("the run hung: not over after {} s", args.timeout_s);
        }
        std::thread::sleep(Duration::from_millis(5 + rng.next_u64() % 25));
        let pick = running[(rng.next_u64() % running.len() as u64) as usize];
        pause(
            &children[pick].0,
            Duration::from_millis(1 + rng.next_u64() % 20),
        );
        stops += 1;
    }
    let wall = started.elapsed();
    report(
        &mut children,
        wall,
        stops,
        Duration::from_millis(args.stall_ms),
    )
}

/// The command of learner `index`, its JSON going to `output`.
fn learner_command(
    experiment: &str,
    count: usize,
    (seed, index, limits): (u64, usize, Limits),
    wake_words: bool,
    output: &PathBuf,
) -> Result<Command> {
    let client = super::ipc::ClientArgs {
        target: experiment.to_string(),
        k: 3,
        count,
        batch: 1,
        together: false,
        pause_seed: Some(seed.wrapping_mul(1_000_003) + index as u64),
        slice_ms: SLICE.as_millis() as u64,
        wake_words: if wake_words { Switch::On } else { Switch::Off },
        max_clients: limits.max_clients,
        max_nodes: limits.max_nodes,
    };
    let mut command = super::child_command(std::env::current_exe()?);
    command
        .args(super::Cli::flags(super::Command::IpcClient(client)))
        .stdout(std::fs::File::create(output)?)
        .stderr(std::fs::File::create(output.with_extension("err"))?);
    Ok(command)
}

/// Stops `child` for `for_how_long`, then lets it go on (a Ctrl-Z and `fg`).
fn pause(child: &Child, for_how_long: Duration) {
    let pid = child.id() as libc::pid_t;
    // SAFETY: kill(2) on a child this benchmark spawned and has not reaped (the caller saw it
    // running); if it has just exited, it is a zombie until reaped and the signal goes nowhere.
    unsafe {
        libc::kill(pid, libc::SIGSTOP);
    }
    std::thread::sleep(for_how_long);
    // SAFETY: as above: nothing reaps it between the two signals.
    unsafe {
        libc::kill(pid, libc::SIGCONT);
    }
}

/// Prints the figures; an error if a learner failed or any round trip took half a slice.
fn report(
    children: &mut [(Child, PathBuf)],
    wall: Duration,
    stops: usize,
    stall: Duration,
) -> Result<()> {
    let mut histogram = Histogram::<u64>::new(3)?;
    for (child, path) in children.iter_mut() {
        let status = child.wait()?;
        ensure!(status.success(), "a learner failed ({status})");
        let line: serde_json::Value = serde_json::from_slice(&std::fs::read(&*path)?)?;
        for latency in line["latencies_ns"].as_array().into_iter().flatten() {
            histogram.record(latency.as_u64().unwrap_or(0).max(1))?;
        }
    }
    let max = Duration::from_nanos(histogram.max());
    println!(
        "{} round trips over {} learners in {:.1} s ({:.0}/s), {stops} SIGSTOP/SIGCONT pauses; latency p50 {:.1} us, p99 {:.1} us, max {:.1} ms",
        histogram.len(),
        children.len(),
        wall.as_secs_f64(),
        histogram.len() as f64 / wall.as_secs_f64(),
        histogram.value_at_quantile(0.5) as f64 / 1000.0,
        histogram.value_at_quantile(0.99) as f64 / 1000.0,
        max.as_secs_f64() * 1000.0
    );
    ensure!(
        max < stall,
        "a round trip took {:.1} s (over --stall-ms {}): a wake-up was lost",
        max.as_secs_f64(),
        stall.as_millis()
    );
    println!(
        "no wake-up lost: every round trip took less than {} ms",
        stall.as_millis()
    );
    Ok(())
}
