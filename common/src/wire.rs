//! **API boundary.** The `#[repr(C)]` messages that cross process boundaries over iceoryx2.
//!
//! Every message is fixed-size and self-contained: no pointers, no host-local handles, so any
//! language with C structs (Python ctypes, C, C++) can read and write it, and a bridge can carry
//! it between hosts unchanged. `docs/protocol.md` documents the same layouts for non-Rust
//! implementers; a change here is a new [`PROTOCOL_VERSION`] and means redeploying every process.
//!
//! Layout rules, which break silently if ignored:
//! - fields are ordered so that no implicit padding is needed (4-byte fields in pairs, then
//!   8-byte fields, then arrays); explicit `_reserved` fields fill any gap;
//! - vectors are `[f64; MAX_FEATURES]` with the used length in `n_features`; unused entries are 0;
//! - names and messages are `[u8; N]`, UTF-8, zero-padded (no terminator needed when full);
//! - the `type_name` of each struct is what other languages must declare.
//!
//! Every message is validated on receipt ([`SolveRequest::decode`] and friends): version, length,
//! finiteness and ranges. A malformed message yields a [`Error`], never a panic.

use crate::{Error, FeatureExpectations, Verdict, Weights};
use iceoryx2::prelude::ZeroCopySend;

/// The protocol version every message carries; receivers refuse any other.
pub const PROTOCOL_VERSION: u32 = 5;
/// The largest number of features a message can carry.
pub const MAX_FEATURES: usize = 64;
/// The size of name fields (robot, learner).
pub const NAME_LEN: usize = 64;
/// The size of error-message fields.
pub const MESSAGE_LEN: usize = 192;

/// Status codes of responses. 0 is success; anything else comes with an error message.
pub mod status {
    /// The request was served.
    pub const OK: i32 = 0;
    /// The request's protocol version is not this receiver's.
    pub const BAD_VERSION: i32 = 1;
    /// A length field is out of range or does not match the receiver's model.
    pub const BAD_LENGTH: i32 = 2;
    /// A vector has a NaN or infinite component.
    pub const NOT_FINITE: i32 = 3;
    /// The request names a robot the simulator does not serve.
    pub const UNKNOWN_ROBOT: i32 = 4;
    /// The simulator or evaluator failed while serving a valid request.
    pub const FAILED: i32 = 5;
    /// A name field is not valid UTF-8 or not a valid identifier.
    pub const BAD_NAME: i32 = 6;
    /// The evaluator stopped before answering (never sent; the question stays open).
    pub const STOPPED: i32 = 7;
    /// The service has no server where the request went: a bridge's other host runs a
    /// simulator that serves `solve` but not `advantages`.
    pub const NOT_SERVED: i32 = 8;
}

/// Copies `text` into a zero-padded fixed field, cutting at a character boundary.
pub fn write_text<const N: usize>(text: &str) -> [u8; N] {
    let mut field = [0u8; N];
    let mut end = text.len().min(N);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    field[..end].copy_from_slice(&text.as_bytes()[..end]);
    field
}

/// Reads a zero-padded fixed text field.
pub fn read_text(field: &[u8]) -> Result<&str, Error> {
    let end = field.iter().position(|b| *b == 0).unwrap_or(field.len());
    std::str::from_utf8(&field[..end]).map_err(|_| Error::NameNotUtf8)
}

fn check_header(version: u32, n_features: u32) -> Result<usize, Error> {
    if version != PROTOCOL_VERSION {
        return Err(Error::Version { received: version });
    }
    if n_features == 0 || n_features as usize > MAX_FEATURES {
        return Err(Error::FeatureCount(n_features));
    }
    Ok(n_features as usize)
}

/// Policies of MDPs with at most this many states travel with their feature expectations (so
/// an evaluator can show the behaviour); larger ones travel as their fingerprint only.
pub const MAX_SHOWN_STATES: usize = 256;

/// A policy's action indices in a fixed field, if it is small enough to show.
fn write_actions(policy: &[u32]) -> [u16; MAX_SHOWN_STATES] {
    let mut field = [0u16; MAX_SHOWN_STATES];
    if policy.len() <= MAX_SHOWN_STATES && policy.iter().all(|a| *a < u16::MAX as u32) {
        for (slot, action) in field.iter_mut().zip(policy) {
            *slot = *action as u16;
        }
    }
    field
}

/// The first `n_states` actions of a field; empty when the policy is not shown (0 or too many).
fn read_actions(field: &[u16; MAX_SHOWN_STATES], n_states: u32) -> Vec<u16> {
    if n_states as usize > MAX_SHOWN_STATES {
        return Vec::new();
    }
    field[..n_states as usize].to_vec()
}

