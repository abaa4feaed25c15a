//! The `irle-bridge` command line, typed, so the launcher builds it as a value.

use irle_common::cli::{parse_count, parse_seconds};
use irle_ipc::ServiceArgs;

/// Carry an irle service (an evaluator or the simulator) between hosts over zenoh.
#[derive(Debug, Clone, PartialEq, clap::Parser, serde::Serialize)]
#[command(name = "irle-bridge", version)]
pub struct Args {
    /// What the bridge does.
    #[command(subcommand)]
    pub mode: Mode,
}

/// What the bridge does.
#[derive(Debug, Clone, PartialEq, clap::Subcommand, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// On the host that has the service: answer queries from other hosts by calling it here.
    Export(BridgeArgs),
    /// On the host that has the learners: serve the service here, forwarding each request.
    Import(BridgeArgs),
    /// Measure the bridge against plain zenoh in the same run (latency; throughput across a
    /// delayed link) and print the figures.
    Bench(BenchArgs),
    /// Reply to benchmark queries (used by `bench`).
    #[command(hide = true)]
    Echo(EchoArgs),
}

/// What an `export` or `import` bridge carries, and how it reaches the other host.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct BridgeArgs {
    /// The experiment, service limits and trace file.
    #[command(flatten)]
    #[serde(flatten)]
    pub service: ServiceArgs,
    /// Carry evaluator NAME's `verdict` service.
    #[arg(
        long,
        value_name = "NAME",
        required_unless_present = "simulator",
        conflicts_with = "simulator"
    )]
    pub evaluator: Option<String>,
    /// Carry the simulator's services: `solve`, and `advantages` (the pages that certify a
    /// vertex-free learner's stop exactly; a simulator that serves `solve` alone is fine, its
    /// learners then stop on samples).
    #[arg(long)]
    pub simulator: bool,
    /// The experiment's name on the network (keys `irle/<network>/...`; default: --experiment).
    #[arg(long)]
    pub network: Option<String>,
    /// Listen on this zenoh endpoint, e.g. tcp/10.0.0.2:17447 (repeatable; default: nowhere).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Connect to this zenoh endpoint (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Mutual TLS: DIR holds `ca.pem` (the certificate authority both hosts trust),
    /// `cert.pem` (this host's certificate from it, naming the host's address) and `key.pem`
    /// (its private key, owner-only). Only a host with a certificate from the same authority can
    /// connect, and the traffic is encrypted. Endpoints are then `tls/HOST:PORT`; without it
    /// they are plain `tcp/` (the README's "Across two machines" makes the files).
    #[arg(long, value_name = "DIR")]
    pub tls: Option<std::path::PathBuf>,
    /// Seconds without traffic after which the other host counts as gone, 0.5 to 60.
    #[arg(long, default_value_t = DEFAULT_LEASE, value_parser = |s: &str| parse_seconds(s, 0.5, 60.0))]
    pub lease: f64,
    /// (import) Seconds to wait for one remote answer before asking again, 0.1 to 86400
    /// (default: 600 for an evaluator, whose person may take minutes; 60 for the simulator).
    #[arg(long, value_parser = |s: &str| parse_seconds(s, 0.1, 86_400.0))]
    pub answer_timeout: Option<f64>,
}

/// Flags of `irle-bridge bench`.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct BenchArgs {
    /// Round trips per latency measurement.
    #[arg(long, default_value_t = 2000, value_parser = |s: &str| parse_count(s, 1_000_000_000))]
    pub requests: usize,
    /// Milliseconds the relay adds in each direction for the throughput run.
    #[arg(long, default_value_t = 5)]
    pub delay_ms: u64,
    /// Clients sending 16 requests at a time each, for the throughput run.
    #[arg(long, default_value_t = 8, value_parser = |s: &str| parse_count(s, 64))]
    pub clients: usize,
    /// Seconds per throughput measurement, 0.1 to 3600.
    #[arg(long, default_value_t = 3.0, value_parser = |s: &str| parse_seconds(s, 0.1, 3600.0))]
    pub seconds: f64,
    /// Solves per batch for the remote simulator's run, as a learner asks them (`split` with no
    /// sign known asks 1000 a question).
    #[arg(long, default_value_t = 1000, value_parser = |s: &str| parse_count(s, 1_000_000))]
    pub solves: usize,
}

