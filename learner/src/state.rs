//! Durable learner state: every question asked and its answer, so an interrupted learner can
//! resume without asking the evaluator anything twice.
//!
//! The file is a header, `IRLESTAT`, the format version (u32), the payload's length (u64) and
//! its FNV-1a checksum (u64), little-endian, then the payload: bincode 2 (standard
//! configuration) of [`LearnerState`]. Any damage (a flipped bit, a cut, another file) is
//! refused as [`Error::StateDamaged`], never read as answers. It is written atomically: a
//! temporary file created owner-only (0600) is written, flushed to disk, and renamed over the
//! old one, so a crash leaves either the old or the new state, never a torn one.
//!
//! [`open`] prepares a run's durability: the answers to resume from and the [`Journal`] that
//! saves every new one; [`shared_answers`] reads the answers of finished learners.

use crate::Error;
use crate::constraint::Constraint;
use crate::problem::{Query, answer_constraints};
use crate::replay::Journal;
use crate::sign::WeightSign;
use irle_common::files;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The state file format this build writes.
pub const STATE_VERSION: u32 = 5;

/// The format before the seed was recorded, still read: its runs drew from each strategy's
/// own seed, which a seed of `None` still means.
const UNSEEDED_VERSION: u32 = 4;

/// The format before the judge was recorded, still read (its answers' judge is then unknown,
/// and the first live answer's judge is taken for it).
const UNJUDGED_VERSION: u32 = 3;

/// The format before the sign was recorded, still read: an answer does not depend on the
/// sign the learner assumed, so its answers resume any learner of the same setup.
const UNSIGNED_VERSION: u32 = 2;

/// The first bytes of every state file of this format.
const MAGIC: &[u8; 8] = b"IRLESTAT";
/// Magic, version, length and checksum.
const HEADER_LEN: usize = 8 + 4 + 8 + 8;

/// The payload's checksum.
fn checksum(bytes: &[u8]) -> u64 {
    irle_common::wire::fnv1a64(bytes.iter().copied())
}

/// What a learner persists.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnerState {
    /// [`STATE_VERSION`].
    pub version: u32,
    /// The learner's name.
    pub learner: String,
    /// Its robot.
    pub robot: String,
    /// The evaluator it asks.
    pub evaluator: String,
    /// Its strategy.
    pub strategy: String,
    /// Its number of features.
    pub n_features: u32,
    /// The signs it was told (`WeightSign::name`); `None` in a file of the older format.
    pub sign: Option<String>,
    /// Every question asked so far, with its answer, in order.
    pub queries: Vec<Query>,
    /// The identity of the judge that gave those answers, if it declared one.
    pub judge: Option<u64>,
    /// The seed of the learner's draws it was given (`None`: its strategy's own).
    pub seed: Option<u64>,
}

/// The fields every format of the file begins with.
#[derive(Deserialize)]
struct Setup {
    version: u32,
    learner: String,
    robot: String,
    evaluator: String,
    strategy: String,
    n_features: u32,
}

/// [`LearnerState`] as format 4 wrote it, without the seed.
#[derive(Deserialize)]
struct UnseededState {
    setup: Setup,
    sign: Option<String>,
    queries: Vec<Query>,
    judge: Option<u64>,
}

/// [`LearnerState`] as format 3 wrote it, without the judge.
#[derive(Deserialize)]
struct UnjudgedState {
    setup: Setup,
    sign: Option<String>,
    queries: Vec<Query>,
}

/// [`LearnerState`] as format 2 wrote it, without the sign.
#[derive(Deserialize)]
struct UnsignedState {
    setup: Setup,
    queries: Vec<Query>,
}

impl UnseededState {
    /// The same state in this format, drawn from its strategy's own seed.
    fn seeded(self) -> LearnerState {
        let setup = self.setup;
        LearnerState {
            version: STATE_VERSION,
            learner: setup.learner,
            robot: setup.robot,
            evaluator: setup.evaluator,
            strategy: setup.strategy,
            n_features: setup.n_features,
            sign: self.sign,
            queries: self.queries,
            judge: self.judge,
            seed: None,
        }
    }
}

