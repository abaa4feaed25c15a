//! The linear systems of policy evaluation, (I - gamma T_pi) x = b and its transpose, as compact
//! sparse rows, and preconditioned BiCGSTAB to solve them.
//!
//! A large system is memory-bound, so the solver streams as few bytes as it can: each row is
//! divided by its diagonal once, when the matrix is built (the iterations read the diagonal
//! only to measure the residual of the rows as given); every pass over the vectors takes the
//! inner products it can; and the vector updates BiCGSTAB needs before a product with the
//! matrix are made inside that product's first pass. The matrix and the work vectors live in a
//! [`Workspace`] that one solver reuses, so a large model's solves do not each fault in fresh
//! pages. Models of [`PARALLEL_STATES`] or more split every pass over two threads in fixed
//! halves, the low half's sums added first: the result does not depend on scheduling.
//!
//! The preconditioner is block symmetric Gauss-Seidel. With A the matrix scaled to a unit
//! diagonal, A = I - L - U - E, where L and U hold the entries left and right of the diagonal
//! whose column lies in the row's own half (see [`split_point`]) and E the others, and
//! M = (I - L)(I - U). BiCGSTAB solves A M^-1 y = b and carries x = M^-1 y along, so the
//! residual it tracks is that of A x = b itself. One preconditioned product is a forward sweep
//! w = (I - L)^-1 p, a backward sweep z = (I - U)^-1 w, and y = A z = w - (L + E) z (since
//! (I - U) z = w), so it reads L twice and U and E once, not the whole matrix three times.

use crate::error::Error;
use crate::mdp::Mdp;
use irle_common::dot;

/// Models at least this large split each pass over two threads.
pub const PARALLEL_STATES: usize = 100_000;

/// I - gamma T_pi (or its transpose), each row divided by its diagonal and kept as the three
/// parts of the preconditioner's splitting; built once per linear solve.
#[derive(Default)]
pub struct PolicyMatrix {
    /// L: the entries left of the diagonal whose column is in the row's own half, as
    /// gamma p / D[s] (A holds their negatives).
    lower: Rows,
    /// U: the entries right of the diagonal whose column is in the row's own half.
    upper: Rows,
    /// E: the entries whose column is in the other half.
    across: Rows,
    /// D[s] = 1 - gamma T_pi[s][s], by which row `s` was divided.
    diagonal: Vec<f64>,
}

/// Compact sparse rows: row `s` spans `start[s]..start[s + 1]` of `column` and `coefficient`.
#[derive(Default)]
struct Rows {
    start: Vec<u32>,
    column: Vec<u32>,
    coefficient: Vec<f64>,
}

impl Rows {
    /// Empties the rows, keeping their memory, for `n` rows of about `entries` entries.
    fn clear(&mut self, n: usize, entries: usize) {
        self.start.clear();
        self.start.reserve(n + 1);
        self.start.push(0);
        self.column.clear();
        self.column.reserve(entries);
        self.coefficient.clear();
        self.coefficient.reserve(entries);
    }

    /// sum(coefficient * x[column - first]) over row `s`.
    #[inline(always)]
    fn row_sum(&self, s: usize, x: &[f64], first: usize) -> f64 {
        let span = self.start[s] as usize..self.start[s + 1] as usize;
        self.column[span.clone()]
            .iter()
            .zip(&self.coefficient[span])
            .map(|(c, a)| a * x[*c as usize - first])
            .sum()
    }
}

impl PolicyMatrix {
    /// Makes this the rows of I - gamma T_pi, reusing its memory.
    fn fill(&mut self, mdp: &Mdp, policy: &[u32]) -> Result<(), Error> {
        let entries = policy
            .iter()
            .enumerate()
            .map(|(s, a)| mdp.successors(s, *a as usize).0.len())
            .sum();
        let mut builder = Builder::new(self, policy.len(), entries)?;
        for (s, action) in policy.iter().enumerate() {
            let (next, p) = mdp.successors(s, *action as usize);
            builder.row(s, next, p, mdp.gamma());
        }
        Ok(())
    }

