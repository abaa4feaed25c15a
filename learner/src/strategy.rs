//! Query strategies: which questions to put to the evaluator, and when to stop.
//!
//! - `paper`: Table I as printed: every vertex pair each iteration, the first new constraint
//!   enters G, stop when no pair yields a new constraint.
//! - `implied`: the paper's pairs, but a question whose answer the current W already implies
//!   (two LPs: min and max of <u, mu' - mu''> over W) is not asked; stops at the certificate.
//! - `active`: one question at a time: the current policy against the alternative that could
//!   beat it by most somewhere in W (the answer either certifies it there or replaces it); among
//!   equals, the hyperplane nearest the Chebyshev centre of W (the most even cut); re-plans after
//!   each answer; stops at the certificate.
//! - `volume-removal`: the sampling baseline of the preference-learning literature (Sadigh et
//!   al. 2017, APReL): the pair that maximises the worst-case fraction of samples of W removed.
//! - `random`: a uniformly random informative pair, as a floor to compare against.
//! - `split`: one question at a time between candidate policies (the policies optimal at W's
//!   vertices, its centre and seeded samples of it, kept across iterations): the pair whose
//!   worse answer leaves the fewest candidates optimal somewhere in W ([`crate::split`]);
//!   ties go to the more even split, then to the hyperplane nearest W's centre.
//!
//! The certificate (Theorem 1's condition): the regret of the current policy is at most a
//! tolerance for every w consistent with the answers. Regret is convex in w, so its maximum
//! over the polytope is attained at a vertex, and the bound over the vertices is exact.

use crate::constraint::Constraint;
use crate::lp::{self, LpOutcome};
use crate::polytope::{Polytope, Vertex};
use irle_common::SplitMix64;

/// How a strategy uses an iteration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Visit a set of vertex pairs (Table I); the answers' new constraints wait in H.
    AllPairs,
    /// Ask one chosen question and cut W with its answer at once.
    OneAtATime,
    /// Ask one question between candidate policies by the split rule ([`crate::split`]); the
    /// strategy's `pick` decides when no pair of candidates cuts W.
    Split,
}

/// An informative question: two vertices whose policies differ, with the normal `d` (u space)
/// of its answer's constraint (`d . u > 0` if the first is preferred).
#[derive(Debug, Clone)]
pub struct Candidate {
    /// The first vertex's index.
    pub first: usize,
    /// The second vertex's index.
    pub second: usize,
    /// s (mu' - mu'') in u space.
    pub normal: Vec<f64>,
    /// Whether the second endpoint is the current policy (optimal at the vertex average).
    pub involves_current: bool,
    /// The largest |<w, mu' - mu''>| over the vertices: how much the answer can matter.
    pub stake: f64,
}

/// A pluggable choice of questions for the Incremental Feasibility loop.
pub trait QueryStrategy {
    /// The strategy's name as given to `--strategy`.
    fn name(&self) -> &'static str;
    /// How the strategy uses an iteration.
    fn mode(&self) -> Mode {
        Mode::AllPairs
    }
    /// Whether to stop as soon as the regret bound certifies the current policy.
    fn certified_stop(&self) -> bool {
        false
    }
    /// Whether to skip questions whose answer W already implies (`AllPairs` mode).
    fn skip_implied(&self) -> bool {
        false
    }
    /// The vertex pairs (indices into `vertices`) to compare in this iteration (`AllPairs`).
    fn pairs(&mut self, vertices: &[Vertex]) -> Vec<(usize, usize)> {
        let n = vertices.len();
        (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .collect()
    }
    /// Which of the non-implied candidate constraints (in generation order) enters G next.
    fn choose(&mut self, _candidates: &[Constraint]) -> usize {
        0
    }
    /// Which candidate question to ask (`OneAtATime`); `candidates` is never empty.
    fn pick(&mut self, _candidates: &[Candidate], _polytope: &Polytope) -> usize {
        0
    }
    /// Interior points of W whose policies join the candidates (`Split`).
    fn split_samples(&mut self, _polytope: &Polytope) -> Vec<Vec<f64>> {
        Vec::new()
    }
}

/// Table I as printed: every unordered pair of distinct vertices, and the first new constraint.
#[derive(Debug, Clone, Copy, Default)]
pub struct PaperStrategy;

impl QueryStrategy for PaperStrategy {
    fn name(&self) -> &'static str {
        "paper"
    }
}

