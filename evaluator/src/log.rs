//! The evaluator's answer log: every answered question appended to a checksummed file, so a
//! restarted evaluator answers a repeated question the same way without asking its judge (a
//! person) again.
//!
//! Each record is `[u32 length][u64 FNV-1a checksum of the payload][payload]`, little-endian,
//! the payload a bincode 2 (standard) [`AnsweredQuestion`]. On opening, records are replayed in
//! order; a torn or damaged last record (a crash mid-append) is detected by its length or
//! checksum, dropped, and cut off the file, never misread. Damage in the middle costs only the
//! records it touched: the reader skips to the next whole record, the damaged file is kept as
//! `<log>.damaged` and the log rewritten with every whole record. A new log is created with its
//! header in one step, so an empty log is damage, refused with its path.
//!
//! The header is `IRLELOG3`, the identity of the judge whose answers the log holds (0 for a
//! person or another judge without a fingerprint of its own) and a checksum of both, so a log is
//! never replayed as the answers of another judge. A log of the version before (`IRLELOG2`,
//! no judge recorded), or one whose header is damaged (the damaged file kept beside it), is
//! taken as the opening judge's and rewritten with its identity.

use crate::Error;
use crate::judge::{Answerer, Judge};
use irle_common::Verdict;
use irle_common::files::{sibling, write_in_one_step};
use irle_common::wire::VerdictQuestion;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fs::File;
use std::io::Write;
use std::os::fd::AsRawFd;
use std::os::unix::fs::MetadataExt;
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
const MAGIC: &[u8; 8] = b"IRLELOG3";

/// The first bytes of the answer logs of the version before, which record no judge.
const MAGIC_NO_JUDGE: &[u8; 8] = b"IRLELOG2";

/// The header's length: the magic, the judge's identity and the checksum of both.
const HEADER_LEN: usize = 24;

/// The header of a log of `judge`'s answers.
fn header(judge: u64) -> [u8; HEADER_LEN] {
    let mut bytes = [0u8; HEADER_LEN];
    bytes[..8].copy_from_slice(MAGIC);
    bytes[8..16].copy_from_slice(&judge.to_le_bytes());
    let sum = checksum(&bytes[..16]);
    bytes[16..].copy_from_slice(&sum.to_le_bytes());
    bytes
}

/// Whose answers a log's header says the log holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Recorded {
    /// This judge's.
    Judge(u64),
    /// It does not say: a log of the version before.
    NoJudge,
    /// It cannot say: the header is damaged (the records after it may be whole).
    Damaged,
}

/// What a log's header says, and where its records start.
fn read_header(bytes: &[u8], path: &Path) -> Result<(Recorded, usize), Error> {
    if bytes.starts_with(MAGIC_NO_JUDGE) {
        return Ok((Recorded::NoJudge, MAGIC_NO_JUDGE.len()));
    }
    let refused = |what: String| {
        Error::Judge(format!(
            "{} {what}; move it aside to start a new one",
            path.display()
        ))
    };
    if !bytes.starts_with(MAGIC) {
        return Err(refused(match bytes.is_empty() {
            true => "is empty, but a new log is created with its header in one step, so \
                     answers it held are gone"
                .to_string(),
            false => format!(
                "is not an irle answer log of this version (it does not start with {:?})",
                String::from_utf8_lossy(MAGIC)
            ),
        }));
    }
    let Some(head) = bytes.get(..HEADER_LEN) else {
        return Ok((Recorded::Damaged, bytes.len()));
    };
    let mut judge = [0u8; 8];
    judge.copy_from_slice(&head[8..16]);
    let judge = u64::from_le_bytes(judge);
    match head == header(judge) {
        true => Ok((Recorded::Judge(judge), HEADER_LEN)),
        false => Ok((Recorded::Damaged, HEADER_LEN)),
    }
}

/// A judge's identity in words for a message.
fn describe(judge: u64) -> String {
    match judge {
        0 => "a person (or a judge with no fingerprint of its own)".to_string(),
        judge => format!("judge {judge:016x}"),
    }
}

/// The pause after an answer that could not be saved, before the question is asked again.
const NOT_SAVED_PAUSE: std::time::Duration = std::time::Duration::from_secs(1);

/// The largest answer log read (a person answers far fewer questions).
const ANSWER_LOG_LIMIT: u64 = 1 << 30;

/// Creates a new log of `judge`'s answers at `path` holding only its header, in one step, so
/// an empty log is never one this code made.
fn create(path: &Path, judge: u64) -> std::io::Result<()> {
    write_in_one_step(path, &[&header(judge)])
}