fn write_vector(values: &[f64]) -> [f64; MAX_FEATURES] {
    let mut field = [0.0; MAX_FEATURES];
    field[..values.len()].copy_from_slice(values);
    field
}

fn check_fits(n: usize) -> Result<u32, Error> {
    if n == 0 || n > MAX_FEATURES {
        return Err(Error::FeatureCount(n as u32));
    }
    Ok(n as u32)
}

/// simulator `solve` request: the preferred optimal policy of `robot` for `weights`, please.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("IrleSolveRequest")]
pub struct SolveRequest {
    /// Must be [`PROTOCOL_VERSION`].
    pub version: u32,
    /// The number of weights used in `weights`.
    pub n_features: u32,
    /// Chosen by the client; echoed in the response.
    pub request_id: u64,
    /// The client's wake-up token: the server notifies `<service>/responses/<token as 16 hex
    /// digits>` after answering (0: the shared `<service>/responses`). Set by the transport.
    pub reply_to: u64,
    /// The robot's name, UTF-8, zero-padded.
    pub robot: [u8; NAME_LEN],
    /// The asking learner's name, UTF-8, zero-padded (for traces and logs).
    pub learner: [u8; NAME_LEN],
    /// The weights w.
    pub weights: [f64; MAX_FEATURES],
}

/// simulator `solve` response.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("IrleSolveResponse")]
pub struct SolveResponse {
    /// [`PROTOCOL_VERSION`].
    pub version: u32,
    /// [`status::OK`] or an error code; on error `message` says why.
    pub status: i32,
    /// The request's id.
    pub request_id: u64,
    /// A stable 64-bit fingerprint of the policy (FNV-1a of its action indices).
    pub policy_id: u64,
    /// Eval = <w, mu> under the requested weights.
    pub eval: f64,
    /// The number of components used in `mu`.
    pub n_features: u32,
    /// The number of states of the robot's MDP.
    pub n_states: u32,
    /// Policy evaluations the solve took.
    pub policy_evaluations: u32,
    /// 1 if the solve was warm-started from the robot's previous policy.
    pub warm_started: u32,
    /// The feature expectations mu.
    pub mu: [f64; MAX_FEATURES],
    /// Empty on success, else the error, UTF-8, zero-padded.
    pub message: [u8; MESSAGE_LEN],
    /// The policy's action index per state, if `n_states` <= [`MAX_SHOWN_STATES`].
    pub actions: [u16; MAX_SHOWN_STATES],
}

/// Advantage features per [`AdvantageResponse`].
pub const ADVANTAGES_PER_PAGE: usize = 32;

/// simulator `advantages` request: a page of the advantage features of the preferred optimal
/// policy of `solve.robot` for `solve.weights` (what certifies that policy optimal over a set
/// of weights), starting at advantage `first`.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("IrleAdvantageRequest")]
pub struct AdvantageRequest {
    /// The robot, the weights and the routing, as for `solve`.
    pub solve: SolveRequest,
    /// The index of the page's first advantage.
    pub first: u32,
    /// Zero.
    pub reserved: u32,
}

/// simulator `advantages` response: the policy (as `solve` answers it) and one page of its
/// advantage features, `count` vectors of `solve.n_features` values each, packed.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("IrleAdvantageResponse")]
pub struct AdvantageResponse {
    /// The policy, or the error.
    pub solve: SolveResponse,
    /// Advantages in all (states x other actions).
    pub total: u32,
    /// The index of the page's first advantage.
    pub first: u32,
    /// Advantages in this page.
    pub count: u32,
    /// Zero.
    pub reserved: u32,
    /// The page's advantage vectors, packed.
    pub values: [f64; ADVANTAGES_PER_PAGE * MAX_FEATURES],
}

