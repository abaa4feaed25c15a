//! Linear constraints on the weights: a . u >= b, or a . u = b.
//!
//! The learner works in u = -w when the objective's weights are negative (the paper's
//! convention, see `docs/reading-table-1.md`); a constraint does not know which space it is in.

use serde::{Deserialize, Serialize};

/// How the two sides of a constraint relate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Relation {
    /// a . u >= b; `strict` constraints (from a preference) mean a . u > b, entered by closure.
    AtLeast {
        /// Whether the evaluator's answer asked for a strict inequality.
        strict: bool,
    },
    /// a . u = b (an indifference, or the normalisation sum(u) = 1).
    Equal,
}

/// One linear constraint of the feasibility problem, with its normal scaled to unit length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Constraint {
    /// The normal a, of unit Euclidean length.
    pub normal: Vec<f64>,
    /// The offset b, scaled with the normal.
    pub offset: f64,
    /// Inequality or equality.
    pub relation: Relation,
}

impl Constraint {
    /// a . u >= b (closed); `None` if a is zero.
    pub fn at_least(normal: Vec<f64>, offset: f64) -> Option<Self> {
        Self::scaled(normal, offset, Relation::AtLeast { strict: false })
    }

    /// a . u > b, kept as its closure a . u >= b; `None` if a is zero.
    pub fn greater(normal: Vec<f64>, offset: f64) -> Option<Self> {
        Self::scaled(normal, offset, Relation::AtLeast { strict: true })
    }

    /// a . u = b; `None` if a is zero.
    pub fn equal(normal: Vec<f64>, offset: f64) -> Option<Self> {
        Self::scaled(normal, offset, Relation::Equal)
    }

    fn scaled(normal: Vec<f64>, offset: f64, relation: Relation) -> Option<Self> {
        let length = normal.iter().map(|a| a * a).sum::<f64>().sqrt();
        if !(length.is_finite() && length > 0.0 && offset.is_finite()) {
            return None;
        }
        Some(Self {
            normal: normal.iter().map(|a| a / length).collect(),
            offset: offset / length,
            relation,
        })
    }

    /// a . u - b: positive inside an inequality, zero on the hyperplane.
    pub fn slack(&self, point: &[f64]) -> f64 {
        irle_common::dot(&self.normal, point) - self.offset
    }

    /// Whether this is an equality.
    pub fn is_equality(&self) -> bool {
        self.relation == Relation::Equal
    }

    /// The constraints of the standard simplex in Table I's order: c_1..c_k (u_i >= 0), then c0.
    pub fn simplex(dimension: usize) -> Vec<Constraint> {
        let mut constraints = Vec::with_capacity(dimension + 1);
        for i in 0..dimension {
            let mut normal = vec![0.0; dimension];
            normal[i] = 1.0;
            constraints.extend(Self::at_least(normal, 0.0));
        }
        constraints.extend(Self::equal(vec![1.0; dimension], 1.0));
        constraints
    }
}
