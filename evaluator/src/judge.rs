//! Judges: whatever decides a verdict for a question, behind one trait, so the `verdict`
//! service can serve a linear, a noisy or a human evaluator alike.

use crate::{Error, LinearEvaluator};
use irle_common::wire::VerdictQuestion;
use irle_common::{SplitMix64, Verdict};

/// Decides verdicts for the `verdict` service.
pub trait Judge {
    /// The number of features this judge expects, if it has one.
    fn n_features(&self) -> Option<usize>;
    /// The verdict on `question`, or why there is none.
    fn judge(&mut self, question: &VerdictQuestion) -> Result<Verdict, Error>;

    /// The questions waiting behind the next one, by asking learner and robot.
    fn waiting(&mut self, waiting: &[Waiting]) {
        let _ = waiting;
    }

    /// [`Judge::judge`] for a judge that takes its time (a person): `waiting` tells, whenever
    /// called, what waits behind the question now, newcomers included.
    fn judge_watching(
        &mut self,
        question: &VerdictQuestion,
        waiting: &mut dyn FnMut() -> Vec<Waiting>,
    ) -> Result<Verdict, Error> {
        let _ = waiting;
        self.judge(question)
    }

    /// Makes every answer given so far durable; called before any of them is sent.
    fn commit(&mut self) -> Result<(), Error> {
        Ok(())
    }

    /// Who this judge is, the same across restarts: a fingerprint of a program's parameters,
    /// of a person's answer log; 0 when there is nothing to tell one judge from another.
    fn identity(&self) -> u64 {
        0
    }

    /// Tells whoever answers that their last answer could not be saved (`message` says why
    /// and where) and that the question is asked again; a program has no one to tell.
    fn not_saved(&mut self, message: &str) {
        let _ = message;
    }
}

/// A judge's identity from the words that make it what it is (never 0, which declares none).
pub fn fingerprint(words: &[u64]) -> u64 {
    irle_common::wire::fnv1a64(words.iter().flat_map(|w| w.to_le_bytes())).max(1)
}

/// Who answers a judge's questions. Chosen once, where the judge is set up, it decides how
/// the `verdict` service serves the judge and how the judge's answer log syncs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answerer {
    /// A program whose verdict is a function of the question (the linear and the seeded
    /// noisy evaluators): asking again costs nothing.
    Program,
    /// A program whose answers cost time (`--think-ms`, a person's pace for demos and tests).
    Costly,
    /// Whoever answers on a stream at their own pace (`--stdin`): one question at a time,
    /// no deadline.
    Stream,
    /// A person at a screen (`--human`, `--web`): questions queued fairly, the queue shown,
    /// no deadline.
    Person,
}

impl Answerer {
    /// Whether answers may take any time: the service declares it, and learners put no
    /// deadline on them.
    pub fn takes_any_time(self) -> bool {
        matches!(self, Answerer::Stream | Answerer::Person)
    }

    /// Whether each answer costs something to get again, so a log makes it durable at once
    /// rather than with its batch.
    pub fn is_costly(self) -> bool {
        self != Answerer::Program
    }
}

/// A question in the queue behind the one being answered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Waiting {
    /// The asking learner.
    pub learner: String,
    /// Its robot.
    pub robot: String,
    /// How long it has waited.
    pub waited: std::time::Duration,
}

impl Judge for LinearEvaluator {
    fn n_features(&self) -> Option<usize> {
        Some(self.weights().len())
    }

    fn judge(&mut self, question: &VerdictQuestion) -> Result<Verdict, Error> {
        self.verdict(&question.first, &question.second)
    }

    fn identity(&self) -> u64 {
        let mut words = vec![
            u64::from_le_bytes(*b"linear\0\0"),
            self.indifference().to_bits(),
        ];
        words.extend(self.weights().as_slice().iter().map(|w| w.to_bits()));
        fingerprint(&words)
    }
}

/// A linear evaluator that answers wrongly with a given probability.
///
/// Whether a question is flipped depends only on the seed and the question (both mu and the
/// attempt), never on who asks or in what order, so runs repeat whatever the scheduling and a
/// repeated asking (a higher attempt) is an independent draw.
#[derive(Debug, Clone)]
pub struct NoisyEvaluator {
    /// The honest evaluator underneath.
    pub inner: LinearEvaluator,
    /// Probability of answering the opposite (or, for indifference, a random preference).
    pub noise: f64,
    /// The seed of the flips.
    pub seed: u64,
}

impl Judge for NoisyEvaluator {
    fn n_features(&self) -> Option<usize> {
        self.inner.n_features()
    }

    fn identity(&self) -> u64 {
        fingerprint(&[self.inner.identity(), self.noise.to_bits(), self.seed])
    }

    fn judge(&mut self, question: &VerdictQuestion) -> Result<Verdict, Error> {
        let honest = self.inner.judge(question)?;
        let mut key = self.seed ^ u64::from(question.attempt).rotate_left(17);
        for v in question
            .first
            .as_slice()
            .iter()
            .chain(question.second.as_slice())
        {
            key = key.rotate_left(7) ^ v.to_bits();
        }
        let mut rng = SplitMix64::new(key);
        if rng.next_f64() >= self.noise {
            return Ok(honest);
        }
        Ok(match honest {
            Verdict::Indifferent if rng.below(2) == 0 => Verdict::PreferFirst,
            Verdict::Indifferent => Verdict::PreferSecond,
            other => other.reversed(),
        })
    }
}

/// A judge that takes a fixed time to think before each answer (a person's pace, for demos,
/// benchmarks and fault tests).
pub struct Paced<J: Judge> {
    /// The judge that answers.
    pub inner: J,
    /// The pause before each answer.
    pub think: std::time::Duration,
}

impl<J: Judge> Judge for Paced<J> {
    fn n_features(&self) -> Option<usize> {
        self.inner.n_features()
    }

    fn waiting(&mut self, waiting: &[Waiting]) {
        self.inner.waiting(waiting)
    }

    fn judge(&mut self, question: &VerdictQuestion) -> Result<Verdict, Error> {
        std::thread::sleep(self.think);
        self.inner.judge(question)
    }

    fn judge_watching(
        &mut self,
        question: &VerdictQuestion,
        waiting: &mut dyn FnMut() -> Vec<Waiting>,
    ) -> Result<Verdict, Error> {
        std::thread::sleep(self.think);
        self.inner.judge_watching(question, waiting)
    }

    fn commit(&mut self) -> Result<(), Error> {
        self.inner.commit()
    }

    fn identity(&self) -> u64 {
        self.inner.identity()
    }

    fn not_saved(&mut self, message: &str) {
        self.inner.not_saved(message)
    }
}

impl<'a> Judge for Box<dyn Judge + 'a> {
    fn n_features(&self) -> Option<usize> {
        (**self).n_features()
    }

    fn judge(&mut self, question: &VerdictQuestion) -> Result<Verdict, Error> {
        (**self).judge(question)
    }

    fn judge_watching(
        &mut self,
        question: &VerdictQuestion,
        waiting: &mut dyn FnMut() -> Vec<Waiting>,
    ) -> Result<Verdict, Error> {
        (**self).judge_watching(question, waiting)
    }

    fn waiting(&mut self, waiting: &[Waiting]) {
        (**self).waiting(waiting)
    }

    fn commit(&mut self) -> Result<(), Error> {
        (**self).commit()
    }

    fn identity(&self) -> u64 {
        (**self).identity()
    }

    fn not_saved(&mut self, message: &str) {
        (**self).not_saved(message)
    }
}