/// evaluator `verdict` request: which of mu' and mu'' do you prefer?
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("IrleVerdictRequest")]
pub struct VerdictRequest {
    /// Must be [`PROTOCOL_VERSION`].
    pub version: u32,
    /// The number of components used in each mu.
    pub n_features: u32,
    /// Unique per learner; echoed in the response.
    pub query_id: u64,
    /// The client's wake-up token, as in [`SolveRequest::reply_to`]. Set by the transport.
    pub reply_to: u64,
    /// The policy id of mu' (0 if unknown), for evaluators that want to look at behaviour.
    pub first_policy_id: u64,
    /// The policy id of mu'' (0 if unknown).
    pub second_policy_id: u64,
    /// 0 for a question's first asking; n for its n-th repetition (majority voting against a
    /// noisy evaluator). An answer log keys on (mu', mu'', attempt).
    pub attempt: u32,
    /// The number of states of both behaviours in `first_actions`/`second_actions`; 0 when
    /// they are not shown (unknown, or more than [`MAX_SHOWN_STATES`] states).
    pub n_states: u32,
    /// Questions the asking learner has had answered before this one.
    pub answered: u32,
    /// A bound on the learner's questions still to come, this one included, over the policies
    /// it has found so far (it can rise when it finds more); 0 if its strategy gives none.
    pub at_most: u32,
    /// The asking learner's name, UTF-8, zero-padded (e.g. "crawler-w2").
    pub learner: [u8; NAME_LEN],
    /// The asking learner's robot, UTF-8, zero-padded, so an evaluator can show behaviour.
    pub robot: [u8; NAME_LEN],
    /// mu'.
    pub first_mu: [f64; MAX_FEATURES],
    /// mu''.
    pub second_mu: [f64; MAX_FEATURES],
    /// The action index per state of the policy of mu' (the first `n_states` entries).
    pub first_actions: [u16; MAX_SHOWN_STATES],
    /// The same for mu''.
    pub second_actions: [u16; MAX_SHOWN_STATES],
}

/// evaluator `verdict` response.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("IrleVerdictResponse")]
pub struct VerdictResponse {
    /// [`PROTOCOL_VERSION`].
    pub version: u32,
    /// [`status::OK`] or an error code; on error `message` says why.
    pub status: i32,
    /// The request's query id.
    pub query_id: u64,
    /// 1 (prefer mu'), 0 (indifferent) or -1 (prefer mu'').
    pub verdict: i32,
    /// The evaluator's number of features (lets a learner detect a mismatch on the first reply).
    pub n_features: u32,
    /// Who gave the verdict: a fingerprint of a program judge, a person's answer log; 0 when
    /// the evaluator declares no identity. A learner never mixes two judges' answers.
    pub judge: u64,
    /// Empty on success, else the error, UTF-8, zero-padded.
    pub message: [u8; MESSAGE_LEN],
}

/// learner `progress` (publish-subscribe): where a learner is.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("IrleProgress")]
pub struct Progress {
    /// [`PROTOCOL_VERSION`].
    pub version: u32,
    /// 0 running, 1 done (converged), 2 failed (see `message`).
    pub state: u32,
    /// Iterations so far.
    pub iteration: u32,
    /// Vertices of the current polytope.
    pub n_vertices: u32,
    /// Distinct questions asked so far.
    pub n_queries: u32,
    /// The number of components used in `weights`.
    pub n_features: u32,
    /// Vertex pairs visited so far (cached answers included).
    pub pair_visits: u64,
    /// The learner's name, UTF-8, zero-padded.
    pub learner: [u8; NAME_LEN],
    /// The current average of the vertices, in w space.
    pub weights: [f64; MAX_FEATURES],
    /// Empty unless failed, UTF-8, zero-padded.
    pub message: [u8; MESSAGE_LEN],
}

/// Where a learner is: the meaning of [`Progress::state`] (0, 1, 2 on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgressState {
    /// Still learning.
    Running,
    /// Converged; `weights` are the learned weights.
    Done,
    /// Stopped with an error; `message` says why.
    Failed,
}

impl ProgressState {
    /// The state's code on the wire.
    pub fn code(self) -> u32 {
        match self {
            ProgressState::Running => 0,
            ProgressState::Done => 1,
            ProgressState::Failed => 2,
        }
    }

    /// The state of a wire code, if it is one.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(ProgressState::Running),
            1 => Some(ProgressState::Done),
            2 => Some(ProgressState::Failed),
            _ => None,
        }
    }

    /// The state's name in output: running, done or failed.
    pub fn name(self) -> &'static str {
        match self {
            ProgressState::Running => "running",
            ProgressState::Done => "done",
            ProgressState::Failed => "failed",
        }
    }
}

impl SolveRequest {
    /// A request from `learner` for `robot` and `weights`.
    pub fn new(
        request_id: u64,
        learner: &str,
        robot: &str,
        weights: &Weights,
    ) -> Result<Self, Error> {
        Ok(Self {
            version: PROTOCOL_VERSION,
            n_features: check_fits(weights.len())?,
            request_id,
            reply_to: 0,
            robot: write_text(robot),
            learner: write_text(learner),
            weights: write_vector(weights.as_slice()),
        })
    }

