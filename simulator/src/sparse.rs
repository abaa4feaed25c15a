//! The linear systems of policy evaluation, (I - gamma T_pi) x = b and its transpose, as compact
//! sparse rows, and BiCGSTAB to solve them.
//!
//! A large system is memory-bound: the solver streams its vectors once per pass, and each pass
//! also takes every inner product it can (the product with the matrix takes two), so one
//! iteration is five passes instead of ten. Models of [`PARALLEL_STATES`] or more split every
//! pass over two threads in fixed halves, the low half's sums added first: the result does not
//! depend on scheduling.

use crate::error::Error;
use crate::mdp::Mdp;
use irle_common::dot;

/// Models at least this large split each pass over two threads.
pub const PARALLEL_STATES: usize = 100_000;

/// I - gamma T_pi (or its transpose) as compact rows, built once per linear solve so that the
/// passes stream through contiguous memory.
pub struct PolicyMatrix {
    /// Row `s` spans `start[s]..start[s + 1]`.
    start: Vec<usize>,
    column: Vec<u32>,
    /// gamma * p, so y = x - sum(coefficient * x[column]).
    coefficient: Vec<f64>,
}

impl PolicyMatrix {
    /// The rows of I - gamma T_pi.
    pub fn new(mdp: &Mdp, policy: &[u32]) -> Self {
        let gamma = mdp.gamma();
        let entries: usize = policy
            .iter()
            .enumerate()
            .map(|(s, a)| mdp.successors(s, *a as usize).0.len())
            .sum();
        let mut matrix = Self {
            start: Vec::with_capacity(policy.len() + 1),
            column: Vec::with_capacity(entries),
            coefficient: Vec::with_capacity(entries),
        };
        matrix.start.push(0);
        for (s, action) in policy.iter().enumerate() {
            let (next, p) = mdp.successors(s, *action as usize);
            matrix.column.extend_from_slice(next);
            matrix.coefficient.extend(p.iter().map(|p| gamma * p));
            matrix.start.push(matrix.column.len());
        }
        matrix
    }

    /// The rows of (I - gamma T_pi)^T.
    pub fn transposed(mdp: &Mdp, policy: &[u32]) -> Self {
        let forward = Self::new(mdp, policy);
        let n = policy.len();
        let mut count = vec![0usize; n + 1];
        for c in &forward.column {
            count[*c as usize + 1] += 1;
        }
        for i in 0..n {
            count[i + 1] += count[i];
        }
        let mut fill = count.clone();
        let mut column = vec![0u32; forward.column.len()];
        let mut coefficient = vec![0.0; forward.column.len()];
        for s in 0..n {
            for k in forward.start[s]..forward.start[s + 1] {
                let target = forward.column[k] as usize;
                column[fill[target]] = s as u32;
                coefficient[fill[target]] = forward.coefficient[k];
                fill[target] += 1;
            }
        }
        Self {
            start: count,
            column,
            coefficient,
        }
    }

    /// y = A x over the rows `first..first + y.len()`, and the sums of y * y and y * w there.
    fn rows(&self, first: usize, x: &[f64], y: &mut [f64], w: &[f64]) -> [f64; 2] {
        let mut sums = [0.0; 2];
        for (offset, (value, w)) in y.iter_mut().zip(w).enumerate() {
            let s = first + offset;
            let span = self.start[s]..self.start[s + 1];
            let inflow: f64 = self.column[span.clone()]
                .iter()
                .zip(&self.coefficient[span])
                .map(|(c, a)| a * x[*c as usize])
                .sum();
            *value = x[s] - inflow;
            sums[0] += *value * *value;
            sums[1] += *value * w;
        }
        sums
    }

    /// y = A x, returning y . y and y . w.
    pub fn apply(&self, x: &[f64], y: &mut [f64], w: &[f64]) -> [f64; 2] {
        let half = split_point(y.len());
        let (low, high) = y.split_at_mut(half);
        let (w_low, w_high) = w.split_at(half);
        in_halves(
            half < x.len(),
            add,
            || self.rows(0, x, low, w_low),
            || self.rows(half, x, high, w_high),
        )
    }