    /// Makes this the rows of (I - gamma T_pi)^T, reusing its memory.
    fn fill_transposed(&mut self, mdp: &Mdp, policy: &[u32]) -> Result<(), Error> {
        let n = policy.len();
        let successors = |s: usize| mdp.successors(s, policy[s] as usize);
        let mut start = vec![0usize; n + 1];
        for s in 0..n {
            for c in successors(s).0 {
                start[*c as usize + 1] += 1;
            }
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut column = vec![0u32; start[n]];
        let mut probability = vec![0.0; start[n]];
        for s in 0..n {
            let (next, p) = successors(s);
            for (target, p) in next.iter().zip(p) {
                let at = &mut fill[*target as usize];
                column[*at] = s as u32;
                probability[*at] = *p;
                *at += 1;
            }
        }
        let mut builder = Builder::new(self, n, start[n])?;
        for s in 0..n {
            let span = start[s]..start[s + 1];
            builder.row(s, &column[span.clone()], &probability[span], mdp.gamma());
        }
        Ok(())
    }

    /// y = A x over the rows `first..first + y.len()` (A with its unit diagonal).
    fn rows(&self, first: usize, x: &[f64], y: &mut [f64]) -> [f64; 2] {
        for (offset, value) in y.iter_mut().enumerate() {
            let s = first + offset;
            *value = x[s]
                - self.lower.row_sum(s, x, 0)
                - self.upper.row_sum(s, x, 0)
                - self.across.row_sum(s, x, 0);
        }
        [0.0; 2]
    }

    /// y = A x (A with its unit diagonal).
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        let half = split_point(y.len());
        let (low, high) = y.split_at_mut(half);
        in_halves(
            half < x.len(),
            add,
            || self.rows(0, x, low),
            || self.rows(half, x, high),
        );
    }

    /// Over the rows `first..first + x.len()`: x[s] = next(s, x[s]), then the forward sweep
    /// w = (I - L)^-1 x and the backward sweep z = (I - U)^-1 w, which read only their own half.
    fn sweep(
        &self,
        first: usize,
        (x, w, z): (&mut [f64], &mut [f64], &mut [f64]),
        next: &(impl Fn(usize, f64) -> f64 + Sync),
    ) -> [f64; 2] {
        for i in 0..x.len() {
            let s = first + i;
            x[i] = next(s, x[i]);
            w[i] = x[i] + self.lower.row_sum(s, w, first);
        }
        for i in (0..x.len()).rev() {
            z[i] = w[i] + self.upper.row_sum(first + i, z, first);
        }
        [0.0; 2]
    }

    /// x = next(x) row by row, then w = (I - L)^-1 x and z = M^-1 x = (I - U)^-1 w.
    fn precondition(
        &self,
        (x, w, z): (&mut [f64], &mut [f64], &mut [f64]),
        next: impl Fn(usize, f64) -> f64 + Sync,
    ) {
        let n = x.len();
        let half = split_point(n);
        let (x_low, x_high) = x.split_at_mut(half);
        let (w_low, w_high) = w.split_at_mut(half);
        let (z_low, z_high) = z.split_at_mut(half);
        in_halves(
            half < n,
            add,
            || self.sweep(0, (x_low, w_low, z_low), &next),
            || self.sweep(half, (x_high, w_high, z_high), &next),
        );
    }

    /// y = w - (L + E) z over the rows `first..first + y.len()`, and the sums there of y * y
    /// and of y * against.
    fn remainder(
        &self,
        first: usize,
        (w, z, against): (&[f64], &[f64], &[f64]),
        y: &mut [f64],
    ) -> [f64; 2] {
        let mut sums = [0.0; 2];
        for (offset, value) in y.iter_mut().enumerate() {
            let s = first + offset;
            *value = w[s] - self.lower.row_sum(s, z, 0) - self.across.row_sum(s, z, 0);
            sums[0] += *value * *value;
            sums[1] += *value * against[s];
        }
        sums
    }

    /// y = w - (L + E) z, which is A M^-1 x when w and z are [`Self::precondition`]'s;
    /// returns y . y and y . against.
    fn product(&self, (w, z): (&[f64], &[f64]), y: &mut [f64], against: &[f64]) -> [f64; 2] {
        let half = split_point(w.len());
        let (low, high) = y.split_at_mut(half);
        in_halves(
            half < w.len(),
            add,
            || self.remainder(0, (w, z, against), low),
            || self.remainder(half, (w, z, against), high),
        )
    }

