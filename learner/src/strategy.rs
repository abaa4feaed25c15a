//! Query strategies: which vertex pairs to put to the evaluator, and which new constraint to
//! add to G next. The paper's strategy is [`PaperStrategy`].

use crate::constraint::Constraint;
use crate::polytope::Vertex;

/// A pluggable choice of questions for the Incremental Feasibility loop.
pub trait QueryStrategy {
    /// The strategy's name as given to `--strategy`.
    fn name(&self) -> &'static str;
    /// The vertex pairs (indices into `vertices`) to compare in this iteration, in order.
    fn pairs(&mut self, vertices: &[Vertex]) -> Vec<(usize, usize)>;
    /// Which of the non-implied candidate constraints (in generation order) enters G next.
    fn choose(&mut self, candidates: &[Constraint]) -> usize;
}

/// Table I as printed: every unordered pair of distinct vertices, and the first new constraint.
#[derive(Debug, Clone, Copy, Default)]
pub struct PaperStrategy;

impl QueryStrategy for PaperStrategy {
    fn name(&self) -> &'static str {
        "paper"
    }

    fn pairs(&mut self, vertices: &[Vertex]) -> Vec<(usize, usize)> {
        let n = vertices.len();
        (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .collect()
    }

    fn choose(&mut self, _candidates: &[Constraint]) -> usize {
        0
    }
}

/// The strategies this build offers, by name.
pub const STRATEGIES: &[&str] = &["paper"];

/// The strategy called `name`, if this build has it.
pub fn by_name(name: &str) -> Option<Box<dyn QueryStrategy>> {
    match name {
        "paper" => Some(Box::new(PaperStrategy)),
        _ => None,
    }
}

impl QueryStrategy for Box<dyn QueryStrategy> {
    fn name(&self) -> &'static str {
        (**self).name()
    }

    fn pairs(&mut self, vertices: &[Vertex]) -> Vec<(usize, usize)> {
        (**self).pairs(vertices)
    }

    fn choose(&mut self, candidates: &[Constraint]) -> usize {
        (**self).choose(candidates)
    }
}