    /// The robot and weights, validated.
    pub fn decode(&self) -> Result<(String, Weights), Error> {
        let n = check_header(self.version, self.n_features)?;
        let robot = read_text(&self.robot)?.to_string();
        Ok((robot, Weights::new(self.weights[..n].to_vec())?))
    }
}

/// What the RL-solver returns for a weight vector: a decoded `SolveResponse`, and what the
/// learner's solver port gives in process too.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicySolution {
    /// A stable fingerprint of the preferred optimal policy (see [`policy_id`]).
    pub policy_id: u64,
    /// Its exact feature expectations.
    pub mu: FeatureExpectations,
    /// <w, mu> for the weights asked about.
    pub eval: f64,
    /// The policy's action per state, for evaluators that show behaviour; empty if unknown or
    /// too large to send (see [`MAX_SHOWN_STATES`]).
    pub actions: Vec<u16>,
}

impl SolveResponse {
    /// A successful response.
    pub fn ok(
        request_id: u64,
        policy: &[u32],
        mu: &FeatureExpectations,
        eval: f64,
        policy_evaluations: u32,
        warm_started: bool,
    ) -> Self {
        let (policy_id, n_states) = (policy_id(policy), policy.len() as u32);
        Self {
            version: PROTOCOL_VERSION,
            status: status::OK,
            request_id,
            policy_id,
            eval,
            n_features: mu.len() as u32,
            n_states,
            policy_evaluations,
            warm_started: warm_started as u32,
            mu: write_vector(mu.as_slice()),
            message: [0; MESSAGE_LEN],
            actions: write_actions(policy),
        }
    }

    /// An error response.
    pub fn error(request_id: u64, status: i32, message: &str) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            status,
            request_id,
            policy_id: 0,
            eval: 0.0,
            n_features: 0,
            n_states: 0,
            policy_evaluations: 0,
            warm_started: 0,
            mu: [0.0; MAX_FEATURES],
            message: write_text(message),
            actions: [0; MAX_SHOWN_STATES],
        }
    }

    /// The answer, validated; an error status becomes [`Error::Remote`].
    pub fn decode(&self) -> Result<PolicySolution, Error> {
        if self.version != PROTOCOL_VERSION {
            return Err(Error::Version {
                received: self.version,
            });
        }
        if self.status != status::OK {
            return Err(Error::Remote {
                status: self.status,
                message: read_text(&self.message).unwrap_or("?").to_string(),
            });
        }
        let n = check_header(self.version, self.n_features)?;
        if !self.eval.is_finite() {
            return Err(crate::Error::NonFinite {
                what: "eval",
                index: 0,
                value: self.eval,
            });
        }
        Ok(PolicySolution {
            policy_id: self.policy_id,
            mu: FeatureExpectations::new(self.mu[..n].to_vec())?,
            eval: self.eval,
            actions: read_actions(&self.actions, self.n_states),
        })
    }
}

impl AdvantageRequest {
    /// A request for the page of advantages from `first`.
    pub fn new(solve: SolveRequest, first: usize) -> Self {
        Self {
            solve,
            first: first.min(u32::MAX as usize) as u32,
            reserved: 0,
        }
    }
}

/// A page of advantage features as the learner uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct AdvantagePage {
    /// The policy.
    pub answer: PolicySolution,
    /// Advantages in all.
    pub total: usize,
    /// The page's first index.
    pub first: usize,
    /// The page's advantage vectors.
    pub advantages: Vec<Vec<f64>>,
}

impl AdvantageResponse {
    /// A successful page: `advantages` from index `first` of `total`, of the policy `solve`.
    pub fn ok(solve: SolveResponse, total: usize, first: usize, advantages: &[Vec<f64>]) -> Self {
        let k = solve.n_features as usize;
        let count = advantages.len().min(ADVANTAGES_PER_PAGE);
        let mut values = [0.0; ADVANTAGES_PER_PAGE * MAX_FEATURES];
        for (i, g) in advantages[..count].iter().enumerate() {
            values[i * k..i * k + k.min(g.len())].copy_from_slice(&g[..k.min(g.len())]);
        }
        Self {
            solve,
            total: total as u32,
            first: first as u32,
            count: count as u32,
            reserved: 0,
            values,
        }
    }

    /// An error response.
    pub fn error(request_id: u64, status: i32, message: &str) -> Self {
        Self {
            solve: SolveResponse::error(request_id, status, message),
            total: 0,
            first: 0,
            count: 0,
            reserved: 0,
            values: [0.0; ADVANTAGES_PER_PAGE * MAX_FEATURES],
        }
    }

