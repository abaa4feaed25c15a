//! How a process joins the transport: the flags every irle process shares ([`ServiceArgs`]),
//! and the typed settings they give ([`Transport`]: limits, how clients wait, how servers poll).
//!
//! This is the one place the transport's tuning knobs are read: each is a flag, which its
//! `IRLE_*` environment variable fills when the flag is not given.

use irle_common::services::Limits;
use std::time::Duration;

/// The most clients a service takes: iceoryx2 0.10 takes about 3.5 s of system time to make a
/// service's shared memory at 4096 (every client's slots in every process's mapping), and fails
/// to make one at 32768.
pub const MAX_CLIENTS: usize = 4096;

/// The most processes a service takes (for [`MAX_CLIENTS`] learners and the other processes).
pub const MAX_NODES: usize = 8192;

/// A service limit of at least 1 and at most `MAX`.
fn limit<const MAX: usize>(text: &str) -> Result<usize, String> {
    irle_common::cli::parse_count(text, MAX)
}

/// The flags that say which services a process joins, how long it waits for peers, how it
/// polls before it blocks, and where it writes its trace.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct ServiceArgs {
    /// The experiment: every service name is namespaced by it, so experiments never cross.
    #[arg(long, default_value = DEFAULT_EXPERIMENT, value_parser = irle_common::cli::parse_experiment)]
    pub experiment: String,
    /// Clients per service (learners sharing one evaluator), 1 to 4096; must be equal in every
    /// process.
    #[arg(long, default_value_t = Limits::default().max_clients, value_parser = limit::<MAX_CLIENTS>)]
    pub max_clients: usize,
    /// Processes per service, 1 to 8192; must be equal in every process.
    #[arg(long, default_value_t = Limits::default().max_nodes, value_parser = limit::<MAX_NODES>)]
    pub max_nodes: usize,
    /// Seconds to wait for a peer (a server to appear, an answer) before giving up; never on a
    /// peer that is paused, where a person answers, or whose process (or a child process of it,
    /// or behind a bridge, its servers on the other host) is working (using CPU).
    #[arg(long, default_value_t = DEFAULT_WAIT_TIMEOUT)]
    pub wait_timeout: u64,
    /// Write a Chrome/Perfetto trace of this process's spans to FILE (open it in ui.perfetto.dev).
    #[arg(long, value_name = "FILE")]
    pub trace: Option<std::path::PathBuf>,
    /// How long a client polls for its answer before it blocks, in microseconds.
    #[arg(
        long,
        env = "IRLE_CLIENT_SPIN_US",
        default_value_t = 50,
        value_name = "US",
        help_heading = "Transport tuning (for measuring; BENCHMARKS.md §1)"
    )]
    pub client_spin_us: u64,
    /// How long a server polls for the next request after answering, in microseconds.
    #[arg(
        long,
        env = "IRLE_SERVER_SPIN_US",
        default_value_t = 100,
        value_name = "US",
        help_heading = "Transport tuning (for measuring; BENCHMARKS.md §1)"
    )]
    pub server_spin_us: u64,
    /// How long an idle server sleeps at most before it looks around (for a stop, dead
    /// peers), in milliseconds; no wake-up waits for it.
    #[arg(
        long,
        env = "IRLE_IDLE_TICK_MS",
        default_value_t = 1000,
        value_name = "MS",
        help_heading = "Transport tuning (for measuring; BENCHMARKS.md §1)"
    )]
    pub idle_tick_ms: u64,
    /// Whether a client shares sleep words with its server, so that each side wakes the other
    /// only when it sleeps (`off`: every wake-up through an iceoryx2 event).
    #[arg(long, env = "IRLE_WAKE_WORDS", value_enum, default_value_t = Switch::On,
          help_heading = "Transport tuning (for measuring; BENCHMARKS.md §1)")]
    pub wake_words: Switch,
    /// Whether a server also answers on lanes of its service, a few clients each, so that a
    /// response's cost does not grow with the clients (`off`: one port for all).
    #[arg(long, env = "IRLE_LANES", value_enum, default_value_t = Switch::On,
          help_heading = "Transport tuning (for measuring; BENCHMARKS.md §1)")]
    pub lanes: Switch,
}

