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

/// The event service whose existence says that a request-response service's servers are
/// working elsewhere (`<service>/working`): a bridge declares it while the servers it stands
/// for on another host use CPU, a judge while it waits on work outside its processes (a GPU
/// server, a web service), and a client past its deadline waits on, as for a server it sees
/// working.
pub fn works_elsewhere(service: &str) -> String {
    format!("{service}/working")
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

/// Processes beside the clients that a service's nodes must leave room for (its server, the
/// simulator, the launcher, monitors, bridges).
const NODES_BESIDE_CLIENTS: usize = 16;

impl Limits {
    /// The default limits, raised where `learners` clients of one service need more.
    pub fn for_learners(learners: usize) -> Self {
        let default = Self::default();
        let max_clients = default.max_clients.max(learners);
        Self {
            max_clients,
            max_nodes: default.max_nodes.max(max_clients + NODES_BESIDE_CLIENTS),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_for_learners_are_the_defaults_until_the_learners_need_more() {
        assert_eq!(Limits::for_learners(3), Limits::default());
        assert_eq!(
            Limits::for_learners(256),
            Limits {
                max_clients: 256,
                max_nodes: 272
            }
        );
    }
}