impl UnjudgedState {
    /// The same state in format 4's shape, its judge unknown.
    fn judged(self) -> UnseededState {
        UnseededState {
            setup: self.setup,
            sign: self.sign,
            queries: self.queries,
            judge: None,
        }
    }
}

impl UnsignedState {
    /// The same state in format 3's shape, its sign unknown.
    fn signed(self) -> UnjudgedState {
        UnjudgedState {
            setup: self.setup,
            sign: None,
            queries: self.queries,
        }
    }
}

impl LearnerState {
    /// Whether a run of `other`'s setup may resume from this state (the sign is compared only
    /// where both record one).
    pub fn same_setup(&self, other: &LearnerState) -> bool {
        let signs = match (&self.sign, &other.sign) {
            (Some(a), Some(b)) => a == b,
            _ => true,
        };
        signs
            && (
                &self.learner,
                &self.robot,
                &self.evaluator,
                &self.strategy,
                self.n_features,
                self.seed,
            ) == (
                &other.learner,
                &other.robot,
                &other.evaluator,
                &other.strategy,
                other.n_features,
                other.seed,
            )
    }

    /// A short description of the setup, for mismatch messages.
    pub fn setup(&self) -> String {
        let sign = self.sign.as_deref().unwrap_or("not recorded");
        let seed = self
            .seed
            .map_or("the strategy's own".to_string(), |s| s.to_string());
        format!(
            "learner {} (robot {}, evaluator {}, strategy {}, {}, sign {sign}, seed {seed})",
            self.learner,
            self.robot,
            self.evaluator,
            self.strategy,
            irle_common::cli::count(self.n_features as usize, "feature")
        )
    }
}

/// Writes `state` to `path` atomically, owner-only.
pub fn save(path: &Path, state: &LearnerState) -> Result<(), Error> {
    let io = |source| Error::StateIo {
        path: path.to_path_buf(),
        source,
    };
    let payload =
        bincode::serde::encode_to_vec(state, bincode::config::standard()).map_err(|e| {
            Error::StateFormat {
                path: path.to_path_buf(),
                reason: e.to_string(),
            }
        })?;
    let bytes = frame(STATE_VERSION, &payload);
    files::write_in_one_step(path, &[&bytes]).map_err(io)
}

/// The file's bytes: the header for `payload` of format `version`, then the payload.
fn frame(version: u32, payload: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(HEADER_LEN + payload.len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&version.to_le_bytes());
    bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&checksum(payload).to_le_bytes());
    bytes.extend_from_slice(payload);
    bytes
}

/// The `N` bytes of `bytes` at `at` (the caller has checked the length).
fn word<const N: usize>(bytes: &[u8], at: usize) -> [u8; N] {
    let mut word = [0u8; N];
    word.copy_from_slice(&bytes[at..at + N]);
    word
}

/// The format version and payload of a state file's bytes, or what is wrong with them.
fn payload(bytes: &[u8]) -> Result<(u32, &[u8]), String> {
    if bytes.len() < HEADER_LEN || &bytes[..8] != MAGIC {
        return Err("no irle learner state header (an older irle's file, or another file)".into());
    }
    let version = u32::from_le_bytes(word(bytes, 8));
    if ![
        STATE_VERSION,
        UNSEEDED_VERSION,
        UNJUDGED_VERSION,
        UNSIGNED_VERSION,
    ]
    .contains(&version)
    {
        return Err(format!("it is version {version}"));
    }
    let length = u64::from_le_bytes(word(bytes, 12));
    let body = &bytes[HEADER_LEN..];
    if length != body.len() as u64 {
        return Err(format!(
            "the header says {length} bytes follow, the file has {}",
            body.len()
        ));
    }
    if u64::from_le_bytes(word(bytes, 20)) != checksum(body) {
        return Err("its checksum does not match (a changed or damaged byte)".into());
    }
    Ok((version, body))
}

