//! Which of this host's iceoryx2 nodes are dead, told by their monitors alone, which are
//! paused (their process stopped: Ctrl-Z, SIGSTOP), and how much CPU their processes (with
//! their children) used.
//!
//! iceoryx2 0.10's cleanup of dead nodes (`Node::try_cleanup_dead_nodes`, also run when a node
//! is created or dropped, and for a service's nodes when it is opened) reads every node's
//! details, a TOML file holding the whole configuration, before it asks the node's monitor
//! whether its process lives. With n processes one cleanup costs n parses, and n processes
//! that clean up now and then cost n²: 256 learners on one evaluator spent most of their CPU
//! there (BENCHMARKS.md §1, "Many learners starting at once"). A monitor alone says whether its
//! node is dead, for a file lock's price, so irle asks the monitors first and runs iceoryx2's
//! cleanup only when one says dead.

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use iceoryx2_cal::monitoring::{Monitoring, MonitoringBuilder, MonitoringMonitor, State};
use iceoryx2_cal::named_concept::{
    NamedConceptBuilder, NamedConceptConfiguration, NamedConceptMgmt,
};

/// Where and how the monitors of `S`'s nodes are named.
type MonitorConfig<S> = <<S as Service>::Monitoring as NamedConceptMgmt>::Configuration;

/// The monitors' configuration under `config`, as iceoryx2 0.10 derives it for its nodes.
fn monitor_config<S: Service>(config: &Config) -> MonitorConfig<S> {
    MonitorConfig::<S>::default()
        .prefix(&config.global.prefix)
        .suffix(&config.global.node.monitor_suffix)
        .path_hint(&config.global.node_dir())
}

/// Whether some node under `config` is dead: its process ended without removing it, or
/// another process is cleaning up after it. When the monitors cannot be listed, true, so that
/// iceoryx2's own cleanup looks.
pub(crate) fn any_dead<S: Service>(config: &Config) -> bool {
    let monitors = monitor_config::<S>(config);
    match <S::Monitoring as NamedConceptMgmt>::list_cfg(&monitors) {
        Ok(nodes) => nodes.iter().any(|node| is_dead::<S>(node, &monitors)),
        Err(_) => true,
    }
}

/// Whether the node `id` under `config` is dead (see [`any_dead`]).
pub(crate) fn is_node_dead<S: Service>(config: &Config, id: &UniqueNodeId) -> bool {
    FileName::new(id.value().to_string().as_bytes())
        .is_ok_and(|node| is_dead::<S>(&node, &monitor_config::<S>(config)))
}

/// Whether the process of node `id` is stopped (state `T` or `t` in `/proc/<pid>/stat`): paused,
/// not hung. A process whose state cannot be read is not.
pub(crate) fn is_node_paused<S: Service>(id: &UniqueNodeId) -> bool {
    process_stat::<S>(id).is_some_and(|fields| fields.starts_with(['T', 't']))
}

/// The CPU time, user and system, that the process of node `id` and its descendants have used
/// so far, in seconds; `None` if it cannot be read. A judge whose simulation runs in a child
/// process works there, not in its own. This process, should it descend from the node's (a
/// judge that started its own learner), is left out with its descendants.
pub(crate) fn node_cpu_seconds<S: Service>(id: &UniqueNodeId) -> Option<f64> {
    let pid = id.pid::<S>().ok()?.value();
    seconds(tree_cpu_ticks(
        pid as u32,
        &process_table(),
        std::process::id(),
    )?)
}

/// The CPU time, user and system, that process `pid` and the children it has waited for have
/// used so far, in seconds; `None` if it cannot be read (for benchmarks' CPU per unit of work).
pub fn process_cpu_seconds(pid: u32) -> Option<f64> {
    seconds(parse_times(pid, &stat_after_name(pid)?)?.ticks)
}

/// `ticks` of the CPU clock in seconds.
fn seconds(ticks: u64) -> Option<f64> {
    // SAFETY: sysconf(3) reads a constant of the system.
    let per_second = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (per_second > 0).then(|| ticks as f64 / per_second as f64)
}

/// One process as `/proc/<pid>/stat` tells it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ProcessTimes {
    pid: u32,
    parent: u32,
    /// Its CPU time, user and system, and that of its children it has waited for, in ticks.
    ticks: u64,
}

/// Every process of this host that can be read.
fn process_table() -> Vec<ProcessTimes> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .filter_map(|entry| entry.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter_map(|pid| parse_times(pid, &stat_after_name(pid)?))
        .collect()
}

