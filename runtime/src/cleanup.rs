//! Removal of what crashed runs leave behind.
//!
//! A process killed with SIGKILL leaves its iceoryx2 node and the services
//! it held. The launcher calls [`remove_stale`] before it starts a cell and
//! after every child exit; iceoryx2 removes a dead node's resources (shared
//! memory in `/dev/shm` and the files below its root path, the cell
//! directory of [`crate::cell_dir`]) together. The launcher removes stale
//! resources only while it holds the instance's lock
//! ([`crate::instance_lock`]).

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use std::path::Path;

use crate::ipc::{Svc, instance_config_in};

/// What a cleanup found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub removed: usize,
    /// Dead nodes whose resources could not be removed (yet).
    pub failed: usize,
    /// Live nodes of the instance: (pid, node name).
    pub alive: Vec<(u32, String)>,
}

/// Removes the resources of every dead node of `instance` (in this
/// process's cell directory, [`crate::cell_dir::path`]) and lists the live
/// ones.
pub fn remove_stale(instance: &str) -> CleanupReport {
    remove_stale_in(instance, &crate::cell_dir::path())
}

/// As [`remove_stale`], for the cell directory `dir`.
pub fn remove_stale_in(instance: &str, dir: &Path) -> CleanupReport {
    let config = instance_config_in(instance, dir);
    let mut report = CleanupReport::default();
    let _ = Node::<Svc>::list(&config, |state| {
        match state {
            NodeState::Alive(view) => {
                if let Some(d) = view.details() {
                    report
                        .alive
                        .push((d.process_id().value() as u32, d.name().to_string()));
                }
            }
            NodeState::Dead(view) => match view.try_remove_stale_resources() {
                Ok(()) => report.removed += 1,
                Err(_) => report.failed += 1,
            },
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => report.failed += 1,
        }
        CallbackProgression::Continue
    });
    report
}
