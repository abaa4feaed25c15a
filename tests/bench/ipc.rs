//! Verdict round trips across processes: irle's iceoryx2 `verdict` service (the real
//! `irle-evaluator`) against the same exchange over a blocking Unix domain socket, measured in
//! the same run with the same messages (the whole `#[repr(C)]` structs, validated on receipt
//! on both paths), for k = 3 and 64 and 1 to 256 concurrent learners; and, one question at a
//! time, through plain shared memory (`shm_floor`), the floor any such transport has here.

use anyhow::{Context, Result, bail};
use hdrhistogram::Histogram;
use irle_common::cli::CommandLine;
use irle_common::services::{self, Limits};
use irle_common::wire::{
    VerdictQuestion, VerdictRequest, VerdictResponse, message_bytes, message_from_bytes, status,
};
use irle_common::{FeatureExpectations, SplitMix64, Verdict};
use irle_ipc::{RpcClient, Switch, Transport, WaitSettings, open_node};
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

pub(super) const REQUEST_BYTES: usize = std::mem::size_of::<VerdictRequest>();
pub(super) const RESPONSE_BYTES: usize = std::mem::size_of::<VerdictResponse>();

/// Flags of `irle-bench ipc`.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct IpcArgs {
    /// Timed round trips per learner (enough that 8 learners take about a second: the spread
    /// of the clients' start-up is then a small part of the throughput's window).
    #[arg(long, default_value_t = 10_000, value_parser = super::positive::<usize>)]
    pub count: usize,
    /// Feature counts.
    #[arg(long, value_delimiter = ',', default_values_t = [3usize, 64], value_parser = super::at_most::<{ irle_common::wire::MAX_FEATURES }>)]
    pub ks: Vec<usize>,
    /// Configurations as LEARNERSxBATCH (learners in parallel, questions per round trip).
    #[arg(long, value_delimiter = ',', default_value = "1x1,8x1,16x1,64x1,1x8,8x8", value_parser = Shape::parse)]
    pub rows: Vec<Shape>,
    /// Seconds to watch the idle evaluator's CPU time.
    #[arg(long, default_value_t = 2.0)]
    pub idle_seconds: f64,
    /// Also write the figures as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    pub json: Option<std::path::PathBuf>,
    /// Clients per service for the evaluator and every client (`--max-clients`); default: 64,
    /// or the largest row's learners if more.
    #[arg(long)]
    pub max_clients: Option<usize>,
}

impl IpcArgs {
    /// The service limits of every process of the run: enough clients (and nodes) for the
    /// largest row unless `--max-clients` says otherwise.
    pub fn limits(&self) -> Limits {
        let largest = self.rows.iter().map(|r| r.learners).max().unwrap_or(1);
        Limits::for_learners(self.max_clients.unwrap_or(largest))
    }
}

/// One configuration of `--rows`: learners in parallel, questions per round trip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    /// Learners in parallel.
    pub learners: usize,
    /// Questions per round trip.
    pub batch: usize,
}

impl Shape {
    /// Parses `LEARNERSxBATCH`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (learners, batch) = text
            .split_once('x')
            .ok_or_else(|| format!("{text:?} is not LEARNERSxBATCH"))?;
        let number = |part: &str| {
            part.parse::<usize>()
                .ok()
                .filter(|n| *n > 0)
                .ok_or_else(|| format!("{part:?} in {text:?} is not a positive number"))
        };
        Ok(Self {
            learners: number(learners)?,
            batch: number(batch)?,
        })
    }
}

impl serde::Serialize for Shape {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(&format_args!("{}x{}", self.learners, self.batch))
    }
}

/// Flags of a client process.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct ClientArgs {
    /// iceoryx2 experiment name, or the socket path for UDS.
    #[arg(long)]
    pub target: String,
    #[arg(long)]
    pub k: usize,
    #[arg(long)]
    pub count: usize,
    /// Questions sent together per round trip.
    #[arg(long, default_value_t = 1)]
    pub batch: usize,
    /// Start together: connect, say `ready` on stdout, and start once a line comes on stdin
    /// (so that the others' start-up is not in the figures).
    #[arg(long)]
    pub together: bool,
    /// Pause at random between round trips (seeded): a sleep of up to 2 ms before one in 32.
    #[arg(long)]
    pub pause_seed: Option<u64>,
    /// Block at most this many ms at a time while waiting (see `WaitSettings::slice`).
    #[arg(long, default_value_t = 200)]
    pub slice_ms: u64,
    /// Whether the client shares sleep words with the evaluator (`off`: events only).
    #[arg(long, value_enum, default_value_t = Switch::On)]
    pub wake_words: Switch,
    /// Clients per service, as the evaluator's.
    #[arg(long, default_value_t = Limits::default().max_clients)]
    pub max_clients: usize,
    /// Processes per service, as the evaluator's.
    #[arg(long, default_value_t = Limits::default().max_nodes)]
    pub max_nodes: usize,
}

