//! Service names, defined once, namespaced by the experiment: `irle/<experiment>/...`.
//!
//! Each request-response service has companion event services: `<name>/requests`, which the
//! server listens on and clients notify after sending, and one `<name>/responses/<token>` per
//! client, which that client listens on and the server notifies after answering its requests
//! (`<name>/responses` alone, for a client without a token).

/// The root of every irle service name.
pub const ROOT: &str = "irle";

/// The simulator's `solve` request-response service.
pub fn solve(experiment: &str) -> String {
    format!("{ROOT}/{experiment}/simulator/solve")
}

/// The simulator's `advantages` request-response service (pages of advantage features).
pub fn advantages(experiment: &str) -> String {
    format!("{ROOT}/{experiment}/simulator/advantages")
}

/// The `verdict` request-response service of the evaluator called `evaluator`.
pub fn verdict(experiment: &str, evaluator: &str) -> String {
    format!("{ROOT}/{experiment}/evaluator/{evaluator}/verdict")
}

/// The event service whose existence says that a person answers a request-response service
/// (`<service>/person`): its clients wait for an answer as long as the server lives.
pub fn person_answers(service: &str) -> String {
    format!("{service}/person")
}

/// The `progress` publish-subscribe service of the learner called `learner`.
pub fn progress(experiment: &str, learner: &str) -> String {
    format!("{ROOT}/{experiment}/learner/{learner}/progress")
}

/// The event service a server listens on for new requests.
pub fn requests_event(service: &str) -> String {
    format!("{service}/requests")
}

/// The event service clients listen on for new responses.
pub fn responses_event(service: &str) -> String {
    format!("{service}/responses")
}

/// Capacity limits every process opens the services with; they must agree everywhere.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Clients (learners, monitors) per request-response service.
    pub max_clients: usize,
    /// Nodes (processes) per service; also the event services' listeners and notifiers.
    pub max_nodes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_clients: 64,
            max_nodes: 80,
        }
    }
}