    /// Solves A x = b by BiCGSTAB from `guess` (b itself if it is not of b's length), to a
    /// residual of `tolerance` relative to |b|; with the relative residual reached.
    fn bicgstab(
        &self,
        vectors: &mut Krylov,
        b: &[f64],
        guess: &[f64],
        tolerance: f64,
    ) -> Result<(Vec<f64>, f64), Error> {
        let n = b.len();
        let b_norm = dot(b, b).sqrt().max(f64::MIN_POSITIVE);
        let target = tolerance * b_norm;
        // A good guess (the previous solve's values) saves most iterations.
        let mut x = if guess.len() == n {
            guess.to_vec()
        } else {
            b.to_vec()
        };
        let mut budget = 10 * n.max(100);
        let mut residual = f64::INFINITY;
        for _ in 0..=RESTARTS {
            let outcome;
            (outcome, residual) = self.iterate(vectors, b, &mut x, target, &mut budget);
            match outcome {
                Outcome::Converged => return Ok((x, residual / b_norm)),
                // The recurrences lost touch with the true residual, or the iterations that
                // were allowed are spent.
                Outcome::BrokeDown => continue,
                Outcome::OutOfIterations => break,
            }
        }
        let relative = residual / b_norm;
        if relative <= tolerance * 1e3 {
            return Ok((x, relative));
        }
        Err(Error::Numerical(format!(
            "BiCGSTAB stalled at relative residual {relative:.3e}"
        )))
    }

    /// BiCGSTAB iterations from x until |A x - b| <= `target`, a breakdown, or `budget` is
    /// spent; with |A x - b| as the recurrences track it.
    fn iterate(
        &self,
        vectors: &mut Krylov,
        b: &[f64],
        x: &mut [f64],
        target: f64,
        budget: &mut usize,
    ) -> (Outcome, f64) {
        let n = b.len();
        vectors.reset(n);
        self.apply(x, &mut vectors.r);
        for ((r, b), d) in vectors.r.iter_mut().zip(b).zip(&self.diagonal) {
            *r = b / d - *r;
        }
        vectors.r_hat.copy_from_slice(&vectors.r);
        // sums[0] is |A x - b|^2 for the rows as given, D r . D r: the scaled residual r may be
        // up to 1 / (1 - gamma) times larger, and is not what the tolerance is about.
        let true_residual: f64 = vectors
            .r
            .iter()
            .zip(&self.diagonal)
            .map(|(r, d)| (d * r) * (d * r))
            .sum();
        let mut sums = [true_residual, dot(&vectors.r, &vectors.r)];
        let (mut rho, mut alpha, mut omega) = (1.0, 1.0, 1.0);
        let mut iteration = 0;
        loop {
            let residual = sums[0].sqrt();
            if residual <= target {
                tracing::debug!("BiCGSTAB: {iteration} iterations to a residual of {residual:.1e}");
                return (Outcome::Converged, residual);
            }
            if *budget == 0 {
                return (Outcome::OutOfIterations, residual);
            }
            *budget -= 1;
            iteration += 1;
            let rho_next = sums[1];
            if rho_next == 0.0 || omega == 0.0 || !rho_next.is_finite() {
                return (Outcome::BrokeDown, residual);
            }
            let beta = (rho_next / rho) * (alpha / omega);
            rho = rho_next;
            let Krylov {
                r,
                r_hat,
                p,
                v,
                s,
                t,
                p_hat,
                s_hat,
                w,
            } = &mut *vectors;
            // p = r + beta (p - omega v), and v = A M^-1 p.
            self.precondition((p, w, p_hat), |i, p| r[i] + beta * (p - omega * v[i]));
            let [_, v_r_hat] = self.product((w, p_hat), v, r_hat);
            alpha = rho / v_r_hat;
            if !alpha.is_finite() {
                return (Outcome::BrokeDown, residual);
            }
            // s = r - alpha v, and t = A M^-1 s.
            self.precondition((s, w, s_hat), |i, _| r[i] - alpha * v[i]);
            let [tt, ts] = self.product((w, s_hat), t, s);
            omega = if tt > 0.0 { ts / tt } else { 0.0 };
            sums = vectors.step(x, &self.diagonal, alpha, omega);
        }
    }
}

