//! Verdict round trips across processes: irle's iceoryx2 `verdict` service (the real
//! `irle-evaluator`) against the same exchange over a blocking Unix domain socket, measured in
//! the same run with the same message sizes, k = 3 and 64, 1 and 8 concurrent learners.

use anyhow::{Context, Result, bail};
use hdrhistogram::Histogram;
use irle_common::ipc::{RpcClient, WaitSettings, open_node};
use irle_common::services::{self, Limits};
use irle_common::wire::{VerdictQuestion, VerdictRequest, VerdictResponse};
use irle_common::{FeatureExpectations, SplitMix64};
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

const REQUEST_BYTES: usize = std::mem::size_of::<VerdictRequest>();
const RESPONSE_BYTES: usize = std::mem::size_of::<VerdictResponse>();

/// Flags of `irle-bench ipc`.
#[derive(clap::Args)]
pub struct IpcArgs {
    /// Timed round trips per learner.
    #[arg(long, default_value_t = 3000)]
    count: usize,
}

/// Flags of a client process.
#[derive(clap::Args, Clone)]
pub struct ClientArgs {
    /// iceoryx2 experiment name, or the socket path for UDS.
    #[arg(long)]
    target: String,
    #[arg(long)]
    k: usize,
    #[arg(long)]
    count: usize,
    /// Questions sent together per round trip.
    #[arg(long, default_value_t = 1)]
    batch: usize,
    /// Wall-clock start (UNIX microseconds): every client connects first, then all start together.
    #[arg(long, default_value_t = 0.0)]
    start_at: f64,
}

/// Sleeps until the common start time.
fn wait_for_start(start_at: f64) {
    let remaining = start_at - now_us();
    if remaining > 0.0 {
        std::thread::sleep(Duration::from_micros(remaining as u64));
    }
}

/// Flags of the socket server.
#[derive(clap::Args)]
pub struct UdsServerArgs {
    #[arg(long)]
    path: String,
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
    })
}

/// Prints one JSON line: per-round-trip latencies and the wall-clock span.
fn report(latencies: &[u64], start: f64, end: f64, verdicts: usize) {
    println!(
        "{}",
        serde_json::json!({"latencies_ns": latencies, "start_us": start, "end_us": end, "verdicts": verdicts})
    );
}

pub fn iceoryx2_client(args: &ClientArgs) -> Result<()> {
    let node = open_node("irle-bench-client")?;
    let client = RpcClient::<VerdictRequest, VerdictResponse>::create(
        &node,
        &services::verdict(&args.target, "bench"),
        "the bench evaluator",
        Limits::default(),
    )?;
    let settings = WaitSettings {
        timeout: Duration::from_secs(60),
        ..WaitSettings::default()
    };
    wait_for_start(args.start_at);
    let mut rng = SplitMix64::new(std::process::id() as u64);
    let mut latencies = Vec::with_capacity(args.count);
    let mut start = 0.0;
    let warmup = 200;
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
        let began = Instant::now();
        let responses = client.call_many(&node, &requests, &settings)?;
        let elapsed = began.elapsed().as_nanos() as u64;
        if responses.iter().any(|r| r.decode().is_err()) {
            bail!("an error response");
        }
        if i >= warmup {
            latencies.push(elapsed);
        }
    }
    report(&latencies, start, now_us(), args.count * args.batch);
    Ok(())
}