/// The parent and CPU ticks in the fields of `/proc/<pid>/stat` after the command name.
fn parse_times(pid: u32, after_name: &str) -> Option<ProcessTimes> {
    // From the state (field 3): ppid (4), ..., utime, stime, cutime and cstime (14 to 17).
    let fields: Vec<&str> = after_name.split_whitespace().collect();
    let parent = fields.get(1)?.parse().ok()?;
    let ticks = fields
        .get(11..15)?
        .iter()
        .map(|f| f.parse::<u64>().ok())
        .sum::<Option<u64>>()?;
    Some(ProcessTimes { pid, parent, ticks })
}

/// The ticks of `root` and its descendants in `table`, leaving out `skip` and its own; `None`
/// when `root` is not in the table.
fn tree_cpu_ticks(root: u32, table: &[ProcessTimes], skip: u32) -> Option<u64> {
    let mut total = table.iter().find(|p| p.pid == root)?.ticks;
    let mut counted = std::collections::HashSet::from([root]);
    let mut parents = vec![root];
    while let Some(parent) = parents.pop() {
        for child in table.iter().filter(|p| p.parent == parent && p.pid != skip) {
            // A table read while processes come and go may hold a cycle; count each pid once.
            if counted.insert(child.pid) {
                total += child.ticks;
                parents.push(child.pid);
            }
        }
    }
    Some(total)
}

/// The fields of `/proc/<pid>/stat` of node `id`'s process after its command name.
fn process_stat<S: Service>(id: &UniqueNodeId) -> Option<String> {
    stat_after_name(id.pid::<S>().ok()?.value() as u32)
}

/// The fields of `/proc/<pid>/stat` after the command name (which is in parentheses and may
/// hold spaces and parentheses), from the state on.
fn stat_after_name(pid: u32) -> Option<String> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    after_name(&stat).map(str::to_owned)
}

/// The part of a `/proc/<pid>/stat` text after the command name.
fn after_name(stat: &str) -> Option<&str> {
    stat.rsplit_once(") ").map(|(_, rest)| rest)
}