/// Says `ready` and waits for the go (a line on stdin) if the client starts `together`;
/// returns this process's CPU time until then, in µs.
fn start(together: bool) -> Result<f64> {
    if together {
        use std::io::BufRead;
        println!("ready");
        std::io::stdout().flush()?;
        let mut go = String::new();
        std::io::stdin().lock().read_line(&mut go)?;
        anyhow::ensure!(!go.is_empty(), "no go on stdin");
    }
    Ok(cpu_us(libc::RUSAGE_SELF))
}

/// This process's context switches so far: (voluntary, involuntary), that is, (times it
/// blocked, times it was preempted).
fn switches() -> (u64, u64) {
    // SAFETY: getrusage(2) fills the zeroed struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    (usage.ru_nvcsw.max(0) as u64, usage.ru_nivcsw.max(0) as u64)
}

/// Flags of the socket server.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct UdsServerArgs {
    #[arg(long)]
    pub path: String,
}

fn now_us() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64() * 1e6)
        .unwrap_or(0.0)
}

fn question(rng: &mut SplitMix64, k: usize, query_id: u64) -> Result<VerdictQuestion> {
    let mu = |rng: &mut SplitMix64| {
        FeatureExpectations::new((0..k).map(|_| rng.next_f64() * 10.0).collect())
    };
    Ok(VerdictQuestion {
        learner: "bench".into(),
        robot: "bench".into(),
        query_id,
        first: mu(rng)?,
        second: mu(rng)?,
        policy_ids: (1, 2),
        attempt: 0,
        actions: (Vec::new(), Vec::new()),
        progress: irle_common::wire::AskProgress::default(),
    })
}

/// Prints one JSON line: per-round-trip latencies, the wall-clock span, the verdicts timed in
/// it, all questions asked (warm-up included), the CPU time spent asking them (µs, since
/// `cpu_before`) and the context switches since `switches_before`.
fn report(
    latencies: &[u64],
    (start, end): (f64, f64),
    verdicts: usize,
    asked: usize,
    (cpu_before, switches_before): (f64, (u64, u64)),
) {
    let cpu = cpu_us(libc::RUSAGE_SELF) - cpu_before;
    let (blocked, preempted) = switches();
    println!(
        "{}",
        serde_json::json!({"latencies_ns": latencies, "start_us": start, "end_us": end, "verdicts": verdicts, "asked": asked, "cpu_us": cpu, "blocked": blocked - switches_before.0, "preempted": preempted - switches_before.1})
    );
}

pub fn iceoryx2_client(args: &ClientArgs) -> Result<()> {
    let node = open_node("irle-bench-client")?;
    let transport = Transport {
        wait: WaitSettings {
            timeout: Duration::from_secs(60).max(Duration::from_millis(args.slice_ms * 2)),
            slice: Duration::from_millis(args.slice_ms),
            wake_words: args.wake_words == Switch::On,
            ..WaitSettings::default()
        },
        limits: Limits {
            max_clients: args.max_clients,
            max_nodes: args.max_nodes,
        },
        ..Transport::default()
    };
    let client = RpcClient::<VerdictRequest, VerdictResponse>::create(
        &node,
        &services::verdict(&args.target, "bench"),
        "the bench evaluator",
        &transport,
    )?;
    let cpu_before = start(args.together)?;
    let switches_before = switches();
    let mut rng = SplitMix64::new(std::process::id() as u64);
    let mut pauses = args.pause_seed.map(SplitMix64::new);
    let mut latencies = Vec::with_capacity(args.count);
    let mut start = 0.0;
    // Paused runs look for lost wake-ups: every round trip counts but the first, which
    // waits for the evaluator to start.
    let warmup = if args.pause_seed.is_some() {
        1
    } else {
        args.count.min(200)
    };
    for i in 0..warmup + args.count {
        if i == warmup {
            start = now_us();
        }
        let requests = (0..args.batch)
            .map(|b| {
                Ok(VerdictRequest::new(&question(
                    &mut rng,
                    args.k,
                    (i * args.batch + b) as u64,
                )?)?)
            })
            .collect::<Result<Vec<_>>>()?;
        if let Some(pauses) = &mut pauses
            && pauses.next_u64() % 32 == 0
        {
            std::thread::sleep(Duration::from_micros(pauses.next_u64() % 2000));
        }
        let began = Instant::now();
        let responses = client.call_many(&node, &requests)?;
        let elapsed = began.elapsed().as_nanos() as u64;
        if responses.iter().any(|r| r.decode().is_err()) {
            bail!("an error response");
        }
        if i >= warmup {
            latencies.push(elapsed);
        }
    }
    report(
        &latencies,
        (start, now_us()),
        args.count * args.batch,
        (warmup + args.count) * args.batch,
        (cpu_before, switches_before),
    );
    Ok(())
}