/// `--experiment`'s default.
pub const DEFAULT_EXPERIMENT: &str = "default";
/// `--wait-timeout`'s default, in seconds.
pub const DEFAULT_WAIT_TIMEOUT: u64 = 600;

/// A feature that is on or off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Switch {
    /// On.
    On,
    /// Off.
    Off,
}

impl Default for ServiceArgs {
    fn default() -> Self {
        let limits = Limits::default();
        let (wait, server) = (WaitSettings::default(), ServerSettings::default());
        Self {
            experiment: DEFAULT_EXPERIMENT.into(),
            max_clients: limits.max_clients,
            max_nodes: limits.max_nodes,
            wait_timeout: DEFAULT_WAIT_TIMEOUT,
            trace: None,
            client_spin_us: wait.spin.as_micros() as u64,
            server_spin_us: server.spin.as_micros() as u64,
            idle_tick_ms: server.idle_tick.as_millis() as u64,
            wake_words: Switch::On,
            lanes: Switch::On,
        }
    }
}

impl ServiceArgs {
    /// The service limits these flags give.
    pub fn limits(&self) -> Limits {
        Limits {
            max_clients: self.max_clients,
            max_nodes: self.max_nodes,
        }
    }

    /// The transport settings these flags give.
    pub fn transport(&self) -> Transport {
        Transport {
            limits: self.limits(),
            wait: WaitSettings {
                timeout: Duration::from_secs(self.wait_timeout),
                spin: Duration::from_micros(self.client_spin_us),
                wake_words: self.wake_words == Switch::On,
                ..WaitSettings::default()
            },
            server: ServerSettings {
                spin: Duration::from_micros(self.server_spin_us),
                idle_tick: Duration::from_millis(self.idle_tick_ms.max(1)),
                lanes: self.lanes == Switch::On,
                lane_window: None,
            },
        }
    }
}

/// Everything a process needs to open clients and servers: limits, waiting, polling.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Transport {
    /// The services' capacity limits (the same in every process).
    pub limits: Limits,
    /// How clients wait for answers.
    pub wait: WaitSettings,
    /// How servers wait for requests.
    pub server: ServerSettings,
}

/// How long a client waits for a peer, how often it says so, and how it polls before blocking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaitSettings {
    /// Give up after this long without an answer or sign of life (a server that works is one).
    pub timeout: Duration,
    /// Log a "still waiting" line this often.
    pub report_every: Duration,
    /// After sending, poll this long for the answer, yielding the CPU, before blocking; an
    /// idle process blocks, so it uses no CPU.
    pub spin: Duration,
    /// Block at most this long at a time before looking again (for a lost server, a signal,
    /// the deadline); no wake-up is lost, so this is not what bounds an answer's latency.
    pub slice: Duration,
    /// Whether the client shares sleep words with its server (see `wake_words`).
    pub wake_words: bool,
}

impl Default for WaitSettings {
    fn default() -> Self {
        Self {
            timeout: Duration::from_secs(DEFAULT_WAIT_TIMEOUT),
            report_every: Duration::from_secs(5),
            spin: Duration::from_micros(50),
            slice: Duration::from_millis(200),
            wake_words: true,
        }
    }
}

/// How a server waits for requests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServerSettings {
    /// After answering, poll this long for the next request, yielding the CPU, before blocking.
    pub spin: Duration,
    /// Sleep at most this long when no request comes, then look around (the serving loop's
    /// tick: a stop asked for, dead clients); a request wakes the server at once.
    pub idle_tick: Duration,
    /// Whether to answer on the service's lanes too (see `lanes`).
    pub lanes: bool,
    /// Requests a client may keep in flight on this server's lanes, if more than
    /// [`crate::MAX_IN_FLIGHT`]: for a server whose answers come from far away (a bridge), since
    /// a client then gets this many answers per round trip.
    pub lane_window: Option<usize>,
}

impl Default for ServerSettings {
    fn default() -> Self {
        Self {
            spin: Duration::from_micros(100),
            idle_tick: Duration::from_secs(1),
            lanes: true,
            lane_window: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_flags_give_the_default_settings() {
        assert_eq!(ServiceArgs::default().transport(), Transport::default());
    }
}
