//! Node creation and the removal of what crashed processes left behind.
//!
//! A process killed with SIGKILL cannot remove its iceoryx2 node, ports
//! and shared memory. iceoryx2 detects such a node by its monitoring token
//! (a lock the kernel released when the process died); whoever starts next
//! removes its resources and its registrations in every service, so the
//! next daemon or subscriber opens the services as if nothing had
//! happened. Every HydraView node does this before creating ports, and
//! reports what it removed.

use iceoryx2::node::{NodeBuilder, NodeState, NodeView};
use iceoryx2::prelude::{CallbackProgression, Config, Node, NodeName, SignalHandlingMode};

use super::{IpcService, TransportError};

/// What a cleanup pass found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub removed: u64,
    /// Dead nodes that could not be removed (another user's, or being
    /// removed by another process right now).
    pub failed: u64,
}

impl CleanupReport {
    fn add(&mut self, other: CleanupReport) {
        self.removed += other.removed;
        self.failed += other.failed;
    }
}

/// Options of the node a publisher or subscriber creates.
#[derive(Clone, Debug)]
pub struct NodeOptions {
    /// Node name, shown by `iox2 node list`.
    pub name: String,
    /// Whether iceoryx2 installs SIGINT/SIGTERM handlers. The daemon turns
    /// this off: its pipeline owns the signals (graceful stop, sd_notify).
    pub handle_signals: bool,
}

impl NodeOptions {
    /// A node named `name` that leaves signals alone.
    pub fn named(name: &str) -> NodeOptions {
        NodeOptions {
            name: name.to_owned(),
            handle_signals: false,
        }
    }
}

/// Removes the resources of every dead iceoryx2 node this process may
/// access (all services, not only HydraView's).
pub fn cleanup_stale_resources() -> Result<CleanupReport, TransportError> {
    let mut report = CleanupReport::default();
    let mut dead = Vec::new();
    Node::<IpcService>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::Node {
        node: "(listing nodes)".to_owned(),
        source: Box::new(e),
    })?;
    for view in dead {
        let id = format!("{:?}", view.id());
        match view.try_remove_stale_resources() {
            Ok(()) => report.removed += 1,
            Err(e) => {
                tracing::warn!(node = %id, error = ?e, "could not remove a dead iceoryx2 node");
                report.failed += 1;
            }
        }
    }
    Ok(report)
}

/// Cleans up dead nodes, then creates this process's node.
pub(crate) fn open_node(
    opts: &NodeOptions,
) -> Result<(Node<IpcService>, CleanupReport), TransportError> {
    let node_err = |source: Box<dyn std::error::Error + Send + Sync>| TransportError::Node {
        node: opts.name.clone(),
        source,
    };
    let mut report = cleanup_stale_resources()?;
    let name = NodeName::new(&opts.name).map_err(|e| node_err(Box::new(e)))?;
    let mode = if opts.handle_signals {
        SignalHandlingMode::HandleTerminationRequests
    } else {
        SignalHandlingMode::Disabled
    };
    let node = NodeBuilder::new()
        .name(&name)
        .signal_handling_mode(mode)
        .create::<IpcService>()
        .map_err(|e| node_err(Box::new(e)))?;
    // A node may have died between the list above and our creation.
    let late = node.try_cleanup_dead_nodes();
    report.add(CleanupReport {
        removed: late.cleanups,
        failed: late.failed_cleanups,
    });
    if report.removed > 0 || report.failed > 0 {
        tracing::info!(
            node = %opts.name,
            removed = report.removed,
            failed = report.failed,
            "removed stale iceoryx2 resources of dead processes"
        );
    }
    Ok((node, report))
}
