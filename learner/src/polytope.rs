//! The LIS-solver: the exact vertex list of the bounded polyhedron P_W of a set of linear
//! constraints, kept up to date one constraint at a time (the double-description method).
//!
//! Cutting by a ≥ constraint keeps the vertices that satisfy it and adds the crossing point of
//! every edge that leaves it; cutting by an equality keeps the vertices on the hyperplane and
//! adds the same crossing points, which also lowers the dimension. Two vertices span an edge
//! when the constraints tight at both have rank dim - 1 (the algebraic adjacency test), which
//! stays exact for degenerate vertices where more than dim constraints meet.
//!
//! Tolerances: normals have unit length; a point is on a hyperplane when its slack is within
//! [`TIGHT_TOLERANCE`]; two vertices closer than [`MERGE_TOLERANCE`] (max norm) are one; a row
//! adds to a rank when its part outside the span of the rows before it is longer than
//! [`RANK_TOLERANCE`]. Strict constraints are entered by closure.

use crate::Error;
use crate::constraint::Constraint;
use irle_common::dot;

/// |a . v - b| at or below this puts v on the hyperplane of a (unit-length) constraint.
pub const TIGHT_TOLERANCE: f64 = 1e-9;
/// Vertices closer than this in every coordinate are merged.
pub const MERGE_TOLERANCE: f64 = 1e-9;
/// A row whose part outside a span is no longer than this adds nothing to its rank.
pub const RANK_TOLERANCE: f64 = 1e-9;
/// Half the side of the box that bounds a polytope while it is built from scratch.
pub const BOUNDING_BOX: f64 = 1e6;

/// A vertex of P_W and the constraints tight at it.
#[derive(Debug, Clone, PartialEq)]
pub struct Vertex {
    /// The coordinates.
    pub point: Vec<f64>,
    /// Indices (into the polytope's constraints) of the constraints tight here, ascending.
    pub tight: Vec<usize>,
}

/// What a cut did to the polytope.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[must_use]
pub enum Cut {
    /// The constraint joined G and the vertices were updated.
    Narrowed,
    /// No point of the polytope satisfies the constraint: nothing changed.
    Emptied,
}

/// A bounded convex polytope in vertex and constraint form.
#[derive(Debug, Clone)]
pub struct Polytope {
    dimension: usize,
    constraints: Vec<Constraint>,
    /// How many leading constraints are the internal bounding box (0 once checked bounded).
    n_bounding: usize,
    vertices: Vec<Vertex>,
}

impl Polytope {
    /// The standard simplex {u : sum(u) = 1, u >= 0}: constraint i is u_i >= 0, constraint k the sum.
    pub fn simplex(dimension: usize) -> Self {
        let constraints = Constraint::simplex(dimension);
        let vertices = (0..dimension)
            .map(|corner| {
                let mut point = vec![0.0; dimension];
                point[corner] = 1.0;
                Vertex {
                    point,
                    tight: Vec::new(),
                }
            })
            .collect();
        let mut polytope = Self {
            dimension,
            constraints,
            n_bounding: 0,
            vertices,
        };
        polytope.retighten();
        polytope.sort_vertices();
        polytope
    }

    /// The LIS-solver from scratch: the vertices of the polytope of `constraints`.
    pub fn from_constraints(dimension: usize, constraints: &[Constraint]) -> Result<Self, Error> {
        let mut polytope = Self::bounding_box(dimension);
        for constraint in constraints {
            if polytope.cut(constraint.clone())? == Cut::Emptied {
                return Err(Error::Infeasible);
            }
        }
        let bounded = polytope
            .vertices
            .iter()
            .all(|v| v.tight.iter().all(|i| *i >= polytope.n_bounding));
        if !bounded {
            return Err(Error::Unbounded);
        }
        // The box is slack everywhere: drop it so indices match the caller's constraints.
        let n_box = polytope.n_bounding;
        polytope.constraints.drain(..n_box);
        polytope.n_bounding = 0;
        for vertex in &mut polytope.vertices {
            vertex.tight.iter_mut().for_each(|i| *i -= n_box);
        }
        Ok(polytope)
    }

