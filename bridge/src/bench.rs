//! `irle-bridge bench`: what the bridge costs, measured against plain zenoh in the same run.
//!
//! 1. Latency: a verdict round trip from an iceoryx2 client through `import`, zenoh (loopback
//!    TCP), `export` and a linear evaluator, against a raw zenoh get/reply of the same sizes
//!    between two processes (`irle-bridge echo`).
//! 2. Throughput across a link with `--delay-ms` added each way by a userspace TCP relay
//!    (netem is missing on this kernel): verdicts per second with one request in flight (the
//!    baseline) and with `--clients` x 16 in flight.

use anyhow::{Context, Result, anyhow};
use clap::Parser;
use irle_bridge::cli::{Args, BenchArgs, BridgeArgs, EchoArgs, Mode};
use irle_common::cli::CommandLine;
use irle_common::services;
use irle_common::wire::{
    SolveRequest, SolveResponse, VerdictQuestion, VerdictRequest, VerdictResponse,
};
use irle_common::{FeatureExpectations, SplitMix64, Weights};
use irle_evaluator::cli::Args as EvaluatorArgs;
use irle_ipc::{self as ipc, RpcClient, Transport, WaitSettings};
use irle_simulator::cli::Args as SimulatorArgs;
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use zenoh::Wait;

const ECHO_KEY: &str = "irle-bench/echo";

fn session(listen: &[String], connect: &[String]) -> Result<zenoh::Session> {
    let config = irle_bridge::session::quiet_config(listen, connect, &[])?;
    zenoh::open(config)
        .wait()
        .map_err(|e| anyhow!("zenoh: {e}"))
}

/// Replies to every echo query with a verdict-response-sized payload, until killed.
pub fn echo(args: &EchoArgs) -> Result<()> {
    let session = session(std::slice::from_ref(&args.listen), &[])?;
    let queryable = session
        .declare_queryable(ECHO_KEY)
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    let reply = vec![0u8; std::mem::size_of::<VerdictResponse>()];
    while let Ok(query) = queryable.recv() {
        let _ = query.reply(ECHO_KEY, reply.clone()).wait();
    }
    Ok(())
}

/// Children killed on drop.
struct Started(Vec<Child>);

impl Started {
    /// The CPU seconds this process and every child have used so far (the CPU per unit of work
    /// is the difference over a phase, divided by its work).
    fn cpu_seconds(&self) -> f64 {
        std::iter::once(std::process::id())
            .chain(self.0.iter().map(Child::id))
            .filter_map(ipc::process_cpu_seconds)
            .sum()
    }
}

