//! Beyond one host: `irle-bridge` carries an evaluator's `verdict` service and the simulator's
//! `solve` and `advantages` services over zenoh between two "hosts" on loopback (each its own
//! experiment namespace in iceoryx2, joined by one zenoh link). Learners on host A reach their
//! optimal policy through it, also when the evaluator's bridge is killed and restarted, and
//! when it is stopped for longer than the lease; the evaluator's answer log shows no question
//! reached it twice. A vertex-free learner certifies its stop across hosts as on one, and each
//! answer crosses as soon as it is given. The bridge is built with the workspace, so every test
//! here runs it.

use crate::harness::{
    self, Processes, TempDir, binary, check_learner_matches_in_process, free_port,
    in_process_result, learner_args, learner_result, objective_args, reproduce_args,
    simulator_args, unique,
};
use crate::multi_process::{finds_the_walkers_w1_policy, impatient_walker};
use crate::python::FirstQuestion;
use irle_bridge::cli::{Args as BridgeCommand, BridgeArgs, Mode};
use irle_common::cli::CommandLine;
use irle_common::wire::{SolveRequest, SolveResponse};
use irle_ipc::{RpcClient, RpcServer};
use irle_launcher::cli::{Command as Subcommand, RemoteArg};
use std::collections::HashSet;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const TIMEOUT: Duration = Duration::from_secs(120);

/// What an `irle-bridge` of `experiment` carries: evaluator `evaluator`'s service (the
/// simulator's if `None`), under `network` on the network if given.
fn carry(experiment: &str, evaluator: Option<&str>, network: Option<&str>) -> BridgeArgs {
    BridgeArgs {
        service: harness::service(experiment),
        network: network.map(str::to_string),
        connect: Vec::new(),
        ..BridgeArgs::carrying(evaluator.map(str::to_string), "", "")
    }
}

/// The flags of a bridge exporting `carry`, listening on `endpoint`.
fn export_flags(mut carry: BridgeArgs, endpoint: &str) -> Vec<String> {
    carry.listen = vec![endpoint.to_string()];
    bridge_flags(Mode::Export(carry))
}

/// The flags of a bridge importing `carry`, connecting to `endpoint`.
fn import_flags(mut carry: BridgeArgs, endpoint: &str) -> Vec<String> {
    carry.connect = vec![endpoint.to_string()];
    bridge_flags(Mode::Import(carry))
}

fn bridge_flags(mode: Mode) -> Vec<String> {
    BridgeCommand { mode }.to_args().unwrap()
}

/// An `irle-bridge` with `flags`, its stdout dropped.
fn bridge(flags: Vec<String>) -> Command {
    let mut command = Command::new(binary("irle-bridge"));
    command.args(flags).stdout(Stdio::null());
    command
}

/// An evaluator of `experiment` judging as objective `objective`.
fn evaluator(experiment: &str, objective: &str) -> Command {
    harness::server("irle-evaluator", &objective_args(experiment, objective))
}

/// The simulator of `experiment`.
fn simulator(experiment: &str) -> Command {
    harness::server("irle-simulator", &simulator_args(experiment))
}

/// `irle reproduce` as `host_a`, reaching the `remotes` (`NAME=ENDPOINT`) of `host_b`.
fn remote_reproduce(
    host_a: &str,
    host_b: &str,
    remotes: &[String],
) -> irle_launcher::cli::ReproduceArgs {
    let mut args = reproduce_args(host_a);
    args.remote_network = Some(host_b.to_string());
    args.remote_evaluator = remotes
        .iter()
        .map(|r| RemoteArg::parse(r).unwrap())
        .collect();
    args
}

fn log_records(path: &std::path::Path) -> usize {
    irle_evaluator::log::read_log(path).map_or(0, |r| r.len())
}