    fn bounding_box(dimension: usize) -> Self {
        let mut constraints = Vec::with_capacity(2 * dimension);
        for i in 0..dimension {
            for sign in [1.0, -1.0] {
                let mut normal = vec![0.0; dimension];
                normal[i] = sign;
                constraints.extend(Constraint::at_least(normal, -BOUNDING_BOX));
            }
        }
        let vertices = (0..1usize << dimension)
            .map(|corner| {
                let point = (0..dimension)
                    .map(|i| {
                        if corner >> i & 1 == 1 {
                            -BOUNDING_BOX
                        } else {
                            BOUNDING_BOX
                        }
                    })
                    .collect();
                Vertex {
                    point,
                    tight: Vec::new(),
                }
            })
            .collect();
        let mut polytope = Self {
            dimension,
            n_bounding: 2 * dimension,
            constraints,
            vertices,
        };
        polytope.retighten();
        polytope
    }

    /// The number of weights (the ambient dimension k).
    pub fn dimension(&self) -> usize {
        self.dimension
    }

    /// The vertices, in a deterministic order: survivors of each cut first, then new ones.
    pub fn vertices(&self) -> &[Vertex] {
        &self.vertices
    }

    /// The constraints G that define the polytope.
    pub fn constraints(&self) -> &[Constraint] {
        &self.constraints
    }

    /// The average of the vertices (a point of the relative interior).
    pub fn vertex_average(&self) -> Vec<f64> {
        let mut average = vec![0.0; self.dimension];
        for vertex in &self.vertices {
            for (total, x) in average.iter_mut().zip(&vertex.point) {
                *total += x;
            }
        }
        let count = self.vertices.len().max(1) as f64;
        average.iter_mut().for_each(|x| *x /= count);
        average
    }

    /// Whether every point of the polytope satisfies `constraint` (within the tolerance).
    ///
    /// A linear function attains its minimum over a polytope at a vertex, so checking the
    /// vertices is the exact answer of the LP min { a . u : u in P_W }.
    pub fn implies(&self, constraint: &Constraint) -> bool {
        self.vertices.iter().all(|v| {
            let slack = constraint.slack(&v.point);
            if constraint.is_equality() {
                slack.abs() <= TIGHT_TOLERANCE
            } else {
                slack >= -TIGHT_TOLERANCE
            }
        })
    }

    /// Adds a constraint to G and updates the vertices, unless no point satisfies it
    /// ([`Cut::Emptied`]: nothing changes); an error only for a constraint of another dimension.
    pub fn cut(&mut self, constraint: Constraint) -> Result<Cut, Error> {
        if constraint.normal.len() != self.dimension {
            return Err(Error::ConstraintDimension {
                expected: self.dimension,
                actual: constraint.normal.len(),
            });
        }
        let slacks: Vec<f64> = self
            .vertices
            .iter()
            .map(|v| constraint.slack(&v.point))
            .collect();
        let on = |s: f64| s.abs() <= TIGHT_TOLERANCE;
        let equality = constraint.is_equality();
        let mut next: Vec<Vec<f64>> = Vec::new();
        for (vertex, slack) in self.vertices.iter().zip(&slacks) {
            if on(*slack) || (!equality && *slack > 0.0) {
                next.push(vertex.point.clone());
            }
        }
        // New vertices: where an edge from a strictly inside vertex to a strictly outside one
        // crosses the hyperplane.
        for (i, inside) in self.vertices.iter().enumerate() {
            if slacks[i] <= TIGHT_TOLERANCE {
                continue;
            }
            for (j, outside) in self.vertices.iter().enumerate() {
                if slacks[j] >= -TIGHT_TOLERANCE || !self.adjacent(inside, outside) {
                    continue;
                }
                let t = slacks[i] / (slacks[i] - slacks[j]);
                let point: Vec<f64> = inside
                    .point
                    .iter()
                    .zip(&outside.point)
                    .map(|(a, b)| a + t * (b - a))
                    .collect();
                next.push(point);
            }
        }
        if next.is_empty() {
            return Ok(Cut::Emptied);
        }
        self.constraints.push(constraint);
        self.vertices = deduplicate(next)
            .into_iter()
            .map(|point| Vertex {
                point,
                tight: Vec::new(),
            })
            .collect();
        self.retighten();
        self.sort_vertices();
        Ok(Cut::Narrowed)
    }

