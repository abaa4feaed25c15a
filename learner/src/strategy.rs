//! Query strategies: which questions to put to the evaluator, and when to stop. [`Strategy`]
//! is the one place their names are spelt; its variants own their choice of question
//! ([`Chooser`] holds the seeded draws a run makes).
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

use crate::lp::{self, LpOutcome};
use crate::polytope::Polytope;
use crate::sign::Signs;
use irle_common::SplitMix64;

/// A query strategy: the one place strategy names are spelt and parsed.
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

    /// Whether the run stops on the regret certificate (every strategy but the paper's,
    /// which stops when no vertex pair yields a new constraint).
    pub fn certifies(self) -> bool {
        self != Strategy::Paper
    }

    /// Whether a question whose answer W already implies is skipped (`implied`).
    pub fn skips_implied(self) -> bool {
        self == Strategy::Implied
    }

    /// Whether the vertex learner draws at random for this strategy, so its seed matters.
    pub fn draws(self) -> bool {
        self.seed() != 0
    }

    /// Whether the vertex-free learner runs this strategy (it has no vertex pairs to visit).
    pub fn runs_without_vertices(self) -> bool {
        !matches!(self, Strategy::Paper | Strategy::Implied)
    }

    /// How an iteration of the vertex learner asks.
    pub(crate) fn asking(self) -> Asking {
        match self {
            Strategy::Paper | Strategy::Implied => Asking::AllPairs,
            Strategy::Active | Strategy::VolumeRemoval | Strategy::Random => Asking::OneAtATime,
            Strategy::Split => Asking::Split,
        }
    }

    /// The seed of the strategy's draws unless the settings give one: fixed per strategy, so
    /// every run repeats (0 for the strategies that draw nothing on the vertex list).
    fn seed(self) -> u64 {
        match self {
            Strategy::VolumeRemoval => 17,
            Strategy::Random => 23,
            Strategy::Split => 29,
            Strategy::Paper | Strategy::Implied | Strategy::Active => 0,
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

/// How an iteration of the vertex learner uses W's vertices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Asking {
    /// Visit every vertex pair (Table I); the answers' new constraints wait in H.
    AllPairs,
    /// Ask one chosen question and cut W with its answer at once.
    OneAtATime,
    /// Ask one question between candidate policies by the split rule ([`crate::split`]).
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
}

/// Samples of W a sampling strategy looks at per question (and the split rule's witnesses with
/// every sign known).
pub(crate) const SAMPLES: usize = 200;

/// A strategy at work in one run: its choice of question and the seeded draws it makes.
#[derive(Debug, Clone)]
pub struct Chooser {
    strategy: Strategy,
    rng: SplitMix64,
}

impl Chooser {
    /// `strategy` at the start of a run, drawing from `seed` (`None`: the strategy's own).
    pub fn new(strategy: Strategy, seed: Option<u64>) -> Self {
        Self {
            strategy,
            rng: SplitMix64::new(seed.unwrap_or(strategy.seed())),
        }
    }

    /// The strategy.
    pub fn strategy(&self) -> Strategy {
        self.strategy
    }

    /// Which candidate question to ask; `candidates` is never empty. `split` asks so only when
    /// no pair of its candidate policies cuts W, by the active rule. `points` are W's vertices
    /// that stand for distinct weights (`Signs::distinct`), where samples of W are drawn.
    pub fn pick(
        &mut self,
        candidates: &[Candidate],
        polytope: &Polytope,
        points: &[&[f64]],
    ) -> usize {
        match self.strategy {
            Strategy::Active | Strategy::Split | Strategy::Paper | Strategy::Implied => {
                nearest_centre(candidates, polytope)
            }
            Strategy::VolumeRemoval => {
                let points = sample_points(points, SAMPLES, &mut self.rng);
                // Maximising the smaller side is minimising its negative.
                nearest(candidates, |c| {
                    let positive = points
                        .iter()
                        .filter(|p| irle_common::dot(&c.normal, p) > 0.0)
                        .count();
                    -(positive.min(points.len() - positive) as f64)
                })
            }
            Strategy::Random => self.rng.below(candidates.len()),
        }
    }

    /// Up to `count` points of W whose weights are uniform over W's directions: uniform
    /// points of the unit L1 sphere of `signs`, kept when `within` W; `None` when fewer than
    /// one draw in [`MAX_DRAWS_PER_SAMPLE`] is kept (W is too small a part of the sphere).
    pub fn sphere_samples(
        &mut self,
        signs: &Signs,
        count: usize,
        within: impl Fn(&[f64]) -> bool,
    ) -> Option<Vec<Vec<f64>>> {
        let mut kept = Vec::with_capacity(count);
        for _ in 0..count * MAX_DRAWS_PER_SAMPLE {
            let point = signs.sphere_point(|| self.rng.next_f64());
            if within(&point) {
                kept.push(point);
                if kept.len() == count {
                    return Some(kept);
                }
            }
        }
        None
    }

    /// Interior points of W whose policies join the split rule's candidates, drawn over
    /// `points` (W's vertices that stand for distinct weights).
    pub fn split_samples(&mut self, points: &[&[f64]], count: usize) -> Vec<Vec<f64>> {
        sample_points(points, count, &mut self.rng)
    }
}

/// Draws per sample kept before direction sampling gives way to vertex combinations.
const MAX_DRAWS_PER_SAMPLE: usize = 200;

/// The active rule: the candidate whose hyperplane passes nearest W's Chebyshev centre.
fn nearest_centre(candidates: &[Candidate], polytope: &Polytope) -> usize {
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

/// Points of W: random convex combinations of `vertices`, some of its vertices (Dirichlet(1)
/// weights), seeded.
///
/// This covers W but is not uniform on it; the literature's hit-and-run sampler would be.
pub fn sample_points(vertices: &[&[f64]], count: usize, rng: &mut SplitMix64) -> Vec<Vec<f64>> {
    let dimension = vertices.first().map_or(0, |v| v.len());
    (0..count)
        .map(|_| {
            let weights: Vec<f64> = vertices
                .iter()
                .map(|_| -(1.0 - rng.next_f64()).ln())
                .collect();
            let total: f64 = weights.iter().sum();
            let mut point = vec![0.0; dimension];
            for (vertex, weight) in vertices.iter().zip(&weights) {
                for (p, v) in point.iter_mut().zip(vertex.iter()) {
                    *p += weight / total * v;
                }
            }
            point
        })
        .collect()
}
