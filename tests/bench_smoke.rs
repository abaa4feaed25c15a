//! Every benchmark runs here with tiny counts, so a benchmark that breaks (or hangs: every run
//! has a time bound) fails the test suite. Nothing about speed is asserted.

use crate::harness::{TempDir, binary, run_with_timeout, unique};
use std::process::Command;
use std::time::Duration;

/// The bound on one benchmark's smoke run.
const TIMEOUT: Duration = Duration::from_secs(180);

/// Runs `program` with `args`; it must succeed and print the command that reproduces it.
fn smoke(program: &str, args: &[&str]) -> String {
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
    let json_arg = format!("--json={}", json.display());
    let args = [
        "ipc",
        "--count=30",
        "--ks=3",
        "--rows=1x1,2x1,2x2",
        "--idle-seconds=0.2",
    ];
    smoke("irle-bench", &[&args[..], &[json_arg.as_str()]].concat());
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
    assert_eq!(configurations, [(3, 1, 1), (3, 2, 1), (3, 2, 2)]);
    for row in rows {
        for path in ["iceoryx2", "iceoryx2_events_only", "socket"] {
            for figure in ["p50_us", "p99_us", "verdicts_per_s"] {
                let value = row[path][figure].as_f64().unwrap();
                assert!(
                    value.is_finite() && value > 0.0,
                    "{path} {figure} = {value}"
                );
            }
            // CPU time comes in clock ticks: a smoke run's few questions may take none.
            let cpu = row[path]["server_cpu_us"].as_f64().unwrap();
            assert!(
                cpu.is_finite() && cpu >= 0.0,
                "{path} server_cpu_us = {cpu}"
            );
        }
    }
    assert!(document["idle_cpu_ticks"].is_u64(), "{document}");
}

#[test]
fn the_solver_lis_questions_features_and_noise_benchmarks_run() {
    let solver = smoke(
        "irle-bench",
        &["solver", "--sides=6,8", "--gamma=0.9", "--scipy"],
    );
    assert!(solver.contains("from .npz"), "{solver}");
    // CI installs scipy, so there the baseline must have run (elsewhere it may be skipped).
    if std::env::var_os("IRLE_REQUIRE_SCIPY").is_some() {
        assert!(!solver.contains("skipped"), "{solver}");
    }
    smoke(
        "irle-bench",
        &["lis", "--ks=3,4", "--sizes=10", "--brute-force-limit=10000"],
    );
    let dir = TempDir::new(&unique("bench-questions"));
    let plots = format!("--plots={}", dir.0.display());
    smoke(
        "irle-bench",
        &[
            "questions",
            "--seeds=1",
            "--features=4",
            "--side=4",
            "--study=2",
            &plots,
        ],
    );
    smoke(
        "irle-bench",
        &["features", "--seeds=1", "--features=4", "--side=4"],
    );
    smoke("irle-bench", &["noise", "--seeds=1"]);
}

#[test]
fn the_end_to_end_and_bridge_benchmarks_run() {
    smoke("irle-bench", &["e2e", "--runs=1"]);
    let stdout = smoke(
        "irle-bridge",
        &[
            "bench",
            "--requests=20",
            "--delay-ms=1",
            "--clients=2",
            "--seconds=0.2",
        ],
    );
    assert!(stdout.contains("bridge / raw at p50"), "{stdout}");
}

/// Lost wake-ups: 16 learners paused at random (seeded sleeps, SIGSTOP/SIGCONT) against one
/// evaluator, both sides blocking a minute at a time, so a lost wake-up would stall a round
/// trip for that minute and fail the run; the run itself has a time bound. With wake words (as
/// shipped) and without (every wake-up an iceoryx2 event).
#[test]
fn learners_paused_at_random_lose_no_wake_up() {
    let stress = [
        "stress",
        "--learners=16",
        "--round-trips=16000",
        "--seed=7",
        "--timeout-s=150",
    ];
    for extra in [&[][..], &["--no-wake-words"][..]] {
        let stdout = smoke("irle-bench", &[&stress[..], extra].concat());
        assert!(stdout.contains("no wake-up lost"), "{stdout}");
    }
}
