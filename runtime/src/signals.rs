//! Termination requests (SIGINT, SIGTERM, SIGHUP) as a flag the cycle loops poll.

use std::sync::Once;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);
static COUNT: AtomicU32 = AtomicU32::new(0);
static INSTALL: Once = Once::new();

/// Installs the handler once per process. Loops poll [`stop_requested`];
/// nothing else happens inside the signal context.
pub fn install() {
    INSTALL.call_once(|| {
        if let Err(e) = ctrlc::set_handler(|| {
            STOP.store(true, Ordering::SeqCst);
            COUNT.fetch_add(1, Ordering::SeqCst);
        }) {
            tracing::warn!("cannot install the termination handler: {e}");
        }
    });
}

/// Whether a termination signal arrived (or [`request_stop`] was called).
pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// How many termination signals arrived (a second Ctrl-C can force an exit).
pub fn signal_count() -> u32 {
    COUNT.load(Ordering::SeqCst)
}

/// Asks this process's loops to stop, as a signal would.
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}
