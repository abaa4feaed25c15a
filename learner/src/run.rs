//! A whole learning run: [`run`] takes ports that are already open, puts majority voting and
//! durability around the evaluator, and steps the [`Learner`] until it ends, telling `observe`
//! after every step and asking `keep_going` before the next. The `irle-learner` process calls
//! it with its iceoryx2 ports; the launcher's in-process mode with the libraries' own.

use crate::Error;
use crate::engine::{Learner, Step};
use crate::ports::{Evaluator, RlSolver};
use crate::problem::Problem;
use crate::replay::Replayed;
use crate::report::{LearnerReport, Outcome, Snapshot};
use crate::settings::LearnerSettings;
use crate::state::Record;
use crate::voting::MajorityVote;

/// The two oracles a run asks: the paper's RL-solver and evaluator.
pub struct Ports<S, E> {
    /// (pi, mu) = RL-solver(w).
    pub solver: S,
    /// f_e(mu', mu'').
    pub evaluator: E,
}

/// How a run asks, beyond the learner's own settings.
pub struct RunSettings {
    /// The learner's settings.
    pub learner: LearnerSettings,
    /// Ask each question until one verdict leads the others by this many answers (1: once).
    pub confirm: u32,
    /// Where answers are saved and resumed from, if anywhere ([`crate::state::open`]).
    pub record: Option<Record>,
}

impl RunSettings {
    /// `learner`'s settings, each question asked once, nothing saved.
    pub fn of(learner: LearnerSettings) -> Self {
        Self {
            learner,
            confirm: 1,
            record: None,
        }
    }
}

/// Runs `problem` over `ports` as `settings` say until it ends, or until `keep_going` says
/// stop ([`Outcome::Stopped`]); `observe` sees where the run is after every step. An error
/// only when a port or the set-up fails: research outcomes are in the report.
pub fn run<S: RlSolver, E: Evaluator>(
    problem: Problem,
    ports: Ports<S, E>,
    settings: RunSettings,
    observe: &mut dyn FnMut(&Snapshot),
    keep_going: &mut dyn FnMut() -> bool,
) -> Result<LearnerReport, Error> {
    let Ports { solver, evaluator } = ports;
    let mut voted = MajorityVote::new(evaluator, settings.confirm);
    let mut report = match settings.record {
        Some(record) => {
            let replayed = Replayed::new(
                &mut voted,
                record.recorded,
                record.judge,
                Some(record.journal),
            );
            let learner = Learner::new(problem, &settings.learner, solver, replayed)?;
            drive(learner, observe, keep_going)?
        }
        None => {
            let learner = Learner::new(problem, &settings.learner, solver, &mut voted)?;
            drive(learner, observe, keep_going)?
        }
    };
    report.askings = voted.askings;
    report.outvoted = voted.outvoted;
    let ended = report.outcome.as_ref().is_some_and(Outcome::is_success);
    if ended && report.weights.as_slice().iter().all(|w| *w == 0.0) {
        // Not a weight vector anyone chose: W holds -w for each w, so its average is 0.
        tracing::warn!(
            "the weights are reported as 0: for each weight vector w consistent with the \
             answers ({}), -w is consistent too, so they do not say which way the features \
             count; features that tell the behaviours apart are needed to learn more",
            match report.queries.len() {
                0 => "none could be asked".to_string(),
                n => irle_common::cli::count(n, "answer"),
            }
        );
    }
    Ok(report)
}

/// Steps `learner` until it ends or `keep_going` says stop.
fn drive<S: RlSolver, E: Evaluator>(
    mut learner: Learner<S, E>,
    observe: &mut dyn FnMut(&Snapshot),
    keep_going: &mut dyn FnMut() -> bool,
) -> Result<LearnerReport, Error> {
    loop {
        if !keep_going() {
            let mut report = learner.report()?;
            report.outcome = Some(Outcome::Stopped);
            return Ok(report);
        }
        let step = learner.step()?;
        observe(&learner.snapshot()?);
        if let Step::Done(_) = step {
            return learner.report();
        }
    }
}
