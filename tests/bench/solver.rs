//! The exact RL-solver at scale: gridworlds of 10^3..10^6 states, 4 actions, about 4 successors
//! per action, k = 4. Baselines in the same run: value iteration to the same accuracy and, with
//! `--scipy`, scipy.sparse policy iteration on the same model read from the same `.npz` file.

use anyhow::{Context, Result};
use irle_common::Weights;
use irle_simulator::gridworld::gridworld;
use irle_simulator::{ExactSolver, Mdp};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// The weights every size is solved for (k = 4).
const WEIGHTS: [f64; 4] = [-0.4, 0.3, -0.2, 0.1];

/// The scipy baseline, run by the Python given with `--python`.
const SCIPY_SCRIPT: &str = include_str!("scipy_policy_iteration.py");

/// Flags of `irle-bench solver`.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct SolverArgs {
    /// Grid sides to run (|S| = side^2).
    #[arg(long, value_delimiter = ',', default_values_t = [32usize, 100, 317, 1000], value_parser = super::at_most::<1000>)]
    pub sides: Vec<usize>,
    /// The discount factor, in (0, 1).
    #[arg(long, default_value_t = 0.95, value_parser = irle_launcher::cli::parse_discount)]
    pub gamma: f64,
    /// Skip the value-iteration and scipy baselines above this many states (they are slow;
    /// scipy's sparse LU of a 10^6-state model takes minutes and gigabytes).
    #[arg(long, default_value_t = 200_000)]
    pub baseline_limit: usize,
    /// Also write each model as `.npz` and time loading it and solving it cold, in a process
    /// of its own (so its peak memory is load + solve alone).
    #[arg(long)]
    pub npz: bool,
    /// Also run scipy.sparse policy iteration on the same `.npz` (implies `--npz`); skipped,
    /// with a message, when the Python has no scipy.
    #[arg(long)]
    pub scipy: bool,
    /// The Python for `--scipy` (default: the test suite's venv if built, else `python3`).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

/// Flags of one size, run in its own process so peak memory is its own.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct OneArgs {
    #[arg(long)]
    pub side: usize,
    #[arg(long)]
    pub gamma: f64,
    #[arg(long)]
    pub baseline: bool,
    /// Write the model here as `.npz` once measured.
    #[arg(long)]
    pub write_npz: Option<PathBuf>,
}

/// Flags of a cold solve of a model file, run in its own process.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct FileArgs {
    #[arg(long)]
    pub mdp: PathBuf,
}

pub fn run(args: &SolverArgs) -> Result<()> {
    let sides: Vec<String> = args.sides.iter().map(|s| s.to_string()).collect();
    let flags = [(args.npz, " --npz"), (args.scipy, " --scipy")];
    let extra: String = flags
        .iter()
        .filter(|(on, _)| *on)
        .map(|(_, f)| *f)
        .collect();
    println!(
        "command: cargo run --release -p irle-tests --bin irle-bench -- solver --sides {} --gamma {}{extra}",
        sides.join(","),
        args.gamma
    );
    let python = args
        .scipy
        .then(|| scipy_python(args.python.as_deref()))
        .flatten();
    let scratch = std::env::temp_dir().join(format!("irle-bench-solver-{}", std::process::id()));
    std::fs::create_dir_all(&scratch)?;
    println!(
        "{:>9} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>9} {:>16}",
        "states", "solve s", "warm s", "same-w s", "evals", "peak MiB", "VI s", "VI/solve", "Eval"
    );
    let mut files = Vec::new();
    for side in &args.sides {
        let npz = (args.npz || args.scipy).then(|| scratch.join(format!("grid-{side}.npz")));
        let one = OneArgs {
            side: *side,
            gamma: args.gamma,
            baseline: side * side <= args.baseline_limit,
            write_npz: npz.clone(),
        };
        let mut command = Command::new(std::env::current_exe()?);
        command.args(super::Cli::flags(super::Command::SolverOne(one)));
        if print_child(command, side * side)? {
            files.extend(npz.map(|npz| (side * side, npz)));
        }
    }
    if !files.is_empty() {
        from_files(&files, python.as_deref(), args.baseline_limit)?;
    }
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(())
}