/// Whether the monitor of `node` says dead; one that cannot be read is not (iceoryx2's cleanup
/// skips it too).
fn is_dead<S: Service>(node: &FileName, monitors: &MonitorConfig<S>) -> bool {
    <S::Monitoring as Monitoring>::Builder::new(node)
        .config(monitors)
        .monitor()
        .is_ok_and(|monitor| matches!(monitor.state(), Ok(State::Dead)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Ipc;
    use iceoryx2::node::NodeView;
    use std::time::Duration;

    #[test]
    fn a_live_node_is_not_dead_and_a_node_removed_is_not_either() {
        let node = NodeBuilder::new().create::<Ipc>().unwrap();
        let config = Config::global_config();
        assert!(!is_node_dead::<Ipc>(config, node.id()));
        let other = NodeBuilder::new().create::<Ipc>().unwrap();
        let gone = *other.id();
        drop(other);
        assert!(
            !is_node_dead::<Ipc>(config, &gone),
            "a node removed is not dead"
        );
    }

    #[test]
    fn a_nodes_cpu_time_is_read_from_its_process() {
        let node = NodeBuilder::new().create::<Ipc>().unwrap();
        let before = node_cpu_seconds::<Ipc>(node.id()).expect("this process's CPU time");
        let cpu = || {
            let mut now = libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            };
            // SAFETY: clock_gettime(2) writes the time into `now`.
            unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut now) };
            now.tv_sec as f64 + now.tv_nsec as f64 * 1e-9
        };
        let start = cpu();
        let mut spun = 0u64;
        while cpu() - start < 0.3 {
            spun = std::hint::black_box(spun.wrapping_add(1));
        }
        let after = node_cpu_seconds::<Ipc>(node.id()).expect("this process's CPU time");
        assert!(
            after - before >= 0.2,
            "{before} s, then {after} s after 0.3 s of work"
        );
        assert!(
            !is_node_paused::<Ipc>(node.id()),
            "a running process is not paused"
        );
    }

    #[test]
    fn a_process_trees_cpu_time_counts_descendants_but_not_the_caller() {
        let times = |pid, parent, ticks| ProcessTimes { pid, parent, ticks };
        let table = [
            times(10, 1, 5),
            times(11, 10, 7),
            times(12, 11, 11),
            times(13, 10, 1000),
            times(14, 13, 1000),
            times(20, 1, 1000),
        ];
        assert_eq!(tree_cpu_ticks(10, &table, 13), Some(5 + 7 + 11));
        assert_eq!(tree_cpu_ticks(11, &table, 13), Some(7 + 11));
        assert_eq!(tree_cpu_ticks(99, &table, 13), None, "no such process");
        // A cycle (pids reused while the table was read) is walked once.
        let cycle = [times(10, 12, 1), times(11, 10, 2), times(12, 11, 4)];
        assert_eq!(tree_cpu_ticks(10, &cycle, 0), Some(7));
    }

    #[test]
    fn a_stat_line_gives_the_parent_and_every_cpu_time() {
        // The command name may hold spaces and parentheses; the fields count from after it.
        let stat = "42 (a (b) c) S 7 42 42 0 -1 4194560 100 0 0 0 30 12 5 3 20 0 1 0 99 0 0";
        assert_eq!(
            after_name(stat).and_then(|rest| parse_times(42, rest)),
            Some(ProcessTimes {
                pid: 42,
                parent: 7,
                ticks: 30 + 12 + 5 + 3
            })
        );
        assert_eq!(
            after_name("42 (cut short) S 7").and_then(|r| parse_times(42, r)),
            None
        );
    }

    #[test]
    fn a_nodes_cpu_time_counts_what_its_child_processes_compute() {
        let node = NodeBuilder::new().create::<Ipc>().unwrap();
        let child = std::process::Command::new("sh")
            .args(["-c", "while :; do :; done"])
            .spawn()
            .expect("a shell");
        let child = KilledOnDrop(child);
        // SAFETY: sysconf(3) reads a constant of the system.
        let per_second = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
        let seconds_of =
            |pid: u32| Some(parse_times(pid, &stat_after_name(pid)?)?.ticks as f64 / per_second);
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        let mut worked = 0.0;
        while worked < 0.3 && std::time::Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
            worked = seconds_of(child.0.id()).unwrap_or(0.0);
        }
        // Read in this order, each later reading of a process counts at least as much, so the
        // tree holds this process's time and the child's (other tests' work here only adds).
        let alone = seconds_of(std::process::id()).expect("this process's CPU time");
        let tree = node_cpu_seconds::<Ipc>(node.id()).expect("this process's CPU time");
        drop(child);
        assert!(worked >= 0.3, "the child never ran: {worked} s");
        assert!(
            tree - alone >= worked - 1e-9,
            "the process alone {alone} s, with its children {tree} s, a child {worked} s"
        );
    }

    /// A child process, killed and reaped when dropped, even by a failing assertion.
    struct KilledOnDrop(std::process::Child);

    impl Drop for KilledOnDrop {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }

    /// iceoryx2's configuration with its root at `root`, so that no other test's cleanup sees
    /// the nodes made there, and without the cleanups that would hide a dead one.
    fn config_at(root: &std::path::Path) -> Config {
        let mut config = Config::global_config().clone();
        let root = format!("{}/", root.display());
        config
            .global
            .set_root_path(&iceoryx2::prelude::Path::new(root.as_bytes()).unwrap());
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        config
    }

    /// Set in the child process of the test below: the root of its node.
    const NODE_CHILD: &str = "IRLE_DEAD_NODE_CHILD";

    /// Creates a node under the root in [`NODE_CHILD`], says so on stdout, and waits to be
    /// killed. Run only as the child of the test below.
    #[test]
    #[ignore = "run as a child process by a_killed_processs_node_is_dead_until_cleaned_up"]
    fn hold_a_node_until_killed() {
        let Some(root) = std::env::var_os(NODE_CHILD) else {
            return;
        };
        let config = config_at(std::path::Path::new(&root));
        let _node = NodeBuilder::new().config(&config).create::<Ipc>().unwrap();
        println!("holding");
        std::thread::sleep(Duration::from_secs(60));
    }

    #[test]
    fn a_killed_processs_node_is_dead_until_cleaned_up() {
        let root = RemovedOnDrop(
            std::env::temp_dir().join(format!("irle-monitors-{}", std::process::id())),
        );
        let config = config_at(&root.0);
        let test = "monitors::tests::hold_a_node_until_killed";
        let mut child = crate::tests::holding_child(test, NODE_CHILD, root.0.as_os_str())
            .expect("the child makes its node");
        let alive = any_dead::<Ipc>(&config);
        child.kill().unwrap();
        child.wait().unwrap();
        assert!(!alive, "a live node counted as dead");
        let mut listed = None;
        Node::<Ipc>::list(&config, |state| {
            if let iceoryx2::node::NodeState::Dead(view) = &state {
                listed = Some(*view.id());
            }
            CallbackProgression::Continue
        })
        .unwrap();
        let id = listed.expect("iceoryx2 lists the killed node as dead");
        assert!(is_node_dead::<Ipc>(&config, &id), "the killed node is dead");
        assert!(any_dead::<Ipc>(&config), "some node is dead");
        let cleaner = NodeBuilder::new().config(&config).create::<Ipc>().unwrap();
        assert_eq!(cleaner.try_cleanup_dead_nodes().cleanups, 1);
        assert!(!any_dead::<Ipc>(&config), "no node is dead once cleaned up");
        drop(cleaner);
    }

    /// A test's own iceoryx2 root, removed when the test ends, passed or failed.
    struct RemovedOnDrop(std::path::PathBuf);

    impl Drop for RemovedOnDrop {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}