/// The paper's pairs without the questions whose answers are already implied.
#[derive(Debug, Clone, Copy, Default)]
pub struct ImpliedStrategy;

impl QueryStrategy for ImpliedStrategy {
    fn name(&self) -> &'static str {
        "implied"
    }
    fn certified_stop(&self) -> bool {
        true
    }
    fn skip_implied(&self) -> bool {
        true
    }
}

/// One question at a time: the hyperplane nearest the Chebyshev centre of W.
#[derive(Debug, Clone, Copy, Default)]
pub struct ActiveStrategy;

impl QueryStrategy for ActiveStrategy {
    fn name(&self) -> &'static str {
        "active"
    }
    fn mode(&self) -> Mode {
        Mode::OneAtATime
    }
    fn certified_stop(&self) -> bool {
        true
    }
    fn pick(&mut self, candidates: &[Candidate], polytope: &Polytope) -> usize {
        let centre = match lp::chebyshev_center(polytope.dimension(), polytope.constraints()) {
            LpOutcome::Optimal { point, .. } => point[..polytope.dimension()].to_vec(),
            // Without a centre, the vertex average is a point of W too.
            _ => polytope.vertex_average(),
        };
        nearest(candidates, |c| {
            let length = irle_common::dot(&c.normal, &c.normal)
                .sqrt()
                .max(f64::MIN_POSITIVE);
            irle_common::dot(&c.normal, &centre).abs() / length
        })
    }
}

/// The index minimising `score` (the first on ties, so runs repeat).
fn nearest(candidates: &[Candidate], score: impl Fn(&Candidate) -> f64) -> usize {
    let mut best = (0, f64::INFINITY);
    for (index, candidate) in candidates.iter().enumerate() {
        let value = score(candidate);
        if value < best.1 {
            best = (index, value);
        }
    }
    best.0
}

/// Points of W: random convex combinations of its vertices (Dirichlet(1) weights), seeded.
///
/// This covers W but is not uniform on it; the literature's hit-and-run sampler would be.
pub fn sample_points(polytope: &Polytope, count: usize, rng: &mut SplitMix64) -> Vec<Vec<f64>> {
    let vertices = polytope.vertices();
    (0..count)
        .map(|_| {
            let weights: Vec<f64> = vertices
                .iter()
                .map(|_| -(1.0 - rng.next_f64()).ln())
                .collect();
            let total: f64 = weights.iter().sum();
            let mut point = vec![0.0; polytope.dimension()];
            for (vertex, weight) in vertices.iter().zip(&weights) {
                for (p, v) in point.iter_mut().zip(&vertex.point) {
                    *p += weight / total * v;
                }
            }
            point
        })
        .collect()
}

/// The sampling baseline: the question whose worst answer removes the most samples of W.
#[derive(Debug, Clone)]
pub struct VolumeRemovalStrategy {
    rng: SplitMix64,
    samples: usize,
}

impl Default for VolumeRemovalStrategy {
    fn default() -> Self {
        Self {
            rng: SplitMix64::new(17),
            samples: 200,
        }
    }
}

impl QueryStrategy for VolumeRemovalStrategy {
    fn name(&self) -> &'static str {
        "volume-removal"
    }
    fn mode(&self) -> Mode {
        Mode::OneAtATime
    }
    fn certified_stop(&self) -> bool {
        true
    }
    fn pick(&mut self, candidates: &[Candidate], polytope: &Polytope) -> usize {
        let points = sample_points(polytope, self.samples, &mut self.rng);
        // Maximising the smaller side is minimising its negative.
        nearest(candidates, |c| {
            let positive = points
                .iter()
                .filter(|p| irle_common::dot(&c.normal, p) > 0.0)
                .count();
            -(positive.min(points.len() - positive) as f64)
        })
    }
}

/// A uniformly random informative question (seeded).
#[derive(Debug, Clone)]
pub struct RandomStrategy {
    rng: SplitMix64,
}

impl Default for RandomStrategy {
    fn default() -> Self {
        Self {
            rng: SplitMix64::new(23),
        }
    }
}