    /// The page, validated: the policy as `solve` checks it, the page within its header, every
    /// value finite.
    pub fn decode(&self) -> Result<AdvantagePage, Error> {
        let answer = self.solve.decode()?;
        let k = answer.mu.len();
        let (first, count, total) = (self.first, self.count, self.total);
        if count as usize > ADVANTAGES_PER_PAGE || first as u64 + count as u64 > total as u64 {
            return Err(Error::Page {
                first,
                count,
                total,
            });
        }
        let mut advantages = Vec::with_capacity(count as usize);
        for (i, g) in self.values[..count as usize * k].chunks(k).enumerate() {
            if let Some(j) = g.iter().position(|v| !v.is_finite()) {
                return Err(crate::Error::NonFinite {
                    what: "advantage feature",
                    index: i * k + j,
                    value: g[j],
                });
            }
            advantages.push(g.to_vec());
        }
        Ok(AdvantagePage {
            answer,
            total: total as usize,
            first: first as usize,
            advantages,
        })
    }
}

/// A verdict request as the evaluator uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct VerdictQuestion {
    /// The asking learner.
    pub learner: String,
    /// The asking learner's robot.
    pub robot: String,
    /// The learner's query id.
    pub query_id: u64,
    /// mu'.
    pub first: FeatureExpectations,
    /// mu''.
    pub second: FeatureExpectations,
    /// Policy ids of mu' and mu'' (0 if unknown).
    pub policy_ids: (u64, u64),
    /// 0 for the first asking, n for the n-th repetition of the same pair.
    pub attempt: u32,
    /// The behaviours (action index per state) of mu' and mu''; both empty when not shown.
    pub actions: (Vec<u16>, Vec<u16>),
    /// How far the asking learner is.
    pub progress: AskProgress,
}

/// How far a learner is, shown to a person with each question.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AskProgress {
    /// Questions the learner has had answered before this one.
    pub answered: u32,
    /// A bound on its questions still to come, this one included, over the policies found so
    /// far (it can rise when more are found), if it has one.
    pub at_most: Option<u32>,
}

impl std::fmt::Display for AskProgress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} answered", self.answered)?;
        match self.at_most {
            Some(n) => write!(
                f,
                ", at most {n} to go by the behaviours found so far (this one included)"
            ),
            None => Ok(()),
        }
    }
}

impl VerdictRequest {
    /// A request comparing `first` (mu') with `second` (mu'').
    pub fn new(question: &VerdictQuestion) -> Result<Self, Error> {
        let n = check_fits(question.first.len())?;
        if question.second.len() != question.first.len() {
            return Err(crate::Error::LengthMismatch {
                what: "feature-expectation pair",
                expected: question.first.len(),
                actual: question.second.len(),
            });
        }
        let (first_actions, second_actions) = &question.actions;
        let shown =
            first_actions.len() == second_actions.len() && first_actions.len() <= MAX_SHOWN_STATES;
        let n_states = if shown { first_actions.len() } else { 0 };
        let field = |actions: &[u16]| {
            let mut field = [0u16; MAX_SHOWN_STATES];
            field[..n_states].copy_from_slice(&actions[..n_states]);
            field
        };
        Ok(Self {
            version: PROTOCOL_VERSION,
            n_features: n,
            query_id: question.query_id,
            reply_to: 0,
            first_policy_id: question.policy_ids.0,
            second_policy_id: question.policy_ids.1,
            attempt: question.attempt,
            n_states: n_states as u32,
            answered: question.progress.answered,
            at_most: question.progress.at_most.unwrap_or(0),
            learner: write_text(&question.learner),
            robot: write_text(&question.robot),
            first_mu: write_vector(question.first.as_slice()),
            second_mu: write_vector(question.second.as_slice()),
            first_actions: field(first_actions),
            second_actions: field(second_actions),
        })
    }

    /// The asking learner's and robot's names, for queues and logs (`?` where not UTF-8).
    pub fn names(&self) -> (String, String) {
        let text = |field: &[u8]| read_text(field).unwrap_or("?").to_string();
        (text(&self.learner), text(&self.robot))
    }

    /// The question, validated.
    pub fn decode(&self) -> Result<VerdictQuestion, Error> {
        let n = check_header(self.version, self.n_features)?;
        Ok(VerdictQuestion {
            learner: read_text(&self.learner)?.to_string(),
            robot: read_text(&self.robot)?.to_string(),
            query_id: self.query_id,
            first: FeatureExpectations::new(self.first_mu[..n].to_vec())?,
            second: FeatureExpectations::new(self.second_mu[..n].to_vec())?,
            policy_ids: (self.first_policy_id, self.second_policy_id),
            attempt: self.attempt,
            actions: (
                read_actions(&self.first_actions, self.n_states),
                read_actions(&self.second_actions, self.n_states),
            ),
            progress: AskProgress {
                answered: self.answered,
                at_most: (self.at_most > 0).then_some(self.at_most),
            },
        })
    }
}

