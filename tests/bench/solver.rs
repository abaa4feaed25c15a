//! The exact RL-solver at scale: gridworlds of 10^3..10^6 states, 4 actions, about 4 successors
//! per action, k = 4. Baseline in the same run: value iteration to the same accuracy.

use anyhow::{Context, Result};
use irle_common::Weights;
use irle_simulator::gridworld::gridworld;
use irle_simulator::{ExactSolver, Mdp};
use std::time::Instant;

/// Flags of `irle-bench solver`.
#[derive(clap::Args)]
pub struct SolverArgs {
    /// Grid sides to run (|S| = side^2).
    #[arg(long, value_delimiter = ',', default_values_t = [32usize, 100, 317, 1000])]
    sides: Vec<usize>,
    /// The discount factor.
    #[arg(long, default_value_t = 0.95)]
    gamma: f64,
    /// Skip the value-iteration baseline above this many states (it is slow).
    #[arg(long, default_value_t = 200_000)]
    baseline_limit: usize,
}

/// Flags of one size, run in its own process so peak memory is its own.
#[derive(clap::Args)]
pub struct OneArgs {
    #[arg(long)]
    side: usize,
    #[arg(long)]
    gamma: f64,
    #[arg(long)]
    baseline: bool,
}

pub fn run(args: &SolverArgs) -> Result<()> {
    let sides: Vec<String> = args.sides.iter().map(|s| s.to_string()).collect();
    println!(
        "command: cargo run --release -p irle-tests --bin irle-bench -- solver --sides {} --gamma {}",
        sides.join(","),
        args.gamma
    );
    println!(
        "{:>9} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>9}",
        "states", "solve s", "warm s", "same-w s", "evals", "peak MiB", "VI s", "VI/solve"
    );
    for side in &args.sides {
        let baseline = side * side <= args.baseline_limit;
        let output = std::process::Command::new(std::env::current_exe()?)
            .args([
                "solver-one",
                "--side",
                &side.to_string(),
                "--gamma",
                &args.gamma.to_string(),
            ])
            .args(baseline.then_some("--baseline"))
            .output()
            .context("running one size")?;
        print!("{}", String::from_utf8_lossy(&output.stdout));
        if !output.status.success() {
            println!(
                "{:>9} failed: {}",
                side * side,
                String::from_utf8_lossy(&output.stderr)
            );
        }
    }
    Ok(())
}

/// Value iteration (Gauss-Seidel free, Jacobi sweeps) until the Bellman residual is below
/// `tolerance`; returns the sweeps done.
fn value_iteration(mdp: &Mdp, weights: &[f64], tolerance: f64) -> usize {
    let (n, m, gamma) = (mdp.n_states(), mdp.n_actions(), mdp.gamma());
    let rewards: Vec<f64> = (0..n * m)
        .map(|row| irle_common::dot(weights, mdp.features(row / m, row % m)))
        .collect();
    let mut values = vec![0.0; n];
    let mut next = vec![0.0; n];
    for sweep in 1..100_000 {
        let mut residual: f64 = 0.0;
        for s in 0..n {
            let mut best = f64::NEG_INFINITY;
            for a in 0..m {
                let (succ, p) = mdp.successors(s, a);
                let q = rewards[s * m + a]
                    + gamma
                        * succ
                            .iter()
                            .zip(p)
                            .map(|(t, p)| p * values[*t as usize])
                            .sum::<f64>();
                best = best.max(q);
            }
            residual = residual.max((best - values[s]).abs());
            next[s] = best;
        }
        std::mem::swap(&mut values, &mut next);
        if residual < tolerance {
            return sweep;
        }
    }
    100_000
}

pub fn one(args: &OneArgs) -> Result<()> {
    let mdp = gridworld(args.side, 4, args.gamma, 7)?;
    let w = Weights::new(vec![-0.4, 0.3, -0.2, 0.1])?;
    let mut solver = ExactSolver::new(&mdp);
    let started = Instant::now();
    let cold = solver.solve(&w)?;
    let solve_s = started.elapsed().as_secs_f64();
    // The learner moves between nearby vertices: a small change of w, warm-started.
    let nearby = Weights::new(vec![-0.41, 0.3, -0.19, 0.1])?;
    let started = Instant::now();
    solver.solve(&nearby)?;
    let warm_s = started.elapsed().as_secs_f64();
    let started = Instant::now();
    solver.solve(&nearby)?;
    let same_s = started.elapsed().as_secs_f64();
    let peak = crate::peak_memory_mib();
    let (vi, ratio) = if args.baseline {
        let started = Instant::now();
        value_iteration(&mdp, w.as_slice(), 1e-8);
        let vi_s = started.elapsed().as_secs_f64();
        (format!("{vi_s:.3}"), format!("{:.1}x", vi_s / solve_s))
    } else {
        ("-".into(), "-".into())
    };
    println!(
        "{:>9} {:>10.3} {:>10.3} {:>10.3} {:>10} {:>10.0} {:>10} {:>9}",
        mdp.n_states(),
        solve_s,
        warm_s,
        same_s,
        cold.stats.policy_evaluations,
        peak,
        vi,
        ratio
    );
    Ok(())
}
