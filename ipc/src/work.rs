//! Whether a service's servers are working: the CPU time their processes (with the processes
//! they started) use between two looks, or their word that they work elsewhere. A client
//! waiting past its deadline looks so before it gives up ([`crate::RpcClient`]); [`WorkWatch`]
//! looks so for a process that is not waiting, such as a bridge telling another host that its
//! simulator or judge is working.

use crate::IpcNode;
use crate::monitors;
use crate::node::{Factory, is_declared, open_existing_request_response};
use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use irle_common::services::{self, Limits};
use std::fmt::Debug;
use std::time::Instant;

/// The share of one CPU a server's processes must use to count as working: far above what an
/// idle server uses on its wake-ups, far below a computation's whole CPU.
pub(crate) const WORKING_SHARE: f64 = 0.1;

/// The CPU time, in seconds, the processes of `factory`'s servers (each with its descendants)
/// have used, summed; `None` when there is no server or none can be read.
pub(crate) fn servers_cpu_seconds<S: Service, Req, Resp>(
    factory: &Factory<S, Req, Resp>,
) -> Option<f64>
where
    Req: Debug + ZeroCopySend + Copy + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
{
    let mut total: Option<f64> = None;
    factory.dynamic_config().list_servers(|server| {
        if let Some(cpu) = monitors::node_cpu_seconds::<S>(&server.node_id) {
            *total.get_or_insert(0.0) += cpu;
        }
        CallbackProgression::Continue
    });
    total
}

/// Watches whether the servers of one request-response service are working.
pub struct WorkWatch<Req, Resp>
where
    Req: Debug + ZeroCopySend + Copy + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
{
    factory: Factory<crate::Ipc, Req, Resp>,
    /// The event service whose existence says that a server works elsewhere.
    elsewhere: String,
    /// The servers' CPU time at the last look, and when it was taken.
    last: Option<(f64, Instant)>,
}

impl<Req, Resp> WorkWatch<Req, Resp>
where
    Req: Debug + ZeroCopySend + Copy + 'static,
    Resp: Debug + ZeroCopySend + Copy + 'static,
{
    /// Watches the service `name`; `None` while it does not exist (it is never created here).
    pub fn open(node: &IpcNode, name: &str, limits: Limits) -> Option<Self> {
        let factory = open_existing_request_response::<crate::Ipc, Req, Resp>(node, name, limits)?;
        Some(Self {
            factory,
            elsewhere: services::works_elsewhere(name),
            last: None,
        })
    }

    /// The share of a CPU the servers' processes used since the last look (1.0 is one whole
    /// CPU); `None` at the first look, or when their CPU time cannot be read.
    pub fn share(&mut self) -> Option<f64> {
        let now = Instant::now();
        let cpu = servers_cpu_seconds(&self.factory);
        let last = std::mem::replace(&mut self.last, cpu.map(|cpu| (cpu, now)));
        let ((before, then), cpu) = (last?, cpu?);
        let seconds = now.saturating_duration_since(then).as_secs_f64();
        (seconds > 0.0).then(|| (cpu - before).max(0.0) / seconds)
    }

    /// Whether the servers used at least a tenth of a CPU since the last look (so not at the
    /// first), or, while a server serves, one declares that it works elsewhere (a judge
    /// waiting on a GPU server; see [`services::works_elsewhere`]).
    pub fn working(&mut self) -> bool {
        let computing = self.share().is_some_and(|share| share >= WORKING_SHARE);
        let served = self.factory.dynamic_config().number_of_servers() > 0;
        computing || (served && is_declared(&self.elsewhere))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Ipc, RpcServer, Transport};
    use iceoryx2::node::NodeBuilder;
    use irle_common::wire::{SolveRequest, SolveResponse};
    use std::time::Duration;

    /// The CPU time this thread has used, in seconds.
    fn thread_cpu() -> f64 {
        let mut now = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: clock_gettime(2) writes the time into `now`.
        unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut now) };
        now.tv_sec as f64 + now.tv_nsec as f64 * 1e-9
    }

    #[test]
    fn a_watch_sees_the_cpu_its_servers_use_and_no_service_is_not_watched() {
        let node = NodeBuilder::new().create::<Ipc>().unwrap();
        let name = format!("irle/test-work-{}/solve", std::process::id());
        let limits = Transport::default().limits;
        assert!(WorkWatch::<SolveRequest, SolveResponse>::open(&node, &name, limits).is_none());
        let transport = Transport::default();
        let _server =
            RpcServer::<SolveRequest, SolveResponse, Ipc>::create(&node, &name, &transport)
                .unwrap();
        let mut watch = WorkWatch::<SolveRequest, SolveResponse>::open(&node, &name, limits)
            .expect("the served service");
        let started = Instant::now();
        assert_eq!(watch.share(), None, "nothing to compare at the first look");
        // This process serves it: what this thread computes is its server's work.
        let spun_from = thread_cpu();
        let mut spun = 0u64;
        while thread_cpu() - spun_from < 0.2 {
            spun = std::hint::black_box(spun.wrapping_add(1));
        }
        std::thread::sleep(Duration::from_millis(10));
        let share = watch.share().expect("a second look");
        let (worked, wall) = (thread_cpu() - spun_from, started.elapsed().as_secs_f64());
        // The looks' interval lies within `wall`, and in it the process used at least the 0.2 s
        // spun, less a clock tick (10 ms) at each end of the CPU times read.
        assert!(
            share >= (0.2 - 0.02) / wall,
            "a share of {share} after {worked} s of work in {wall} s"
        );
    }

    #[test]
    fn a_watch_takes_a_servers_word_that_it_works_elsewhere_only_while_it_serves() {
        let node = NodeBuilder::new().create::<Ipc>().unwrap();
        let name = format!("irle/test-elsewhere-{}/verdict", std::process::id());
        let transport = Transport::default();
        let server =
            RpcServer::<SolveRequest, SolveResponse, Ipc>::create(&node, &name, &transport)
                .unwrap();
        let limits = transport.limits;
        let mut watch = WorkWatch::<SolveRequest, SolveResponse>::open(&node, &name, limits)
            .expect("the served service");
        assert!(
            !watch.working(),
            "no word, and nothing to compare at the first look"
        );
        let word = crate::declare(&node, &services::works_elsewhere(&name), limits).unwrap();
        assert!(watch.working(), "the server's word");
        drop(server);
        assert!(!watch.working(), "the word of a service no one serves");
        drop(word);
    }
}