fn wait_for_records(path: &std::path::Path, at_least: usize, processes: &Processes) {
    let started = Instant::now();
    while log_records(path) < at_least {
        assert!(started.elapsed() < TIMEOUT, "{}", processes.all_logs());
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn learners_reach_a_remote_evaluator_through_two_bridges_across_faults() {
    let (host_a, host_b, network) = (unique("host-a"), unique("host-b"), unique("net"));
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let dir = TempDir::new(&unique("bridge"));
    let log = dir.0.join("answers.log");
    let mut processes = Processes::new("bridge");
    // Host B: the evaluator and its bridge, listening.
    let logged = irle_evaluator::cli::Args {
        think_ms: 15,
        log: Some(log.clone()),
        ..objective_args(&host_b, "w1")
    };
    processes.start("evaluator", &mut harness::server("irle-evaluator", &logged));
    let export = |processes: &mut Processes, label: &str| {
        let carried = carry(&host_b, Some("w1"), Some(&network));
        processes.start(label, &mut bridge(export_flags(carried, &endpoint)));
    };
    export(&mut processes, "export-1");
    // The simulator too lives on B, behind a bridge of its own.
    let simulator_endpoint = format!("tcp/127.0.0.1:{}", free_port());
    processes.start("simulator", &mut simulator(&host_b));
    let carried = carry(&host_b, None, Some(&network));
    processes.start(
        "export-simulator",
        &mut bridge(export_flags(carried, &simulator_endpoint)),
    );
    // Host A: the bridges connecting to B, and two learners.
    let carried = carry(&host_a, None, Some(&network));
    processes.start(
        "import-simulator",
        &mut bridge(import_flags(carried, &simulator_endpoint)),
    );
    let carried = BridgeArgs {
        answer_timeout: Some(2.0),
        ..carry(&host_a, Some("w1"), Some(&network))
    };
    processes.start("import", &mut bridge(import_flags(carried, &endpoint)));
    for robot in ["puller", "crawler"] {
        let mut args = learner_args(&host_a, robot, "w1", robot);
        args.service.wait_timeout = 90;
        processes.start(robot, &mut harness::learner(&args));
    }
    // A crash of B's bridge, a restart, then a stop longer than the lease.
    wait_for_records(&log, 5, &processes);
    processes.kill("export-1");
    std::thread::sleep(Duration::from_millis(300));
    export(&mut processes, "export-2");
    let before_stop = log_records(&log);
    wait_for_records(&log, before_stop + 5, &processes);
    processes.signal("export-2", libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(4));
    processes.signal("export-2", libc::SIGCONT);

    let mut asked = 0;
    for robot in ["puller", "crawler"] {
        let (status, stdout) = processes.wait_exit(robot, TIMEOUT);
        assert!(status.success(), "{}", processes.all_logs());
        check_learner_matches_in_process(&learner_result(&stdout), robot, "w1");
        asked += in_process_result(robot, "w1").1;
    }
    let records = irle_evaluator::log::read_log(&log).unwrap();
    let mut seen = HashSet::new();
    for record in &records {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert!(
            seen.insert((bits(&record.first), bits(&record.second), record.attempt)),
            "question {} of {} reached the evaluator twice",
            record.query_id,
            record.learner
        );
    }
    assert!(
        records.len() <= asked,
        "{} answers for {asked} questions",
        records.len()
    );
    let said = processes.log("import");
    assert!(
        said.contains("unavailable") || said.contains("hung"),
        "the importing bridge never reported the faults:\n{said}"
    );
}

/// No deadline on a person across hosts: a learner on host A whose `--wait-timeout` is 1 s
/// waits for a person on host B (a `--stdin` evaluator) who takes 6 s an answer, while the
/// importing bridge asks again every 2 s; that bridge says a person is answering, not that B
/// is hung. Before, the learner gave up after 1 s: no one on A said that a person answers.
/// Carries evaluator `name` of `host_b` to `host_a` under `network` through two bridges at
/// `endpoint` (the importing one asking again after `answer_timeout` s), and starts `host_a`'s
/// simulator.
fn bridge_evaluator(
    processes: &mut Processes,
    (host_a, host_b, network): (&str, &str, &str),
    endpoint: &str,
    name: &str,
    answer_timeout: f64,
) {
    let carried = carry(host_b, Some(name), Some(network));
    processes.start("export", &mut bridge(export_flags(carried, endpoint)));
    processes.start("simulator", &mut simulator(host_a));
    let carried = BridgeArgs {
        answer_timeout: Some(answer_timeout),
        ..carry(host_a, Some(name), Some(network))
    };
    processes.start("import", &mut bridge(import_flags(carried, endpoint)));
}

#[test]
fn a_person_on_the_other_host_is_waited_for_without_a_deadline() {
    let (host_a, host_b, network) = (unique("person-a"), unique("person-b"), unique("net"));
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut processes = Processes::new("bridge-person");
    let person = irle_evaluator::cli::Args {
        stdin: true,
        features: Some(3),
        name: Some("w1".into()),
        ..harness::evaluator_args(&host_b)
    };
    let mut command = harness::typed("irle-evaluator", &person);
    command.stdin(Stdio::piped()).stdout(Stdio::piped());
    let never = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let child = processes.start("person", &mut command);
    let script = crate::multi_process::scripted_person(child, never, Duration::from_secs(6));
    let hosts = (host_a.as_str(), host_b.as_str(), network.as_str());
    bridge_evaluator(&mut processes, hosts, &endpoint, "w1", 2.0);
    // Once A's bridge has B's word, the learner starts (sooner, it would wait 1 s at most for
    // a bridge that has not heard from B yet).
    processes.wait_for_log("import", "a person answers on the other host", TIMEOUT);
    let learner = &mut impatient_walker(&host_a, "w1", "walker-w1", 1);
    processes.start("learner", learner);
    finds_the_walkers_w1_policy(&mut processes, "learner");
    let (learner, import) = (processes.log("learner"), processes.log("import"));
    assert!(learner.contains("a person is answering"), "{learner}");
    assert!(
        import.contains("a person is answering") && !import.contains("hung"),
        "{import}"
    );
    drop(processes);
    assert!(!script.join().unwrap().is_empty());
}

/// A judge on the other host that computes longer than the importing bridge's `--answer-timeout`
/// and its learner's `--wait-timeout` (1.5 s of CPU, then 8 s in a child process, against 1 s
/// and 6 s) is said to be working there, and the learner waits on for its answer. The bridge's
/// first timeouts may still say "hung": the exporting bridge knows the servers work after two
/// looks at their CPU a second apart, and the importing bridge hears it within a second more
/// (the learner's 6 s leave room for that), so this is the order of things at a 1 s timeout,
/// not at the default 60 s.
#[test]
fn a_judge_that_computes_on_the_other_host_is_said_to_be_working() {
    let first = FirstQuestion {
        own_cpu: 1.5,
        in_child: 8.0,
        ..FirstQuestion::default()
    };
    a_slow_judge_on_the_other_host_is_said_to_be_working("busy", first);
}

/// A judge on the other host that waits 8 s on work outside its processes, and says so
/// (`declare_working`), is said to be working there too.
#[test]
fn a_judge_that_declares_it_works_elsewhere_on_the_other_host_is_said_to_be_working() {
    let first = FirstQuestion {
        asleep: 8.0,
        declare_working: true,
        ..FirstQuestion::default()
    };
    a_slow_judge_on_the_other_host_is_said_to_be_working("asleep", first);
}

/// When the link to a judge said to be working is cut (the exporting bridge killed), the
/// importing bridge stops saying so after its silent looks, and the learner, whose
/// `--wait-timeout` is 6 s, gives up instead of waiting for good.
#[test]
fn a_word_of_work_lapses_when_the_other_host_falls_silent() {
    let first = FirstQuestion {
        asleep: 600.0,
        declare_working: true,
        ..FirstQuestion::default()
    };
    let mut processes = slow_judge_across_hosts("silent", first);
    processes.wait_for_log("import", "on the other host is working", TIMEOUT);
    processes.kill("export");
    let (status, _) = processes.wait_exit("learner", TIMEOUT);
    let (learner, import) = (processes.log("learner"), processes.log("import"));
    assert!(!status.success(), "{learner}");
    assert!(learner.contains("no answer or sign of life"), "{learner}");
    assert!(import.contains("no word from the other host"), "{import}");
}

/// A learner on host A with a `--wait-timeout` of 6 s, asking a judge on host B that takes its
/// time over its first question as `first` says, through bridges whose `--answer-timeout` is
/// 1 s, waits on for the answer, told that the judge is working.
fn a_slow_judge_on_the_other_host_is_said_to_be_working(label: &str, first: FirstQuestion) {
    let mut processes = slow_judge_across_hosts(label, first);
    finds_the_walkers_w1_policy(&mut processes, "learner");
    let import = processes.log("import");
    assert!(
        import.contains("on the other host is working"),
        "{}",
        processes.all_logs()
    );
    assert!(processes.log("judge").contains("computed"), "{import}");
    let learner = processes.log("learner");
    assert!(
        learner.contains("declares it is working elsewhere"),
        "{learner}"
    );
}

/// A Python judge on host B that takes its time over its first question as `first` says
/// ("judge"), the bridges with an `--answer-timeout` of 1 s ("export", "import") and the
/// simulator on host A, and a learner there with a `--wait-timeout` of 6 s ("learner").
fn slow_judge_across_hosts(label: &str, first: FirstQuestion) -> Processes {
    let python = crate::python::venv_with_iceoryx2();
    let (host_a, host_b) = (unique(&format!("{label}-a")), unique(&format!("{label}-b")));
    let (network, endpoint) = (unique("net"), format!("tcp/127.0.0.1:{}", free_port()));
    let mut processes = Processes::new(&format!("bridge-{label}"));
    let judge = &mut crate::python::slow_judge(&python, (&host_b, "slow"), first);
    processes.start("judge", judge);
    processes.wait_for_log("judge", "serving", TIMEOUT);
    let hosts = (host_a.as_str(), host_b.as_str(), network.as_str());
    bridge_evaluator(&mut processes, hosts, &endpoint, "slow", 1.0);
    let learner = &mut impatient_walker(&host_a, "slow", "walker-slow", 6);
    processes.start("learner", learner);
    processes
}

/// The paper's experiment with both evaluators and the simulator on host B and the learners on
/// host A (`irle reproduce --remote-evaluator --remote-simulator`): the same tables as one host.
#[test]
fn the_papers_experiment_with_remote_evaluators_gives_the_one_host_tables() {
    let (host_a, host_b) = (unique("paper-a"), unique("paper-b"));
    let dir = TempDir::new(&unique("remote-paper"));
    let mut processes = Processes::new("remote-paper");
    let mut remotes = Vec::new();
    for objective in ["w1", "w2"] {
        processes.start(
            &format!("evaluator-{objective}"),
            &mut evaluator(&host_b, objective),
        );
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let carried = carry(&host_b, Some(objective), None);
        processes.start(
            &format!("export-{objective}"),
            &mut bridge(export_flags(carried, &endpoint)),
        );
        remotes.push(format!("{objective}={endpoint}"));
    }
    // The simulator is on B too.
    processes.start("simulator", &mut simulator(&host_b));
    let simulator_endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let carried = carry(&host_b, None, None);
    processes.start(
        "export-simulator",
        &mut bridge(export_flags(carried, &simulator_endpoint)),
    );
    let mut args = remote_reproduce(&host_a, &host_b, &remotes);
    args.remote_simulator = Some(simulator_endpoint);
    let remote = equals_one_host(args, harness::irle_with, &dir.0, &processes);
    let bridges = remote["processes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["role"] == "bridge")
        .count();
    assert_eq!(bridges, 3, "{}", remote["processes"]);
}

/// Runs `args` (an `irle reproduce` with remote services, its JSON written here) as the
/// command `run` makes of its flags, and checks its tables equal the one-host in-process run's;
/// returns its JSON.
fn equals_one_host(
    mut args: irle_launcher::cli::ReproduceArgs,
    run: impl FnOnce(Vec<String>) -> Command,
    dir: &std::path::Path,
    processes: &Processes,
) -> serde_json::Value {
    let (remote, local) = (dir.join("remote.json"), dir.join("local.json"));
    args.json = Some(remote.clone());
    let flags = irle_launcher::cli::Args {
        command: Subcommand::Reproduce(Box::new(args)),
    };
    let output = harness::run_with_timeout(&mut run(flags.to_args().unwrap()), TIMEOUT);
    assert!(
        output.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&output.stderr),
        processes.all_logs()
    );
    let mut args = reproduce_args(harness::DEFAULT_EXPERIMENT);
    (args.in_process, args.json) = (true, Some(local.clone()));
    let output = harness::run_with_timeout(&mut harness::reproduce(args), TIMEOUT);
    assert!(output.status.success());
    let read = |path: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    let (remote, local) = (read(&remote), read(&local));
    for table in ["table2", "table3", "table4"] {
        assert_eq!(remote[table], local[table], "{table} differs");
    }
    remote
}

/// Two network namespaces joined by a veth pair, removed on drop.
struct TwoHosts {
    names: [String; 2],
}

impl TwoHosts {
    /// Hosts A and B at 10.200.<subnet>.1 and .2, or why they cannot be made here.
    fn create(subnet: u8) -> Result<Self, String> {
        let id = std::process::id() % 100_000;
        let names = [format!("irle-a-{id}"), format!("irle-b-{id}")];
        let ip = |args: &[&str]| -> Result<(), String> {
            let output = Command::new("ip")
                .args(args)
                .output()
                .map_err(|e| format!("ip: {e}"))?;
            if output.status.success() {
                Ok(())
            } else {
                Err(format!(
                    "ip {}: {}",
                    args.join(" "),
                    String::from_utf8_lossy(&output.stderr).trim()
                ))
            }
        };
        ip(&["netns", "add", &names[0]])?;
        let hosts = Self { names };
        ip(&["netns", "add", &hosts.names[1]])?;
        let (va, vb) = (format!("ia{id}"), format!("ib{id}"));
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])?;
        for (host, link, address) in [(&hosts.names[0], &va, 1), (&hosts.names[1], &vb, 2)] {
            ip(&["link", "set", link, "netns", host])?;
            ip(&[
                "-n",
                host,
                "addr",
                "add",
                &format!("10.200.{subnet}.{address}/30"),
                "dev",
                link,
            ])?;
            ip(&["-n", host, "link", "set", link, "up"])?;
            ip(&["-n", host, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }

    /// `program` to run inside host `index` (0: A, 1: B).
    fn command(&self, index: usize, program: &std::path::Path) -> Command {
        let mut command = Command::new("ip");
        command
            .args(["netns", "exec", &self.names[index]])
            .arg(program);
        command
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        for name in &self.names {
            let _ = Command::new("ip").args(["netns", "del", name]).output();
        }
    }
}

/// The paper's experiment with both evaluators' bridges on host B and the learners, the
/// simulator and their bridges on host A, two network namespaces joined by a veth pair: the
/// one-host tables. Where namespaces cannot be made (no root, no `ip`), the test says so and
/// passes; the loopback tests above cover the same path.
#[test]
fn the_papers_experiment_across_two_network_namespaces_gives_the_one_host_tables() {
    let subnet = (std::process::id() % 250) as u8;
    let hosts = match TwoHosts::create(subnet) {
        Ok(hosts) => hosts,
        Err(why) => {
            eprintln!("skipped: cannot make two network namespaces here ({why})");
            return;
        }
    };
    let (host_a, host_b) = (unique("netns-a"), unique("netns-b"));
    let dir = TempDir::new(&unique("netns"));
    let mut processes = Processes::new("netns");
    let mut remotes = Vec::new();
    for (i, objective) in ["w1", "w2"].into_iter().enumerate() {
        processes.start(
            &format!("evaluator-{objective}"),
            &mut evaluator(&host_b, objective),
        );
        let endpoint = format!("tcp/10.200.{subnet}.2:{}", 17447 + i);
        let flags = export_flags(carry(&host_b, Some(objective), None), &endpoint);
        let mut export = hosts.command(1, &binary("irle-bridge"));
        export.args(flags).stdout(Stdio::null());
        processes.start(&format!("export-{objective}"), &mut export);
        remotes.push(format!("{objective}={endpoint}"));
    }
    let args = remote_reproduce(&host_a, &host_b, &remotes);
    let run = |flags: Vec<String>| {
        let mut command = hosts.command(0, &binary("irle"));
        command.args(flags);
        command
    };
    equals_one_host(args, run, &dir.0, &processes);
    drop(processes);
    drop(hosts);
}

/// An experiment file places an evaluator on another host (`remote = "tcp/..."`): the launcher
/// reaches it through a bridge, and the learner ends where the local evaluator leads.
#[test]
fn an_experiment_file_places_an_evaluator_on_another_host() {
    let (host_a, host_b) = (unique("file-a"), unique("file-b"));
    let dir = TempDir::new(&unique("remote-file"));
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut processes = Processes::new("remote-file");
    let far = irle_evaluator::cli::Args {
        name: Some("far".into()),
        ..objective_args(&host_b, "w1")
    };
    processes.start("evaluator", &mut harness::server("irle-evaluator", &far));
    processes.start(
        "export",
        &mut bridge(export_flags(carry(&host_b, Some("far"), None), &endpoint)),
    );
    let file = dir.0.join("placed.toml");
    std::fs::write(
        &file,
        format!(
            "[[evaluators]]\nname = \"far\"\nremote = \"{endpoint}\"\nnetwork = \"{host_b}\"\n\n\
             [[learners]]\nrobot = \"crawler\"\nevaluator = \"far\"\n"
        ),
    )
    .unwrap();
    let json = dir.0.join("out.json");
    let command = harness::experiment_command(&file, &host_a, |json_file, _, _| {
        *json_file = Some(json.clone());
    });
    let output = harness::run_with_timeout(&mut harness::irle(command), TIMEOUT);
    assert!(
        output.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&output.stderr),
        processes.all_logs()
    );
    let document: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let mut result = document["learners"][0].clone();
    result["state"] = "done".into();
    // Experiment files default to the split strategy.
    crate::harness::check_learner_matches_with(
        &result,
        "crawler",
        "w1",
        irle_learner::strategy::Strategy::Split,
    );
}

/// Makes, with the `openssl` command, a certificate authority and a certificate from it for
/// 127.0.0.1 in `dir` (`ca.pem`, `cert.pem`, `key.pem`, as `irle-bridge --tls DIR` reads them).
fn make_tls_dir(dir: &std::path::Path, label: &str) {
    std::fs::create_dir_all(dir).unwrap();
    let openssl = |args: &[String]| {
        let output = Command::new("openssl")
            .args(args)
            .current_dir(dir)
            .output()
            .expect("the openssl command runs");
        assert!(
            output.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
    };
    let words = |text: &str| -> Vec<String> { text.split_whitespace().map(String::from).collect() };
    let new_key = words("-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes");
    let mut ca = words("req -x509");
    ca.extend(new_key.iter().cloned());
    ca.extend(words("-keyout ca-key.pem -out ca.pem -days 2 -addext"));
    ca.extend(words(
        "basicConstraints=critical,CA:TRUE -addext keyUsage=critical,keyCertSign",
    ));
    ca.extend(["-subj".to_string(), format!("/CN=irle test CA {label}")]);
    openssl(&ca);
    let mut host = words("req");
    host.extend(new_key);
    host.extend(words("-keyout key.pem -out host.csr -subj /CN=127.0.0.1"));
    openssl(&host);
    std::fs::write(
        dir.join("host.ext"),
        "subjectAltName=IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n",
    )
    .unwrap();
    let sign = "x509 -req -in host.csr -CA ca.pem -CAkey ca-key.pem -CAcreateserial \
                -out cert.pem -days 2 -extfile host.ext";
    openssl(&words(sign));
}

/// `--tls DIR` between the hosts: a learner reaches the remote evaluator over mutual TLS, and
/// a host whose certificate comes from another authority gets no answer at all.
#[test]
fn bridges_with_tls_answer_only_hosts_of_the_same_authority() {
    let (host_a, host_b, rogue, network) = (
        unique("tls-a"),
        unique("tls-b"),
        unique("tls-rogue"),
        unique("tls-net"),
    );
    let dir = TempDir::new(&unique("tls"));
    let (ours, theirs) = (dir.0.join("ours"), dir.0.join("theirs"));
    make_tls_dir(&ours, "ours");
    make_tls_dir(&theirs, "theirs");
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let mut processes = Processes::new("tls");
    processes.start("evaluator", &mut evaluator(&host_b, "w1"));
    let tls = |experiment: &str, certificates: &std::path::Path| BridgeArgs {
        tls: Some(certificates.to_path_buf()),
        ..carry(experiment, Some("w1"), Some(&network))
    };
    processes.start(
        "export",
        &mut bridge(export_flags(tls(&host_b, &ours), &endpoint)),
    );
    for (host, certificates) in [(&host_a, &ours), (&rogue, &theirs)] {
        processes.start(&format!("simulator-{host}"), &mut simulator(host));
        let flags = import_flags(tls(host, certificates), &endpoint);
        processes.start(&format!("import-{host}"), &mut bridge(flags));
    }
    let learner = |host: &str, wait: u64| {
        let mut args = learner_args(host, "crawler", "w1", "crawler-w1");
        args.service.wait_timeout = wait;
        harness::learner(&args)
    };
    processes.start("learner", &mut learner(&host_a, 60));
    processes.start("rogue-learner", &mut learner(&rogue, 4));
    let (status, stdout) = processes.wait_exit("learner", TIMEOUT);
    assert!(status.success(), "{}", processes.all_logs());
    check_learner_matches_in_process(&learner_result(&stdout), "crawler", "w1");
    let (status, _) = processes.wait_exit("rogue-learner", TIMEOUT);
    assert!(
        !status.success()
            && processes
                .log("rogue-learner")
                .contains("no answer or sign of life"),
        "a host of another authority got answers: {}",
        processes.all_logs()
    );
}

/// Serves the solve service of `experiment` in this process, one request at a time: of requests
/// 1 and 2, whichever comes first is answered at once and the other only once `first_seen` is
/// set (at most a minute later); request `u64::MAX` stops it. Returns whether `first_seen` came
/// in time.
fn answer_one_then_wait(experiment: &str, first_seen: &AtomicBool) -> bool {
    let node = irle_ipc::open_node("test-judge").unwrap();
    let name = irle_common::services::solve(experiment);
    let transport = harness::service(experiment).transport();
    let server =
        RpcServer::<SolveRequest, SolveResponse>::create(&node, &name, &transport).unwrap();
    let mu = irle_common::FeatureExpectations::new(vec![0.0; 3]).unwrap();
    let (mut in_time, mut answered_one) = (true, false);
    let serving = server.serve_queued(
        &node,
        |_| 0,
        |request, _| {
            let started = Instant::now();
            let waits = [1, 2].contains(&request.request_id) && answered_one;
            answered_one |= [1, 2].contains(&request.request_id);
            while waits && !first_seen.load(Ordering::SeqCst) {
                if started.elapsed() > Duration::from_secs(60) {
                    in_time = false;
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            let answer = SolveResponse::ok(request.request_id, &[0], &mu, 0.0, 1, false);
            (request.request_id != u64::MAX).then_some(answer)
        },
    );
    serving.unwrap();
    in_time
}

/// The exporting bridge passes each answer on as soon as it is given, not once its batch's last
/// one is: a server on B answers the second of two requests only after the first answer has
/// reached A (whichever B gets first). Before, a learner sharing a person with others across
/// hosts waited for the person's answers to everyone in the bridge's batch.
#[test]
fn each_answer_crosses_as_soon_as_it_is_given() {
    let (host_a, host_b, network) = (unique("each-a"), unique("each-b"), unique("net"));
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut processes = Processes::new("bridge-each");
    let (exported, imported) = (
        carry(&host_b, None, Some(&network)),
        carry(&host_a, None, Some(&network)),
    );
    processes.start("export", &mut bridge(export_flags(exported, &endpoint)));
    processes.start("import", &mut bridge(import_flags(imported, &endpoint)));
    let node = irle_ipc::open_node("test-learner").unwrap();
    let open = |host: &str, timeout: Duration| {
        let mut transport = harness::service(host).transport();
        transport.wait.timeout = timeout;
        let service = irle_common::services::solve(host);
        RpcClient::<SolveRequest, SolveResponse>::create(&node, &service, "B", &transport).unwrap()
    };
    // The clients are had before B's server starts, so nothing below can stop the test before
    // it stops that server.
    let (client, stopper) = (
        open(&host_a, TIMEOUT),
        open(&host_b, Duration::from_millis(500)),
    );
    let weights = irle_common::Weights::new(vec![-1.0; 3]).unwrap();
    let request = |id| SolveRequest::new(id, "learner", "walker", &weights).unwrap();
    let (first_seen, mut order) = (AtomicBool::new(false), Vec::new());
    let (warmed, asked, in_time) = std::thread::scope(|scope| {
        let server = scope.spawn(|| answer_one_then_wait(&host_b, &first_seen));
        // Once the link carries a first answer, the two requests reach B's bridge together.
        let warmed = client.call(&node, request(0));
        let asked = warmed.is_ok().then(|| {
            client.call_each(&node, &[request(1), request(2)], |_, response| {
                order.push(response.request_id);
                first_seen.store(true, Ordering::SeqCst);
            })
        });
        let _ = stopper.call(&node, request(u64::MAX));
        (warmed, asked, server.join().unwrap())
    });
    warmed.unwrap();
    asked.unwrap().unwrap();
    assert!(in_time, "the first answer waited for the second");
    order.sort_unstable();
    assert_eq!(order, [1, 2]);
}

/// A vertex-free learner whose simulator is on another host certifies its stop exactly, as on
/// one host, and learns what it learns alone: the bridges carry the simulator's `advantages`
/// service beside `solve`. Before, only `solve` crossed, and the learner, finding no
/// advantages on its host, stopped on samples (`certified` false).
#[test]
fn a_vertex_free_learner_certifies_exactly_with_its_simulator_on_another_host() {
    use crate::multi_process::{grid_simulator, many_feature_learner, many_feature_run};
    let mut processes = Processes::new("bridge-pages");
    let hosts = ManyFeatureHosts::start(&mut processes, "pages");
    let model = format!("grid={}", hosts.path.display());
    processes.start("simulator", &mut grid_simulator(&hosts.b, &model));
    let rule = irle_learner::Strategy::Active;
    processes.start("learner", &mut many_feature_learner(&hosts.a, rule));
    let (status, stdout) = processes.wait_exit("learner", TIMEOUT);
    let alone = many_feature_run(&hosts.mdp, &hosts.hidden, rule, 7);
    assert_learned(&processes, (status, &stdout), true, &alone);
}

/// A vertex-free learner whose simulator on another host serves `solve` but not `advantages`
/// (a simulator of the user's own) is told so by the bridges, and stops on samples as it does
/// on one host with such a simulator, learning what it learns alone on samples. Before, the
/// importing bridge served `advantages` here and asked the other host for pages that never
/// came, so the learner waited until its `--wait-timeout`.
#[test]
fn a_vertex_free_learner_stops_on_samples_when_the_other_host_serves_no_advantages() {
    use crate::multi_process::{many_feature_learn, many_feature_learner};
    use irle_launcher::in_process::LocalSolver;
    let mut processes = Processes::new("bridge-solve-only");
    let hosts = ManyFeatureHosts::start(&mut processes, "solve-only");
    let rule = irle_learner::Strategy::Active;
    let stop = AtomicBool::new(false);
    let (status, stdout) = std::thread::scope(|scope| {
        let _stop = StopOnDrop(&stop);
        scope.spawn(|| serve_solve_only(&hosts.b, &hosts.mdp, &stop));
        processes.start("learner", &mut many_feature_learner(&hosts.a, rule));
        processes.wait_exit("learner", TIMEOUT)
    });
    // Alone, with a solver that gives no advantages.
    let solver = LocalSolver(irle_simulator::ExactSolver::new(&hosts.mdp));
    let solver = irle_learner::ports::WithoutCertificate(solver);
    let alone = many_feature_learn(solver, &hosts.hidden, rule, 7);
    assert_learned(&processes, (status, &stdout), false, &alone);
    let result = harness::learner_result(&stdout);
    assert_eq!(result["outcome"], "sampled-stop", "{result}");
}

/// The many-feature gridworld's two hosts: the simulator's bridges between them and the
/// hidden evaluator on A are started; the simulator on B is the test's.
struct ManyFeatureHosts {
    /// The learners' host.
    a: String,
    /// The simulator's host.
    b: String,
    /// The model's file, in `_dir`.
    path: std::path::PathBuf,
    /// The model.
    mdp: irle_simulator::Mdp,
    /// The evaluator's weights.
    hidden: Vec<f64>,
    _dir: TempDir,
}

impl ManyFeatureHosts {
    /// Starts the bridges and the evaluator in `processes`, with names made from `prefix`.
    fn start(processes: &mut Processes, prefix: &str) -> Self {
        use crate::multi_process::{hidden_args, many_feature_model};
        let (a, b, network) = (
            unique(&format!("{prefix}-a")),
            unique(&format!("{prefix}-b")),
            unique("net"),
        );
        let (dir, endpoint) = (
            TempDir::new(&format!("remote-{prefix}")),
            format!("tcp/127.0.0.1:{}", free_port()),
        );
        let (path, mdp, hidden, weights) = many_feature_model(&dir);
        let (exported, imported) = (
            carry(&b, None, Some(&network)),
            carry(&a, None, Some(&network)),
        );
        processes.start("export", &mut bridge(export_flags(exported, &endpoint)));
        processes.start("import", &mut bridge(import_flags(imported, &endpoint)));
        let evaluator = &hidden_args(&a, &weights);
        processes.start(
            "evaluator",
            &mut harness::server("irle-evaluator", evaluator),
        );
        Self {
            a,
            b,
            path,
            mdp,
            hidden,
            _dir: dir,
        }
    }
}

/// Checks that the vertex-free learner that ended with `status` and printed `stdout` succeeded,
/// `certified` its stop or not, and learned the weights of `alone`.
fn assert_learned(
    processes: &Processes,
    (status, stdout): (std::process::ExitStatus, &str),
    certified: bool,
    alone: &irle_learner::LearnerReport,
) {
    assert!(status.success(), "{}", processes.all_logs());
    let result = harness::learner_result(stdout);
    assert_eq!(result["vertex_free"], true, "{result}");
    assert_eq!(result["certified"], certified, "{result}");
    let learned = crate::multi_process::result_weights(&result);
    assert_eq!(learned, alone.weights.as_slice(), "{result}");
}

/// Sets its flag when dropped, so a thread it stops ends even if the test fails first.
struct StopOnDrop<'a>(&'a AtomicBool);

impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// Serves `solve` (and no `advantages`) for the robot "grid" of `mdp` on `experiment` until
/// `stop`, as a user's own simulator might.
fn serve_solve_only(experiment: &str, mdp: &irle_simulator::Mdp, stop: &AtomicBool) {
    let node = irle_ipc::open_node("test-solve-only").unwrap();
    let transport = harness::service(experiment).transport();
    let robots = [("grid".to_string(), mdp)];
    irle_simulator::ipc::serve(&node, experiment, &robots, &transport, stop).unwrap();
}
