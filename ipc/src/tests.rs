//! `RpcServer` and `RpcClient` on iceoryx2's in-process `local::Service`: the same code as
//! between processes, with threads instead of processes.

use crate::{Error, RpcClient, RpcServer, ServerSettings, Transport, WaitSettings};
use iceoryx2::prelude::*;
use irle_common::wire::{SolveRequest, SolveResponse};
use irle_common::{FeatureExpectations, Weights};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

type Local = iceoryx2::service::local::Service;

fn local_node(name: &str) -> Node<Local> {
    NodeBuilder::new()
        .name(&NodeName::new(name).unwrap())
        .create::<Local>()
        .unwrap()
}

fn request(id: u64) -> SolveRequest {
    let weights = Weights::new(vec![id as f64, 1.0]).unwrap();
    SolveRequest::new(id, "learner", "walker", &weights).unwrap()
}

/// Answers with the request's first weight as Eval, until `stop` is set.
fn serve_until(name: &str, stop: &AtomicBool, served: &AtomicBool) {
    serve_on(name, true, stop, served);
}

/// [`serve_until`], on the service's lanes too if `lanes`.
fn serve_on(name: &str, lanes: bool, stop: &AtomicBool, served: &AtomicBool) {
    let node = local_node("server");
    let transport = Transport {
        server: ServerSettings {
            idle_tick: Duration::from_millis(5),
            lanes,
            ..ServerSettings::default()
        },
        ..Transport::default()
    };
    let server =
        RpcServer::<SolveRequest, SolveResponse, Local>::create(&node, name, &transport).unwrap();
    served.store(true, Ordering::SeqCst);
    let mu = FeatureExpectations::new(vec![0.0, 0.0]).unwrap();
    server
        .serve(
            &node,
            |r| SolveResponse::ok(r.request_id, &[0], &mu, r.weights[0], 1, false),
            || !stop.load(Ordering::SeqCst),
        )
        .unwrap();
}

/// A client of `name` on `node`, its calls waiting as `settings` say.
fn client(
    node: &Node<Local>,
    name: &str,
    wait: WaitSettings,
) -> RpcClient<SolveRequest, SolveResponse, Local> {
    let transport = Transport {
        wait,
        ..Transport::default()
    };
    RpcClient::create(node, name, "the test server", &transport).unwrap()
}

fn quick() -> WaitSettings {
    WaitSettings {
        timeout: Duration::from_secs(60),
        ..WaitSettings::default()
    }
}

#[test]
fn every_request_gets_its_own_answer_in_request_order() {
    let (stop, served) = (AtomicBool::new(false), AtomicBool::new(false));
    std::thread::scope(|scope| {
        scope.spawn(|| serve_until("test/rpc/order", &stop, &served));
        let node = local_node("client");
        let client = client(&node, "test/rpc/order", quick());
        let requests: Vec<SolveRequest> = (1..=40).map(request).collect();
        let answers = client.call_many(&node, &requests);
        stop.store(true, Ordering::SeqCst);
        let answers = answers.unwrap();
        let ids: Vec<u64> = answers.iter().map(|a| a.request_id).collect();
        assert_eq!(ids, (1..=40).collect::<Vec<u64>>());
        assert!(answers.iter().all(|a| a.eval == a.request_id as f64));
        assert!(served.load(Ordering::SeqCst));
    });
}

#[test]
fn a_second_server_of_a_served_name_is_refused() {
    let (stop, served) = (AtomicBool::new(false), AtomicBool::new(false));
    std::thread::scope(|scope| {
        scope.spawn(|| serve_until("test/rpc/twice", &stop, &served));
        let node = local_node("second");
        // The first server is up once the client's call is answered.
        let client = client(&node, "test/rpc/twice", quick());
        let answered = client.call(&node, request(1));
        let second = RpcServer::<SolveRequest, SolveResponse, Local>::create(
            &node,
            "test/rpc/twice",
            &Transport::default(),
        );
        stop.store(true, Ordering::SeqCst);
        assert_eq!(answered.unwrap().request_id, 1);
        assert!(matches!(second, Err(Error::InUse(_))), "{:?}", second.err());
    });
}