pub fn uds_client(args: &ClientArgs) -> Result<()> {
    let mut stream =
        UnixStream::connect(&args.target).context("connecting to the socket server")?;
    timed_round_trips(args, |requests, responses| {
        stream.write_all(requests)?;
        for response in responses.chunks_mut(RESPONSE_BYTES) {
            stream.read_exact(response)?;
        }
        Ok(())
    })
}

/// A client of the shared-memory floor (`shm_floor`): the socket client's round trips, one
/// question at a time, through its slot of the file at `args.target`.
pub fn shm_client(args: &ClientArgs) -> Result<()> {
    anyhow::ensure!(
        args.batch == 1,
        "the shared-memory floor asks one question at a time"
    );
    let mut client = super::shm_floor::Client::open(&args.target)?;
    timed_round_trips(args, |request, response| {
        client.call(request, response);
        Ok(())
    })
}

/// The round trips of a client that sends raw message bytes: `exchange` sends a batch of
/// requests and fills the batch's responses, which are then decoded and checked; prints the
/// client's figures ([`report`]).
fn timed_round_trips(
    args: &ClientArgs,
    mut exchange: impl FnMut(&[u8], &mut [u8]) -> Result<()>,
) -> Result<()> {
    let cpu_before = start(args.together)?;
    let switches_before = switches();
    let mut rng = SplitMix64::new(std::process::id() as u64);
    let mut latencies = Vec::with_capacity(args.count);
    let mut responses = vec![0u8; RESPONSE_BYTES * args.batch];
    let mut start = 0.0;
    // Paused runs look for lost wake-ups: every round trip counts but the first, which
    // waits for the evaluator to start.
    let warmup = if args.pause_seed.is_some() {
        1
    } else {
        args.count.min(200)
    };
    for i in 0..warmup + args.count {
        if i == warmup {
            start = now_us();
        }
        let mut bytes = Vec::with_capacity(REQUEST_BYTES * args.batch);
        for b in 0..args.batch {
            let request =
                VerdictRequest::new(&question(&mut rng, args.k, (i * args.batch + b) as u64)?)?;
            bytes.extend_from_slice(message_bytes(&request));
        }
        let began = Instant::now();
        exchange(&bytes, &mut responses)?;
        for response in responses.chunks(RESPONSE_BYTES) {
            let decoded = message_from_bytes::<VerdictResponse>(response)
                .context("a short response")?
                .decode();
            if decoded.is_err() {
                bail!("an error response: {decoded:?}");
            }
        }
        let elapsed = began.elapsed().as_nanos() as u64;
        if i >= warmup {
            latencies.push(elapsed);
        }
    }
    report(
        &latencies,
        (start, now_us()),
        args.count * args.batch,
        (warmup + args.count) * args.batch,
        (cpu_before, switches_before),
    );
    Ok(())
}

