//! Judges: whatever decides a verdict for a question, behind one trait, so the `verdict`
//! service can serve a linear, a noisy or a human evaluator alike.

use crate::{Error, LinearEvaluator};
use irle_common::wire::VerdictQuestion;
use irle_common::{SplitMix64, Verdict};
use std::io::{BufRead, Write};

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
}

/// A judge that shows each question on a writer (one JSON line) and reads the verdict from a
/// reader: `1` (prefer the first), `-1` or `2` (prefer the second), `0` or `=` (indifferent).
pub struct StreamJudge<R: BufRead, W: Write> {
    input: R,
    output: W,
    n_features: Option<usize>,
}

impl<R: BufRead, W: Write> StreamJudge<R, W> {
    /// A judge over `input` and `output`; `n_features` is checked when given.
    pub fn new(input: R, output: W, n_features: Option<usize>) -> Self {
        Self {
            input,
            output,
            n_features,
        }
    }
}

impl<R: BufRead, W: Write> Judge for StreamJudge<R, W> {
    fn n_features(&self) -> Option<usize> {
        self.n_features
    }

    fn judge(&mut self, question: &VerdictQuestion) -> Result<Verdict, Error> {
        let shown = serde_json::json!({
            "learner": question.learner,
            "robot": question.robot,
            "query_id": question.query_id,
            "first": question.first.as_slice(),
            "second": question.second.as_slice(),
            "answer": "1 = first, -1 or 2 = second, 0 or = indifferent",
        });
        let io = |e: std::io::Error| Error::Judge(format!("terminal: {e}"));
        writeln!(self.output, "{shown}").map_err(io)?;
        self.output.flush().map_err(io)?;
        loop {
            let mut line = String::new();
            if self.input.read_line(&mut line).map_err(io)? == 0 {
                return Err(Error::Judge(
                    "standard input closed before an answer".into(),
                ));
            }
            match line.trim() {
                "1" => return Ok(Verdict::PreferFirst),
                "-1" | "2" => return Ok(Verdict::PreferSecond),
                "0" | "=" => return Ok(Verdict::Indifferent),
                other => {
                    writeln!(self.output, "{}", serde_json::json!({"error": format!("{other:?} is not 1, -1, 2, 0 or =; answer again")})).map_err(io)?;
                    self.output.flush().map_err(io)?;
                }
            }
        }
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
}
