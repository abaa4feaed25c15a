//! The LIS-solver: incremental vertex enumeration for k = 3..8 and 10..200 constraints, against
//! brute force (every k-subset of constraints, solved and filtered) where that is feasible.

use anyhow::Result;
use irle_common::SplitMix64;
use irle_learner::constraint::Constraint;
use irle_learner::polytope::{Cut, Polytope};
use nalgebra_free::brute_force_count;
use std::time::Instant;

/// Flags of `irle-bench lis`.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct LisArgs {
    /// Brute force only while C(m + k + 1, k) is at most this.
    #[arg(long, default_value_t = 2_000_000)]
    pub brute_force_limit: u64,
    /// Feature counts.
    #[arg(long, value_delimiter = ',', default_values_t = [3usize, 4, 5, 6, 7, 8], value_parser = super::at_most::<{ irle_common::wire::MAX_FEATURES }>)]
    pub ks: Vec<usize>,
    /// Constraint counts.
    #[arg(long, value_delimiter = ',', default_values_t = [10usize, 50, 100, 200], value_parser = super::positive::<usize>)]
    pub sizes: Vec<usize>,
}

/// Random constraints through points near the simplex's centre, like a learner's answers.
fn constraints(seed: u64, k: usize, m: usize) -> Vec<Constraint> {
    let mut rng = SplitMix64::new(seed);
    let centre: Vec<f64> = vec![1.0 / k as f64; k];
    (0..m)
        .filter_map(|_| {
            let normal: Vec<f64> = (0..k).map(|_| 2.0 * rng.next_f64() - 1.0).collect();
            let offset = irle_common::dot(&normal, &centre) - 0.05 * rng.next_f64();
            Constraint::greater(normal, offset)
        })
        .collect()
}

fn binomial(n: u64, k: u64) -> u64 {
    (0..k).fold(1u64, |acc, i| acc.saturating_mul(n - i) / (i + 1))
}

pub fn run(args: &LisArgs) -> Result<()> {
    let list = |values: &[usize]| {
        let words: Vec<String> = values.iter().map(usize::to_string).collect();
        words.join(",")
    };
    println!(
        "command: cargo run --release -p irle-tests --bin irle-bench -- lis --ks {} --sizes {} --brute-force-limit {}",
        list(&args.ks),
        list(&args.sizes),
        args.brute_force_limit
    );
    println!(
        "{:>2} {:>4} {:>9} {:>12} {:>14} {:>14} {:>9}",
        "k", "m", "vertices", "cut ms", "per cut us", "brute ms", "ratio"
    );
    for &k in &args.ks {
        for &m in &args.sizes {
            let all = constraints(k as u64 * 1000 + m as u64, k, m);
            let started = Instant::now();
            let mut polytope = Polytope::simplex(k);
            for c in &all {
                if polytope.cut(c.clone())? == Cut::Emptied {
                    anyhow::bail!("the random constraints of k = {k}, m = {m} leave no point");
                }
            }
            let cut_ms = started.elapsed().as_secs_f64() * 1000.0;
            let mut every = Constraint::simplex(k);
            every.extend(all);
            let subsets = binomial(every.len() as u64, k as u64);
            let (brute, ratio) = if subsets <= args.brute_force_limit {
                let started = Instant::now();
                let count = brute_force_count(k, &every);
                let ms = started.elapsed().as_secs_f64() * 1000.0;
                assert_eq!(
                    count,
                    polytope.vertices().len(),
                    "brute force disagrees at k={k} m={m}"
                );
                (format!("{ms:.1}"), format!("{:.1}x", ms / cut_ms.max(1e-6)))
            } else {
                ("-".into(), "-".into())
            };
            println!(
                "{k:>2} {m:>4} {:>9} {cut_ms:>12.2} {:>14.1} {brute:>14} {ratio:>9}",
                polytope.vertices().len(),
                cut_ms * 1000.0 / m as f64
            );
        }
    }
    Ok(())
}

/// The brute-force baseline, kept apart so the benchmark reads as the comparison.
mod nalgebra_free {
    use irle_learner::constraint::Constraint;

    /// Counts vertices by solving every k-subset of constraints (Gaussian elimination).
    pub fn brute_force_count(k: usize, constraints: &[Constraint]) -> usize {
        let n = constraints.len();
        let mut subset: Vec<usize> = (0..k).collect();
        let mut found: Vec<Vec<f64>> = Vec::new();
        loop {
            if let Some(point) = solve(k, constraints, &subset) {
                let feasible = constraints.iter().all(|c| {
                    if c.is_equality() {
                        c.slack(&point).abs() <= 1e-7
                    } else {
                        c.slack(&point) >= -1e-7
                    }
                });
                if feasible
                    && !found
                        .iter()
                        .any(|f| f.iter().zip(&point).all(|(a, b)| (a - b).abs() <= 1e-7))
                {
                    found.push(point);
                }
            }
            let mut i = k;
            while i > 0 && subset[i - 1] == n - k + i - 1 {
                i -= 1;
            }
            if i == 0 {
                return found.len();
            }
            subset[i - 1] += 1;
            for j in i..k {
                subset[j] = subset[j - 1] + 1;
            }
        }
    }

    fn solve(k: usize, constraints: &[Constraint], rows: &[usize]) -> Option<Vec<f64>> {
        let mut a: Vec<Vec<f64>> = rows
            .iter()
            .map(|r| {
                let mut row = constraints[*r].normal.clone();
                row.push(constraints[*r].offset);
                row
            })
            .collect();
        for col in 0..k {
            let pivot = (col..k).max_by(|x, y| a[*x][col].abs().total_cmp(&a[*y][col].abs()))?;
            if a[pivot][col].abs() < 1e-9 {
                return None;
            }
            a.swap(col, pivot);
            let pivot_row = a[col].clone();
            for (r, row) in a.iter_mut().enumerate() {
                if r != col {
                    let factor = row[col] / pivot_row[col];
                    for (value, pivot_value) in row.iter_mut().zip(&pivot_row).skip(col) {
                        *value -= factor * pivot_value;
                    }
                }
            }
        }
        Some((0..k).map(|i| a[i][k] / a[i][i]).collect())
    }
}