impl VerdictResponse {
    /// A verdict for `query_id` from an evaluator with `n_features` features.
    pub fn ok(query_id: u64, verdict: Verdict, n_features: usize) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            status: status::OK,
            query_id,
            verdict: verdict.code() as i32,
            n_features: n_features as u32,
            judge: 0,
            message: [0; MESSAGE_LEN],
        }
    }

    /// This response, as given by the judge of identity `judge`.
    pub fn from_judge(self, judge: u64) -> Self {
        Self { judge, ..self }
    }

    /// An error response.
    pub fn error(query_id: u64, status: i32, n_features: usize, message: &str) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            status,
            query_id,
            verdict: 0,
            n_features: n_features as u32,
            judge: 0,
            message: write_text(message),
        }
    }

    /// The verdict, validated as the answer to `request`: its query id and its feature count
    /// (a response for another question or another number of features is refused).
    pub fn answer_to(&self, request: &VerdictRequest) -> Result<Verdict, Error> {
        if self.query_id != request.query_id {
            return Err(Error::Mismatch(format!(
                "it answers query {} to query {}",
                self.query_id, request.query_id
            )));
        }
        let verdict = self.decode()?;
        if self.n_features != request.n_features {
            return Err(Error::Mismatch(format!(
                "it is for {}, the question has {}",
                crate::cli::count(self.n_features as usize, "feature"),
                request.n_features
            )));
        }
        Ok(verdict)
    }

    /// The verdict, validated; an error status becomes [`Error::Remote`].
    pub fn decode(&self) -> Result<Verdict, Error> {
        if self.version != PROTOCOL_VERSION {
            return Err(Error::Version {
                received: self.version,
            });
        }
        if self.status != status::OK {
            return Err(Error::Remote {
                status: self.status,
                message: read_text(&self.message).unwrap_or("?").to_string(),
            });
        }
        Verdict::from_code(self.verdict as i64).map_err(|_| Error::BadVerdict(self.verdict as i64))
    }
}

/// A progress report as a monitor uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct ProgressReport {
    /// The learner's name.
    pub learner: String,
    /// Where the learner is.
    pub state: ProgressState,
    /// Iterations so far.
    pub iteration: u32,
    /// Vertices of the current polytope.
    pub n_vertices: u32,
    /// Distinct questions asked so far.
    pub n_queries: u32,
    /// Vertex pairs visited so far.
    pub pair_visits: u64,
    /// The current (or, when done, learned) weights.
    pub weights: Vec<f64>,
    /// Why it failed, if it did.
    pub message: String,
}

impl Progress {
    /// Encodes a report.
    pub fn new(report: &ProgressReport) -> Result<Self, Error> {
        Ok(Self {
            version: PROTOCOL_VERSION,
            state: report.state.code(),
            iteration: report.iteration,
            n_vertices: report.n_vertices,
            n_queries: report.n_queries,
            n_features: check_fits(report.weights.len())?,
            pair_visits: report.pair_visits,
            learner: write_text(&report.learner),
            weights: write_vector(&report.weights),
            message: write_text(&report.message),
        })
    }

    /// The report, validated.
    pub fn decode(&self) -> Result<ProgressReport, Error> {
        let n = check_header(self.version, self.n_features)?;
        let state =
            ProgressState::from_code(self.state).ok_or(Error::BadProgressState(self.state))?;
        let weights = self.weights[..n].to_vec();
        Weights::new(weights.clone())?;
        Ok(ProgressReport {
            learner: read_text(&self.learner)?.to_string(),
            state,
            iteration: self.iteration,
            n_vertices: self.n_vertices,
            n_queries: self.n_queries,
            pair_visits: self.pair_visits,
            weights,
            message: read_text(&self.message)?.to_string(),
        })
    }
}

/// A request whose server should wake only the client that sent it.
pub trait Routed {
    /// The client's wake-up token (0: none).
    fn reply_to(&self) -> u64;
    /// Sets the client's wake-up token.
    fn set_reply_to(&mut self, token: u64);
}

impl Routed for SolveRequest {
    fn reply_to(&self) -> u64 {
        self.reply_to
    }
    fn set_reply_to(&mut self, token: u64) {
        self.reply_to = token;
    }
}

