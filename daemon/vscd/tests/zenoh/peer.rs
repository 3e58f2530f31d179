//! A zenoh client of an in-process daemon's peer on 127.0.0.1, retried
//! until the daemon's hub listens (shared by the tests that run
//! `vscd::emulate` on a thread and watch its telemetry).

use std::time::{Duration, Instant};

use vsc_telemetry::{Client, ZenohSettings};

/// Opens a client of `127.0.0.1:port`, retrying every 50 ms for up to 30 s
/// while `daemon_gone()` is false.
pub fn client(rt: &tokio::runtime::Runtime, port: u16, daemon_gone: impl Fn() -> bool) -> Client {
    let zs = ZenohSettings::client(&[format!("tcp/127.0.0.1:{port}")]);
    let t0 = Instant::now();
    loop {
        match rt.block_on(Client::open(&zs)) {
            Ok(c) => return c,
            Err(e) => assert!(
                t0.elapsed() < Duration::from_secs(30) && !daemon_gone(),
                "no zenoh peer on 127.0.0.1:{port}: {e}"
            ),
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}
