//! Durability as an evaluator port: [`Replayed`] answers a resumed run's questions from its
//! record, in order, and asks and saves only what is new, one question at a time, so each
//! answer is saved before the next question is asked. A learner is deterministic given its
//! answers, so one resumed through it asks the evaluator nothing twice.

use crate::ports::{Evaluator, PolicySolution, PortError};
use crate::problem::Query;
use irle_common::Verdict;
use irle_common::wire::AskProgress;

/// A callback that makes the questions asked so far durable, with the identity of the judge
/// that answered them (if it declared one).
pub type Journal = Box<dyn FnMut(&[Query], Option<u64>) -> Result<(), String>>;

/// An evaluator port that replays recorded answers before asking its inner evaluator.
pub struct Replayed<E> {
    inner: E,
    recorded: Vec<Query>,
    queries: Vec<Query>,
    journal: Option<Journal>,
    /// How far the learner is, as it last said (the bound on questions to come).
    progress: AskProgress,
    /// The judge that gave the recorded and new answers, once known.
    judge: Option<u64>,
}

impl<E: Evaluator> Replayed<E> {
    /// Replays `recorded` (answered by `judge`, if known), then asks `inner`, saving every
    /// question with `journal`; an answer from another judge is refused.
    pub fn new(
        inner: E,
        recorded: Vec<Query>,
        judge: Option<u64>,
        journal: Option<Journal>,
    ) -> Self {
        Self {
            inner,
            recorded,
            queries: Vec::new(),
            journal,
            progress: AskProgress::default(),
            judge,
        }
    }

    /// The inner evaluator.
    pub fn inner(&self) -> &E {
        &self.inner
    }

    /// Every question so far, replayed ones included, in order.
    pub fn queries(&self) -> &[Query] {
        &self.queries
    }
}

impl<E: Evaluator> Evaluator for Replayed<E> {
    fn set_progress(&mut self, progress: AskProgress) {
        self.progress = progress;
    }

    fn judge(&self) -> Option<u64> {
        self.judge
    }

    /// One question at a time, in order, so each is checked against the record.
    fn compare_attempt(
        &mut self,
        pairs: &[(&PolicySolution, &PolicySolution)],
        _attempt: u32,
    ) -> Result<Vec<Verdict>, PortError> {
        pairs
            .iter()
            .map(|(first, second)| self.replay_one(first, second))
            .collect()
    }
}

