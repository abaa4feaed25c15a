//! Every benchmark runs here with tiny counts, so a benchmark that breaks (or hangs: every run
//! has a time bound) fails the test suite. Nothing about speed is asserted.

use crate::harness::{TempDir, binary, run_with_timeout, unique};
use irle_common::cli::CommandLine;
use irle_tests::bench::floor::{difference_rank, shortest_mean};
use irle_tests::bench::{Cli, Command as Bench, ipc::Shape};
use std::process::Command;
use std::time::Duration;

/// The bound on one benchmark's smoke run.
const TIMEOUT: Duration = Duration::from_secs(180);

/// The arguments of the benchmark `name` at their defaults.
fn defaults(name: &str) -> Bench {
    <Cli as clap::Parser>::parse_from(["irle-bench", name]).command
}

/// Runs `irle-bench` with `bench`; it must succeed and print the command that reproduces it.
fn bench(bench: Bench) -> String {
    smoke("irle-bench", &Cli::flags(bench))
}

/// Runs `program` with `args`; it must succeed and print the command that reproduces it.
fn smoke(program: &str, args: &[String]) -> String {
    let output = run_with_timeout(Command::new(binary(program)).args(args), TIMEOUT);
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(
        output.status.success(),
        "{program} {args:?} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains("command: "),
        "{program} {args:?}: no command line:\n{stdout}"
    );
    stdout
}

#[test]
fn the_ipc_benchmark_runs_and_writes_its_json() {
    let dir = TempDir::new(&unique("bench-ipc"));
    let json = dir.0.join("ipc.json");
    let Bench::Ipc(mut args) = defaults("ipc") else {
        unreachable!("ipc parses as ipc")
    };
    (args.count, args.ks, args.idle_seconds) = (30, vec![3], 0.2);
    // 256 learners: beyond the default 64 clients, so the limits follow the largest row.
    args.rows = ["1x1", "2x1", "2x2", "256x1"]
        .map(|r| Shape::parse(r).unwrap())
        .to_vec();
    args.json = Some(json.clone());
    bench(Bench::Ipc(args));
    let document: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = document["rows"].as_array().expect("rows");
    let configurations: Vec<(u64, u64, u64)> = rows
        .iter()
        .map(|r| {
            let field = |name: &str| r[name].as_u64().unwrap();
            (field("k"), field("learners"), field("batch"))
        })
        .collect();
    assert_eq!(
        configurations,
        [(3, 1, 1), (3, 2, 1), (3, 2, 2), (3, 256, 1)]
    );
    for row in rows {
        // The shared-memory floor asks one question at a time, so it has no batch row.
        let floor = row["batch"].as_u64() == Some(1);
        assert_eq!(row["shm_floor"].is_object(), floor, "{row}");
        let paths: &[&str] = match floor {
            true => &["iceoryx2", "iceoryx2_events_only", "socket", "shm_floor"],
            false => &["iceoryx2", "iceoryx2_events_only", "socket"],
        };
        for &path in paths {
            for figure in ["p50_us", "p99_us", "verdicts_per_s", "total_cpu_us"] {
                let value = row[path][figure].as_f64().unwrap();
                assert!(
                    value.is_finite() && value > 0.0,
                    "{path} {figure} = {value}"
                );
            }
            // CPU time comes in clock ticks: a smoke run's few questions may take none; a
            // client that polls may never block nor be preempted.
            for figure in ["server_cpu_us", "client_blocks", "client_preemptions"] {
                let value = row[path][figure].as_f64().unwrap();
                assert!(
                    value.is_finite() && value >= 0.0,
                    "{path} {figure} = {value}"
                );
            }
        }
    }
    assert!(document["idle_cpu_ticks"].is_u64(), "{document}");
    // The exact idle CPU is read from the scheduler (this machine kind's kernel shows it), in
    // µs: at most the 0.2 s watched on every core.
    let idle_us = document["idle_cpu_us"].as_f64().expect("idle_cpu_us");
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
    assert!((0.0..=0.2e6 * cores).contains(&idle_us), "{document}");
}