/// Writes the log at `path` anew, in one step: the header of `judge` and every whole record of
/// `parsed` (read from `bytes`).
fn rewrite(path: &Path, bytes: &[u8], parsed: &Parsed, judge: u64) -> std::io::Result<()> {
    let header = header(judge);
    let mut parts: Vec<&[u8]> = vec![&header];
    parts.extend(parsed.frames.iter().map(|frame| &bytes[frame.clone()]));
    write_in_one_step(path, &parts)
}

/// Keeps the damaged log as `<path>.damaged` and writes in its place the header of `judge` and
/// every whole record, in one step; damage between the records is logged with where it was.
fn repair(path: &Path, bytes: &[u8], parsed: &Parsed, judge: u64) -> std::io::Result<()> {
    let where_: Vec<String> = parsed
        .damaged
        .iter()
        .map(|r| format!("bytes {}..{}", r.start, r.end))
        .collect();
    let kept = sibling(path, "damaged");
    // The person's answers stay theirs alone, damaged or not.
    write_in_one_step(&kept, &[bytes])?;
    rewrite(path, bytes, parsed, judge)?;
    if !where_.is_empty() {
        tracing::warn!(
            "answer log {}: damaged at {}; the records there are lost (their questions may be \
             asked again), the {} whole records around them are kept; the damaged file is kept \
             as {}",
            path.display(),
            where_.join(", "),
            parsed.records.len(),
            kept.display()
        );
    }
    Ok(())
}

