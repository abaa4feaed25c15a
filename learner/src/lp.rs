//! Linear programs over the constraints G, solved with Clarabel. This is the only module that
//! names clarabel.
//!
//! Two programs are offered. The **margin LP** asks whether the answers admit weights that meet
//! every strict constraint strictly (the paper's c > 0, not only its closure):
//!
//! ```text
//!   maximise   t
//!   subject to a_i . u - b_i >= t   for strict inequalities (answers 1 and -1),
//!              a_i . u - b_i >= 0   for closed inequalities (u_i >= 0),
//!              a_i . u  = b_i       for equalities (c0: sum(u) = 1, and answers 0),
//!              t <= 1.
//! ```
//!
//! t* > 0 means the strict system is feasible; t* <= 0 means the evaluator's answers contradict
//! every linear evaluator. With the margin on every inequality instead, the same LP gives the
//! **Chebyshev centre** of W (normals have unit length), which the active strategy aims at. The **range LP** gives min and max of c . u over the closure of G,
//! which tells whether a new constraint is implied without looking at vertices.
//!
//! Clarabel's standard form is `A x + s = b, s in K`; a row a . u >= b enters as
//! `-a . u + s = -b` with s in the non-negative cone, an equality with s in the zero cone.

use crate::constraint::{Constraint, Relation};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// The outcome of an LP: an optimum, infeasibility, or no reliable answer.
#[derive(Debug, Clone, PartialEq)]
pub enum LpOutcome {
    /// Solved: the optimal value and a point attaining it.
    Optimal {
        /// The optimal objective value.
        value: f64,
        /// An optimal point (u, and t for the margin LP).
        point: Vec<f64>,
    },
    /// The constraints have no feasible point.
    Infeasible,
    /// The solver stopped without a reliable answer, for the stated reason.
    Inconclusive(String),
}

/// Sorts constraints into Clarabel's rows: equalities (zero cone) first, then inequalities.
struct Rows {
    /// Dense rows of A, one per constraint row, over `n_columns` variables.
    matrix: Vec<Vec<f64>>,
    rhs: Vec<f64>,
    n_zero: usize,
}

/// Which inequalities a margin variable t enters (a . u - b >= t).
#[derive(Clone, Copy, PartialEq)]
enum Margin {
    /// Only the strict ones (the margin LP).
    Strict,
    /// Every inequality (the Chebyshev centre, as normals have unit length).
    All,
}

fn rows(
    constraints: &[Constraint],
    n_columns: usize,
    margin_column: Option<(usize, Margin)>,
) -> Rows {
    let mut equalities = Vec::new();
    let mut inequalities = Vec::new();
    for c in constraints {
        let mut row: Vec<f64> = c.normal.iter().map(|a| -a).collect();
        row.resize(n_columns, 0.0);
        match c.relation {
            Relation::Equal => equalities.push((row, -c.offset)),
            Relation::AtLeast { strict } => {
                if let Some((t, margin)) = margin_column
                    && (strict || margin == Margin::All)
                {
                    row[t] = 1.0;
                }
                inequalities.push((row, -c.offset));
            }
        }
    }
    let n_zero = equalities.len();
    let (matrix, rhs) = equalities.into_iter().chain(inequalities).unzip();
    Rows {
        matrix,
        rhs,
        n_zero,
    }
}

