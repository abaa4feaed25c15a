//! Lanes: the request-response services beside a service on which irle's own server also
//! answers, each for a few of its clients, so that what a response costs does not grow with
//! the number of clients.
//!
//! On every response it sends (and every chunk it loans), an iceoryx2 0.10 server looks at
//! every channel of every client connected to its port (`retrieve_returned_chunks`): with 256
//! learners on one port that is 2,048 looks per answer, and most of the server's time
//! (BENCHMARKS.md §1). So irle's server serves `<name>` (the documented service, which any
//! evaluator serves) and also [`count`] lanes `<name>/lane/<i>`, one port each. A client takes
//! the lane its wake-up token picks when that lane is served, and `<name>` otherwise (an
//! evaluator in Python serves `<name>` only); every client still announces its requests on
//! `<name>/requests` and is woken as before, so nothing else changes.

use irle_common::services::Limits;

/// The clients a lane is meant for: few enough that a response's look at them is cheap.
pub const CLIENTS_PER_LANE: usize = 8;

/// How many lanes a service opened with `limits` has: enough for its clients at
/// [`CLIENTS_PER_LANE`] each.
pub fn count(limits: Limits) -> usize {
    limits.max_clients.div_ceil(CLIENTS_PER_LANE)
}

/// The limits a lane of a service opened with `limits` is opened with: room for twice its
/// share of clients (a client that finds its lane full asks on the service itself). Small on
/// purpose: a port's every look at its clients goes over all its slots, used or not.
pub fn limits(limits: Limits) -> Limits {
    let max_clients = (2 * CLIENTS_PER_LANE).min(limits.max_clients);
    Limits {
        max_clients,
        max_nodes: max_clients + 4,
    }
}

/// The name of lane `index` of the service `service`.
pub fn name(service: &str, index: usize) -> String {
    format!("{service}/lane/{index}")
}

/// The lane the client with wake-up token `token` takes among `lanes` (its process id and
/// port number spread consecutive learners over the lanes).
pub fn of_token(token: u64, lanes: usize) -> usize {
    let (pid, port) = (token >> 24, token & 0xff_ffff);
    (pid.wrapping_add(port) % lanes.max(1) as u64) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consecutive_learners_spread_evenly_over_the_lanes() {
        let limits = Limits {
            max_clients: 256,
            max_nodes: 272,
        };
        let lanes = count(limits);
        assert_eq!(lanes, 32);
        let mut load = vec![0usize; lanes];
        for pid in 4000..4256u64 {
            load[of_token((pid << 24) | 1, lanes)] += 1;
        }
        assert!(load.iter().all(|&n| n == CLIENTS_PER_LANE), "{load:?}");
        assert_eq!(count(Limits::default()), 8);
    }
}
