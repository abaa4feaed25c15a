//! The evaluator's answer log: every answered question appended to a checksummed file, so a
//! restarted evaluator answers a repeated question the same way without asking its judge (a
//! person) again.
//!
//! Each record is `[u32 length][u64 FNV-1a checksum of the payload][payload]`, little-endian,
//! the payload a bincode 2 (standard) [`AnsweredQuestion`]. On opening, records are replayed in
//! order; a torn or damaged last record (a crash mid-append) is detected by its length or
//! checksum, dropped, and cut off the file, never misread.

use crate::Error;
use crate::judge::Judge;
use irle_common::Verdict;
use irle_common::wire::VerdictQuestion;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fs::File;
use std::io::{Read, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;
use std::time::Instant;

/// One logged answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnsweredQuestion {
    /// The asking learner.
    pub learner: String,
    /// Its query id.
    pub query_id: u64,
    /// mu'.
    pub first: Vec<f64>,
    /// mu''.
    pub second: Vec<f64>,
    /// 0 for the first asking of this pair, n for its n-th repetition.
    pub attempt: u32,
    /// The verdict code, 1, 0 or -1.
    pub verdict: i8,
    /// How long the judge took, in microseconds.
    pub micros: u64,
}

fn checksum(bytes: &[u8]) -> u64 {
    irle_common::wire::fnv1a64(bytes.iter().copied())
}

/// The first bytes of every answer log; a file without them is not one (or is older).
const MAGIC: &[u8; 8] = b"IRLELOG2";

/// What identifies a question: both mu (bit patterns) and the attempt.
type Key = (Vec<u64>, Vec<u64>, u32);

fn key(first: &[f64], second: &[f64], attempt: u32) -> Key {
    (
        first.iter().map(|v| v.to_bits()).collect(),
        second.iter().map(|v| v.to_bits()).collect(),
        attempt,
    )
}

/// A judge whose answers are logged and, for questions answered before, replayed.
pub struct LoggedJudge<J: Judge> {
    inner: J,
    file: File,
    /// Answers by (mu', mu'', attempt), from the log and this session.
    known: HashMap<Key, Verdict>,
    /// Records replayed from the log when it was opened.
    pub replayed: usize,
    /// Whether a torn last record was dropped when the log was opened.
    pub dropped_torn_record: bool,
    /// Records written since the last sync (a pure judge's answers are synced per batch).
    unsynced: bool,
}

/// The whole records of a log's bytes (after the header) and where they end; a torn or damaged
/// last record ends the list. A record with a good checksum that does not decode is an error,
/// not a torn record: answers are never cut off because they were misread.
fn parse_records(
    bytes: &[u8],
    path: &Path,
) -> Result<(Vec<(AnsweredQuestion, Verdict)>, usize), Error> {
    let (mut records, mut offset) = (Vec::new(), MAGIC.len());
    let bad = |n: usize, e: &dyn std::fmt::Display| {
        Error::Judge(format!("answer log {}: record {n}: {e}", path.display()))
    };
    while let Some(header) = bytes.get(offset..offset + 12) {
        let length = u32::from_le_bytes(header[0..4].try_into().unwrap_or([0; 4])) as usize;
        let sum = u64::from_le_bytes(header[4..12].try_into().unwrap_or([0; 8]));
        let Some(payload) = bytes.get(offset + 12..offset + 12 + length) else {
            break;
        };
        if checksum(payload) != sum {
            break;
        }
        let n = records.len() + 1;
        let (record, _) = bincode::serde::decode_from_slice::<AnsweredQuestion, _>(
            payload,
            bincode::config::standard(),
        )
        .map_err(|e| bad(n, &e))?;
        let verdict = Verdict::from_code(record.verdict as i64).map_err(|e| bad(n, &e))?;
        records.push((record, verdict));
        offset += 12 + length;
    }
    Ok((records, offset))
}

/// Every whole answer recorded in the log at `path`, in order (for audits and tests).
pub fn read_log(path: &Path) -> Result<Vec<AnsweredQuestion>, Error> {
    let bytes = std::fs::read(path)
        .map_err(|e| Error::Judge(format!("answer log {}: {e}", path.display())))?;
    if !bytes.starts_with(MAGIC) {
        return Err(Error::Judge(format!(
            "{} is not an irle answer log of this version",
            path.display()
        )));
    }
    Ok(parse_records(&bytes, path)?
        .0
        .into_iter()
        .map(|(record, _)| record)
        .collect())
}