impl<E: Evaluator> Replayed<E> {
    /// Notes the judge of the answer just given: an error if it is another than the recorded
    /// answers' (a replaced evaluator), so that answer is never entered.
    fn same_judge(&mut self) -> Result<(), PortError> {
        match (self.judge, self.inner.judge()) {
            (Some(before), Some(now)) if before != now => {
                Err(crate::ports::judge_changed("the evaluator", before, now))
            }
            (_, Some(now)) => {
                self.judge = Some(now);
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// The recorded answer to the next question, or the evaluator's if the record ends there.
    fn replay_one(
        &mut self,
        first: &PolicySolution,
        second: &PolicySolution,
    ) -> Result<Verdict, PortError> {
        let index = self.queries.len();
        let (first_mu, second_mu) = (first.mu.as_slice(), second.mu.as_slice());
        let verdict = match self.recorded.get(index) {
            Some(recorded) if recorded.first_mu == first_mu && recorded.second_mu == second_mu => {
                Verdict::from_code(recorded.verdict as i64)?
            }
            Some(_) => {
                return Err(format!(
                    "the resumed run's question {} differs from the recorded one (other \
                     settings, seed or model than the recorded run?)",
                    index + 1
                )
                .into());
            }
            None => {
                // Each question is asked alone: it comes after every one answered so far.
                self.inner.set_progress(AskProgress {
                    answered: index as u32,
                    ..self.progress
                });
                let verdict = self.inner.compare(first, second)?;
                self.same_judge()?;
                verdict
            }
        };
        self.queries.push(Query {
            iteration: index as u32 + 1,
            first_weights: Vec::new(),
            second_weights: Vec::new(),
            first_mu: first_mu.to_vec(),
            second_mu: second_mu.to_vec(),
            verdict: verdict.code(),
        });
        if index >= self.recorded.len()
            && let Some(journal) = &mut self.journal
        {
            journal(&self.queries, self.judge)?;
        }
        Ok(verdict)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use irle_common::FeatureExpectations;

    fn policy(mu: &[f64]) -> PolicySolution {
        PolicySolution {
            policy_id: 0,
            mu: FeatureExpectations::new(mu.to_vec()).unwrap(),
            eval: 0.0,
            actions: Vec::new(),
        }
    }

    /// Counts the questions that reach it; prefers the larger first component.
    struct Counting(usize);

    impl Evaluator for Counting {
        fn compare_attempt(
            &mut self,
            pairs: &[(&PolicySolution, &PolicySolution)],
            _: u32,
        ) -> Result<Vec<Verdict>, PortError> {
            self.0 += pairs.len();
            Ok(pairs
                .iter()
                .map(|(first, second)| {
                    let d = first.mu.as_slice()[0] - second.mu.as_slice()[0];
                    if d > 0.0 {
                        Verdict::PreferFirst
                    } else {
                        Verdict::PreferSecond
                    }
                })
                .collect())
        }
    }

    /// Recorded answers are replayed (even when the evaluator would now say otherwise), new
    /// questions are asked and journalled, and a question that differs from the record is an
    /// error, not a silent re-ask.
    #[test]
    fn replays_the_record_then_asks_and_refuses_a_diverging_run() {
        let saved = std::rc::Rc::new(std::cell::RefCell::new(0usize));
        let seen = saved.clone();
        let journal: Journal = Box::new(move |queries, _| {
            *seen.borrow_mut() = queries.len();
            Ok(())
        });
        let (a, b, c) = (
            policy(&[1.0, 0.0]),
            policy(&[0.0, 1.0]),
            policy(&[0.5, 0.5]),
        );
        let mut first = Replayed::new(Counting(0), Vec::new(), None, None);
        first.compare(&a, &b).unwrap();
        let mut record = first.queries().to_vec();
        record[0].verdict = -1;
        let mut resumed = Replayed::new(Counting(0), record.clone(), None, Some(journal));
        assert_eq!(resumed.compare(&a, &b).unwrap(), Verdict::PreferSecond);
        assert_eq!((resumed.inner().0, *saved.borrow()), (0, 0));
        assert_eq!(resumed.compare(&a, &c).unwrap(), Verdict::PreferFirst);
        assert_eq!((resumed.inner().0, *saved.borrow()), (1, 2));
        let mut diverging = Replayed::new(Counting(0), record, None, None);
        assert!(diverging.compare(&b, &c).is_err());
        assert_eq!(diverging.inner().0, 0);
    }

    /// An evaluator whose answers come from judge `.0` (prefers the larger first component).
    struct Judged(u64);

    impl Evaluator for Judged {
        fn compare_attempt(
            &mut self,
            pairs: &[(&PolicySolution, &PolicySolution)],
            attempt: u32,
        ) -> Result<Vec<Verdict>, PortError> {
            Counting(0).compare_attempt(pairs, attempt)
        }

        fn judge(&self) -> Option<u64> {
            Some(self.0)
        }
    }

    /// Answers recorded from one judge are never continued by another: its answer is refused
    /// (not journalled), naming both; the same judge goes on, and the journal records it.
    #[test]
    fn an_answer_from_another_judge_is_refused_and_not_journalled() {
        let saved = std::rc::Rc::new(std::cell::RefCell::new((0usize, None)));
        let seen = saved.clone();
        let journal = move || -> Journal {
            let seen = seen.clone();
            Box::new(move |queries, judge| {
                *seen.borrow_mut() = (queries.len(), judge);
                Ok(())
            })
        };
        let (a, b) = (policy(&[1.0, 0.0]), policy(&[0.0, 1.0]));
        let mut other = Replayed::new(Judged(2), Vec::new(), Some(1), Some(journal()));
        let error = other.compare(&a, &b).unwrap_err().to_string();
        assert!(
            error.contains(&format!("{:016x}", 1)) && error.contains(&format!("{:016x}", 2)),
            "{error}"
        );
        assert_eq!(
            *saved.borrow(),
            (0, None),
            "the other judge's answer was saved"
        );
        let mut same = Replayed::new(Judged(1), Vec::new(), Some(1), Some(journal()));
        same.compare(&a, &b).unwrap();
        assert_eq!(*saved.borrow(), (1, Some(1)));
        let mut first = Replayed::new(Judged(7), Vec::new(), None, Some(journal()));
        first.compare(&a, &b).unwrap();
        assert_eq!((first.judge(), saved.borrow().1), (Some(7), Some(7)));
    }
}