#[test]
fn a_call_without_a_server_ends_with_a_timeout_that_names_the_service() {
    let node = local_node("alone");
    let settings = WaitSettings {
        timeout: Duration::from_millis(50),
        ..WaitSettings::default()
    };
    let client = client(&node, "test/rpc/nobody", settings);
    match client.call(&node, request(1)) {
        Err(Error::Timeout { what, .. }) => {
            assert!(
                what.contains("nobody") && what.contains("test/rpc/nobody"),
                "{what}"
            )
        }
        other => panic!("expected a timeout, got {other:?}"),
    }
}

/// Waits (bounded) until `served` says a server is up.
fn until_served(served: &AtomicBool) {
    let started = std::time::Instant::now();
    while !served.load(Ordering::SeqCst) {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "no server came up"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn a_client_asks_on_its_lane_when_it_is_served_and_on_the_service_when_not() {
    for (lanes, name) in [(true, "test/rpc/laned"), (false, "test/rpc/unlaned")] {
        let (stop, served) = (AtomicBool::new(false), AtomicBool::new(false));
        std::thread::scope(|scope| {
            scope.spawn(|| serve_on(name, lanes, &stop, &served));
            until_served(&served);
            let node = local_node("client");
            let client = client(&node, name, quick());
            let answered = client.call(&node, request(7));
            let on = client.asking_on();
            stop.store(true, Ordering::SeqCst);
            assert_eq!(answered.unwrap().eval, 7.0);
            if lanes {
                assert!(on.starts_with(&format!("{name}/lane/")), "{on}");
            } else {
                assert_eq!(on, name);
            }
        });
    }
}

#[test]
fn a_client_follows_its_server_between_the_lane_and_the_service() {
    let name = "test/rpc/moves";
    let node = local_node("client");
    // Before any server: on the service itself.
    let client = client(&node, name, quick());
    assert_eq!(client.asking_on(), name);
    let (stop, served) = (AtomicBool::new(false), AtomicBool::new(false));
    std::thread::scope(|scope| {
        scope.spawn(|| serve_on(name, true, &stop, &served));
        until_served(&served);
        assert_eq!(client.call(&node, request(1)).unwrap().eval, 1.0);
        // It looks for its lane about once a second while it asks on the service.
        std::thread::sleep(Duration::from_millis(1100));
        assert_eq!(client.call(&node, request(2)).unwrap().eval, 2.0);
        stop.store(true, Ordering::SeqCst);
    });
    let on_lane = client.asking_on();
    assert!(on_lane.starts_with(&format!("{name}/lane/")), "{on_lane}");
    // Its lane's server gone and one of the service alone up: back on the service.
    let (stop, served) = (AtomicBool::new(false), AtomicBool::new(false));
    std::thread::scope(|scope| {
        scope.spawn(|| serve_on(name, false, &stop, &served));
        until_served(&served);
        let answered = client.call(&node, request(3));
        stop.store(true, Ordering::SeqCst);
        assert_eq!(answered.unwrap().eval, 3.0);
    });
    assert_eq!(client.asking_on(), name);
}

/// A child process running the ignored test `test` of this binary, with `var` set to `value`,
/// once it has said "holding" on stdout; `None` if it ended without saying so. The child
/// holds something (a node, a monitor) until it is killed.
pub(crate) fn holding_child(
    test: &str,
    var: &str,
    value: &std::ffi::OsStr,
) -> Option<std::process::Child> {
    use std::io::BufRead;
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--ignored", "--exact", test, "--nocapture"])
        .env(var, value)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    if lines.any(|line| line.is_ok_and(|l| l.contains("holding"))) {
        return Some(child);
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

/// The waiting request with the lowest id.
fn lowest_id(waiting: &[&SolveRequest]) -> usize {
    (0..waiting.len())
        .min_by_key(|&i| waiting[i].request_id)
        .unwrap_or(0)
}

/// Sends request id `u64::MAX`, on which the test servers below stop without answering, so the
/// call ends at its half-second timeout.
fn stop_with_the_last_id(node: &Node<Local>, name: &str) {
    let settings = WaitSettings {
        timeout: Duration::from_millis(500),
        ..WaitSettings::default()
    };
    let _ = client(node, name, settings).call(node, request(u64::MAX));
}

/// Serves `name` (its lanes `window` requests wide, if given) one request at a time; the first
/// request of each wave of `wave` (ids 0, `wave`, ...) waits until the rest of its wave has
/// arrived, for at most a minute. Returns the most requests seen waiting at once, or `None` if
/// a wave never filled. Request id `u64::MAX` stops it.
fn serve_in_waves(
    name: &str,
    window: Option<usize>,
    wave: usize,
    served: &AtomicBool,
) -> Option<usize> {
    let node = local_node("server");
    let mut transport = Transport::default();
    transport.server.lane_window = window;
    let server =
        RpcServer::<SolveRequest, SolveResponse, Local>::create(&node, name, &transport).unwrap();
    served.store(true, Ordering::SeqCst);
    let mu = FeatureExpectations::new(vec![0.0, 0.0]).unwrap();
    let (mut most, mut filled) = (0, true);
    server
        .serve_queued(&node, lowest_id, |request, waiting| {
            let started = std::time::Instant::now();
            let mut others = waiting().len();
            let first_of_wave = request.request_id.is_multiple_of(wave as u64);
            while first_of_wave && others + 1 < wave && started.elapsed().as_secs() < 60 {
                std::thread::sleep(Duration::from_millis(1));
                others = waiting().len();
            }
            most = most.max(others + 1);
            filled &= !first_of_wave || others + 1 >= wave;
            let answer = SolveResponse::ok(request.request_id, &[0], &mu, 0.0, 1, false);
            (request.request_id != u64::MAX && filled).then_some(answer)
        })
        .unwrap();
    filled.then_some(most)
}

#[test]
fn a_client_keeps_as_many_requests_in_flight_as_its_lane_allows() {
    for (window, wave, name) in [
        (None, 4, "test/rpc/narrow"),
        (Some(16), 16, "test/rpc/wide"),
    ] {
        let served = AtomicBool::new(false);
        std::thread::scope(|scope| {
            let server = scope.spawn(|| serve_in_waves(name, window, wave, &served));
            until_served(&served);
            let node = local_node("client");
            let client = client(&node, name, quick());
            let requests: Vec<_> = (0..2 * wave as u64).map(request).collect();
            let answered = client.call_many(&node, &requests);
            let on = client.asking_on();
            stop_with_the_last_id(&node, name);
            assert_eq!(server.join().unwrap(), Some(wave), "window {window:?}");
            let ids: Vec<u64> = answered.unwrap().iter().map(|r| r.request_id).collect();
            assert_eq!(ids, (0..2 * wave as u64).collect::<Vec<_>>());
            assert!(on.starts_with(&format!("{name}/lane/")), "{on}");
        });
    }
}

/// Serves `name` one request at a time, answering request 1 only once `first_seen` is set (at
/// most a minute later). Returns whether it was set in time. Request id `u64::MAX` stops it.
fn serve_second_after_first_seen(name: &str, first_seen: &AtomicBool, served: &AtomicBool) -> bool {
    let node = local_node("server");
    let server =
        RpcServer::<SolveRequest, SolveResponse, Local>::create(&node, name, &Transport::default())
            .unwrap();
    served.store(true, Ordering::SeqCst);
    let mu = FeatureExpectations::new(vec![0.0, 0.0]).unwrap();
    let mut in_time = true;
    server
        .serve_queued(&node, lowest_id, |request, _| {
            let started = std::time::Instant::now();
            while request.request_id == 1
                && !first_seen.load(Ordering::SeqCst)
                && started.elapsed().as_secs() < 60
            {
                std::thread::sleep(Duration::from_millis(1));
            }
            in_time &= request.request_id != 1 || first_seen.load(Ordering::SeqCst);
            let answer = SolveResponse::ok(request.request_id, &[0], &mu, 0.0, 1, false);
            (request.request_id != u64::MAX).then_some(answer)
        })
        .unwrap();
    in_time
}

#[test]
fn each_answer_is_handed_on_as_soon_as_it_comes() {
    let name = "test/rpc/each";
    let (first_seen, served) = (AtomicBool::new(false), AtomicBool::new(false));
    std::thread::scope(|scope| {
        let server = scope.spawn(|| serve_second_after_first_seen(name, &first_seen, &served));
        until_served(&served);
        let node = local_node("client");
        let client = client(&node, name, quick());
        let mut order = Vec::new();
        let asked = client.call_each(&node, &[request(0), request(1)], |index, response| {
            order.push((index, response.request_id));
            first_seen.store(true, Ordering::SeqCst);
        });
        stop_with_the_last_id(&node, name);
        assert!(
            server.join().unwrap(),
            "the first answer was held back until the second"
        );
        asked.unwrap();
        assert_eq!(order, [(0, 0), (1, 1)]);
    });
}