/// Answers one socket request as the linear evaluator with weights -1/k does: the request is
/// validated like any received message, and a malformed one gets an error response.
pub(super) fn decide(bytes: &[u8]) -> VerdictResponse {
    let Some(request) = message_from_bytes::<VerdictRequest>(bytes) else {
        return VerdictResponse::error(0, status::BAD_LENGTH, 0, "a request of the wrong size");
    };
    match request.decode() {
        Ok(question) => {
            let k = question.first.len();
            let margin: f64 = question
                .first
                .as_slice()
                .iter()
                .zip(question.second.as_slice())
                .map(|(a, b)| -(a - b) / k as f64)
                .sum();
            let verdict = if margin > 0.0 {
                Verdict::PreferFirst
            } else if margin < 0.0 {
                Verdict::PreferSecond
            } else {
                Verdict::Indifferent
            };
            VerdictResponse::ok(question.query_id, verdict, k)
        }
        Err(error) => {
            VerdictResponse::error(request.query_id, error.status(), 0, &error.to_string())
        }
    }
}

pub fn uds_server(args: &UdsServerArgs) -> Result<()> {
    let _ = std::fs::remove_file(&args.path);
    let listener = UnixListener::bind(&args.path)?;
    for stream in listener.incoming() {
        let mut stream = stream?;
        std::thread::spawn(move || {
            let mut request = vec![0u8; REQUEST_BYTES];
            while stream.read_exact(&mut request).is_ok() {
                if stream.write_all(message_bytes(&decide(&request))).is_err() {
                    break;
                }
            }
        });
    }
    Ok(())
}

/// The merged outcome of one configuration.
#[derive(serde::Serialize)]
struct Figures {
    p50_us: f64,
    p99_us: f64,
    verdicts_per_s: f64,
    /// CPU time the server (evaluator or socket server) spent per verdict, in µs: its cost,
    /// whatever share of the cores the scheduler gave it.
    server_cpu_us: f64,
    /// CPU time the server and every client spent per verdict, in µs: the whole machine's
    /// cost of a verdict, which a noisy baseline's wall-clock figures cannot hide. Counted
    /// from the moment all clients start together, so process start-up is not in it.
    total_cpu_us: f64,
    /// CPU time a client process spent starting and ending (everything but asking), in ms.
    startup_cpu_ms: f64,
    /// Times a client blocked (voluntary context switches) per question it asked: about 1
    /// when each answer costs one wake-up, near 0 when clients poll.
    client_blocks: f64,
    /// Times a client was preempted (involuntary context switches) per question it asked.
    client_preemptions: f64,
    /// Questions the clients asked, warm-up included (what the server's CPU time served).
    #[serde(skip)]
    asked: usize,
    /// CPU time the clients spent asking, in µs.
    #[serde(skip)]
    clients_cpu_us: f64,
    /// How many clients there were.
    #[serde(skip)]
    clients: usize,
}

/// Runs the clients `spawn` starts against the server `server_pid`: waits until every one is
/// ready, starts them together, and merges their figures with the server's CPU time per
/// question (from the start until the last client is done).
fn measure(spawn: impl FnOnce() -> Result<Vec<Child>>, server_pid: u32) -> Result<Figures> {
    let children_before = cpu_us(libc::RUSAGE_CHILDREN);
    let mut clients = Vec::new();
    for mut child in spawn()? {
        let stdout = child.stdout.take().context("a client's stdout")?;
        clients.push((child, std::io::BufReader::new(stdout)));
    }
    for (_, stdout) in &mut clients {
        let mut ready = String::new();
        std::io::BufRead::read_line(stdout, &mut ready)?;
        anyhow::ensure!(ready.trim() == "ready", "a client did not start: {ready:?}");
    }
    let before = cpu_ticks(server_pid);
    for (child, _) in &mut clients {
        let stdin = child.stdin.as_mut().context("a client's stdin")?;
        stdin.write_all(b"go\n")?;
        stdin.flush()?;
    }
    let mut figures = collect(clients)?;
    let ticks = cpu_ticks(server_pid).saturating_sub(before);
    let server_us = ticks as f64 * 1e6 / ticks_per_second();
    // The clients are waited for in `collect`, so their CPU time is in RUSAGE_CHILDREN.
    let whole_lives = cpu_us(libc::RUSAGE_CHILDREN) - children_before;
    let asked = figures.asked.max(1) as f64;
    figures.server_cpu_us = server_us / asked;
    figures.total_cpu_us = (server_us + figures.clients_cpu_us) / asked;
    figures.startup_cpu_ms =
        (whole_lives - figures.clients_cpu_us) / 1000.0 / figures.clients.max(1) as f64;
    Ok(figures)
}

