//! Majority voting: an evaluator port that asks each question until one verdict leads every
//! other by a margin, so an evaluator who errs now and then (noise, a person's slip) rarely
//! gets a wrong answer into the learner's constraints.
//!
//! Asking until a lead of `m` is a sequential test: with an error rate p per answer, a wrong
//! verdict wins with probability about (p / (1 - p))^m (1.4e-3 for p = 0.1, m = 3), at about
//! m / (1 - 2p) askings per question.

use crate::ports::{Evaluator, PolicySolution, PortError};
use irle_common::Verdict;

/// Askings of one question after which the most frequent verdict is taken, lead or not.
pub const MAX_ASKINGS_PER_LEAD: u32 = 8;

/// An evaluator port that repeats each question until one verdict leads by `lead` answers.
pub struct MajorityVote<E: Evaluator> {
    inner: E,
    lead: u32,
    /// Every question put to the evaluator, repetitions included.
    pub askings: usize,
    /// Questions whose first answer was outvoted.
    pub outvoted: usize,
}

impl<E: Evaluator> MajorityVote<E> {
    /// Wraps `inner`; `lead` 1 asks every question once (no voting).
    pub fn new(inner: E, lead: u32) -> Self {
        Self {
            inner,
            lead: lead.max(1),
            askings: 0,
            outvoted: 0,
        }
    }

    /// The evaluator underneath.
    pub fn inner(&self) -> &E {
        &self.inner
    }
}

/// Tallies of one question's answers, by verdict code + 1 (so -1, 0, 1 index 0, 1, 2).
#[derive(Debug, Clone, Copy, Default)]
struct Tally([u32; 3]);

impl Tally {
    fn add(&mut self, verdict: Verdict) {
        self.0[(verdict.code() + 1) as usize] += 1;
    }

    /// The verdict leading every other by at least `lead`, if any.
    fn leader(&self, lead: u32) -> Option<Verdict> {
        (0..3).find_map(|i| {
            let others = (0..3).filter(|j| *j != i).map(|j| self.0[j]).max()?;
            (self.0[i] >= others + lead)
                .then(|| Verdict::from_code(i as i64 - 1).ok())
                .flatten()
        })
    }

    /// The most frequent verdict; indifference on a tie between preferences.
    fn plurality(&self) -> Verdict {
        let best = self.0.iter().copied().max().unwrap_or(0);
        match (self.0[0] == best, self.0[2] == best) {
            (true, false) => Verdict::PreferSecond,
            (false, true) => Verdict::PreferFirst,
            _ => Verdict::Indifferent,
        }
    }
}

impl<E: Evaluator> Evaluator for MajorityVote<E> {
    fn set_progress(&mut self, progress: irle_common::wire::AskProgress) {
        self.inner.set_progress(progress)
    }

    fn judge(&self) -> Option<u64> {
        self.inner.judge()
    }

    /// One vote per pair; the vote numbers its own askings, so a repeated vote (an outer
    /// `attempt`) is the same vote.
    fn compare_attempt(
        &mut self,
        pairs: &[(&PolicySolution, &PolicySolution)],
        _attempt: u32,
    ) -> Result<Vec<Verdict>, PortError> {
        let mut tallies = vec![Tally::default(); pairs.len()];
        let mut first_answers = vec![None; pairs.len()];
        let mut decided: Vec<Option<Verdict>> = vec![None; pairs.len()];
        let max_askings = self.lead * MAX_ASKINGS_PER_LEAD;
        for attempt in 0..max_askings {
            let open: Vec<usize> = (0..pairs.len()).filter(|i| decided[*i].is_none()).collect();
            if open.is_empty() {
                break;
            }
            let asked: Vec<_> = open.iter().map(|i| pairs[*i]).collect();
            let answers = self.inner.compare_attempt(&asked, attempt)?;
            if answers.len() != asked.len() {
                return Err(format!(
                    "asked {} questions, got {} answers",
                    asked.len(),
                    answers.len()
                )
                .into());
            }
            self.askings += asked.len();
            for (i, verdict) in open.into_iter().zip(answers) {
                tallies[i].add(verdict);
                first_answers[i].get_or_insert(verdict);
                decided[i] = tallies[i].leader(self.lead);
            }
        }
        let verdicts: Vec<Verdict> = decided
            .iter()
            .zip(&tallies)
            .map(|(d, t)| d.unwrap_or_else(|| t.plurality()))
            .collect();
        self.outvoted += verdicts
            .iter()
            .zip(&first_answers)
            .filter(|(v, f)| f.is_some_and(|f| f != **v))
            .count();
        Ok(verdicts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use irle_common::FeatureExpectations;

    /// Answers from a script, one per asking, recording the attempts it was given.
    struct Scripted(Vec<Verdict>, Vec<u32>);

    impl Evaluator for Scripted {
        fn compare_attempt(
            &mut self,
            pairs: &[(&PolicySolution, &PolicySolution)],
            attempt: u32,
        ) -> Result<Vec<Verdict>, PortError> {
            self.1.push(attempt);
            Ok(pairs.iter().map(|_| self.0.remove(0)).collect())
        }
    }

    fn solution() -> PolicySolution {
        PolicySolution {
            policy_id: 1,
            mu: FeatureExpectations::new(vec![1.0]).unwrap(),
            eval: 0.0,
            actions: Vec::new(),
        }
    }

    #[test]
    fn a_question_is_repeated_until_one_verdict_leads_by_the_margin() {
        use Verdict::*;
        let script = vec![PreferSecond, PreferFirst, PreferFirst, PreferFirst];
        let mut vote = MajorityVote::new(Scripted(script, Vec::new()), 2);
        let s = solution();
        assert_eq!(vote.compare(&s, &s).unwrap(), PreferFirst);
        assert_eq!((vote.askings, vote.outvoted), (4, 1));
        assert_eq!(
            vote.inner().1,
            vec![0, 1, 2, 3],
            "each repetition has its number"
        );
    }

    #[test]
    fn a_lead_of_one_asks_once_and_an_endless_tie_takes_indifference() {
        use Verdict::*;
        let mut once = MajorityVote::new(Scripted(vec![PreferSecond], Vec::new()), 1);
        let s = solution();
        assert_eq!(once.compare(&s, &s).unwrap(), PreferSecond);
        assert_eq!(once.askings, 1);
        let flip_flop: Vec<Verdict> = (0..16)
            .map(|i| {
                if i % 2 == 0 {
                    PreferFirst
                } else {
                    PreferSecond
                }
            })
            .collect();
        let mut tied = MajorityVote::new(Scripted(flip_flop, Vec::new()), 2);
        assert_eq!(tied.compare(&s, &s).unwrap(), Indifferent);
        assert_eq!(
            tied.askings, 16,
            "gives up after lead x {MAX_ASKINGS_PER_LEAD} askings"
        );
    }
}