/// How a run of BiCGSTAB iterations ended.
enum Outcome {
    Converged,
    BrokeDown,
    OutOfIterations,
}

/// Fresh starts from the true residual after a breakdown, before a solve gives up.
const RESTARTS: usize = 8;

/// Sorts rows, as they come, into a [`PolicyMatrix`]'s parts.
struct Builder<'a> {
    n: usize,
    half: usize,
    matrix: &'a mut PolicyMatrix,
}

impl<'a> Builder<'a> {
    /// Empties `matrix` for `n` rows of `entries` entries in all, to be added.
    fn new(matrix: &'a mut PolicyMatrix, n: usize, entries: usize) -> Result<Self, Error> {
        if u32::try_from(entries).is_err() {
            return Err(Error::Numerical(format!(
                "{entries} transitions under one policy: the sparse solver holds at most {}",
                u32::MAX
            )));
        }
        // About half of a row's entries are left of its diagonal, few are in the other half.
        matrix.lower.clear(n, entries / 2 + n / 8);
        matrix.upper.clear(n, entries / 2 + n / 8);
        matrix.across.clear(n, n / 64);
        matrix.diagonal.clear();
        matrix.diagonal.reserve(n);
        Ok(Self {
            n,
            half: split_point(n),
            matrix,
        })
    }

    /// Adds row `s` (the next one) of I - gamma T: T[s][column[i]] = probability[i].
    fn row(&mut self, s: usize, column: &[u32], probability: &[f64], gamma: f64) {
        let own: f64 = column
            .iter()
            .zip(probability)
            .filter(|(c, _)| **c as usize == s)
            .map(|(_, p)| gamma * p)
            .sum();
        let diagonal = 1.0 - own;
        let block = if s < self.half {
            0..self.half
        } else {
            self.half..self.n
        };
        let PolicyMatrix {
            lower,
            upper,
            across,
            ..
        } = &mut *self.matrix;
        for (c, p) in column.iter().zip(probability) {
            let index = *c as usize;
            let part = if !block.contains(&index) {
                &mut *across
            } else if index < s {
                &mut *lower
            } else if index > s {
                &mut *upper
            } else {
                continue;
            };
            part.column.push(*c);
            part.coefficient.push(gamma * p / diagonal);
        }
        for part in [lower, upper, across] {
            // At most the `entries` that `new` checked fit in a u32.
            part.start.push(part.column.len() as u32);
        }
        self.matrix.diagonal.push(diagonal);
    }
}

/// Memory kept from one linear solve to the next: a large model's solves would otherwise each
/// fault in some hundred megabytes of fresh pages.
#[derive(Default)]
pub struct Workspace {
    matrix: PolicyMatrix,
    vectors: Krylov,
}

impl std::fmt::Debug for Workspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Workspace")
            .field("rows", &self.matrix.diagonal.len())
            .finish_non_exhaustive()
    }
}

impl Workspace {
    /// Solves the policy's `system` A x = b by preconditioned BiCGSTAB from `guess` (b if it
    /// is not of b's length) to a residual of `tolerance` relative to |b|; with the residual
    /// reached.
    pub fn solve(
        &mut self,
        system: System,
        (mdp, policy): (&Mdp, &[u32]),
        b: &[f64],
        guess: &[f64],
        tolerance: f64,
    ) -> Result<(Vec<f64>, f64), Error> {
        match system {
            System::Forward => self.matrix.fill(mdp, policy)?,
            System::Transposed => self.matrix.fill_transposed(mdp, policy)?,
        }
        self.matrix.bicgstab(&mut self.vectors, b, guess, tolerance)
    }
}

/// Which of a policy's two linear systems to solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum System {
    /// (I - gamma T_pi) x = b, as for the policy's values.
    Forward,
    /// (I - gamma T_pi)^T x = b, as for its discounted occupancy.
    Transposed,
}