/// CPU time (user + system) of this process (`RUSAGE_SELF`) or of its children that have been
/// waited for (`RUSAGE_CHILDREN`), in µs.
pub(super) fn cpu_us(who: libc::c_int) -> f64 {
    // SAFETY: getrusage(2) fills the zeroed struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(who, &mut usage) };
    let us = |t: libc::timeval| t.tv_sec as f64 * 1e6 + t.tv_usec as f64;
    us(usage.ru_utime) + us(usage.ru_stime)
}

/// The clock ticks per second of `/proc/<pid>/stat`.
fn ticks_per_second() -> f64 {
    // SAFETY: sysconf(3) reads a constant of the system.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if ticks > 0 { ticks as f64 } else { 100.0 }
}

/// Reads each client's figures (the rest of its stdout) once it ends, and merges them.
fn collect(
    clients: Vec<(Child, std::io::BufReader<std::process::ChildStdout>)>,
) -> Result<Figures> {
    let mut histogram = Histogram::<u64>::new(3)?;
    let (mut start, mut end, mut verdicts, mut asked) = (f64::MAX, 0.0f64, 0usize, 0usize);
    let (mut clients_cpu_us, count) = (0.0, clients.len());
    let (mut blocked, mut preempted) = (0u64, 0u64);
    for (child, mut stdout) in clients {
        let mut line = String::new();
        std::io::Read::read_to_string(&mut stdout, &mut line)?;
        let output = child.wait_with_output()?;
        if !output.status.success() {
            bail!(
                "a client failed: {}",
                String::from_utf8_lossy(&output.stderr)
            );
        }
        let line: serde_json::Value = serde_json::from_str(&line)?;
        for latency in line["latencies_ns"].as_array().into_iter().flatten() {
            histogram.record(latency.as_u64().unwrap_or(0).max(1))?;
        }
        start = start.min(line["start_us"].as_f64().unwrap_or(0.0));
        end = end.max(line["end_us"].as_f64().unwrap_or(0.0));
        verdicts += line["verdicts"].as_u64().unwrap_or(0) as usize;
        asked += line["asked"].as_u64().unwrap_or(0) as usize;
        clients_cpu_us += line["cpu_us"].as_f64().unwrap_or(0.0);
        blocked += line["blocked"].as_u64().unwrap_or(0);
        preempted += line["preempted"].as_u64().unwrap_or(0);
    }
    let per_question = |n: u64| n as f64 / asked.max(1) as f64;
    Ok(Figures {
        p50_us: histogram.value_at_quantile(0.5) as f64 / 1000.0,
        p99_us: histogram.value_at_quantile(0.99) as f64 / 1000.0,
        verdicts_per_s: verdicts as f64 / ((end - start) / 1e6).max(1e-9),
        server_cpu_us: 0.0,
        total_cpu_us: 0.0,
        startup_cpu_ms: 0.0,
        client_blocks: per_question(blocked),
        client_preemptions: per_question(preempted),
        asked,
        clients_cpu_us,
        clients: count,
    })
}

fn spawn_clients(client: &super::Command, learners: usize) -> Result<Vec<Child>> {
    (0..learners)
        .map(|_| {
            super::child_command(std::env::current_exe()?)
                .args(super::Cli::flags(client.clone()))
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .context("starting a client")
        })
        .collect()
}

/// The evaluator `bench` of `experiment` judging with `weights` (comma-separated), its idle
/// tick `idle_tick_ms` if given.
pub fn bench_evaluator(
    experiment: &str,
    weights: &str,
    idle_tick_ms: Option<u64>,
) -> irle_evaluator::cli::Args {
    let mut args: irle_evaluator::cli::Args = clap::Parser::parse_from(["irle-evaluator"]);
    args.service.experiment = experiment.to_string();
    args.name = Some("bench".into());
    args.weights = Some(weights.to_string());
    if let Some(tick) = idle_tick_ms {
        args.service.idle_tick_ms = tick;
    }
    args
}

/// CPU time (user + system) a process has used, in clock ticks.
fn cpu_ticks(pid: u32) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let fields: Vec<&str> = stat
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    fields
        .get(11)
        .and_then(|u| u.parse::<u64>().ok())
        .unwrap_or(0)
        + fields
            .get(12)
            .and_then(|s| s.parse::<u64>().ok())
            .unwrap_or(0)
}

