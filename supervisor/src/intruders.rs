//! Processes in the instance that the launcher did not start: the nodes of
//! the instance that are neither the cell's nor a known client's, and what
//! the log says about a pid.

use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::*;
use runtime::ipc::{Svc, instance_config};

/// The node-name prefixes of the clients snapcell itself ships (`snapcell
/// status` and `ctl`, the console, the soak's console, the tests' recorder):
/// they come and go as users look at the cell and are not alarms.
pub const CLIENT_NODE_PREFIXES: [&str; 4] = ["console-", "tui-", "soak-tui-", "recorder-"];

/// A node found in the instance.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeSeen {
    /// Its name.
    pub name: String,
    /// The pid of the process that created it.
    pub pid: u32,
}

/// Whether a node named `name` is one of snapcell's own clients.
pub fn is_client(name: &str) -> bool {
    CLIENT_NODE_PREFIXES.iter().any(|p| name.starts_with(p))
}

/// The live nodes of `instance` whose pid is not in `known` and whose name is
/// not a client's (an empty list when the nodes cannot be listed).
pub fn unknown_nodes(instance: &str, known: &[u32]) -> Vec<NodeSeen> {
    let config = instance_config(instance);
    let mut out = Vec::new();
    let _ = Node::<Svc>::list(&config, |state| {
        if let NodeState::Alive(view) = &state {
            let pid = view.id().pid::<Svc>().map_or(0, |p| p.value() as u32);
            let name = view
                .details()
                .as_ref()
                .map(|d| d.name().to_string())
                .unwrap_or_default();
            if !known.contains(&pid) && !is_client(&name) {
                out.push(NodeSeen { name, pid });
            }
        }
        CallbackProgression::Continue
    });
    out.sort_by_key(|n| n.pid);
    out
}

/// Lists the instance's nodes every second on a thread of its own at nice 10
/// (listing opens a file per node: milliseconds the supervision tick must
/// not wait for), against the pids the shell says are the cell's.
pub struct NodeScanner {
    known: std::sync::Arc<std::sync::Mutex<Vec<u32>>>,
    found: std::sync::mpsc::Receiver<Vec<NodeSeen>>,
}

impl NodeScanner {
    /// Starts scanning `instance` (the thread ends with the scanner).
    pub fn start(instance: &str) -> std::io::Result<Self> {
        let known = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let (tx, found) = std::sync::mpsc::channel();
        let instance = instance.to_string();
        let k = known.clone();
        std::thread::Builder::new()
            .name("node-scan".into())
            .spawn(move || {
                // SAFETY: plain syscall on the calling thread (who = 0).
                unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 10) };
                loop {
                    std::thread::sleep(std::time::Duration::from_secs(1));
                    let known = k.lock().map(|v| v.clone()).unwrap_or_default();
                    if tx.send(unknown_nodes(&instance, &known)).is_err() {
                        return;
                    }
                }
            })?;
        Ok(Self { known, found })
    }

    /// The pids that are the cell's (the launcher's, its children's).
    pub fn set_known(&self, pids: impl IntoIterator<Item = u32>) {
        if let Ok(mut k) = self.known.lock() {
            k.clear();
            k.extend(pids);
        }
    }

    /// The newest scan's unknown nodes, if a scan ended since the last call.
    pub fn take(&self) -> Option<Vec<NodeSeen>> {
        self.found.try_iter().last()
    }
}

/// What `/proc` says of `pid`: its command name, or that it is gone.
pub fn describe_pid(pid: u32) -> String {
    match std::fs::read_to_string(format!("/proc/{pid}/comm")) {
        Ok(comm) => format!("command '{}'", comm.trim()),
        Err(_) => "no longer running".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clients_are_told_by_their_prefix() {
        assert!(is_client("console-123"));
        assert!(is_client("tui-9"));
        assert!(is_client("recorder-77"));
        assert!(!is_client("rogue"));
        assert!(!is_client("controller"));
        assert!(!is_client("consol"));
    }
}