fn csc(dense: &[Vec<f64>], n_columns: usize) -> CscMatrix<f64> {
    let mut colptr = vec![0];
    let (mut rowval, mut nzval) = (Vec::new(), Vec::new());
    for column in 0..n_columns {
        for (r, row) in dense.iter().enumerate() {
            if row[column] != 0.0 {
                rowval.push(r);
                nzval.push(row[column]);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(dense.len(), n_columns, colptr, rowval, nzval)
}

fn solve(objective: &[f64], mut rows: Rows) -> LpOutcome {
    let n = objective.len();
    if rows.matrix.len() == rows.n_zero {
        // Clarabel needs every cone non-empty: add the trivially true row 0 <= 1.
        rows.matrix.push(vec![0.0; n]);
        rows.rhs.push(1.0);
    }
    let n_rows = rows.matrix.len();
    let a = csc(&rows.matrix, n);
    let p = CscMatrix::zeros((n, n));
    let mut cones = Vec::new();
    if rows.n_zero > 0 {
        cones.push(SupportedConeT::ZeroConeT(rows.n_zero));
    }
    cones.push(SupportedConeT::NonnegativeConeT(n_rows - rows.n_zero));
    let settings = match DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .build()
    {
        Ok(settings) => settings,
        Err(e) => return LpOutcome::Inconclusive(format!("invalid solver settings: {e}")),
    };
    let mut solver = match DefaultSolver::new(&p, objective, &a, &rows.rhs, &cones, settings) {
        Ok(solver) => solver,
        Err(e) => return LpOutcome::Inconclusive(format!("solver set-up failed: {e}")),
    };
    solver.solve();
    let solution = &solver.solution;
    match solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => LpOutcome::Optimal {
            value: solution.obj_val,
            point: solution.x.clone(),
        },
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            LpOutcome::Infeasible
        }
        other => LpOutcome::Inconclusive(format!("clarabel stopped with status {other:?}")),
    }
}

/// The margin LP: the largest t such that every strict constraint holds with slack t (t <= 1).
pub fn strict_margin(dimension: usize, constraints: &[Constraint]) -> LpOutcome {
    margin_lp(dimension, constraints, Margin::Strict)
}

/// The Chebyshev centre of the closure of the constraints: the point deepest inside every
/// inequality (within the equalities' subspace); `value` is the depth, `point[..dimension]` the centre.
pub fn chebyshev_center(dimension: usize, constraints: &[Constraint]) -> LpOutcome {
    margin_lp(dimension, constraints, Margin::All)
}

fn margin_lp(dimension: usize, constraints: &[Constraint], margin: Margin) -> LpOutcome {
    let n = dimension + 1;
    let mut rows = rows(constraints, n, Some((dimension, margin)));
    let mut cap = vec![0.0; n];
    cap[dimension] = 1.0;
    rows.matrix.push(cap);
    rows.rhs.push(1.0);
    let mut objective = vec![0.0; n];
    objective[dimension] = -1.0;
    match solve(&objective, rows) {
        LpOutcome::Optimal { value, point } => LpOutcome::Optimal {
            value: -value,
            point,
        },
        other => other,
    }
}

/// The tolerant LP: weights meeting every `hard` constraint that violate the `soft` ones
/// (answers) as little as possible in total,
///
/// ```text
///   minimise   sum_i s_i
///   subject to a_i . u - b_i + s_i >= margin,  s_i >= 0   for each soft a_i . u >= b_i
///              (an equality enters as two such inequalities, with one s_i)
///              the hard constraints.
/// ```
///
/// The point holds u, then one s_i per soft constraint.
pub fn least_violation(
    dimension: usize,
    hard: &[Constraint],
    soft: &[Constraint],
    margin: f64,
) -> LpOutcome {
    let n = dimension + soft.len();
    let mut all = rows(hard, n, None);
    for (i, c) in soft.iter().enumerate() {
        let mut row: Vec<f64> = c.normal.iter().map(|a| -a).collect();
        row.resize(n, 0.0);
        row[dimension + i] = -1.0;
        all.matrix.push(row.clone());
        all.rhs.push(-c.offset - margin);
        if c.is_equality() {
            // a . u <= b + s as well.
            let mut upper: Vec<f64> = c.normal.clone();
            upper.resize(n, 0.0);
            upper[dimension + i] = -1.0;
            all.matrix.push(upper);
            all.rhs.push(c.offset);
        }
        let mut nonnegative = vec![0.0; n];
        nonnegative[dimension + i] = -1.0;
        all.matrix.push(nonnegative);
        all.rhs.push(0.0);
    }
    let mut objective = vec![0.0; n];
    objective[dimension..].iter_mut().for_each(|o| *o = 1.0);
    solve(&objective, all)
}

/// min and max of `direction . u` over the closure of the constraints.
pub fn range(direction: &[f64], constraints: &[Constraint]) -> (LpOutcome, LpOutcome) {
    let n = direction.len();
    let low = solve(direction, rows(constraints, n, None));
    let negated: Vec<f64> = direction.iter().map(|d| -d).collect();
    let high = match solve(&negated, rows(constraints, n, None)) {
        LpOutcome::Optimal { value, point } => LpOutcome::Optimal {
            value: -value,
            point,
        },
        other => other,
    };
    (low, high)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_margin(constraints: &[Constraint], expected: Option<f64>) {
        match (strict_margin(2, constraints), expected) {
            (LpOutcome::Optimal { value, .. }, Some(margin)) => {
                assert!((value - margin).abs() < 1e-6, "{value} vs {margin}")
            }
            (LpOutcome::Optimal { value, .. }, None) => assert!(
                value <= 1e-7,
                "expected no strict solution, got margin {value}"
            ),
            (outcome, expected) => panic!("{outcome:?} vs {expected:?}"),
        }
    }

    #[test]
    fn margin_detects_contradicting_strict_answers() {
        let mut constraints = Constraint::simplex(2);
        constraints.extend(Constraint::greater(vec![1.0, -1.0], 0.0));
        // u0 - u1 > 0 on the segment: the best margin is at u = (1, 0), slack 1/sqrt(2).
        check_margin(&constraints, Some(std::f64::consts::FRAC_1_SQRT_2));
        constraints.extend(Constraint::greater(vec![-1.0, 1.0], 0.0));
        check_margin(&constraints, None);
    }

    #[test]
    fn range_of_a_direction_over_the_simplex() {
        let (low, high) = range(&[1.0, 3.0], &Constraint::simplex(2));
        assert!(matches!(low, LpOutcome::Optimal { value, .. } if (value - 1.0).abs() < 1e-7));
        assert!(matches!(high, LpOutcome::Optimal { value, .. } if (value - 3.0).abs() < 1e-7));
        let mut empty = Constraint::simplex(2);
        empty.extend(Constraint::at_least(vec![1.0, 1.0], 2.0));
        assert_eq!(range(&[1.0, 0.0], &empty).0, LpOutcome::Infeasible);
    }
}