/// What the idle evaluator spent while watched.
#[derive(Debug, Default, Clone, Copy)]
struct Idle {
    /// CPU ticks (user + system, from `/proc/PID/stat`), the measure.
    ticks: u64,
    /// CPU time in µs, exact (the scheduler's run time of every thread), so that a tick is
    /// told apart from a cost: the ticks are that run time rounded, so a few µs that carry it
    /// over a tick's boundary add one. `None` where the kernel does not show it.
    cpu_us: Option<f64>,
}

/// The scheduler's run time of every thread of process `pid` so far, in µs
/// (`se.sum_exec_runtime` of `/proc/PID/task/*/sched`, in ms there); `None` where no thread's
/// can be read (a kernel without `/proc/PID/sched`, or the process gone).
fn run_time_us(pid: u32) -> Option<f64> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).ok()?;
    let times: Vec<f64> = tasks
        .flatten()
        .filter_map(|task| std::fs::read_to_string(task.path().join("sched")).ok())
        .filter_map(|sched| {
            let line = sched
                .lines()
                .find(|l| l.starts_with("se.sum_exec_runtime"))?;
            line.rsplit(':').next()?.trim().parse::<f64>().ok()
        })
        .collect();
    (!times.is_empty()).then(|| times.iter().sum::<f64>() * 1000.0)
}