impl QueryStrategy for RandomStrategy {
    fn name(&self) -> &'static str {
        "random"
    }
    fn mode(&self) -> Mode {
        Mode::OneAtATime
    }
    fn certified_stop(&self) -> bool {
        true
    }
    fn pick(&mut self, candidates: &[Candidate], _polytope: &Polytope) -> usize {
        self.rng.below(candidates.len())
    }
}

/// Candidate policies, split by the question that leaves fewest in the worse case.
#[derive(Debug, Clone)]
pub struct SplitStrategy {
    rng: SplitMix64,
    samples: usize,
}

impl Default for SplitStrategy {
    fn default() -> Self {
        Self {
            rng: SplitMix64::new(29),
            samples: 200,
        }
    }
}

impl QueryStrategy for SplitStrategy {
    fn name(&self) -> &'static str {
        "split"
    }
    fn mode(&self) -> Mode {
        Mode::Split
    }
    fn certified_stop(&self) -> bool {
        true
    }
    /// When no two candidates' hyperplane cuts W: the active rule over the vertex pairs.
    fn pick(&mut self, candidates: &[Candidate], polytope: &Polytope) -> usize {
        ActiveStrategy.pick(candidates, polytope)
    }
    fn split_samples(&mut self, polytope: &Polytope) -> Vec<Vec<f64>> {
        sample_points(polytope, self.samples, &mut self.rng)
    }
}

/// A query strategy by name: the one place strategy names are spelt and parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Strategy {
    /// The paper's Table I: every pair of W's vertices.
    Paper,
    /// The paper's pairs, skipping questions whose answers W already implies.
    Implied,
    /// The pair with the largest regret bound, nearest W's centre.
    Active,
    /// The pair whose worse answer removes most of W's volume.
    VolumeRemoval,
    /// A random pair of W's vertices.
    Random,
    /// The pair of candidate policies whose worse answer leaves fewest optimal in W.
    Split,
}

impl Strategy {
    /// Every strategy this build offers, in the order they are reported.
    pub const ALL: [Strategy; 6] = [
        Strategy::Paper,
        Strategy::Implied,
        Strategy::Active,
        Strategy::VolumeRemoval,
        Strategy::Random,
        Strategy::Split,
    ];

    /// The strategy's name on command lines, in files and in output.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::Paper => "paper",
            Strategy::Implied => "implied",
            Strategy::Active => "active",
            Strategy::VolumeRemoval => "volume-removal",
            Strategy::Random => "random",
            Strategy::Split => "split",
        }
    }

    /// The strategy called `name`, or an error that lists the ones this build offers.
    pub fn parse(name: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|strategy| strategy.name() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|s| s.name()).collect();
                format!(
                    "unknown strategy {name:?}; this build offers: {}",
                    names.join(", ")
                )
            })
    }

    /// A fresh instance of the strategy, for one run.
    pub fn build(self) -> Box<dyn QueryStrategy> {
        match self {
            Strategy::Paper => Box::new(PaperStrategy),
            Strategy::Implied => Box::new(ImpliedStrategy),
            Strategy::Active => Box::new(ActiveStrategy),
            Strategy::VolumeRemoval => Box::new(VolumeRemovalStrategy::default()),
            Strategy::Random => Box::new(RandomStrategy::default()),
            Strategy::Split => Box::new(SplitStrategy::default()),
        }
    }
}

impl serde::Serialize for Strategy {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl std::fmt::Display for Strategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

impl QueryStrategy for Box<dyn QueryStrategy> {
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn mode(&self) -> Mode {
        (**self).mode()
    }
    fn certified_stop(&self) -> bool {
        (**self).certified_stop()
    }
    fn skip_implied(&self) -> bool {
        (**self).skip_implied()
    }
    fn pairs(&mut self, vertices: &[Vertex]) -> Vec<(usize, usize)> {
        (**self).pairs(vertices)
    }
    fn choose(&mut self, candidates: &[Constraint]) -> usize {
        (**self).choose(candidates)
    }
    fn pick(&mut self, candidates: &[Candidate], polytope: &Polytope) -> usize {
        (**self).pick(candidates, polytope)
    }
    fn split_samples(&mut self, polytope: &Polytope) -> Vec<Vec<f64>> {
        (**self).split_samples(polytope)
    }
}
