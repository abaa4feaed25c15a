//! Models straight from Gymnasium: Taxi and FrozenLake written as `.npz` by the Python
//! package's `irle_evaluator.models.write_npz`, with their natural features (a delivery, an
//! illegal move, a step; the goal, a hole, a step), learned with `--sign any` by an
//! `irle-learner` that asks a Python evaluator judging by the environment's own reward. The
//! learned policy must be optimal for that reward, by value iteration on the environment itself
//! (`gym_check.py`, which knows nothing of irle).

use crate::harness::{self, Processes, TempDir, learner_result, run_with_timeout, unique};
use irle_learner::{Strategy, WeightSign};
use std::process::Command;
use std::time::Duration;

const TIMEOUT: Duration = Duration::from_secs(300);

/// The Python side of the test.
const CHECK: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/gym_check.py");

/// Runs `gym_check.py` with `args`; its stdout, and whether it succeeded.
fn check(python: &std::path::Path, args: &[&str]) -> (String, bool) {
    let output = run_with_timeout(Command::new(python).arg(CHECK).args(args), TIMEOUT);
    let stdout = String::from_utf8_lossy(&output.stdout).trim().to_string();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !stderr.contains("Traceback"),
        "gym_check.py {args:?}: {stderr}"
    );
    (stdout, output.status.success())
}

/// Learns environment `name` across processes and checks the policy on the environment.
fn learn_environment(name: &str) {
    let python = crate::python::venv_with(&["numpy", "gymnasium"]);
    let (dir, experiment) = (TempDir::new(&unique(name)), unique(name));
    let model = dir.0.join(format!("{name}.npz"));
    let (weights, written) = check(&python, &["write", name, &model.display().to_string()]);
    assert!(written, "{weights}");
    let weights: Vec<f64> = serde_json::from_str(&weights).unwrap();
    let mut processes = Processes::new(name);
    let simulator = irle_simulator::cli::Args {
        mdp: vec![
            irle_simulator::cli::ModelArg::parse(&format!("{name}={}", model.display())).unwrap(),
        ],
        ..harness::simulator_args(&experiment)
    };
    processes.start(
        "simulator",
        &mut harness::server("irle-simulator", &simulator),
    );
    // The package's own evaluator: `python -m irle_evaluator` judges by these weights.
    processes.start(
        "evaluator",
        &mut crate::python::linear_evaluator(&python, &experiment, "env", &weights),
    );
    let mut args = harness::learner_args(&experiment, name, "env", name);
    (args.features, args.sign, args.strategy) = (3, WeightSign::ANY, Strategy::Split);
    processes.start("learner", &mut harness::learner(&args));
    let (status, stdout) = processes.wait_exit("learner", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    let result = learner_result(&stdout);
    assert_eq!(result["certified"], true, "{result}");
    let learned: Vec<f64> = result["weights"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_f64().unwrap())
        .collect();
    let norm: f64 = learned.iter().map(|w| w.abs()).sum();
    assert!(
        (norm - 1.0).abs() < 1e-9,
        "learned weights at |w|_1 = 1: {learned:?}"
    );
    let solve = harness::irle(irle_launcher::cli::Command::Solve {
        robot: None,
        weights: irle_launcher::cli::WeightList(learned),
        building: None,
        mdp: Some(model),
        json: true,
    });
    let output = run_with_timeout(&mut { solve }, TIMEOUT);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let solved: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let policy = solved["policy"].to_string();
    let (verdict, optimal) = check(&python, &["check", name, &policy]);
    assert!(
        optimal,
        "{name}: the learned policy is not optimal for the reward: {verdict}"
    );
}

#[test]
fn taxi_with_natural_features_and_unknown_signs_learns_the_optimal_policy() {
    learn_environment("taxi");
}

#[test]
fn frozen_lake_with_natural_features_and_unknown_signs_learns_the_optimal_policy() {
    learn_environment("frozenlake");
}