impl Routed for AdvantageRequest {
    fn reply_to(&self) -> u64 {
        self.solve.reply_to
    }
    fn set_reply_to(&mut self, token: u64) {
        self.solve.reply_to = token;
    }
}

impl Routed for VerdictRequest {
    fn reply_to(&self) -> u64 {
        self.reply_to
    }
    fn set_reply_to(&mut self, token: u64) {
        self.reply_to = token;
    }
}

/// A stable 64-bit fingerprint of a policy (FNV-1a over its action indices, little-endian).
pub fn policy_id(actions: &[u32]) -> u64 {
    fnv1a64(actions.iter().flat_map(|a| a.to_le_bytes()))
}

/// The seven message types: fixed `#[repr(C)]` layouts without padding whose fields are plain
/// integers, floats and byte arrays, so every bit pattern is a value (validity is checked by
/// `decode`, not by the type).
pub trait Message: Copy + sealed::Sealed {}

mod sealed {
    /// Only irle's messages are [`super::Message`]s.
    pub trait Sealed {}
}

macro_rules! messages {
    ($($t:ty),*) => {$(
        impl sealed::Sealed for $t {}
        impl Message for $t {}
    )*};
}
messages!(
    SolveRequest,
    SolveResponse,
    AdvantageRequest,
    AdvantageResponse,
    VerdictRequest,
    VerdictResponse,
    Progress
);

/// A message's bytes, to carry it beyond shared memory (a bridge between hosts).
pub fn message_bytes<T: Message>(message: &T) -> &[u8] {
    // SAFETY: `T` is one of irle's `#[repr(C)]` messages, which have no padding (see the
    // layout test), so all `size_of::<T>()` bytes are initialised.
    unsafe {
        std::slice::from_raw_parts((message as *const T).cast::<u8>(), std::mem::size_of::<T>())
    }
}

