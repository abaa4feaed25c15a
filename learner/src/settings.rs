//! How a learner asks and when it gives up: [`LearnerSettings`], with the one [`Strategy`]
//! that chooses the questions and, with [`Backend`], which learner runs it.

use crate::Error;
use crate::sign::Signs;
use crate::strategy::Strategy;

/// Which learner runs the strategy (`--learner`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// The vertex-free learner above 8 features (`VERTEX_FREE_ABOVE`) for the strategies it
    /// runs, else the vertex list (never in a report: it is resolved before the run).
    Auto,
    /// The Incremental Feasibility Algorithm over W's vertex list: an exact regret bound
    /// every iteration.
    Vertices,
    /// The vertex-free learner: LPs and hit-and-run samples of W, for many features.
    Samples,
}

/// `Backend::Auto` runs the vertex-free learner above this many features.
pub const VERTEX_FREE_ABOVE: usize = 8;

/// The vertex-free learner's seed when the settings give none.
pub const SAMPLES_SEED: u64 = 1;

/// Settings of one learning run.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnerSettings {
    /// How questions are chosen, and when the run stops.
    pub strategy: Strategy,
    /// Which learner runs the strategy.
    pub backend: Backend,
    /// Iterations before the vertex learner gives up.
    pub max_iterations: u32,
    /// Questions before the vertex-free learner gives up.
    pub max_questions: usize,
    /// Feature-expectation pairs closer than this (max norm, relative to max(1, |mu|)) are one.
    pub same_mu_tolerance: f64,
    /// A regret bound at most this (relative to max(1, |mu|)) certifies the current policy.
    pub certificate_tolerance: f64,
    /// Answers the vertex learner may overrule when they admit no linear evaluator (0: none;
    /// stop and name them instead).
    pub tolerate: usize,
    /// Samples of W per round of the vertex-free learner.
    pub samples: usize,
    /// Hit-and-run steps between kept samples.
    pub thinning: usize,
    /// The seed of the run's random draws: the strategy's samples and random picks, and the
    /// vertex-free learner's samples of W. `None`: each strategy's own fixed seed (the
    /// vertex-free learner's [`SAMPLES_SEED`]), so every run repeats; another seed shows how
    /// much a result owes to the draws.
    pub seed: Option<u64>,
}

impl Default for LearnerSettings {
    fn default() -> Self {
        Self {
            strategy: Strategy::Paper,
            backend: Backend::Auto,
            max_iterations: 500,
            max_questions: 400,
            same_mu_tolerance: 1e-12,
            certificate_tolerance: 1e-9,
            tolerate: 0,
            samples: 48,
            thinning: 8,
            seed: None,
        }
    }
}

impl LearnerSettings {
    /// The default settings with `strategy`.
    pub fn of(strategy: Strategy) -> Self {
        Self {
            strategy,
            ..Self::default()
        }
    }

    /// The learner that runs these settings on features of `signs` (never `Auto`), or why
    /// none can.
    pub fn resolve(&self, signs: &Signs) -> Result<Backend, Error> {
        let n_features = signs.n_features();
        if self.strategy == Strategy::Paper && !signs.all_known() {
            return Err(Error::Unsupported(format!(
                "the paper's strategy keeps the paper's simplex, which needs every feature's sign \
                 (the sign is {}): give them (--sign negative, positive, or a list of + and -), \
                 or use another strategy (--strategy split)",
                signs.given()
            )));
        }
        let wanted = match self.backend {
            Backend::Auto
                if n_features > VERTEX_FREE_ABOVE && self.strategy.runs_without_vertices() =>
            {
                Backend::Samples
            }
            Backend::Auto => Backend::Vertices,
            chosen => chosen,
        };
        if wanted == Backend::Samples {
            if !self.strategy.runs_without_vertices() {
                return Err(Error::Unsupported(format!(
                    "the vertex-free learner runs active, volume-removal, random or split; {:?} \
                     needs the vertex list (--learner vertices)",
                    self.strategy.name()
                )));
            }
            if self.tolerate > 0 {
                return Err(Error::Unsupported(format!(
                    "the vertex-free learner (--learner samples, or auto above \
                     {VERTEX_FREE_ABOVE} features) does not support --tolerate"
                )));
            }
        }
        Ok(wanted)
    }
}