/// The log at `path`, opened to append and locked for as long as the file is open: another
/// evaluator appending to it (or writing it anew) would cut records, or lose them. A lock on a
/// file that another evaluator has since replaced at `path` (made or written anew at the same
/// moment) is let go and taken again on the new one. An evaluator that is ending (its restart
/// comes at once) is given [`irle_ipc::IN_USE_GRACE`].
fn open_locked(path: &Path) -> Result<std::fs::File, Error> {
    let failed = |e: std::io::Error| Error::Judge(format!("answer log {}: {e}", path.display()));
    let identity = |m: std::fs::Metadata| (m.dev(), m.ino());
    let started = Instant::now();
    loop {
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(failed)?;
        // SAFETY: flock(2) on a descriptor this function owns; the lock ends when it is closed.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
            let held = file.metadata().map(identity).map_err(failed)?;
            if std::fs::metadata(path).map(identity).map_err(failed)? == held {
                return Ok(file);
            }
        } else if started.elapsed() >= irle_ipc::IN_USE_GRACE {
            return Err(Error::Judge(format!(
                "answer log {} is in use by another evaluator; each needs a log of its own \
                 (--log; for irle reproduce or experiment, another --state-dir)",
                path.display()
            )));
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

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
    /// Who answers: a costly answer is synced at once, a program's with its batch.
    answerer: Answerer,
    /// The log's absolute path, named in every error and the source of a person's identity.
    path: std::path::PathBuf,
    file: File,
    /// Answers by (mu', mu'', attempt), from the log and this session.
    known: HashMap<Key, Verdict>,
    /// Records replayed from the log when it was opened.
    pub replayed: usize,
    /// Whether a torn last record was dropped when the log was opened.
    pub dropped_torn_record: bool,
    /// Bytes of damage skipped in the middle of the log when it was opened (0: none).
    pub damaged_bytes: usize,
    /// Records written since the last sync (a program's answers are synced per batch).
    unsynced: bool,
}

/// What reading a log's records found: the records, where the last whole one ends, and the
/// byte ranges skipped as damaged between whole records.
struct Parsed {
    records: Vec<(AnsweredQuestion, Verdict)>,
    /// The byte ranges of each whole record, in order.
    frames: Vec<std::ops::Range<usize>>,
    end: usize,
    damaged: Vec<std::ops::Range<usize>>,
}

/// The record framed at `offset`, if a whole one with a good checksum starts there.
fn frame_at(bytes: &[u8], offset: usize) -> Option<(&[u8], usize)> {
    let header = bytes.get(offset..offset.checked_add(12)?)?;
    let length = u32::from_le_bytes(header[0..4].try_into().ok()?) as usize;
    let sum = u64::from_le_bytes(header[4..12].try_into().ok()?);
    let end = offset.checked_add(12)?.checked_add(length)?;
    let payload = bytes.get(offset + 12..end)?;
    (checksum(payload) == sum).then_some((payload, end))
}

/// The whole records of a log's bytes (after the header). Damage in the middle (a record whose
/// checksum fails with whole records after it) is skipped to the next whole record, so it costs
/// only the records it touched; a torn or damaged last record ends the list. A record with a
/// good checksum that does not decode is an error, not damage: answers are never dropped
/// because they were misread.
fn parse_records(bytes: &[u8], start: usize, path: &Path) -> Result<Parsed, Error> {
    let mut parsed = Parsed {
        records: Vec::new(),
        frames: Vec::new(),
        end: start,
        damaged: Vec::new(),
    };
    let bad = |n: usize, e: &dyn std::fmt::Display| {
        Error::Judge(format!("answer log {}: record {n}: {e}", path.display()))
    };
    let mut offset = start;
    while offset < bytes.len() {
        let Some((payload, end)) = frame_at(bytes, offset) else {
            // Damage: the next offset where a whole record starts, if any.
            match (offset + 1..bytes.len()).find(|o| frame_at(bytes, *o).is_some()) {
                Some(next) => {
                    parsed.damaged.push(offset..next);
                    offset = next;
                    continue;
                }
                None => break,
            }
        };
        let n = parsed.records.len() + 1;
        let (record, _) = bincode::serde::decode_from_slice::<AnsweredQuestion, _>(
            payload,
            bincode::config::standard(),
        )
        .map_err(|e| bad(n, &e))?;
        let verdict = Verdict::from_code(record.verdict as i64).map_err(|e| bad(n, &e))?;
        parsed.records.push((record, verdict));
        parsed.frames.push(offset..end);
        offset = end;
        parsed.end = end;
    }
    Ok(parsed)
}

/// Every whole answer recorded in the log at `path`, in order (for audits and tests).
pub fn read_log(path: &Path) -> Result<Vec<AnsweredQuestion>, Error> {
    let bytes = std::fs::read(path)
        .map_err(|e| Error::Judge(format!("answer log {}: {e}", path.display())))?;
    let (_, start) = read_header(&bytes, path)?;
    Ok(parse_records(&bytes, start, path)?
        .records
        .into_iter()
        .map(|(record, _)| record)
        .collect())
}

impl<J: Judge> LoggedJudge<J> {
    /// Opens (or creates, owner-only) the log at `path`, replays it, and wraps `inner`, whose
    /// answers come from `answerer`. Damage in the middle is reported, the damaged original
    /// kept beside it as `<path>.damaged`, and the log rewritten with every whole record.
    pub fn open(inner: J, path: &Path, answerer: Answerer) -> Result<Self, Error> {
        let io = |e: std::io::Error| Error::Judge(format!("answer log {}: {e}", path.display()));
        let judge = inner.identity();
        if !path.exists() {
            create(path, judge).map_err(io)?;
        }
        let held = open_locked(path)?;
        let bytes = irle_common::files::read_limited(path, ANSWER_LOG_LIMIT, "an answer log")
            .map_err(io)?;
        let (recorded, start) = read_header(&bytes, path)?;
        if let Recorded::Judge(recorded) = recorded
            && recorded != judge
        {
            return Err(Error::Judge(format!(
                "answer log {} holds the answers of {}, but this evaluator is {} (other \
                 weights, noise or seed, or a person where a program answered, or the \
                 reverse): one judge's answers are never given as another's. Start it as \
                 the judge that made the log, give it a log of its own (--log; for irle \
                 reproduce or experiment, another --state-dir), or move {} aside to start a \
                 new one",
                path.display(),
                describe(recorded),
                describe(judge),
                path.display()
            )));
        }
        let parsed = parse_records(&bytes, start, path)?;
        let dropped_torn_record = parsed.end < bytes.len();
        let rewritten = Self::mend(path, &bytes, &parsed, recorded, judge).map_err(io)?;
        // A log written anew is another file: lock it before letting the old one go.
        let file = match rewritten {
            true => open_locked(path)?,
            false => held,
        };
        if !rewritten && parsed.end < bytes.len() {
            // A torn last record (a crash mid-append): cut it off.
            file.set_len(parsed.end as u64).map_err(io)?;
        }
        let mut known = HashMap::new();
        for (record, verdict) in &parsed.records {
            known.insert(key(&record.first, &record.second, record.attempt), *verdict);
        }
        let absolute = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
        Ok(Self {
            inner,
            answerer,
            path: absolute,
            file,
            known,
            replayed: parsed.records.len(),
            dropped_torn_record,
            damaged_bytes: parsed.damaged.iter().map(|r| r.len()).sum(),
            unsynced: false,
        })
    }

    /// Rewrites the log at `path` when it must be (damage in the middle or in the header, or
    /// a log of the version before), with the header of `judge`; whether it did. Whatever the
    /// header no longer tells is the opening judge's, said in the log.
    fn mend(
        path: &Path,
        bytes: &[u8],
        parsed: &Parsed,
        recorded: Recorded,
        judge: u64,
    ) -> std::io::Result<bool> {
        if recorded == Recorded::Damaged {
            tracing::warn!(
                "answer log {}: its header is damaged, so it cannot tell whose answers it holds; \
                 its {} whole answers are taken as those of {} (this evaluator); the damaged \
                 file is kept as {}",
                path.display(),
                parsed.records.len(),
                describe(judge),
                sibling(path, "damaged").display()
            );
        }
        if !parsed.damaged.is_empty() || recorded == Recorded::Damaged {
            repair(path, bytes, parsed, judge)?;
        } else if recorded == Recorded::NoJudge {
            rewrite(path, bytes, parsed, judge)?;
            tracing::info!(
                "answer log {}: an older irle's, which records no judge; its {} answers are \
                 taken as those of {}, and the log now says so",
                path.display(),
                parsed.records.len(),
                describe(judge)
            );
        } else {
            return Ok(false);
        }
        Ok(true)
    }

    /// An error of this log's file: its path and the operating system's reason.
    fn failed(&self, e: impl std::fmt::Display) -> Error {
        Error::Judge(format!("answer log {}: {e}", self.path.display()))
    }

    fn append(&mut self, record: &AnsweredQuestion) -> Result<(), Error> {
        let payload = bincode::serde::encode_to_vec(record, bincode::config::standard())
            .map_err(|e| self.failed(e))?;
        let mut frame = Vec::with_capacity(12 + payload.len());
        frame.extend((payload.len() as u32).to_le_bytes());
        frame.extend(checksum(&payload).to_le_bytes());
        frame.extend(payload);
        let before = self.file.metadata().map(|m| m.len());
        let written = match self.file.write_all(&frame) {
            Err(e) => Err(self.failed(e)),
            Ok(()) => {
                self.unsynced = true;
                // A costly answer is durable at once; a program's with its batch (`commit`).
                match self.answerer.is_costly() {
                    true => self.sync(),
                    false => Ok(()),
                }
            }
        };
        if let (Err(_), Ok(length)) = (&written, before) {
            // Whatever part of the record reached the file is cut off again, so the log
            // holds whole records only.
            let _ = self.file.set_len(length);
        }
        written
    }

    /// Syncs the records written since the last sync.
    fn sync(&mut self) -> Result<(), Error> {
        if self.unsynced {
            if let Err(e) = self.file.sync_data() {
                return Err(self.failed(e));
            }
            self.unsynced = false;
        }
        Ok(())
    }
}

impl<J: Judge> Judge for LoggedJudge<J> {
    fn n_features(&self) -> Option<usize> {
        self.inner.n_features()
    }

    fn waiting(&mut self, waiting: &[crate::judge::Waiting]) {
        self.inner.waiting(waiting)
    }

    fn commit(&mut self) -> Result<(), Error> {
        self.inner.commit()?;
        self.sync()
    }

    /// A program judge's own identity (its log only repeats it); a person's is the log's.
    fn identity(&self) -> u64 {
        match self.inner.identity() {
            0 => crate::judge::fingerprint(&[irle_common::wire::fnv1a64(
                self.path.as_os_str().as_encoded_bytes().iter().copied(),
            )]),
            program => program,
        }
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
        let mut waiting = waiting;
        loop {
            let started = Instant::now();
            let verdict = match waiting.as_mut() {
                Some(waiting) => self.inner.judge_watching(question, &mut **waiting)?,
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
            match self.append(&record) {
                Ok(()) => {
                    self.known.insert((a, b, attempt), verdict);
                    return Ok(verdict);
                }
                // A costly answer is never lost without a word: whoever gave it is told, and
                // the question stays open until an answer is saved.
                Err(error) if self.answerer.is_costly() => self.not_saved_again(&error),
                Err(error) => return Err(error),
            }
        }
    }

    /// Tells the judge its answer was not saved (`error` names the log) before it is asked
    /// again, after a pause, so a full disk is not asked in a tight loop.
    fn not_saved_again(&mut self, error: &Error) {
        let message = format!("not saved: {error}; you will be asked again");
        tracing::warn!("{message}");
        self.inner.not_saved(&message);
        std::thread::sleep(NOT_SAVED_PAUSE);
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

    /// A linear judge of 2 features that counts its questions.
    fn counting() -> Counting {
        Counting(
            LinearEvaluator::new(Weights::new(vec![1.0, 0.0]).unwrap()),
            0,
        )
    }

    /// A fresh directory for a test named `label`, and the log path in it.
    fn fresh(label: &str) -> (std::path::PathBuf, std::path::PathBuf) {
        let dir = std::env::temp_dir().join(format!("irle-log-{label}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("answers.log");
        (dir, path)
    }

    /// The message with which opening the log at `path` for `judge` is refused.
    fn refusal<J: Judge>(judge: J, path: &Path, answerer: Answerer) -> String {
        match LoggedJudge::open(judge, path, answerer) {
            Ok(_) => panic!("{} was opened, not refused", path.display()),
            Err(error) => error.to_string(),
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
    fn a_log_another_evaluator_holds_is_refused_and_free_once_it_ends() {
        let (dir, path) = fresh("held");
        let mut first = LoggedJudge::open(counting(), &path, Answerer::Costly).unwrap();
        first.judge(&question(1, 1.0, 2.0)).unwrap();
        let error = refusal(counting(), &path, Answerer::Costly);
        assert!(error.contains("in use by another evaluator"), "{error}");
        // Written anew (an older irle's log), it is held all the same.
        drop(first);
        let bytes = std::fs::read(&path).unwrap();
        let mut older = MAGIC_NO_JUDGE.to_vec();
        older.extend_from_slice(&bytes[HEADER_LEN..]);
        std::fs::write(&path, older).unwrap();
        let mut second = LoggedJudge::open(counting(), &path, Answerer::Costly).unwrap();
        let error = refusal(counting(), &path, Answerer::Costly);
        assert!(error.contains("in use by another evaluator"), "{error}");
        second.judge(&question(2, 3.0, 1.0)).unwrap();
        drop(second);
        let third = LoggedJudge::open(counting(), &path, Answerer::Costly).unwrap();
        assert_eq!(third.replayed, 2);
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn answers_survive_a_restart_and_a_torn_record_is_dropped() {
        let (dir, path) = fresh("restart");
        let evaluator = counting;
        let mut judge = LoggedJudge::open(evaluator(), &path, Answerer::Costly).unwrap();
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
        let mut judge = LoggedJudge::open(evaluator(), &path, Answerer::Costly).unwrap();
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
        let judge = LoggedJudge::open(evaluator(), &path, Answerer::Costly).unwrap();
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

    /// One flipped byte in the middle costs only the record it touched: the records after it
    /// are kept, the damage is counted, the damaged file kept (owner-only, as the log), and the
    /// log repaired.
    #[test]
    fn damage_in_the_middle_costs_only_the_record_it_touched() {
        let (dir, path) = fresh("damage");
        let evaluator = counting;
        let mut judge = LoggedJudge::open(evaluator(), &path, Answerer::Costly).unwrap();
        for id in 0..6 {
            judge.judge(&question(id, id as f64, 10.0)).unwrap();
        }
        drop(judge);
        let mut bytes = std::fs::read(&path).unwrap();
        let middle = bytes.len() / 2;
        bytes[middle] ^= 0x40;
        std::fs::write(&path, &bytes).unwrap();
        let mut judge = LoggedJudge::open(evaluator(), &path, Answerer::Costly).unwrap();
        assert_eq!(judge.replayed, 5, "one record lost, the others kept");
        assert!(judge.damaged_bytes > 0);
        use std::os::unix::fs::PermissionsExt;
        let kept = std::fs::metadata(dir.join("answers.log.damaged")).unwrap();
        assert_eq!(
            kept.permissions().mode() & 0o777,
            0o600,
            "the copy is owner-only"
        );
        for id in 0..6 {
            judge.judge(&question(id, id as f64, 10.0)).unwrap();
        }
        assert_eq!(judge.inner.1, 1, "only the lost answer is asked again");
        drop(judge);
        let judge = LoggedJudge::open(evaluator(), &path, Answerer::Costly).unwrap();
        assert_eq!((judge.replayed, judge.damaged_bytes), (6, 0), "repaired");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A log emptied to nothing is refused, with its path: a new log is never empty.
    #[test]
    fn an_emptied_log_is_refused() {
        let (dir, path) = fresh("empty");
        std::fs::write(&path, b"").unwrap();
        let error = refusal(counting(), &path, Answerer::Costly);
        assert!(error.contains("is empty"), "{error}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A log holds one judge's answers: another judge (other weights, or a person) is refused
    /// it, with both identities named, and the log is left as it was.
    #[test]
    fn a_log_is_never_replayed_as_another_judges_answers() {
        let (dir, path) = fresh("judge");
        let linear = |w: f64| LinearEvaluator::new(Weights::new(vec![w, -1.0]).unwrap());
        let mut judge = LoggedJudge::open(linear(1.0), &path, Answerer::Program).unwrap();
        judge.judge(&question(1, 1.0, 2.0)).unwrap();
        judge.commit().unwrap();
        drop(judge);
        let before = std::fs::read(&path).unwrap();
        let error = refusal(linear(2.0), &path, Answerer::Program);
        assert!(error.contains("holds the answers of judge"), "{error}");
        let error = refusal(counting(), &path, Answerer::Costly);
        assert!(error.contains("this evaluator is a person"), "{error}");
        assert_eq!(
            std::fs::read(&path).unwrap(),
            before,
            "the log is untouched"
        );
        let judge = LoggedJudge::open(linear(1.0), &path, Answerer::Program).unwrap();
        assert_eq!(judge.replayed, 1, "its own judge replays it");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A log of the version before (no judge recorded) is taken as the opening judge's and
    /// rewritten to say so; from then on another judge is refused it. A damaged header costs
    /// only what it held: the answers after it are kept, taken as the opening judge's, and the
    /// damaged file is kept beside.
    #[test]
    fn an_older_log_or_a_damaged_header_is_taken_as_the_opening_judges() {
        let (dir, path) = fresh("older");
        let mut judge = LoggedJudge::open(counting(), &path, Answerer::Costly).unwrap();
        judge.judge(&question(1, 1.0, 2.0)).unwrap();
        judge.judge(&question(2, 3.0, 2.0)).unwrap();
        drop(judge);
        let bytes = std::fs::read(&path).unwrap();
        let mut older = MAGIC_NO_JUDGE.to_vec();
        older.extend(&bytes[HEADER_LEN..]);
        std::fs::write(&path, &older).unwrap();
        let linear = LinearEvaluator::new(Weights::new(vec![1.0, 0.0]).unwrap());
        let judge = LoggedJudge::open(linear.clone(), &path, Answerer::Program).unwrap();
        assert_eq!((judge.replayed, judge.dropped_torn_record), (2, false));
        drop(judge);
        assert!(std::fs::read(&path).unwrap().starts_with(MAGIC));
        let error = refusal(counting(), &path, Answerer::Costly);
        assert!(
            error.contains("holds the answers of judge"),
            "the adopted log is the linear judge's: {error}"
        );
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[9] ^= 0x01;
        std::fs::write(&path, &bytes).unwrap();
        let judge = LoggedJudge::open(counting(), &path, Answerer::Costly).unwrap();
        assert_eq!(
            (judge.replayed, judge.damaged_bytes),
            (2, 0),
            "the answers are kept"
        );
        drop(judge);
        assert_eq!(
            std::fs::read(dir.join("answers.log.damaged")).unwrap(),
            bytes
        );
        let error = refusal(linear, &path, Answerer::Program);
        assert!(
            error.contains("this evaluator is judge"),
            "the mended log is the person's: {error}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A program's answers are written as they come and synced once per batch (`commit`); a
    /// costly answer is synced at once; a restart replays them all.
    #[test]
    fn a_programs_batch_is_committed_together_and_replayed() {
        let (dir, path) = fresh("pure");
        let linear = || LinearEvaluator::new(Weights::new(vec![1.0, 0.0]).unwrap());
        let mut judge = LoggedJudge::open(linear(), &path, Answerer::Program).unwrap();
        for id in 0..3 {
            judge.judge(&question(id, id as f64, 1.5)).unwrap();
        }
        assert!(
            judge.unsynced,
            "a program's answers wait for the batch's commit"
        );
        judge.commit().unwrap();
        assert!(!judge.unsynced);
        drop(judge);
        let mut judge = LoggedJudge::open(linear(), &path, Answerer::Costly).unwrap();
        assert_eq!((judge.replayed, judge.dropped_torn_record), (3, false));
        judge.judge(&question(3, 3.0, 1.5)).unwrap();
        assert!(
            !judge.unsynced,
            "a costly answer is synced before it is told"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