impl Drop for Started {
    fn drop(&mut self) {
        for child in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn free_port() -> Result<u16> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn question(id: u64) -> Result<VerdictRequest> {
    let mu = |v: f64| FeatureExpectations::new(vec![v, 1.0, 2.0]).map_err(|e| anyhow!("{e}"));
    Ok(VerdictRequest::new(&VerdictQuestion {
        learner: "bench".into(),
        robot: "bench".into(),
        query_id: id,
        first: mu(id as f64)?,
        second: mu(id as f64 + 0.5)?,
        policy_ids: (0, 0),
        attempt: 0,
        actions: (Vec::new(), Vec::new()),
        progress: irle_common::wire::AskProgress::default(),
    })?)
}

/// A relay from 127.0.0.1:`port` to 127.0.0.1:`target` adding `delay` each way.
fn relay(port: u16, target: u16, delay: Duration) -> Result<()> {
    let listener = TcpListener::bind(("127.0.0.1", port))?;
    std::thread::spawn(move || {
        for inbound in listener.incoming().flatten() {
            let Ok(outbound) = TcpStream::connect(("127.0.0.1", target)) else {
                continue;
            };
            let _ = inbound.set_nodelay(true);
            let _ = outbound.set_nodelay(true);
            for (from, to) in [
                (inbound.try_clone(), outbound.try_clone()),
                (outbound.try_clone(), inbound.try_clone()),
            ] {
                let (Ok(mut from), Ok(mut to)) = (from, to) else {
                    continue;
                };
                let (sender, receiver) = std::sync::mpsc::channel::<(Instant, Vec<u8>)>();
                std::thread::spawn(move || {
                    let mut buffer = vec![0u8; 65536];
                    while let Ok(n) = from.read(&mut buffer) {
                        if n == 0
                            || sender
                                .send((Instant::now() + delay, buffer[..n].to_vec()))
                                .is_err()
                        {
                            break;
                        }
                    }
                });
                std::thread::spawn(move || {
                    for (due, bytes) in receiver {
                        let now = Instant::now();
                        if due > now {
                            std::thread::sleep(due - now);
                        }
                        if to.write_all(&bytes).is_err() {
                            break;
                        }
                    }
                });
            }
        }
    });
    Ok(())
}

/// What a bench run carries between its two "hosts".
#[derive(Clone, Copy)]
enum Carried {
    /// Evaluator "w1" of the embedded building's objective w1.
    Evaluator,
    /// The simulator of the embedded building.
    Simulator,
}

/// Starts the carried server on `host_b`, its exporting bridge listening on `listen`, and an
/// importing bridge on `host_a` connecting to `connect`.
fn bridged(
    started: &mut Started,
    carried: Carried,
    (host_a, host_b): (&str, &str),
    (listen, connect): (u16, u16),
) -> Result<()> {
    let dir = irle_common::cli::sibling_dir();
    let quiet = |mut command: Command| {
        command.stdout(Stdio::null()).stderr(Stdio::null());
        command
    };
    let (server, evaluator) = match carried {
        Carried::Evaluator => {
            let mut args = EvaluatorArgs::parse_from(["irle-evaluator"]);
            args.service.experiment = host_b.to_string();
            args.objective = Some("w1".to_string());
            args.name = Some("w1".to_string());
            let mut server = Command::new(dir.join("irle-evaluator"));
            server.args(args.to_args()?);
            (server, Some("w1".to_string()))
        }
        Carried::Simulator => {
            let mut args = SimulatorArgs::parse_from(["irle-simulator"]);
            args.service.experiment = host_b.to_string();
            let mut server = Command::new(dir.join("irle-simulator"));
            server.args(args.to_args()?);
            (server, None)
        }
    };
    started
        .0
        .push(quiet(server).spawn().context("the carried server")?);
    let bridge = |host: &str, endpoint: String, listens: bool| -> Result<Command> {
        let mut carry = BridgeArgs::carrying(evaluator.clone(), host_b, &endpoint);
        carry.service.experiment = host.to_string();
        if listens {
            carry.listen = std::mem::take(&mut carry.connect);
        }
        let mode = if listens {
            Mode::Export(carry)
        } else {
            Mode::Import(carry)
        };
        let mut command = Command::new(dir.join("irle-bridge"));
        command.args(Args { mode }.to_args()?);
        Ok(quiet(command))
    };
    started
        .0
        .push(bridge(host_b, format!("tcp/127.0.0.1:{listen}"), true)?.spawn()?);
    started
        .0
        .push(bridge(host_a, format!("tcp/127.0.0.1:{connect}"), false)?.spawn()?);
    Ok(())
}

pub fn run(args: &BenchArgs) -> Result<()> {
    let flags = Args {
        mode: Mode::Bench(args.clone()),
    }
    .to_args()?;
    println!("command: target/release/irle-bridge {}", flags.join(" "));
    let mut started = Started(Vec::new());
    let raw = raw_round_trips(args, &mut started)?;
    let node = ipc::open_node("irle-bridge-bench")?;
    let bridged = bridged_round_trips(args, &mut started, &node)?;
    println!(
        "\nverdict round trip on loopback, {} requests, one in flight (microseconds)",
        args.requests
    );
    println!("{:<34} {:>9} {:>9} {:>9}", "path", "p50", "p90", "p99");
    for (label, samples) in [
        ("raw zenoh get/reply (baseline)", &raw),
        ("iceoryx2 -> bridges -> evaluator", &bridged),
    ] {
        println!(
            "{label:<34} {:>9.1} {:>9.1} {:>9.1}",
            percentile(samples, 0.5),
            percentile(samples, 0.9),
            percentile(samples, 0.99)
        );
    }
    println!(
        "bridge / raw at p50: {:.2}x (the bridge adds {:.0} us: two iceoryx2 hops and the evaluator)",
        percentile(&bridged, 0.5) / percentile(&raw, 0.5),
        percentile(&bridged, 0.5) - percentile(&raw, 0.5)
    );
    delayed_throughput(args, &mut started, &node)?;
    delayed_solves(args, &mut started, &node)
}

/// The benchmark's transport: its calls wait at most a minute.
fn bench_transport() -> Transport {
    Transport {
        wait: WaitSettings {
            timeout: Duration::from_secs(60),
            ..WaitSettings::default()
        },
        ..Transport::default()
    }
}

/// The baseline: raw zenoh get/reply round trips (microseconds, sorted) to an echo process.
fn raw_round_trips(args: &BenchArgs, started: &mut Started) -> Result<Vec<f64>> {
    let echo_port = free_port()?;
    let exe = std::env::current_exe()?;
    started.0.push(
        Command::new(&exe)
            .args(
                Args {
                    mode: Mode::Echo(EchoArgs {
                        listen: format!("tcp/127.0.0.1:{echo_port}"),
                    }),
                }
                .to_args()?,
            )
            .stdout(Stdio::null())
            .spawn()?,
    );
    let client = session(&[], &[format!("tcp/127.0.0.1:{echo_port}")])?;
    let payload = vec![1u8; std::mem::size_of::<VerdictRequest>()];
    let get = |timeout: Duration| -> Result<bool> {
        let replies = client
            .get(ECHO_KEY)
            .payload(payload.clone())
            .timeout(timeout)
            .wait()
            .map_err(|e| anyhow!("{e}"))?;
        Ok(matches!(replies.recv(), Ok(reply) if reply.result().is_ok()))
    };
    let started_at = Instant::now();
    while !get(Duration::from_secs(1))? {
        anyhow::ensure!(
            started_at.elapsed() < Duration::from_secs(30),
            "the echo process does not answer"
        );
    }
    let mut raw = Vec::with_capacity(args.requests);
    for _ in 0..args.requests {
        let t = Instant::now();
        anyhow::ensure!(get(Duration::from_secs(5))?, "an echo went unanswered");
        raw.push(t.elapsed().as_secs_f64() * 1e6);
    }
    raw.sort_by(f64::total_cmp);
    Ok(raw)
}

/// The same round trip through two bridges to an evaluator (microseconds, sorted).
fn bridged_round_trips(
    args: &BenchArgs,
    started: &mut Started,
    node: &ipc::IpcNode,
) -> Result<Vec<f64>> {
    let tag = std::process::id();
    let (host_a, host_b) = (format!("bench-a-{tag}"), format!("bench-b-{tag}"));
    let port = free_port()?;
    bridged(
        started,
        Carried::Evaluator,
        (&host_a, &host_b),
        (port, port),
    )?;
    let verdicts = RpcClient::<VerdictRequest, VerdictResponse>::create(
        node,
        &services::verdict(&host_a, "w1"),
        "evaluator \"w1\" (bridged)",
        &bench_transport(),
    )?;
    verdicts.call(node, question(0)?)?;
    let mut bridged = Vec::with_capacity(args.requests);
    for i in 0..args.requests {
        let t = Instant::now();
        verdicts.call(node, question(1 + i as u64)?)?;
        bridged.push(t.elapsed().as_secs_f64() * 1e6);
    }
    bridged.sort_by(f64::total_cmp);
    Ok(bridged)
}

/// Starts `carried` on a "host" behind a relay adding `args.delay_ms` each way and the
/// bridges to a host here; returns the experiments of here and there, tagged `tags`.
fn behind_relay(
    args: &BenchArgs,
    started: &mut Started,
    carried: Carried,
    tags: (&str, &str),
) -> Result<(String, String)> {
    let pid = std::process::id();
    let hosts = (
        format!("bench-{}-{pid}", tags.0),
        format!("bench-{}-{pid}", tags.1),
    );
    let (relay_port, export_port) = (free_port()?, free_port()?);
    relay(
        relay_port,
        export_port,
        Duration::from_millis(args.delay_ms),
    )?;
    let ports = (export_port, relay_port);
    bridged(started, carried, (&hosts.0, &hosts.1), ports)?;
    Ok(hosts)
}

/// Verdicts per second across the bridges behind a delaying relay: one request in flight
/// (the baseline), then `args.clients` clients with 16 in flight each.
fn delayed_throughput(args: &BenchArgs, started: &mut Started, node: &ipc::IpcNode) -> Result<()> {
    let (host_c, _) = behind_relay(args, started, Carried::Evaluator, ("c", "d"))?;
    let (service, transport) = (services::verdict(&host_c, "w1"), bench_transport());
    let delayed = RpcClient::<VerdictRequest, VerdictResponse>::create(
        node, &service, "bridged", &transport,
    )?;
    delayed.call(node, question(0)?)?;
    let seconds = Duration::from_secs_f64(args.seconds);
    let (t, mut one) = (Instant::now(), 0u64);
    while t.elapsed() < seconds {
        delayed.call(node, question(10_000_000 + one)?)?;
        one += 1;
    }
    let sequential = one as f64 / t.elapsed().as_secs_f64();
    let (t, cpu) = (Instant::now(), started.cpu_seconds());
    let workers: Vec<_> = (0..args.clients)
        .map(|c| {
            let service = service.clone();
            std::thread::spawn(move || -> Result<u64> {
                let node = ipc::open_node(&format!("irle-bridge-bench-{c}"))?;
                let client = RpcClient::<VerdictRequest, VerdictResponse>::create(
                    &node, &service, "bridged", &transport,
                )?;
                let mut done = 0u64;
                let mut next = 100_000_000 * (c as u64 + 1);
                while t.elapsed() < seconds {
                    let batch: Vec<VerdictRequest> =
                        (0..16).map(|i| question(next + i)).collect::<Result<_>>()?;
                    next += 16;
                    done += client.call_many(&node, &batch)?.len() as u64;
                }
                Ok(done)
            })
        })
        .collect();
    let mut total = 0;
    for worker in workers {
        total += worker
            .join()
            .map_err(|_| anyhow!("a client thread panicked"))??;
    }
    let parallel = total as f64 / t.elapsed().as_secs_f64();
    let cpu_per_verdict = (started.cpu_seconds() - cpu) / total.max(1) as f64;
    println!(
        "\nverdicts per second across the bridges with {} ms added each way by a relay",
        args.delay_ms
    );
    println!("one request in flight (baseline): {sequential:>8.0}/s");
    println!(
        "{} clients x 16 at a time:       {parallel:>8.0}/s  ({:.1}x; CPU of every process {:.1} us per verdict)",
        args.clients,
        parallel / sequential.max(1e-9),
        cpu_per_verdict * 1e6
    );
    Ok(())
}

/// A batch of `count` solve requests for the puller at random weights of negative sign.
fn solve_batch(rng: &mut SplitMix64, next: &mut u64, count: usize) -> Result<Vec<SolveRequest>> {
    (0..count)
        .map(|_| {
            let weights = Weights::new((0..3).map(|_| -rng.next_f64()).collect())?;
            *next += 1;
            Ok(SolveRequest::new(*next, "bench", "puller", &weights)?)
        })
        .collect()
}

/// Seconds `client` takes to solve `batch`, every solve checked, and the CPU seconds of every
/// process meanwhile.
fn time_batch(
    node: &ipc::IpcNode,
    started: &Started,
    client: &RpcClient<SolveRequest, SolveResponse>,
    batch: &[SolveRequest],
) -> Result<(f64, f64)> {
    let (t, cpu) = (Instant::now(), started.cpu_seconds());
    for response in client.call_many(node, batch)? {
        response
            .decode()
            .map_err(|e| anyhow!("a solve failed: {e}"))?;
    }
    Ok((t.elapsed().as_secs_f64(), started.cpu_seconds() - cpu))
}

/// A learner's batch of solves across the bridges behind a delaying relay, against the same
/// batch asked of the simulator on its own host (the baseline); medians of the batches timed
/// in turn for `args.seconds` each way, and the CPU of every process per solve.
fn delayed_solves(args: &BenchArgs, started: &mut Started, node: &ipc::IpcNode) -> Result<()> {
    let (host_e, host_f) = behind_relay(args, started, Carried::Simulator, ("e", "f"))?;
    let transport = bench_transport();
    let open = |host: &str, label: &str| {
        let service = services::solve(host);
        RpcClient::<SolveRequest, SolveResponse>::create(node, &service, label, &transport)
    };
    let (local, remote) = (
        open(&host_f, "simulator")?,
        open(&host_e, "simulator (bridged)")?,
    );
    let (mut rng, mut next) = (SplitMix64::new(7), 0);
    for client in [&local, &remote] {
        time_batch(node, started, client, &solve_batch(&mut rng, &mut next, 1)?)?;
    }
    // Seconds per batch, and CPU seconds in all, on the simulator's host and across.
    let mut runs = [(Vec::new(), 0.0), (Vec::new(), 0.0)];
    let t = Instant::now();
    while runs[0].0.is_empty() || t.elapsed().as_secs_f64() < 2.0 * args.seconds {
        for (client, (times, cpu)) in [&local, &remote].into_iter().zip(&mut runs) {
            let batch = solve_batch(&mut rng, &mut next, args.solves)?;
            let (seconds, used) = time_batch(node, started, client, &batch)?;
            times.push(seconds);
            *cpu += used;
        }
    }
    let n = args.solves as f64;
    let [(local_s, local_cpu), (remote_s, remote_cpu)] = runs.map(|(mut times, cpu)| {
        let solves = n * times.len() as f64;
        times.sort_by(f64::total_cmp);
        (percentile(&times, 0.5), cpu / solves * 1e6)
    });
    println!(
        "\nsolves per batch of {} (the puller, random weights), {} ms added each way; medians",
        args.solves, args.delay_ms
    );
    println!(
        "on the simulator's host (baseline): {:>9.1} ms  ({:>6.0}/s; CPU of every process {local_cpu:.1} us per solve)",
        local_s * 1e3,
        n / local_s
    );
    println!(
        "across the bridges:                 {:>9.1} ms  ({:>6.0}/s, {:.1}x the baseline's time; CPU {remote_cpu:.1} us per solve)",
        remote_s * 1e3,
        n / remote_s,
        remote_s / local_s
    );
    Ok(())
}