pub fn uds_client(args: &ClientArgs) -> Result<()> {
    let mut stream =
        UnixStream::connect(&args.target).context("connecting to the socket server")?;
    wait_for_start(args.start_at);
    let mut rng = SplitMix64::new(std::process::id() as u64);
    let mut latencies = Vec::with_capacity(args.count);
    let mut response = vec![0u8; RESPONSE_BYTES];
    let mut start = 0.0;
    let warmup = 200;
    for i in 0..warmup + args.count {
        if i == warmup {
            start = now_us();
        }
        let mut bytes = Vec::with_capacity(REQUEST_BYTES * args.batch);
        for b in 0..args.batch {
            bytes.extend(encode(&VerdictRequest::new(&question(
                &mut rng,
                args.k,
                (i * args.batch + b) as u64,
            )?)?));
        }
        let began = Instant::now();
        stream.write_all(&bytes)?;
        for _ in 0..args.batch {
            stream.read_exact(&mut response)?;
        }
        let elapsed = began.elapsed().as_nanos() as u64;
        if i >= warmup {
            latencies.push(elapsed);
        }
    }
    report(&latencies, start, now_us(), args.count * args.batch);
    Ok(())
}

/// The request's bytes as they would cross a socket (the same layout as in shared memory).
fn encode(request: &VerdictRequest) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(REQUEST_BYTES);
    bytes.extend(request.version.to_le_bytes());
    bytes.extend(request.n_features.to_le_bytes());
    bytes.extend(request.query_id.to_le_bytes());
    bytes.extend(request.reply_to.to_le_bytes());
    bytes.extend(request.first_policy_id.to_le_bytes());
    bytes.extend(request.second_policy_id.to_le_bytes());
    bytes.extend(request.learner);
    bytes.extend(request.robot);
    for v in request.first_mu.iter().chain(&request.second_mu) {
        bytes.extend(v.to_le_bytes());
    }
    bytes
}

/// Decides a socket request the way the linear evaluator does (weights -1/k).
fn decide(bytes: &[u8]) -> [u8; RESPONSE_BYTES] {
    let word =
        |at: usize| u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
    let float = |at: usize| f64::from_le_bytes(bytes[at..at + 8].try_into().unwrap_or([0; 8]));
    let k = (word(4) as usize).min(64);
    let (first, second) = (40 + 128, 40 + 128 + 512);
    let margin: f64 = (0..k)
        .map(|i| -(float(first + 8 * i) - float(second + 8 * i)) / k as f64)
        .sum();
    let mut response = [0u8; RESPONSE_BYTES];
    response[0..4].copy_from_slice(&1u32.to_le_bytes());
    response[8..16].copy_from_slice(&bytes[8..16]);
    response[16..20].copy_from_slice(&(margin.signum() as i32).to_le_bytes());
    response
}

pub fn uds_server(args: &UdsServerArgs) -> Result<()> {
    let _ = std::fs::remove_file(&args.path);
    let listener = UnixListener::bind(&args.path)?;
    for stream in listener.incoming() {
        let mut stream = stream?;
        std::thread::spawn(move || {
            let mut request = vec![0u8; REQUEST_BYTES];
            while stream.read_exact(&mut request).is_ok() {
                if stream.write_all(&decide(&request)).is_err() {
                    break;
                }
            }
        });
    }
    Ok(())
}

/// The merged outcome of one configuration.
struct Figures {
    p50_us: f64,
    p99_us: f64,
    verdicts_per_s: f64,
}

fn collect(children: Vec<Child>) -> Result<Figures> {
    let mut histogram = Histogram::<u64>::new(3)?;
    let (mut start, mut end, mut verdicts) = (f64::MAX, 0.0f64, 0usize);
    for child in children {
        let output = child.wait_with_output()?;
        if !output.status.success() {
            bail!(
                "a client failed: {}",
                String::from_utf8_lossy(&output.stderr)
            );
        }
        let line: serde_json::Value = serde_json::from_slice(&output.stdout)?;
        for latency in line["latencies_ns"].as_array().into_iter().flatten() {
            histogram.record(latency.as_u64().unwrap_or(0).max(1))?;
        }
        start = start.min(line["start_us"].as_f64().unwrap_or(0.0));
        end = end.max(line["end_us"].as_f64().unwrap_or(0.0));
        verdicts += line["verdicts"].as_u64().unwrap_or(0) as usize;
    }
    Ok(Figures {
        p50_us: histogram.value_at_quantile(0.5) as f64 / 1000.0,
        p99_us: histogram.value_at_quantile(0.99) as f64 / 1000.0,
        verdicts_per_s: verdicts as f64 / ((end - start) / 1e6).max(1e-9),
    })
}

