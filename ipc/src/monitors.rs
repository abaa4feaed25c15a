//! Which of this host's iceoryx2 nodes are dead, told by their monitors alone, which are
//! paused (their process stopped: Ctrl-Z, SIGSTOP), and how much CPU their processes used.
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

/// The CPU time, user and system, that the process of node `id` has used so far, in seconds;
/// `None` if it cannot be read.
pub(crate) fn node_cpu_seconds<S: Service>(id: &UniqueNodeId) -> Option<f64> {
    let fields = process_stat::<S>(id)?;
    // After the command name: state (field 3), ..., utime (14) and stime (15), in clock ticks.
    let mut times = fields.split_whitespace().skip(11);
    let user: u64 = times.next()?.parse().ok()?;
    let system: u64 = times.next()?.parse().ok()?;
    // SAFETY: sysconf(3) reads a constant of the system.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (ticks > 0).then(|| (user + system) as f64 / ticks as f64)
}

/// The fields of `/proc/<pid>/stat` of node `id`'s process after its command name (which is in
/// parentheses and may hold spaces), from its state on.
fn process_stat<S: Service>(id: &UniqueNodeId) -> Option<String> {
    let pid = id.pid::<S>().ok()?;
    let stat = std::fs::read_to_string(format!("/proc/{}/stat", pid.value())).ok()?;
    stat.rsplit_once(") ").map(|(_, rest)| rest.to_owned())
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