/// Runs one measuring child and prints its row; false if it failed (said in the row).
fn print_child(mut command: Command, states: usize) -> Result<bool> {
    let output = command.output().context("running one size")?;
    print!("{}", String::from_utf8_lossy(&output.stdout));
    if !output.status.success() {
        println!(
            "{states:>9} failed: {}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
    Ok(output.status.success())
}

/// The second table: each model loaded from `.npz` and solved cold, by irle and by scipy.
fn from_files(files: &[(usize, PathBuf)], python: Option<&Path>, limit: usize) -> Result<()> {
    println!(
        "\nfrom .npz, cold (load + solve in a fresh process; scipy: policy iteration, sparse LU)"
    );
    println!(
        "{:>9} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9}",
        "states",
        "MB",
        "load s",
        "solve s",
        "MiB",
        "py load",
        "py solve",
        "py MiB",
        "e2e ratio",
        "Eval diff"
    );
    for (states, npz) in files {
        let size = std::fs::metadata(npz)?.len() as f64 / 1e6;
        let file = super::Command::SolverFile(FileArgs { mdp: npz.clone() });
        let mut command = Command::new(std::env::current_exe()?);
        command.args(super::Cli::flags(file));
        let output = command.output().context("solving a model file")?;
        anyhow::ensure!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        let ours = numbers(&String::from_utf8_lossy(&output.stdout), 4, "solver-file")?;
        let theirs = match python {
            Some(python) if *states <= limit => Some(scipy(python, npz)?),
            _ => None,
        };
        // Above --baseline-limit scipy is not run: its columns show "-".
        let baseline = match &theirs {
            Some(theirs) => format!(
                "{:>8.3} {:>8.3} {:>8.0} {:>8.1}x {:>9.1e}",
                theirs[0],
                theirs[1],
                theirs[2],
                (theirs[0] + theirs[1]) / (ours[0] + ours[1]),
                (ours[3] - theirs[4]).abs()
            ),
            None => format!("{:>8} {:>8} {:>8} {:>9} {:>9}", "-", "-", "-", "-", "-"),
        };
        println!(
            "{states:>9} {size:>7.1} {:>8.3} {:>8.3} {:>8.0} {baseline}",
            ours[0], ours[1], ours[2],
        );
    }
    Ok(())
}

/// The whitespace-separated numbers of a child's one-line answer, at least `count` of them.
fn numbers(line: &str, count: usize, child: &str) -> Result<Vec<f64>> {
    let numbers = line
        .split_whitespace()
        .map(str::parse)
        .collect::<Result<Vec<f64>, _>>()
        .with_context(|| format!("{child} answered {line:?}"))?;
    anyhow::ensure!(
        numbers.len() >= count,
        "{child} answered {line:?}: {count} numbers were expected"
    );
    Ok(numbers)
}

/// The Python to run the scipy baseline with, if it has scipy; else says why it is skipped.
fn scipy_python(given: Option<&Path>) -> Option<PathBuf> {
    let venv = super::bin_dir().join("py-venv/bin/python");
    let python = given.map(Path::to_path_buf).unwrap_or_else(|| {
        if venv.exists() {
            venv
        } else {
            "python3".into()
        }
    });
    let has_scipy = Command::new(&python)
        .args(["-c", "import scipy.sparse"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_scipy {
        println!(
            "(scipy baseline skipped: {} cannot import scipy.sparse; `pip install scipy` into it, or --python)",
            python.display()
        );
    }
    has_scipy.then_some(python)
}

/// scipy's load s, solve s, peak MiB, evaluations and Eval on `npz`.
fn scipy(python: &Path, npz: &Path) -> Result<Vec<f64>> {
    let weights: Vec<String> = WEIGHTS.iter().map(|w| w.to_string()).collect();
    let output = Command::new(python)
        .args(["-c", SCIPY_SCRIPT])
        .arg(npz)
        .arg(weights.join(","))
        .output()
        .context("running the scipy baseline")?;
    anyhow::ensure!(
        output.status.success(),
        "scipy baseline: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    numbers(
        &String::from_utf8_lossy(&output.stdout),
        5,
        "the scipy baseline",
    )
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
    let w = Weights::new(WEIGHTS.to_vec())?;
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
    let peak = super::peak_memory_mib();
    let (vi, ratio) = if args.baseline {
        let started = Instant::now();
        value_iteration(&mdp, w.as_slice(), 1e-8);
        let vi_s = started.elapsed().as_secs_f64();
        (format!("{vi_s:.3}"), format!("{:.1}x", vi_s / solve_s))
    } else {
        ("-".into(), "-".into())
    };
    println!(
        "{:>9} {:>10.3} {:>10.3} {:>10.3} {:>10} {:>10.0} {:>10} {:>9} {:>16.12}",
        mdp.n_states(),
        solve_s,
        warm_s,
        same_s,
        cold.stats.policy_evaluations,
        peak,
        vi,
        ratio,
        cold.eval
    );
    if let Some(path) = &args.write_npz {
        mdp.to_npz(path)?;
    }
    Ok(())
}

/// Loads a model file and solves it cold; prints load s, solve s, peak MiB and Eval.
pub fn file(args: &FileArgs) -> Result<()> {
    let started = Instant::now();
    let mdp = Mdp::from_file(&args.mdp)?;
    let load_s = started.elapsed().as_secs_f64();
    let started = Instant::now();
    let solution = ExactSolver::new(&mdp).solve(&Weights::new(WEIGHTS.to_vec())?)?;
    let solve_s = started.elapsed().as_secs_f64();
    println!(
        "{load_s:.3} {solve_s:.3} {:.0} {:.12}",
        super::peak_memory_mib(),
        solution.eval
    );
    Ok(())
}