/// The state in `body`, a payload of format `version`, and the bytes it used.
fn decode(version: u32, body: &[u8]) -> Result<(LearnerState, usize), String> {
    let config = bincode::config::standard();
    if version == STATE_VERSION {
        return bincode::serde::decode_from_slice(body, config).map_err(|e| e.to_string());
    }
    let decoded = |e: bincode::error::DecodeError| e.to_string();
    let (old, used): (UnseededState, usize) = match version {
        UNSEEDED_VERSION => bincode::serde::decode_from_slice(body, config).map_err(decoded)?,
        UNJUDGED_VERSION => {
            let (old, used): (UnjudgedState, usize) =
                bincode::serde::decode_from_slice(body, config).map_err(decoded)?;
            (old.judged(), used)
        }
        _ => {
            let (old, used): (UnsignedState, usize) =
                bincode::serde::decode_from_slice(body, config).map_err(decoded)?;
            (old.signed().judged(), used)
        }
    };
    if old.setup.version != version {
        return Err(format!("it says version {}", old.setup.version));
    }
    Ok((old.seeded(), used))
}

/// Reads a state file written by [`save`]: a damaged one is [`Error::StateDamaged`].
pub fn load(path: &Path) -> Result<LearnerState, Error> {
    let limit = irle_common::files::limits::LEARNER_STATE;
    let bytes = irle_common::files::read_limited(path, limit, "a learner state file").map_err(
        |source| Error::StateIo {
            path: path.to_path_buf(),
            source,
        },
    )?;
    let damaged = |reason: String| Error::StateDamaged {
        path: path.to_path_buf(),
        reason,
    };
    let (version, body) = payload(&bytes).map_err(damaged)?;
    let (state, used) = decode(version, body).map_err(damaged)?;
    if used != body.len() {
        return Err(damaged(format!("{} trailing bytes", body.len() - used)));
    }
    if state.version != STATE_VERSION {
        return Err(damaged(format!("it says version {}", state.version)));
    }
    Ok(state)
}

/// The answers a run resumes from, and the journal that saves every new one to `path` as
/// `fresh` with them.
pub struct Record {
    /// The answers recorded by an earlier, interrupted run, in asking order.
    pub recorded: Vec<Query>,
    /// The identity of the judge that gave them, if it declared one.
    pub judge: Option<u64>,
    /// Saves every question so far after each new answer.
    pub journal: Journal,
}

/// Opens the state file `path` for a run whose setup is `fresh`: with `resume`, the answers it
/// holds (a damaged file is set aside as `<path>.damaged` and the run starts over; a file of
/// another setup is refused); without, nothing, and a file already there is refused, so a
/// fresh run never overwrites a state.
pub fn open(path: &Path, resume: bool, fresh: LearnerState) -> Result<Record, Error> {
    let (recorded, judge) = if resume {
        match load(path) {
            Err(Error::StateDamaged { reason, .. }) => {
                set_aside_damaged(path, &reason)?;
                (Vec::new(), None)
            }
            loaded => {
                let saved = loaded?;
                if !saved.same_setup(&fresh) {
                    return Err(Error::StateMismatch {
                        path: path.to_path_buf(),
                        saved: saved.setup(),
                        current: fresh.setup(),
                    });
                }
                tracing::info!(
                    "resuming with {} from {}",
                    irle_common::cli::count(saved.queries.len(), "recorded answer"),
                    path.display()
                );
                (saved.queries, saved.judge)
            }
        }
    } else if path.exists() {
        return Err(Error::StateExists(path.to_path_buf()));
    } else {
        (Vec::new(), None)
    };
    check_writable(path)?;
    Ok(Record {
        recorded,
        judge,
        journal: journal(path, fresh),
    })
}

/// Fails unless a state can be saved at `path`, so a run that could not keep its answers
/// stops before it asks anyone: makes and removes the temporary file a save writes first.
fn check_writable(path: &Path) -> Result<(), Error> {
    let io = |source| Error::StateIo {
        path: path.to_path_buf(),
        source,
    };
    let temporary = files::temporary(path);
    files::create_owner_only(&temporary).map_err(io)?;
    std::fs::remove_file(&temporary).map_err(io)
}

