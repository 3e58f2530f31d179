//! SIGINT / SIGTERM for the long-running tools (`vsc router`, `vsc mon`):
//! a flag set by the signal, polled by the tool's loop (signal-hook; no
//! tokio `signal` feature needed). A second signal while the flag is set
//! exits the process at once with status 130.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use signal_hook::consts::{SIGINT, SIGTERM};

use crate::TelemetryError;

/// Installs the handlers; the flag turns true at the first SIGINT or SIGTERM.
pub fn termination_flag() -> Result<Arc<AtomicBool>, TelemetryError> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        // Order matters: the conditional exit sees the flag before this
        // signal sets it, so only a second signal exits.
        signal_hook::flag::register_conditional_shutdown(sig, 130, flag.clone())
            .map_err(TelemetryError::Signal)?;
        signal_hook::flag::register(sig, flag.clone()).map_err(TelemetryError::Signal)?;
    }
    Ok(flag)
}
