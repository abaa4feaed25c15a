//! The zenoh session of a bridge: quiet (peer mode, listening and connecting only where told,
//! no scouting), with a lease, connection retries and, with `--tls`, mutual TLS.

use crate::Error;
use crate::cli::BridgeArgs;
use std::path::Path;
use zenoh::Wait;

/// A quiet zenoh configuration: peer mode, listening and connecting only on the endpoints
/// given, multicast and gossip scouting off, and the `extra` settings.
pub fn quiet_config(
    listen: &[String],
    connect: &[String],
    extra: &[(&str, String)],
) -> Result<zenoh::Config, Error> {
    let list =
        |endpoints: &[String]| serde_json::to_string(endpoints).unwrap_or_else(|_| "[]".into());
    let mut config = zenoh::Config::default();
    let quiet = [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", list(listen)),
        ("connect/endpoints", list(connect)),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
    ];
    for (key, value) in quiet.iter().chain(extra) {
        config
            .insert_json5(key, value)
            .map_err(|e| Error::Zenoh(format!("setting {key} = {value}: {e}")))?;
    }
    Ok(config)
}

/// The files of `--tls DIR`, in the order zenoh's settings need them.
const TLS_FILES: [&str; 3] = ["ca.pem", "cert.pem", "key.pem"];

/// The zenoh settings of mutual TLS from `dir` (checked: the files are there, readable, PEM),
/// after checking every endpoint is a `tls/` one; without `dir`, that none is.
fn tls_settings(
    dir: Option<&Path>,
    endpoints: &[String],
) -> Result<Vec<(&'static str, String)>, Error> {
    let Some(dir) = dir else {
        if let Some(endpoint) = endpoints.iter().find(|e| e.starts_with("tls/")) {
            return Err(Error::Usage(format!(
                "{endpoint} is a TLS endpoint: give --tls DIR with ca.pem, cert.pem and key.pem"
            )));
        }
        for endpoint in endpoints.iter().filter(|e| !is_loopback(e)) {
            tracing::warn!(
                "{endpoint} is plain TCP: anyone who reaches it can ask or answer; use --tls DIR between hosts"
            );
        }
        return Ok(Vec::new());
    };
    if let Some(endpoint) = endpoints.iter().find(|e| !e.starts_with("tls/")) {
        return Err(Error::Usage(format!(
            "with --tls every endpoint is tls/HOST:PORT, not {endpoint}"
        )));
    }
    let mut paths = Vec::new();
    for name in TLS_FILES {
        let path = dir.join(name);
        let text =
            irle_common::files::read_text_limited(&path, 1 << 20, "a PEM file").map_err(|e| {
                Error::Usage(format!("--tls {}: cannot read {name}: {e}", dir.display()))
            })?;
        if !text.contains("-----BEGIN ") {
            return Err(Error::Usage(format!(
                "--tls {}: {name} is not a PEM file",
                dir.display()
            )));
        }
        let quoted = serde_json::to_string(&path.display().to_string())
            .map_err(|e| Error::Usage(format!("--tls {}: {e}", dir.display())))?;
        paths.push(quoted);
    }
    let [ca, cert, key] = [&paths[0], &paths[1], &paths[2]];
    Ok(vec![
        ("transport/link/tls/root_ca_certificate", ca.clone()),
        ("transport/link/tls/listen_certificate", cert.clone()),
        ("transport/link/tls/listen_private_key", key.clone()),
        ("transport/link/tls/connect_certificate", cert.clone()),
        ("transport/link/tls/connect_private_key", key.clone()),
        ("transport/link/tls/enable_mtls", "true".into()),
        ("transport/link/tls/verify_name_on_connect", "true".into()),
    ])
}

/// Whether an endpoint's host is this host's loopback.
fn is_loopback(endpoint: &str) -> bool {
    let host = endpoint.split_once('/').map_or(endpoint, |(_, rest)| rest);
    ["127.", "[::1]", "localhost"]
        .iter()
        .any(|prefix| host.starts_with(prefix))
}

/// The zenoh session of these flags: quiet (see [`quiet_config`]), with the lease, retries and
/// (with `--tls`) mutual TLS.
pub fn open_session(args: &BridgeArgs) -> Result<zenoh::Session, Error> {
    if args.listen.is_empty() && args.connect.is_empty() {
        return Err(Error::Usage(
            "give --listen ENDPOINT (this host's address, for the other to connect to) or \
             --connect ENDPOINT (the other host's): with neither, no host can reach this one"
                .into(),
        ));
    }
    let flags = args.listen.iter().map(|e| ("listen", e));
    for (flag, endpoint) in flags.chain(args.connect.iter().map(|e| ("connect", e))) {
        crate::cli::check_endpoint(endpoint)
            .map_err(|why| Error::Usage(format!("--{flag} {endpoint}: {why}")))?;
    }
    let endpoints: Vec<String> = args.listen.iter().chain(&args.connect).cloned().collect();
    let tls = tls_settings(args.tls.as_deref(), &endpoints)?;
    let settings = [
        (
            "transport/link/tx/lease",
            format!("{}", (args.lease * 1000.0) as u64),
        ),
        (
            "connect/retry",
            "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}".into(),
        ),
    ];
    let settings: Vec<(&str, String)> = settings.into_iter().chain(tls).collect();
    let config = quiet_config(&args.listen, &args.connect, &settings)?;
    zenoh::open(config)
        .wait()
        .map_err(|e| Error::Zenoh(format!("cannot open the session: {e}")))
}