    /// Solves A x = b by BiCGSTAB from `guess` (b itself if it is not of b's length), to a
    /// residual of `tolerance` relative to |b|.
    pub fn solve(&self, b: &[f64], guess: &[f64], tolerance: f64) -> Result<Vec<f64>, Error> {
        Ok(self.solve_reporting(b, guess, tolerance)?.0)
    }

    /// As [`Self::solve`], with the relative residual reached.
    pub fn solve_reporting(
        &self,
        b: &[f64],
        guess: &[f64],
        tolerance: f64,
    ) -> Result<(Vec<f64>, f64), Error> {
        let n = b.len();
        let b_norm = dot(b, b).sqrt().max(f64::MIN_POSITIVE);
        // A good guess (the previous solve's values) saves most iterations.
        let mut x = if guess.len() == n {
            guess.to_vec()
        } else {
            b.to_vec()
        };
        let mut r = vec![0.0; n];
        self.apply(&x, &mut r, b);
        for (ri, bi) in r.iter_mut().zip(b) {
            *ri = bi - *ri;
        }
        let r_hat = r.clone();
        let mut vectors = Krylov::new(n);
        let mut sums = [dot(&r, &r), dot(&r_hat, &r)];
        let (mut rho, mut alpha, mut omega) = (1.0, 1.0, 1.0);
        for iteration in 0..10 * n.max(100) {
            if sums[0].sqrt() <= tolerance * b_norm {
                tracing::debug!("BiCGSTAB: {iteration} iterations to {tolerance:e}");
                return Ok((x, sums[0].sqrt() / b_norm));
            }
            let rho_next = sums[1];
            if rho_next == 0.0 || omega == 0.0 || !rho_next.is_finite() {
                break;
            }
            let beta = (rho_next / rho) * (alpha / omega);
            rho = rho_next;
            vectors.direction(&r, beta, omega);
            let [_, v_r_hat] = self.apply(&vectors.p, &mut vectors.v, &r_hat);
            alpha = rho / v_r_hat;
            vectors.halfway(&r, alpha);
            let [tt, ts] = self.apply(&vectors.s, &mut vectors.t, &vectors.s);
            omega = if tt > 0.0 { ts / tt } else { 0.0 };
            sums = vectors.step(&mut x, &mut r, &r_hat, alpha, omega);
        }
        let residual = sums[0].sqrt() / b_norm;
        if residual <= tolerance * 1e3 {
            return Ok((x, residual));
        }
        Err(Error::Numerical(format!(
            "BiCGSTAB stalled at relative residual {residual:.3e}"
        )))
    }
}

/// BiCGSTAB's work vectors besides x and r.
struct Krylov {
    p: Vec<f64>,
    v: Vec<f64>,
    s: Vec<f64>,
    t: Vec<f64>,
}

impl Krylov {
    fn new(n: usize) -> Self {
        Self {
            p: vec![0.0; n],
            v: vec![0.0; n],
            s: vec![0.0; n],
            t: vec![0.0; n],
        }
    }

    /// p = r + beta (p - omega v).
    fn direction(&mut self, r: &[f64], beta: f64, omega: f64) {
        update(&mut self.p, r, &self.v, |p, r, v| {
            r + beta * (p - omega * v)
        });
    }

    /// s = r - alpha v.
    fn halfway(&mut self, r: &[f64], alpha: f64) {
        update(&mut self.s, r, &self.v, |_, r, v| r - alpha * v);
    }

    /// x += alpha p + omega s, r = s - omega t; returns r . r and r_hat . r.
    fn step(
        &self,
        x: &mut [f64],
        r: &mut [f64],
        r_hat: &[f64],
        alpha: f64,
        omega: f64,
    ) -> [f64; 2] {
        let half = split_point(r.len());
        let (x_low, x_high) = x.split_at_mut(half);
        let (r_low, r_high) = r.split_at_mut(half);
        let kernel = |first: usize, x: &mut [f64], r: &mut [f64]| {
            let mut sums = [0.0; 2];
            for (i, (x, r)) in x.iter_mut().zip(r.iter_mut()).enumerate() {
                let j = first + i;
                *x += alpha * self.p[j] + omega * self.s[j];
                *r = self.s[j] - omega * self.t[j];
                sums[0] += *r * *r;
                sums[1] += r_hat[j] * *r;
            }
            sums
        };
        in_halves(
            half < r_hat.len(),
            add,
            || kernel(0, x_low, r_low),
            || kernel(half, x_high, r_high),
        )
    }
}