impl<J: Judge> LoggedJudge<J> {
    /// Opens (or creates, owner-only) the log at `path`, replays it, and wraps `inner`.
    pub fn open(inner: J, path: &Path) -> Result<Self, Error> {
        let io = |e: std::io::Error| Error::Judge(format!("answer log {}: {e}", path.display()));
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .append(true)
            .create(true)
            .mode(0o600)
            .open(path)
            .map_err(io)?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(io)?;
        if bytes.len() < MAGIC.len() && MAGIC.starts_with(&bytes) {
            // Empty, or a crash while the header was written: nothing was answered yet.
            file.set_len(0).map_err(io)?;
            bytes.clear();
            file.write_all(MAGIC)
                .and_then(|_| file.sync_data())
                .map_err(io)?;
            bytes.extend(MAGIC);
        } else if !bytes.starts_with(MAGIC) {
            return Err(Error::Judge(format!(
                "{} is not an irle answer log of this version (it does not start with {:?}); \
                 move it aside to start a new one",
                path.display(),
                String::from_utf8_lossy(MAGIC)
            )));
        }
        let (records, offset) = parse_records(&bytes, path)?;
        let mut known = HashMap::new();
        for (record, verdict) in &records {
            known.insert(key(&record.first, &record.second, record.attempt), *verdict);
        }
        let replayed = records.len();
        let dropped_torn_record = offset < bytes.len();
        if dropped_torn_record {
            file.set_len(offset as u64).map_err(io)?;
        }
        Ok(Self {
            inner,
            file,
            known,
            replayed,
            dropped_torn_record,
            unsynced: false,
        })
    }

    fn append(&mut self, record: &AnsweredQuestion) -> Result<(), Error> {
        let payload = bincode::serde::encode_to_vec(record, bincode::config::standard())
            .map_err(|e| Error::Judge(format!("answer log: {e}")))?;
        let mut frame = Vec::with_capacity(12 + payload.len());
        frame.extend((payload.len() as u32).to_le_bytes());
        frame.extend(checksum(&payload).to_le_bytes());
        frame.extend(payload);
        self.file
            .write_all(&frame)
            .map_err(|e| Error::Judge(format!("answer log: {e}")))?;
        self.unsynced = true;
        // A person's answer is durable at once; a pure judge's with its batch (`commit`).
        if self.inner.pure() {
            Ok(())
        } else {
            self.sync()
        }
    }

    /// Syncs the records written since the last sync.
    fn sync(&mut self) -> Result<(), Error> {
        if self.unsynced {
            self.file
                .sync_data()
                .map_err(|e| Error::Judge(format!("answer log: {e}")))?;
            self.unsynced = false;
        }
        Ok(())
    }
}

impl<J: Judge> Judge for LoggedJudge<J> {
    fn n_features(&self) -> Option<usize> {
        self.inner.n_features()
    }

    fn interactive(&self) -> bool {
        self.inner.interactive()
    }

    fn waiting(&mut self, waiting: &[crate::judge::Waiting]) {
        self.inner.waiting(waiting)
    }

    fn pure(&self) -> bool {
        self.inner.pure()
    }

    fn commit(&mut self) -> Result<(), Error> {
        self.inner.commit()?;
        self.sync()
    }

    fn durable(&self) -> bool {
        true
    }

    fn judge(&mut self, question: &VerdictQuestion) -> Result<Verdict, Error> {
        self.decide(question, None)
    }

    fn judge_watching(
        &mut self,
        question: &VerdictQuestion,
        waiting: &mut dyn FnMut() -> Vec<crate::judge::Waiting>,
    ) -> Result<Verdict, Error> {
        self.decide(question, Some(waiting))
    }
}