/// Flags of the hidden `irle-bridge echo`.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct EchoArgs {
    /// The endpoint to listen on.
    #[arg(long)]
    pub listen: String,
}

/// `--lease`'s default: seconds without traffic before the other host counts as gone.
pub const DEFAULT_LEASE: f64 = 3.0;

impl BridgeArgs {
    /// A bridge that carries evaluator `evaluator`'s service (the simulator's if `None`) for the
    /// experiment called `network` on the network, connecting to `endpoint`; the rest at its
    /// defaults.
    pub fn carrying(evaluator: Option<String>, network: &str, endpoint: &str) -> Self {
        Self {
            service: ServiceArgs::default(),
            simulator: evaluator.is_none(),
            evaluator,
            network: Some(network.to_string()),
            listen: Vec::new(),
            connect: vec![endpoint.to_string()],
            tls: None,
            lease: DEFAULT_LEASE,
            answer_timeout: None,
        }
    }
}

/// Why `endpoint` is not one the bridge can use (`tcp/HOST:PORT` or `tls/HOST:PORT`, as zenoh
/// writes them, with an optional `?metadata` or `#config`), or `Ok`.
pub fn check_endpoint(endpoint: &str) -> Result<(), String> {
    let form = "not PROTOCOL/HOST:PORT, e.g. tcp/10.0.0.2:17447";
    let Some((protocol, address)) = endpoint.split_once('/') else {
        return Err(form.into());
    };
    if !["tcp", "tls"].contains(&protocol) {
        return Err(format!("the bridge speaks tcp/ or tls/, not {protocol}/"));
    }
    let address = address.split(['?', '#']).next().unwrap_or_default();
    let Some((host, port)) = address.rsplit_once(':') else {
        return Err(form.into());
    };
    match port.parse::<u16>() {
        Ok(port) if port > 0 && !host.is_empty() => Ok(()),
        _ => Err(format!(
            "{port:?} is not a port (1 to 65535), or the host is missing; {form}"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use irle_common::cli::CommandLine;

    #[test]
    fn the_flags_parse_back_into_the_same_arguments() {
        let mut args = Args::parse_from(["irle-bridge", "import", "--simulator"]);
        let Mode::Import(carry) = &mut args.mode else {
            panic!("not an import: {args:?}");
        };
        carry.simulator = false;
        carry.evaluator = Some("w1".into());
        carry.connect = vec!["tcp/10.0.0.2:17447".into()];
        carry.network = Some("-net".into());
        carry.answer_timeout = Some(12.5);
        assert_eq!(args.reparse().unwrap(), args);
    }

    #[test]
    fn endpoints_are_checked_before_zenoh_sees_them() {
        for good in [
            "tcp/10.0.0.2:17447",
            "tcp/[::1]:7447",
            "tls/host.example:7447",
            "tcp/127.0.0.1:7447#iface=lo",
        ] {
            assert_eq!(check_endpoint(good), Ok(()), "{good}");
        }
        for (bad, says) in [
            ("nonsense", "not PROTOCOL/HOST:PORT"),
            ("udp/10.0.0.2:7447", "not udp/"),
            ("tcp/10.0.0.2", "not PROTOCOL/HOST:PORT"),
            ("tcp/127.0.0.1:99999", "\"99999\" is not a port"),
            ("tcp/:7447", "the host is missing"),
            ("tcp/127.0.0.1:0", "\"0\" is not a port"),
        ] {
            let why = check_endpoint(bad).expect_err(bad);
            assert!(why.contains(says), "{bad}: {why}");
        }
    }
}