/// Asks a child to stop (SIGTERM), letting it go on if it is paused, and reaps it; kills it
/// (and says so) if it has not stopped after 10 s.
pub fn stop_child(child: &mut Child) {
    // SAFETY: kill(2) on a child this benchmark spawned and has not reaped.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
        libc::kill(child.id() as libc::pid_t, libc::SIGCONT);
    }
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(10) {
        if !matches!(child.try_wait(), Ok(None)) {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    eprintln!(
        "irle-bench: warning: process {} ignored SIGTERM for 10 s; killed",
        child.id()
    );
    let _ = child.kill();
    let _ = child.wait();
}

/// One configuration's figures on every path.
#[derive(serde::Serialize)]
struct Row {
    k: usize,
    learners: usize,
    batch: usize,
    iceoryx2: Figures,
    /// iceoryx2 without wake words (`IRLE_WAKE_WORDS=off`): every request and answer is
    /// notified through iceoryx2's events, as before wake words were on by default.
    iceoryx2_events_only: Figures,
    socket: Figures,
    /// The same round trips through plain shared memory and futexes (`shm_floor`), batch 1
    /// only: what any shared-memory transport could cost here.
    shm_floor: Option<Figures>,
}

pub fn run(args: &IpcArgs) -> Result<()> {
    let rows: Vec<String> = args
        .rows
        .iter()
        .map(|s| format!("{}x{}", s.learners, s.batch))
        .collect();
    let ks: Vec<String> = args.ks.iter().map(usize::to_string).collect();
    println!(
        "command: cargo run --release -p irle-tests --bin irle-bench -- ipc --count {} --ks {} --rows {} --idle-seconds {} --max-clients {}",
        args.count,
        ks.join(","),
        rows.join(","),
        args.idle_seconds,
        args.limits().max_clients
    );
    print_header();
    let (mut rows, mut idle) = (Vec::new(), Idle::default());
    for &k in &args.ks {
        let (figures, idle_k) = run_k(args, k)?;
        rows.extend(figures);
        idle.ticks = idle.ticks.max(idle_k.ticks);
        idle.cpu_us = match (idle.cpu_us, idle_k.cpu_us) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        };
    }
    println!(
        "(iox = iceoryx2 as shipped, with wake words; ev = iceoryx2 with IRLE_WAKE_WORDS=off, every wake-up an event; p50 ratio = iceoryx2 / socket, lower is better; verd/s ratio = iceoryx2 / socket, higher is better; srv = the server's CPU µs per question asked; tot = the server's and every client's CPU µs per question, tot rat = iceoryx2 / socket, lower is better; the shared-memory floor: the same round trips through one slot per client in /dev/shm and a futex wake-up for a side that sleeps, no iceoryx2)"
    );
    if let Some(path) = &args.json {
        let document = serde_json::json!({"rows": rows, "idle_cpu_ticks": idle.ticks, "idle_cpu_us": idle.cpu_us});
        std::fs::write(path, serde_json::to_string_pretty(&document)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

/// Every configuration at `k` features, against one evaluator and one socket server; the
/// rows, and what the idle evaluator spent afterwards.
fn run_k(args: &IpcArgs, k: usize) -> Result<(Vec<Row>, Idle)> {
    let experiment = format!("bench-ipc-{}-{k}", std::process::id());
    let weights: Vec<String> = (0..k).map(|_| format!("{}", -1.0 / k as f64)).collect();
    let mut evaluator_args = bench_evaluator(&experiment, &weights.join(","), None);
    let limits = args.limits();
    (
        evaluator_args.service.max_clients,
        evaluator_args.service.max_nodes,
    ) = (limits.max_clients, limits.max_nodes);
    let mut evaluator = super::child_command(super::bin_dir().join("irle-evaluator"))
        .args(evaluator_args.to_args()?)
        .stderr(Stdio::null())
        .spawn()
        .context("starting irle-evaluator")?;
    let socket = std::env::temp_dir().join(format!("irle-bench-{}-{k}.sock", std::process::id()));
    let socket = socket.display().to_string();
    let uds = super::Command::UdsServer(UdsServerArgs {
        path: socket.clone(),
    });
    let mut server = super::child_command(std::env::current_exe()?)
        .args(super::Cli::flags(uds))
        .spawn()?;
    let floor_path = format!("/dev/shm/irle-bench-floor-{}-{k}", std::process::id());
    let floor = super::Command::ShmServer(super::shm_floor::ShmServerArgs {
        path: floor_path.clone(),
        slots: limits.max_clients,
    });
    let mut floor_server = super::child_command(std::env::current_exe()?)
        .args(super::Cli::flags(floor))
        .spawn()?;
    let servers = Servers {
        experiment: &experiment,
        evaluator: evaluator.id(),
        socket: &socket,
        socket_server: server.id(),
        floor: &floor_path,
        floor_server: floor_server.id(),
    };
    let measured = measure_rows(args, k, &servers);
    // Let the last clients' exits settle, then watch the idle evaluator.
    std::thread::sleep(Duration::from_secs(1));
    let before = (cpu_ticks(evaluator.id()), run_time_us(evaluator.id()));
    std::thread::sleep(Duration::from_secs_f64(args.idle_seconds));
    let idle = Idle {
        ticks: cpu_ticks(evaluator.id()).saturating_sub(before.0),
        cpu_us: run_time_us(evaluator.id())
            .zip(before.1)
            .map(|(after, before)| (after - before).max(0.0)),
    };
    let exact = idle
        .cpu_us
        .map_or("its exact CPU unknown".to_string(), |us| {
            format!("{us:.0} us of CPU")
        });
    println!(
        "    idle irle-evaluator over {} s: {} CPU ticks ({} ms), {exact}",
        args.idle_seconds,
        idle.ticks,
        idle.ticks * 10,
    );
    stop_child(&mut evaluator);
    stop_child(&mut server);
    stop_child(&mut floor_server);
    let _ = std::fs::remove_file(&socket);
    let _ = std::fs::remove_file(&floor_path);
    Ok((measured?, idle))
}

/// The table's heading.
fn print_header() {
    println!(
        "{:>3} {:>8} {:>5} | {:>9} {:>9} {:>11} | {:>9} {:>11} | {:>9} {:>9} {:>11} | {:>10} {:>12} | {:>7} {:>7} {:>7} | {:>7} {:>7} {:>7}",
        "k",
        "learners",
        "batch",
        "iox p50us",
        "iox p99us",
        "iox verd/s",
        "ev p50us",
        "ev verd/s",
        "uds p50us",
        "uds p99us",
        "uds verd/s",
        "p50 ratio",
        "verd/s ratio",
        "iox srv",
        "ev srv",
        "uds srv",
        "iox tot",
        "uds tot",
        "tot rat"
    );
}

/// One configuration's line of the table.
fn print_row(row: &Row) {
    let (iceoryx2, events, socket) = (&row.iceoryx2, &row.iceoryx2_events_only, &row.socket);
    println!(
        "{:>3} {:>8} {:>5} | {:>9.1} {:>9.1} {:>11.0} | {:>9.1} {:>11.0} | {:>9.1} {:>9.1} {:>11.0} | {:>9.2}x {:>11.2}x | {:>7.2} {:>7.2} {:>7.2} | {:>7.2} {:>7.2} {:>6.2}x",
        row.k,
        row.learners,
        row.batch,
        iceoryx2.p50_us,
        iceoryx2.p99_us,
        iceoryx2.verdicts_per_s,
        events.p50_us,
        events.verdicts_per_s,
        socket.p50_us,
        socket.p99_us,
        socket.verdicts_per_s,
        iceoryx2.p50_us / socket.p50_us,
        iceoryx2.verdicts_per_s / socket.verdicts_per_s,
        iceoryx2.server_cpu_us,
        events.server_cpu_us,
        socket.server_cpu_us,
        iceoryx2.total_cpu_us,
        socket.total_cpu_us,
        iceoryx2.total_cpu_us / socket.total_cpu_us.max(1e-9)
    );
    println!(
        "{:>18} | start-up and exit CPU per client: iox {:.1} ms, ev {:.1} ms, uds {:.1} ms (not in tot)",
        "", iceoryx2.startup_cpu_ms, events.startup_cpu_ms, socket.startup_cpu_ms
    );
    println!(
        "{:>18} | a client's blocks / preemptions per question: iox {:.2} / {:.2}, ev {:.2} / {:.2}, uds {:.2} / {:.2}",
        "",
        iceoryx2.client_blocks,
        iceoryx2.client_preemptions,
        events.client_blocks,
        events.client_preemptions,
        socket.client_blocks,
        socket.client_preemptions
    );
    if let Some(floor) = &row.shm_floor {
        println!(
            "{:>18} | shared-memory floor (no iceoryx2): {:.0} verd/s = {:.2}x socket, p50 {:.1} us, p99 {:.1} us, tot {:.2} us = {:.2}x socket, blocks {:.2}; iox at {:.2}x its verd/s, {:.2}x its tot",
            "",
            floor.verdicts_per_s,
            floor.verdicts_per_s / socket.verdicts_per_s.max(1e-9),
            floor.p50_us,
            floor.p99_us,
            floor.total_cpu_us,
            floor.total_cpu_us / socket.total_cpu_us.max(1e-9),
            floor.client_blocks,
            iceoryx2.verdicts_per_s / floor.verdicts_per_s.max(1e-9),
            iceoryx2.total_cpu_us / floor.total_cpu_us.max(1e-9)
        );
    }
}

/// What the clients of one `k` talk to: the evaluator's experiment and the socket's path, with
/// the two servers' processes.
struct Servers<'a> {
    experiment: &'a str,
    evaluator: u32,
    socket: &'a str,
    socket_server: u32,
    floor: &'a str,
    floor_server: u32,
}

/// The configurations of `args.rows` at `k` features, each on every path, printed as they come.
fn measure_rows(args: &IpcArgs, k: usize, servers: &Servers) -> Result<Vec<Row>> {
    let started = Instant::now();
    while !std::path::Path::new(servers.socket).exists()
        || !std::path::Path::new(servers.floor).exists()
    {
        anyhow::ensure!(
            started.elapsed() < Duration::from_secs(10),
            "no socket server or no shared-memory floor"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let (mut rows, limits) = (Vec::new(), args.limits());
    for &Shape { learners, batch } in &args.rows {
        let count = (args.count / batch).max(1);
        let client = |target: &str, wake_words: Switch| ClientArgs {
            target: target.to_string(),
            k,
            count,
            batch,
            together: true,
            pause_seed: None,
            slice_ms: 200,
            wake_words,
            max_clients: limits.max_clients,
            max_nodes: limits.max_nodes,
        };
        let run =
            |client: super::Command, pid: u32| measure(|| spawn_clients(&client, learners), pid);
        let experiment = servers.experiment;
        let iceoryx2 = run(
            super::Command::IpcClient(client(experiment, Switch::On)),
            servers.evaluator,
        )?;
        let events = run(
            super::Command::IpcClient(client(experiment, Switch::Off)),
            servers.evaluator,
        )?;
        let socket = run(
            super::Command::UdsClient(client(servers.socket, Switch::Off)),
            servers.socket_server,
        )?;
        let shm_floor = match batch {
            1 => Some(run(
                super::Command::ShmClient(client(servers.floor, Switch::Off)),
                servers.floor_server,
            )?),
            _ => None,
        };
        let row = Row {
            k,
            learners,
            batch,
            iceoryx2,
            iceoryx2_events_only: events,
            socket,
            shm_floor,
        };
        print_row(&row);
        rows.push(row);
    }
    Ok(rows)
}
