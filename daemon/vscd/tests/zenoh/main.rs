//! vscd's integration tests that talk zenoh (remote sets and commands,
//! late joiners, a fleet behind a router, published gaps, the state after
//! a stop, recording failures), one test binary: each binary links zenoh
//! and the daemon, and six of them cost a CI build about two minutes more
//! than one. The tests run one at a time ([`serial`], [`serial_lock`]): each is a
//! daemon run on a 2-core machine, as when they were binaries of their own.

mod fleet;
mod gaps_published;
mod peer;
mod python_late_joiner;
mod recording_failure;
mod state_after_stop;
mod telemetry;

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

/// A TCP port free on 127.0.0.1 now.
pub fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    l.local_addr().expect("addr").port()
}