    /// Puts the vertices in the order a brute-force LIS-solver would find them: by the
    /// lexicographically smallest set of k constraints (in G's order) that defines each one.
    ///
    /// That order depends only on G, not on the history of cuts, and it is the order of
    /// enumerating k-subsets of G, so pairs are visited as Table I's loop would visit them.
    fn sort_vertices(&mut self) {
        let mut keyed: Vec<(Vec<usize>, Vertex)> = std::mem::take(&mut self.vertices)
            .into_iter()
            .map(|vertex| (self.smallest_basis(&vertex.tight), vertex))
            .collect();
        keyed.sort_by(|a, b| a.0.cmp(&b.0));
        self.vertices = keyed.into_iter().map(|(_, vertex)| vertex).collect();
    }

    /// The greedy (hence lexicographically smallest) basis among the tight constraints.
    fn smallest_basis(&self, tight: &[usize]) -> Vec<usize> {
        let mut basis: Vec<usize> = Vec::with_capacity(self.dimension);
        let mut span = Span::new(self.dimension);
        for &index in tight {
            if span.add(&self.constraints[index].normal) {
                basis.push(index);
            }
            if basis.len() == self.dimension {
                break;
            }
        }
        basis
    }

    /// Recomputes every vertex's tight set against every constraint.
    fn retighten(&mut self) {
        for vertex in &mut self.vertices {
            vertex.tight = self
                .constraints
                .iter()
                .enumerate()
                .filter(|(_, c)| c.slack(&vertex.point).abs() <= TIGHT_TOLERANCE)
                .map(|(i, _)| i)
                .collect();
        }
    }

    /// Whether two vertices span an edge: their common tight constraints have rank dim - 1.
    fn adjacent(&self, u: &Vertex, v: &Vertex) -> bool {
        let common: Vec<usize> = u
            .tight
            .iter()
            .filter(|i| v.tight.binary_search(i).is_ok())
            .copied()
            .collect();
        let needed = self.dimension - 1;
        if common.len() < needed {
            return false;
        }
        if needed == 0 {
            return true;
        }
        let mut span = Span::new(self.dimension);
        for &index in &common {
            span.add(&self.constraints[index].normal);
            if span.rank() > needed {
                return false;
            }
        }
        span.rank() == needed
    }
}

/// An orthonormal basis of the span of the rows added so far, to tell whether one more row is
/// independent of them: the rank test of the vertex enumeration without a decomposition each.
struct Span {
    /// Orthonormal rows, one per independent row added.
    rows: Vec<Vec<f64>>,
    dimension: usize,
}

impl Span {
    /// The span of no rows, in `dimension` coordinates.
    fn new(dimension: usize) -> Self {
        Self {
            rows: Vec::with_capacity(dimension),
            dimension,
        }
    }

    /// How many independent rows were added.
    fn rank(&self) -> usize {
        self.rows.len()
    }

    /// Adds `row` (unit length) if its part outside the span is longer than
    /// [`RANK_TOLERANCE`], as a singular value of the stacked rows would be; whether it was.
    fn add(&mut self, row: &[f64]) -> bool {
        if self.rows.len() == self.dimension {
            return false;
        }
        let mut rest = row.to_vec();
        // Gram-Schmidt twice over: one pass leaves rounding of the size of the projections.
        for _ in 0..2 {
            for basis in &self.rows {
                let along = dot(&rest, basis);
                rest.iter_mut()
                    .zip(basis)
                    .for_each(|(a, b)| *a -= along * b);
            }
        }
        let length = dot(&rest, &rest).sqrt();
        if length <= RANK_TOLERANCE {
            return false;
        }
        rest.iter_mut().for_each(|a| *a /= length);
        self.rows.push(rest);
        true
    }
}