impl<J: Judge> LoggedJudge<J> {
    /// The logged answer, else the inner judge's (watching the queue if `waiting` is given),
    /// appended to the log.
    fn decide(
        &mut self,
        question: &VerdictQuestion,
        waiting: Option<&mut dyn FnMut() -> Vec<crate::judge::Waiting>>,
    ) -> Result<Verdict, Error> {
        let (a, b, attempt) = key(
            question.first.as_slice(),
            question.second.as_slice(),
            question.attempt,
        );
        if let Some(verdict) = self.known.get(&(a.clone(), b.clone(), attempt)) {
            return Ok(*verdict);
        }
        if let Some(verdict) = self.known.get(&(b.clone(), a.clone(), attempt)) {
            return Ok(verdict.reversed());
        }
        let started = Instant::now();
        let verdict = match waiting {
            Some(waiting) => self.inner.judge_watching(question, waiting)?,
            None => self.inner.judge(question)?,
        };
        let record = AnsweredQuestion {
            learner: question.learner.clone(),
            query_id: question.query_id,
            first: question.first.as_slice().to_vec(),
            second: question.second.as_slice().to_vec(),
            attempt,
            verdict: verdict.code(),
            micros: started.elapsed().as_micros() as u64,
        };
        // Written now; durable before anyone is told it (at once, or at `commit`).
        self.append(&record)?;
        self.known.insert((a, b, attempt), verdict);
        Ok(verdict)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::LinearEvaluator;
    use irle_common::{FeatureExpectations, Weights};

    /// Counts how often it is asked.
    struct Counting(LinearEvaluator, usize);
    impl Judge for Counting {
        fn n_features(&self) -> Option<usize> {
            Some(2)
        }
        fn judge(&mut self, question: &VerdictQuestion) -> Result<Verdict, Error> {
            self.1 += 1;
            self.0.verdict(&question.first, &question.second)
        }
    }

    fn question(id: u64, a: f64, b: f64) -> VerdictQuestion {
        let mu = |v: f64| FeatureExpectations::new(vec![v, 1.0]).unwrap();
        VerdictQuestion {
            learner: "l".into(),
            robot: "r".into(),
            query_id: id,
            first: mu(a),
            second: mu(b),
            policy_ids: (0, 0),
            attempt: 0,
            actions: (Vec::new(), Vec::new()),
            progress: irle_common::wire::AskProgress::default(),
        }
    }

    #[test]
    fn answers_survive_a_restart_and_a_torn_record_is_dropped() {
        let dir = std::env::temp_dir().join(format!("irle-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("answers.log");
        let _ = std::fs::remove_file(&path);
        let evaluator = || {
            Counting(
                LinearEvaluator::new(Weights::new(vec![1.0, 0.0]).unwrap()),
                0,
            )
        };
        let mut judge = LoggedJudge::open(evaluator(), &path).unwrap();
        for (id, (a, b)) in [(1.0, 2.0), (3.0, 1.0), (5.0, 4.0)].into_iter().enumerate() {
            judge.judge(&question(id as u64, a, b)).unwrap();
        }
        assert_eq!(judge.inner.1, 3);
        drop(judge);
        // A crash in the middle of the next append leaves half a record.
        let mut file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap();
        file.write_all(&[40, 0, 0, 0, 1, 2, 3]).unwrap();
        drop(file);
        let mut judge = LoggedJudge::open(evaluator(), &path).unwrap();
        assert_eq!((judge.replayed, judge.dropped_torn_record), (3, true));
        // Repeated questions, in either order, are answered from the log.
        assert_eq!(
            judge.judge(&question(9, 1.0, 2.0)).unwrap(),
            Verdict::PreferSecond
        );
        assert_eq!(
            judge.judge(&question(10, 1.0, 3.0)).unwrap(),
            Verdict::PreferSecond
        );
        assert_eq!(
            judge.judge(&question(12, 7.0, 8.0)).unwrap(),
            Verdict::PreferSecond
        );
        assert_eq!(
            judge.judge(&question(11, 2.0, 1.0)).unwrap(),
            Verdict::PreferFirst
        );
        assert_eq!(judge.inner.1, 1, "only the new question reached the judge");
        drop(judge);
        let judge = LoggedJudge::open(evaluator(), &path).unwrap();
        assert_eq!(
            (judge.replayed, judge.dropped_torn_record),
            (4, false),
            "the new answer was appended after the cut"
        );
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(
            std::fs::metadata(&path).unwrap().permissions().mode() & 0o777,
            0o600
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A pure judge's answers are written as they come and synced once per batch (`commit`);
    /// a restart replays them all.
    #[test]
    fn a_pure_judges_batch_is_committed_together_and_replayed() {
        let dir = std::env::temp_dir().join(format!("irle-log-pure-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("answers.log");
        let _ = std::fs::remove_file(&path);
        let linear = || LinearEvaluator::new(Weights::new(vec![1.0, 0.0]).unwrap());
        let mut judge = LoggedJudge::open(linear(), &path).unwrap();
        assert!(judge.pure());
        for id in 0..3 {
            judge.judge(&question(id, id as f64, 1.5)).unwrap();
        }
        assert!(
            judge.unsynced,
            "a pure judge's answers wait for the batch's commit"
        );
        judge.commit().unwrap();
        assert!(!judge.unsynced);
        drop(judge);
        let judge = LoggedJudge::open(linear(), &path).unwrap();
        assert_eq!((judge.replayed, judge.dropped_torn_record), (3, false));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