fn spawn_clients(
    mode: &str,
    target: &str,
    k: usize,
    learners: usize,
    count: usize,
    batch: usize,
) -> Result<Vec<Child>> {
    (0..learners)
        .map(|_| {
            Command::new(std::env::current_exe()?)
                .args([
                    mode,
                    "--target",
                    target,
                    "--k",
                    &k.to_string(),
                    "--count",
                    &count.to_string(),
                    "--batch",
                    &batch.to_string(),
                ])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .context("starting a client")
        })
        .collect()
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

fn stop(mut child: Child) {
    // SAFETY: kill(2) on a child this benchmark spawned and has not reaped.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let _ = child.wait();
}

pub fn run(args: &IpcArgs) -> Result<()> {
    println!(
        "command: cargo run --release -p irle-tests --bin irle-bench -- ipc --count {}",
        args.count
    );
    println!(
        "{:>3} {:>8} {:>5} | {:>9} {:>9} {:>11} | {:>9} {:>9} {:>11} | {:>10} {:>12}",
        "k",
        "learners",
        "batch",
        "iox p50us",
        "iox p99us",
        "iox verd/s",
        "uds p50us",
        "uds p99us",
        "uds verd/s",
        "p50 ratio",
        "verd/s ratio"
    );
    let experiment = format!("bench-ipc-{}", std::process::id());
    for k in [3usize, 64] {
        let weights: Vec<String> = (0..k).map(|_| format!("{}", -1.0 / k as f64)).collect();
        let evaluator = Command::new(crate::bin_dir().join("irle-evaluator"))
            .args([
                "--experiment",
                &experiment,
                "--name",
                "bench",
                &format!("--weights={}", weights.join(",")),
            ])
            .stderr(Stdio::null())
            .spawn()
            .context("starting irle-evaluator")?;
        let socket =
            std::env::temp_dir().join(format!("irle-bench-{}-{k}.sock", std::process::id()));
        let socket = socket.display().to_string();
        let server = Command::new(std::env::current_exe()?)
            .args(["uds-server", "--path", &socket])
            .spawn()?;
        std::thread::sleep(Duration::from_millis(300));
        for (learners, batch) in [(1usize, 1usize), (8, 1), (1, 8), (8, 8)] {
            let count = args.count / batch;
            let iox = collect(spawn_clients(
                "ipc-client",
                &experiment,
                k,
                learners,
                count,
                batch,
            )?)?;
            let uds = collect(spawn_clients(
                "uds-client",
                &socket,
                k,
                learners,
                count,
                batch,
            )?)?;
            println!(
                "{k:>3} {learners:>8} {batch:>5} | {:>9.1} {:>9.1} {:>11.0} | {:>9.1} {:>9.1} {:>11.0} | {:>9.2}x {:>11.2}x",
                iox.p50_us,
                iox.p99_us,
                iox.verdicts_per_s,
                uds.p50_us,
                uds.p99_us,
                uds.verdicts_per_s,
                iox.p50_us / uds.p50_us,
                iox.verdicts_per_s / uds.verdicts_per_s
            );
        }
        // Let the last clients' exits settle, then watch the idle evaluator.
        std::thread::sleep(Duration::from_secs(1));
        let before = cpu_ticks(evaluator.id());
        std::thread::sleep(Duration::from_secs(2));
        let idle = cpu_ticks(evaluator.id()) - before;
        println!(
            "    idle irle-evaluator over 2 s: {idle} CPU ticks ({} ms)",
            idle * 10
        );
        stop(evaluator);
        stop(server);
        let _ = std::fs::remove_file(&socket);
    }
    println!(
        "(p50 ratio = iceoryx2 / socket, lower is better; verd/s ratio = iceoryx2 / socket, higher is better)"
    );
    Ok(())
}