#[test]
fn the_solver_lis_questions_features_and_noise_benchmarks_run() {
    let Bench::Solver(mut solver) = defaults("solver") else {
        unreachable!("solver parses as solver")
    };
    (solver.sides, solver.gamma, solver.scipy) = (vec![6, 8], 0.9, true);
    let solver = bench(Bench::Solver(solver));
    assert!(solver.contains("from .npz"), "{solver}");
    // CI installs scipy, so there the baseline must have run (elsewhere it may be skipped).
    if crate::harness::required(crate::harness::REQUIRE_SCIPY) {
        assert!(!solver.contains("skipped"), "{solver}");
    }
    let Bench::Lis(mut lis) = defaults("lis") else {
        unreachable!("lis parses as lis")
    };
    (lis.ks, lis.sizes, lis.brute_force_limit) = (vec![3, 4], vec![10], 10_000);
    bench(Bench::Lis(lis));
    let dir = TempDir::new(&unique("bench-questions"));
    let Bench::Questions(mut questions) = defaults("questions") else {
        unreachable!("questions parses as questions")
    };
    (questions.seeds, questions.features, questions.side) = (1, vec![4], 4);
    (questions.study, questions.plots) = (2, Some(dir.0.clone()));
    (questions.spread, questions.mixed_floors) = (1, true);
    let questions = bench(Bench::Questions(questions));
    assert!(
        questions.contains("split           unknown / known signs:"),
        "{questions}"
    );
    assert!(questions.contains("floor any"), "{questions}");
    assert!(questions.contains("information     known"), "{questions}");
    assert!(
        questions.contains("the six rescue runs with no sign known:"),
        "{questions}"
    );
    let Bench::Features(mut features) = defaults("features") else {
        unreachable!("features parses as features")
    };
    (features.seeds, features.features, features.side) = (1, vec![4], 4);
    bench(Bench::Features(features));
    let Bench::Noise(mut noise) = defaults("noise") else {
        unreachable!("noise parses as noise")
    };
    noise.seeds = 1;
    bench(Bench::Noise(noise));
}

#[test]
fn the_end_to_end_and_bridge_benchmarks_run() {
    bench(Bench::E2e(irle_tests::bench::E2eArgs { runs: 1 }));
    let bridge_bench = irle_bridge::cli::BenchArgs {
        requests: 20,
        delay_ms: 1,
        clients: 2,
        seconds: 0.2,
        solves: 40,
    };
    let mode = irle_bridge::cli::Mode::Bench(bridge_bench);
    let flags = irle_bridge::cli::Args { mode }.to_args().unwrap();
    let stdout = smoke("irle-bridge", &flags);
    assert!(stdout.contains("bridge / raw at p50"), "{stdout}");
    assert!(stdout.contains("solves per batch of 40"), "{stdout}");
}

/// Lost wake-ups: 16 learners paused at random (seeded sleeps, SIGSTOP/SIGCONT) against one
/// evaluator, both sides blocking a minute at a time, so a lost wake-up would stall a round
/// trip for that minute and fail the run; the run itself has a time bound. With wake words (as
/// shipped) and without (every wake-up an iceoryx2 event).
#[test]
fn learners_paused_at_random_lose_no_wake_up() {
    let Bench::Stress(mut stress) = defaults("stress") else {
        unreachable!("stress parses as stress")
    };
    (stress.learners, stress.round_trips) = (16, 16_000);
    (stress.seed, stress.timeout_s) = (7, 150);
    for no_wake_words in [false, true] {
        stress.no_wake_words = no_wake_words;
        let stdout = bench(Bench::Stress(stress.clone()));
        assert!(stdout.contains("no wake-up lost"), "{stdout}");
    }
}

/// A few real learners on one evaluator, as the 256-learner run does.
#[test]
fn the_many_learners_benchmark_runs_every_learner_to_the_end() {
    let Bench::Learners(mut learners) = defaults("learners") else {
        unreachable!("learners parses as learners")
    };
    (learners.learners, learners.timeout_s) = (4, 150);
    let stdout = bench(Bench::Learners(learners));
    assert!(
        stdout.contains("4 learners on one evaluator: 4 done (4 certified"),
        "{stdout}"
    );
    assert!(stdout.contains("ms per learner"), "{stdout}");
}

/// The information bound of `irle-bench questions` (its study): the entropy with no least
/// length, the least length where the entropy is below it, and Kraft's inequality between.
#[test]
fn the_information_bound_is_the_shortest_prefix_code() {
    let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
    assert!(close(shortest_mean(&[0.125; 8], 0), 3.0));
    assert!(close(shortest_mean(&[0.5, 0.25, 0.25], 0), 1.5));
    assert!(close(shortest_mean(&[0.5, 0.25, 0.25], 2), 2.0));
    // Eight words of at least 2 letters still need 3 each.
    assert!(close(shortest_mean(&[0.125; 8], 2), 3.0));
    // At least 1 letter: the likely word gets 1, the others share what Kraft leaves (3 of 1/6).
    let skewed = shortest_mean(&[0.7, 0.1, 0.1, 0.1], 1);
    assert!(close(skewed, 0.7 + 0.3 * 6f64.log2()), "{skewed}");
    assert!(close(shortest_mean(&[1.0], 0), 0.0));
}

/// The rank bound counts independent differences, not policies.
#[test]
fn the_rank_of_policy_differences_counts_independent_directions() {
    let line = [
        vec![0.0, 0.0, 1.0],
        vec![1.0, 0.0, 1.0],
        vec![3.0, 0.0, 1.0],
    ];
    assert_eq!(difference_rank(&line), 1);
    let mut plane = line.to_vec();
    plane.push(vec![0.0, 2.0, 1.0]);
    assert_eq!(difference_rank(&plane), 2);
    assert_eq!(difference_rank(&[]), 0);
}
