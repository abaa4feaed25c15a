//! Which of this host's iceoryx2 nodes are dead, told by their monitors alone.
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

    #[test]
    fn a_live_node_is_not_dead_and_a_node_never_made_is_not_either() {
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
}