/// Saves the learner's answers to `path` after each one, as `fresh` with them.
fn journal(path: &Path, fresh: LearnerState) -> Journal {
    let path = path.to_path_buf();
    Box::new(move |queries, judge| {
        let state = LearnerState {
            queries: queries.to_vec(),
            judge,
            ..fresh.clone()
        };
        save(&path, &state).map_err(|e| e.to_string())
    })
}

/// Keeps a damaged state file as `<path>.damaged` (never read as answers) and says what that
/// costs: the learner starts over, and its evaluator answers every question it logged from its
/// log (the launcher's evaluators log every answer), so a person is not asked them again.
fn set_aside_damaged(path: &Path, reason: &str) -> Result<(), Error> {
    let aside = files::sibling(path, "damaged");
    std::fs::rename(path, &aside).map_err(|source| Error::StateIo {
        path: path.to_path_buf(),
        source,
    })?;
    tracing::warn!(
        "{} is damaged ({reason}): none of its answers are used; kept as {}. Starting over: \
         the evaluator answers the questions in its answer log without asking again",
        path.display(),
        aside.display()
    );
    Ok(())
}

/// The constraints of the answers saved by the finished learners of `paths` (for the same
/// `evaluator` and `n_features`), in the order given: a shared answer pool; and the judge that
/// gave them, which must be `judge` (this learner's own saved answers') when both are known.
pub fn shared_answers(
    paths: &[std::path::PathBuf],
    evaluator: &str,
    n_features: usize,
    sign: &WeightSign,
    judge: Option<u64>,
) -> Result<(Vec<Constraint>, Option<u64>), Error> {
    let signs = sign.of(n_features).map_err(Error::Unsupported)?;
    let (mut prior, mut judge) = (Vec::new(), judge);
    for path in paths {
        let saved = load(path)?;
        match (judge, saved.judge) {
            (Some(ours), Some(theirs)) if ours != theirs => {
                return Err(Error::SharedJudges {
                    path: path.clone(),
                    theirs,
                    ours,
                });
            }
            (None, theirs) => judge = theirs,
            _ => {}
        }
        if saved.evaluator != evaluator || saved.n_features as usize != n_features {
            return Err(Error::SharedMismatch {
                path: path.clone(),
                saved: (saved.evaluator, saved.n_features as usize),
                wanted: (evaluator.to_string(), n_features),
            });
        }
        prior.extend(answer_constraints(&saved.queries, &signs));
    }
    Ok((prior, judge))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> LearnerState {
        let query = Query {
            iteration: 1,
            first_weights: vec![-1.0, 0.0],
            second_weights: vec![0.0, -1.0],
            first_mu: vec![1.0, 2.0],
            second_mu: vec![2.0, 1.0],
            verdict: -1,
        };
        LearnerState {
            version: STATE_VERSION,
            learner: "l".into(),
            robot: "r".into(),
            evaluator: "e".into(),
            strategy: "paper".into(),
            n_features: 2,
            sign: Some("negative".into()),
            queries: vec![query],
            judge: Some(0x1234),
            seed: Some(3),
        }
    }

    /// The fields of format 3 (no judge, no seed), saying `version`; format 4 adds the judge
    /// after them.
    #[derive(Serialize)]
    struct Unjudged(
        u32,
        String,
        String,
        String,
        String,
        u32,
        Option<String>,
        Vec<Query>,
    );

    /// `saved`'s fields of format 3, saying `version`.
    fn unjudged(saved: &LearnerState, version: u32) -> Unjudged {
        Unjudged(
            version,
            saved.learner.clone(),
            saved.robot.clone(),
            saved.evaluator.clone(),
            saved.strategy.clone(),
            saved.n_features,
            saved.sign.clone(),
            saved.queries.clone(),
        )
    }

    /// A file of format 3 (no judge) is read, its judge unknown.
    #[test]
    fn a_state_of_format_3_is_read_without_its_judge() {
        let saved = state();
        let loaded = load_written(UNJUDGED_VERSION, &unjudged(&saved, UNJUDGED_VERSION));
        assert_eq!(
            loaded,
            LearnerState {
                judge: None,
                seed: None,
                ..saved
            }
        );
    }

    /// A file of format 4 (no seed) is read as drawn from its strategy's own seed, so it
    /// resumes a learner given no seed and is refused to one given another.
    #[test]
    fn a_state_of_format_4_is_read_as_drawn_from_the_strategys_own_seed() {
        let saved = state();
        let old = (unjudged(&saved, UNSEEDED_VERSION), saved.judge);
        let loaded = load_written(UNSEEDED_VERSION, &old);
        let own = LearnerState {
            seed: None,
            ..saved.clone()
        };
        assert_eq!(loaded, own);
        assert!(loaded.same_setup(&own) && !loaded.same_setup(&saved));
        assert!(saved.setup().contains("seed 3"), "{}", saved.setup());
    }

    /// `old` written as a state file of format `version`, and read back.
    fn load_written(version: u32, old: &impl Serialize) -> LearnerState {
        let payload = bincode::serde::encode_to_vec(old, bincode::config::standard()).unwrap();
        let dir =
            std::env::temp_dir().join(format!("irle-state-v{version}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("old.state");
        std::fs::write(&path, frame(version, &payload)).unwrap();
        let loaded = load(&path).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        loaded
    }

    /// A file of format 2 (no sign) is read, and resumes a learner of any sign of its setup.
    #[test]
    fn a_state_of_the_older_format_is_read_without_its_sign() {
        #[derive(Serialize)]
        struct Unsigned(u32, String, String, String, String, u32, Vec<Query>);
        let saved = state();
        let old = Unsigned(
            UNSIGNED_VERSION,
            saved.learner.clone(),
            saved.robot.clone(),
            saved.evaluator.clone(),
            saved.strategy.clone(),
            saved.n_features,
            saved.queries.clone(),
        );
        let loaded = load_written(UNSIGNED_VERSION, &old);
        assert_eq!(
            (loaded.sign.as_deref(), &loaded.queries),
            (None, &saved.queries)
        );
        // Format 2 drew from the strategy's own seed, as a learner given none does.
        let any = LearnerState {
            sign: Some("any".into()),
            seed: None,
            ..saved.clone()
        };
        let negative = LearnerState {
            seed: None,
            ..saved.clone()
        };
        assert!(loaded.same_setup(&any) && !negative.same_setup(&any));
    }

    #[test]
    fn state_round_trips_owner_only_and_refuses_damage() {
        let dir = std::env::temp_dir().join(format!("irle-state-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("learner.state");
        save(&path, &state()).unwrap();
        assert_eq!(load(&path).unwrap(), state());
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(
            std::fs::metadata(&path).unwrap().permissions().mode() & 0o777,
            0o600
        );
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        assert!(matches!(load(&path), Err(Error::StateDamaged { .. })));
        std::fs::write(&path, b"garbage").unwrap();
        assert!(matches!(load(&path), Err(Error::StateDamaged { .. })));
        // Every single flipped bit, the verdict's included, is refused, never read.
        for bit in 0..bytes.len() * 8 {
            let mut flipped = bytes.clone();
            flipped[bit / 8] ^= 1 << (bit % 8);
            std::fs::write(&path, &flipped).unwrap();
            assert!(
                matches!(load(&path), Err(Error::StateDamaged { .. })),
                "bit {bit} flipped was read as {:?}",
                load(&path)
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A state that cannot be saved stops the run before its first question, leaving nothing
    /// behind where it can be saved.
    #[test]
    fn a_state_that_cannot_be_saved_is_refused_before_anything_is_asked() {
        let missing = std::env::temp_dir()
            .join(format!("irle-state-missing-{}", std::process::id()))
            .join("learner.state");
        let refused = open(&missing, false, state()).err().expect("no directory");
        assert!(matches!(refused, Error::StateIo { .. }), "{refused}");
        assert!(
            refused.to_string().starts_with("the learner's state "),
            "{refused}"
        );
        let dir = std::env::temp_dir().join(format!("irle-state-fresh-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("learner.state");
        let record = open(&path, false, state()).unwrap();
        assert!(record.recorded.is_empty());
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            0,
            "left a file behind"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