/// target[i] = f(target[i], r[i], v[i]) for every i, in halves.
fn update(target: &mut [f64], r: &[f64], v: &[f64], f: impl Fn(f64, f64, f64) -> f64 + Sync) {
    let half = split_point(r.len());
    let (low, high) = target.split_at_mut(half);
    let kernel = |target: &mut [f64], r: &[f64], v: &[f64]| {
        for ((t, r), v) in target.iter_mut().zip(r).zip(v) {
            *t = f(*t, *r, *v);
        }
        [0.0; 2]
    };
    in_halves(
        half < r.len(),
        add,
        || kernel(low, &r[..half], &v[..half]),
        || kernel(high, &r[half..], &v[half..]),
    );
}

/// Where a pass over `n` items splits between the two threads: `n` itself (no split) for
/// small models.
pub fn split_point(n: usize) -> usize {
    if n < PARALLEL_STATES { n } else { n / 2 }
}

/// Runs `low` and `high` (on two threads if `parallel`) and combines their results, low
/// first, with `combine`; a thread that failed gives NaN, so the solve fails rather than the
/// process.
pub fn in_halves(
    parallel: bool,
    combine: impl Fn(f64, f64) -> f64,
    low: impl FnOnce() -> [f64; 2] + Send,
    high: impl FnOnce() -> [f64; 2] + Send,
) -> [f64; 2] {
    let (a, b) = if parallel {
        std::thread::scope(|scope| {
            let high = scope.spawn(high);
            let a = low();
            (a, high.join().unwrap_or([f64::NAN; 2]))
        })
    } else {
        (low(), high())
    };
    [combine(a[0], b[0]), combine(a[1], b[1])]
}

/// Sums the halves' results.
fn add(a: f64, b: f64) -> f64 {
    a + b
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gridworld::gridworld;

    /// |A x - b| / |b|, computed row by row in one thread.
    fn relative_residual(mdp: &Mdp, policy: &[u32], x: &[f64], b: &[f64]) -> f64 {
        let gamma = mdp.gamma();
        let squared: f64 = (0..b.len())
            .map(|s| {
                let (next, p) = mdp.successors(s, policy[s] as usize);
                let inflow: f64 = next.iter().zip(p).map(|(t, p)| p * x[*t as usize]).sum();
                let row = x[s] - gamma * inflow - b[s];
                row * row
            })
            .sum();
        squared.sqrt() / dot(b, b).sqrt()
    }

    #[test]
    fn two_thread_solves_are_accurate_and_repeat_bit_for_bit() {
        let mdp = gridworld(317, 2, 0.99, 3).unwrap();
        assert!(
            mdp.n_states() >= PARALLEL_STATES,
            "the two-thread path is taken"
        );
        let policy: Vec<u32> = (0..mdp.n_states()).map(|s| (s % 4) as u32).collect();
        let b: Vec<f64> = (0..mdp.n_states()).map(|s| ((s * 7) % 11) as f64).collect();
        let matrix = PolicyMatrix::new(&mdp, &policy);
        let x = matrix.solve(&b, &[], 1e-12).unwrap();
        assert!(relative_residual(&mdp, &policy, &x, &b) < 1e-11);
        assert_eq!(x, matrix.solve(&b, &[], 1e-12).unwrap());
        // The transposed system, as the occupancy solve uses it.
        let transposed = PolicyMatrix::transposed(&mdp, &policy);
        let d = transposed.solve(mdp.initial(), &[], 1e-12).unwrap();
        let total: f64 = d.iter().sum();
        assert!((total - 1.0 / (1.0 - mdp.gamma())).abs() < 1e-6, "{total}");
    }
}