/// BiCGSTAB's work vectors besides x.
#[derive(Default)]
struct Krylov {
    r: Vec<f64>,
    r_hat: Vec<f64>,
    p: Vec<f64>,
    v: Vec<f64>,
    s: Vec<f64>,
    t: Vec<f64>,
    /// M^-1 p and M^-1 s, the directions x moves along.
    p_hat: Vec<f64>,
    s_hat: Vec<f64>,
    /// (I - L)^-1 p or (I - L)^-1 s, halfway through a preconditioned product.
    w: Vec<f64>,
}

impl Krylov {
    /// Sizes the vectors for `n` unknowns; p and v start at zero (the others are written
    /// before they are read).
    fn reset(&mut self, n: usize) {
        for vector in [&mut self.p, &mut self.v] {
            vector.clear();
            vector.resize(n, 0.0);
        }
        for vector in [
            &mut self.r,
            &mut self.r_hat,
            &mut self.s,
            &mut self.t,
            &mut self.p_hat,
            &mut self.s_hat,
            &mut self.w,
        ] {
            vector.resize(n, 0.0);
        }
    }

    /// x += alpha p_hat + omega s_hat, r = s - omega t; returns D r . D r and r_hat . r.
    fn step(&mut self, x: &mut [f64], diagonal: &[f64], alpha: f64, omega: f64) -> [f64; 2] {
        let Self {
            r,
            r_hat,
            p_hat,
            s,
            t,
            s_hat,
            ..
        } = self;
        let half = split_point(r.len());
        let (x_low, x_high) = x.split_at_mut(half);
        let (r_low, r_high) = r.split_at_mut(half);
        let kernel = |first: usize, x: &mut [f64], r: &mut [f64]| {
            let mut sums = [0.0; 2];
            for (i, (x, r)) in x.iter_mut().zip(r.iter_mut()).enumerate() {
                let j = first + i;
                *x += alpha * p_hat[j] + omega * s_hat[j];
                *r = s[j] - omega * t[j];
                sums[0] += (diagonal[j] * *r) * (diagonal[j] * *r);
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

    /// |A x - b| / |b| for A = I - gamma T_pi (or its transpose), computed in one thread from
    /// the model itself, not from the solver's scaled and split rows.
    fn relative_residual(mdp: &Mdp, policy: &[u32], x: &[f64], b: &[f64], transposed: bool) -> f64 {
        let mut product = x.to_vec();
        for (s, action) in policy.iter().enumerate() {
            let (next, p) = mdp.successors(s, *action as usize);
            for (t, p) in next.iter().zip(p) {
                let (row, column) = if transposed {
                    (*t as usize, s)
                } else {
                    (s, *t as usize)
                };
                product[row] -= mdp.gamma() * p * x[column];
            }
        }
        let squared: f64 = product.iter().zip(b).map(|(y, b)| (y - b) * (y - b)).sum();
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
        let mut workspace = Workspace::default();
        let (x, reached) = workspace
            .solve(System::Forward, (&mdp, &policy), &b, &[], 1e-12)
            .unwrap();
        let residual = relative_residual(&mdp, &policy, &x, &b, false);
        assert!(
            residual < 1e-12 && residual <= reached * 1.01,
            "{residual} {reached}"
        );
        // The transposed system, as the occupancy solve uses it, in the same memory.
        let (d, _) = workspace
            .solve(
                System::Transposed,
                (&mdp, &policy),
                mdp.initial(),
                &[],
                1e-12,
            )
            .unwrap();
        assert!(relative_residual(&mdp, &policy, &d, mdp.initial(), true) < 1e-12);
        let total: f64 = d.iter().sum();
        assert!((total - 1.0 / (1.0 - mdp.gamma())).abs() < 1e-6, "{total}");
        // Reused memory and a fresh workspace give the same bits.
        let again = workspace
            .solve(System::Forward, (&mdp, &policy), &b, &[], 1e-12)
            .unwrap()
            .0;
        assert_eq!(x, again);
        let fresh = Workspace::default()
            .solve(System::Forward, (&mdp, &policy), &b, &[], 1e-12)
            .unwrap()
            .0;
        assert_eq!(x, fresh);
    }
}