/// Drops points that repeat an earlier one within the merge tolerance, keeping the first.
fn deduplicate(points: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
    let mut kept: Vec<Vec<f64>> = Vec::with_capacity(points.len());
    for point in points {
        let repeated = kept.iter().any(|k| {
            k.iter()
                .zip(&point)
                .all(|(a, b)| (a - b).abs() <= MERGE_TOLERANCE)
        });
        if !repeated {
            kept.push(point);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;
    use irle_common::SplitMix64;
    use nalgebra::DMatrix;
    use proptest::prelude::*;

    const CHECK_TOLERANCE: f64 = 1e-7;

    /// The slow, obviously correct LIS-solver: solve every k-subset of constraints of full
    /// rank, keep the feasible points, drop repeats.
    fn brute_force_vertices(dimension: usize, constraints: &[Constraint]) -> Vec<Vec<f64>> {
        let mut found: Vec<Vec<f64>> = Vec::new();
        let n = constraints.len();
        let mut subset: Vec<usize> = (0..dimension).collect();
        if n < dimension {
            return found;
        }
        loop {
            let rows = DMatrix::from_fn(dimension, dimension, |r, c| {
                constraints[subset[r]].normal[c]
            });
            let rhs = nalgebra::DVector::from_fn(dimension, |r, _| constraints[subset[r]].offset);
            let solved = if rows.rank(RANK_TOLERANCE) == dimension {
                rows.lu().solve(&rhs)
            } else {
                None
            };
            if let Some(point) = solved {
                let point: Vec<f64> = point.iter().copied().collect();
                let feasible = constraints.iter().all(|c| {
                    let slack = c.slack(&point);
                    if c.is_equality() {
                        slack.abs() <= CHECK_TOLERANCE
                    } else {
                        slack >= -CHECK_TOLERANCE
                    }
                });
                let repeated = found.iter().any(|f| {
                    f.iter()
                        .zip(&point)
                        .all(|(a, b)| (a - b).abs() <= CHECK_TOLERANCE)
                });
                if feasible && !repeated {
                    found.push(point);
                }
            }
            // Next k-subset in lexicographic order.
            let mut i = dimension;
            while i > 0 && subset[i - 1] == n - dimension + i - 1 {
                i -= 1;
            }
            if i == 0 {
                return found;
            }
            subset[i - 1] += 1;
            for j in i..dimension {
                subset[j] = subset[j - 1] + 1;
            }
        }
    }

    fn check_same_vertices(polytope: &Polytope, expected: &[Vec<f64>]) {
        let got: Vec<&Vec<f64>> = polytope.vertices().iter().map(|v| &v.point).collect();
        let near = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-6);
        for e in expected {
            assert!(
                got.iter().any(|g| near(g, e)),
                "missing vertex {e:?}; got {got:?}"
            );
        }
        for g in &got {
            assert!(
                expected.iter().any(|e| near(g, e)),
                "spurious vertex {g:?}; expected {expected:?}"
            );
        }
        assert_eq!(got.len(), expected.len(), "duplicate vertices in {got:?}");
    }

    /// Random constraints around a common interior point, so the polytope is never empty.
    /// With `degenerate`, some pass exactly through that point or repeat an earlier one, and
    /// one may be an equality.
    fn random_constraints(
        seed: u64,
        dimension: usize,
        count: usize,
        degenerate: bool,
    ) -> Vec<Constraint> {
        let mut rng = SplitMix64::new(seed);
        let mut centre: Vec<f64> = (0..dimension).map(|_| 0.2 + rng.next_f64()).collect();
        let total: f64 = centre.iter().sum();
        centre.iter_mut().for_each(|x| *x /= total);
        let mut constraints = Constraint::simplex(dimension);
        for index in 0..count {
            let normal: Vec<f64> = (0..dimension).map(|_| 2.0 * rng.next_f64() - 1.0).collect();
            let through_centre = dot(&normal, &centre);
            let slack = if degenerate && rng.below(2) == 0 {
                0.0
            } else {
                0.3 * rng.next_f64()
            };
            let constraint = if degenerate && index == 0 && rng.below(3) == 0 {
                Constraint::equal(normal, through_centre)
            } else if degenerate && index > 0 && rng.below(4) == 0 {
                Some(constraints[constraints.len() - 1].clone())
            } else {
                Constraint::at_least(normal, through_centre - slack)
            };
            constraints.extend(constraint);
        }
        constraints
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        #[test]
        fn span_rank_equals_the_singular_value_rank(seed in any::<u64>(), dimension in 1usize..=7, count in 1usize..10) {
            let mut rng = SplitMix64::new(seed);
            let mut rows: Vec<Vec<f64>> = Vec::new();
            let mut span = Span::new(dimension);
            for _ in 0..count {
                // Half the rows are combinations of earlier ones (dependent up to rounding).
                let row: Vec<f64> = match rows.len() > 1 && rng.below(2) == 0 {
                    true => {
                        let (a, b) = (rng.next_f64(), rng.next_f64() - 0.5);
                        let (x, y) = (&rows[rng.below(rows.len())], &rows[0]);
                        x.iter().zip(y).map(|(p, q)| a * p + b * q).collect()
                    }
                    false => (0..dimension).map(|_| 2.0 * rng.next_f64() - 1.0).collect(),
                };
                let length = row.iter().map(|x| x * x).sum::<f64>().sqrt();
                prop_assume!(length > 1e-6);
                rows.push(row.iter().map(|x| x / length).collect());
                span.add(&rows[rows.len() - 1]);
                let stacked = DMatrix::from_fn(rows.len(), dimension, |r, c| rows[r][c]);
                prop_assert_eq!(span.rank(), stacked.rank(RANK_TOLERANCE));
            }
        }

        #[test]
        fn incremental_vertices_equal_brute_force(seed in any::<u64>(), dimension in 2usize..=4, count in 0usize..7, degenerate in any::<bool>()) {
            let constraints = random_constraints(seed, dimension, count, degenerate);
            let mut polytope = Polytope::simplex(dimension);
            for constraint in &constraints[dimension + 1..] {
                prop_assert_eq!(polytope.cut(constraint.clone()).unwrap(), Cut::Narrowed);
            }
            check_same_vertices(&polytope, &brute_force_vertices(dimension, &constraints));
            let scratch = Polytope::from_constraints(dimension, &constraints).unwrap();
            check_same_vertices(&scratch, &brute_force_vertices(dimension, &constraints));
        }
    }

    #[test]
    fn a_cut_through_a_vertex_and_an_equality_lower_the_dimension() {
        let mut polytope = Polytope::simplex(3);
        // u0 >= u1 passes through the vertex e2 = (0, 0, 1): a degenerate cut.
        let cut = polytope.cut(Constraint::at_least(vec![1.0, -1.0, 0.0], 0.0).unwrap());
        assert_eq!(cut.unwrap(), Cut::Narrowed);
        check_same_vertices(
            &polytope,
            &[
                vec![1.0, 0.0, 0.0],
                vec![0.0, 0.0, 1.0],
                vec![0.5, 0.5, 0.0],
            ],
        );
        // u2 = u0 cuts the triangle down to a segment.
        let cut = polytope.cut(Constraint::equal(vec![1.0, 0.0, -1.0], 0.0).unwrap());
        assert_eq!(cut.unwrap(), Cut::Narrowed);
        check_same_vertices(
            &polytope,
            &[vec![0.5, 0.0, 0.5], vec![1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0]],
        );
        assert!(polytope.implies(&Constraint::at_least(vec![1.0, -1.0, 0.0], 0.0).unwrap()));
        assert!(!polytope.implies(&Constraint::at_least(vec![0.0, 1.0, 0.0], 0.2).unwrap()));
    }

    #[test]
    fn infeasible_cuts_leave_the_polytope_unchanged_and_unbounded_sets_are_refused() {
        let mut polytope = Polytope::simplex(2);
        let before = polytope.vertices().to_vec();
        let cut = polytope.cut(Constraint::at_least(vec![1.0, 1.0], 2.0).unwrap());
        assert_eq!(cut.unwrap(), Cut::Emptied);
        assert_eq!(polytope.vertices(), &before[..]);
        let half_plane = [Constraint::at_least(vec![1.0, 0.0], 0.0).unwrap()];
        assert!(matches!(
            Polytope::from_constraints(2, &half_plane),
            Err(Error::Unbounded)
        ));
    }
}