/// A message from bytes received from elsewhere: exactly its size, else `None`. The fields
/// still need `decode`'s checks.
pub fn message_from_bytes<T: Message>(bytes: &[u8]) -> Option<T> {
    if bytes.len() != std::mem::size_of::<T>() {
        return None;
    }
    // SAFETY: the length matches, the read is unaligned-safe, and every bit pattern is a valid
    // `T` (its fields are integers, floats and byte arrays).
    Some(unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

/// The 64-bit FNV-1a hash of a byte stream (fingerprints and log checksums; not cryptographic).
pub fn fnv1a64(bytes: impl IntoIterator<Item = u8>) -> u64 {
    bytes.into_iter().fold(0xcbf2_9ce4_8422_2325u64, |hash, b| {
        (hash ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mu(values: &[f64]) -> FeatureExpectations {
        FeatureExpectations::new(values.to_vec()).unwrap()
    }

    #[test]
    fn messages_round_trip() {
        let weights = Weights::new(vec![-0.1, -0.2, -0.7]).unwrap();
        let request = SolveRequest::new(7, "crawler-w1", "crawler", &weights).unwrap();
        assert_eq!(request.decode().unwrap(), ("crawler".to_string(), weights));
        let question = VerdictQuestion {
            learner: "puller-w1".into(),
            robot: "puller".into(),
            query_id: 3,
            first: mu(&[1.0, 2.0]),
            second: mu(&[2.0, 1.0]),
            policy_ids: (5, 6),
            attempt: 2,
            actions: (vec![0, 1, 2], vec![2, 1, 0]),
            progress: AskProgress {
                answered: 4,
                at_most: Some(3),
            },
        };
        assert_eq!(
            VerdictRequest::new(&question).unwrap().decode().unwrap(),
            question
        );
        assert_eq!(
            VerdictResponse::ok(3, Verdict::PreferSecond, 2)
                .decode()
                .unwrap(),
            Verdict::PreferSecond
        );
    }

    #[test]
    fn malformed_messages_are_refused() {
        let weights = Weights::new(vec![1.0]).unwrap();
        let mut request = SolveRequest::new(1, "walker-w1", "walker", &weights).unwrap();
        request.version = 9;
        assert_eq!(
            request.decode().unwrap_err(),
            Error::Version { received: 9 }
        );
        request.version = PROTOCOL_VERSION;
        request.n_features = 65;
        assert_eq!(request.decode().unwrap_err().status(), status::BAD_LENGTH);
        request.n_features = 1;
        request.weights[0] = f64::NAN;
        assert_eq!(request.decode().unwrap_err().status(), status::NOT_FINITE);
        let mut response = VerdictResponse::ok(1, Verdict::Indifferent, 3);
        response.verdict = 2;
        assert_eq!(response.decode().unwrap_err(), Error::BadVerdict(2));
        response.verdict = 1;
        let question = VerdictQuestion {
            learner: "walker-w1".into(),
            robot: "walker".into(),
            query_id: 1,
            first: mu(&[1.0, 2.0, 3.0]),
            second: mu(&[3.0, 2.0, 1.0]),
            policy_ids: (1, 2),
            attempt: 0,
            actions: (vec![0], vec![1]),
            progress: AskProgress::default(),
        };
        let mut request = VerdictRequest::new(&question).unwrap();
        assert_eq!(response.answer_to(&request), Ok(Verdict::PreferFirst));
        request.n_features = 4;
        assert!(
            matches!(response.answer_to(&request), Err(Error::Mismatch(m)) if m.contains("3 features"))
        );
        (request.query_id, request.n_features) = (2, 3);
        assert!(
            matches!(response.answer_to(&request), Err(Error::Mismatch(m)) if m.contains("query 1 to query 2"))
        );
        response.verdict = 2;
        assert_eq!(response.decode().unwrap_err(), Error::BadVerdict(2));
        let error = VerdictResponse::error(1, status::BAD_LENGTH, 3, "expected 3 features");
        assert!(matches!(
            error.decode(),
            Err(Error::Remote { status: 2, .. })
        ));
        assert_eq!(read_text(&write_text::<4>("héllo")).unwrap(), "hél");
        assert_eq!(read_text(&write_text::<2>("hé")).unwrap(), "h");
    }

    /// A page of advantages decodes to what was sent; a page past its total or a non-finite
    /// value is refused.
    #[test]
    fn advantage_pages_round_trip_and_are_validated() {
        let solved = SolveResponse::ok(3, &[0, 1, 2], &mu(&[1.0, 2.0]), -1.0, 1, false);
        let advantages = vec![vec![0.5, -0.25], vec![-1.0, 0.0]];
        let page = AdvantageResponse::ok(solved, 10, 8, &advantages);
        let decoded = page.decode().unwrap();
        assert_eq!((decoded.total, decoded.first), (10, 8));
        assert_eq!(decoded.advantages, advantages);
        assert_eq!(decoded.answer.mu, mu(&[1.0, 2.0]));
        let mut past = page;
        past.first = 9;
        assert!(matches!(past.decode(), Err(Error::Page { .. })));
        let mut too_many = page;
        too_many.count = ADVANTAGES_PER_PAGE as u32 + 1;
        too_many.total = u32::MAX;
        assert!(matches!(too_many.decode(), Err(Error::Page { .. })));
        let mut not_finite = page;
        not_finite.values[3] = f64::NAN;
        assert!(matches!(not_finite.decode(), Err(Error::NonFinite { .. })));
        let error = AdvantageResponse::error(3, status::UNKNOWN_ROBOT, "no such robot");
        assert!(matches!(
            error.decode(),
            Err(Error::Remote { status: 4, .. })
        ));
        let mut request = AdvantageRequest::new(
            SolveRequest::new(3, "l", "r", &Weights::new(vec![1.0, 0.0]).unwrap()).unwrap(),
            32,
        );
        request.set_reply_to(9);
        assert_eq!((request.reply_to(), request.first), (9, 32));
    }

    #[test]
    fn layouts_have_no_hidden_padding() {
        // The sizes other languages must reproduce (see docs/protocol.md).
        assert_eq!(
            std::mem::size_of::<SolveRequest>(),
            24 + 2 * NAME_LEN + 8 * MAX_FEATURES
        );
        assert_eq!(
            std::mem::size_of::<SolveResponse>(),
            48 + 8 * MAX_FEATURES + MESSAGE_LEN + 2 * MAX_SHOWN_STATES
        );
        assert_eq!(
            std::mem::size_of::<VerdictRequest>(),
            56 + 2 * NAME_LEN + 16 * MAX_FEATURES + 4 * MAX_SHOWN_STATES
        );
        assert_eq!(std::mem::size_of::<VerdictResponse>(), 32 + MESSAGE_LEN);
        assert_eq!(
            std::mem::size_of::<AdvantageRequest>(),
            std::mem::size_of::<SolveRequest>() + 8
        );
        assert_eq!(
            std::mem::size_of::<AdvantageResponse>(),
            std::mem::size_of::<SolveResponse>() + 16 + 8 * ADVANTAGES_PER_PAGE * MAX_FEATURES
        );
        assert_eq!(
            std::mem::size_of::<Progress>(),
            32 + NAME_LEN + 8 * MAX_FEATURES + MESSAGE_LEN
        );
    }
}
