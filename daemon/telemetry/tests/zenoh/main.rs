//! vsc-telemetry's integration tests over real zenoh sessions on loopback,
//! one test binary: each binary links zenoh, and six of them cost a CI
//! build about two minutes more than one. The zenoh tests run one at a
//! time ([`serial`]): two of them in one process at once aborted it once
//! (SIGILL, in a quiet `cargo xtask test`), which as binaries of their own
//! they never were.

mod common;
mod lab_config;
mod late_joiner;
mod params;
mod router;
mod samples_at_20khz;
mod zenoh_config;

/// One test at a time, each with its runtime to itself.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Holds [`SERIAL`] (a failed test's poison is not a reason to fail the
/// next one).
pub fn serial_lock() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `test` on a runtime of its own (multi-threaded, two workers, as
/// `#[tokio::test]` made it) while holding [`SERIAL`], the runtime's
/// shutdown included: in one process the tests' zenoh sessions and
/// runtimes never overlap, as when they were binaries of their own.
pub fn serial<F: std::future::Future>(test: F) -> F::Output {
    let _one = serial_lock();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a tokio runtime");
    let out = rt.block_on(test);
    drop(rt);
    out
}
