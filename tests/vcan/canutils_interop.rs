//! Interoperability with can-utils on a real vcan interface: a frame sent by
//! `cansend` arrives on a Rust socket, and a frame sent from Rust is printed
//! by `candump -L` in its log format.
//!
//! Needs vcan and can-utils; fails (never skips) without them. Built only with
//! `--features vcan`; run by `cargo xtask vcan`.

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use socketcan::EmbeddedFrame;
use vsc_vcan_tests::{TestSocket, iface, std_frame};

fn tool(name: &str) -> Command {
    let mut c = Command::new(name);
    c.stdin(Stdio::null());
    c
}

fn spawn_error(name: &str, e: std::io::Error) -> ! {
    panic!("cannot run {name}: {e} (install can-utils; `cargo xtask vcan` does)")
}

#[test]
fn cansend_frame_reaches_rust_socket() {
    let ifc = iface();
    let rx = TestSocket::open(&ifc, 0x123, 0x7FF).unwrap_or_else(|e| panic!("{e}"));
    let out = tool("cansend")
        .args([ifc.as_str(), "123#DEADBEEF"])
        .output()
        .unwrap_or_else(|e| spawn_error("cansend", e));
    assert!(
        out.status.success(),
        "cansend failed: {} {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let f = rx
        .recv_id(0x123, Duration::from_secs(5))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(f.data(), &[0xDE, 0xAD, 0xBE, 0xEF][..]);
    assert!(!f.is_extended());
}

#[test]
fn rust_frame_is_logged_by_candump() {
    let ifc = iface();
    let tx = TestSocket::open(&ifc, 0x7FF, 0x7FF).unwrap_or_else(|e| panic!("{e}"));
    // `-n 1`: exit after the first frame that passes the 321:7FF filter.
    let mut dump = tool("candump")
        .args(["-L", "-n", "1", &format!("{ifc},321:7FF")])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| spawn_error("candump", e));
    let frame = std_frame(0x321, &[1, 2, 3, 4, 5, 6, 7, 8]).expect("valid frame");
    // candump binds asynchronously after spawn; keep sending until it has seen one.
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        tx.send(&frame).unwrap_or_else(|e| panic!("{e}"));
        match dump.try_wait() {
            Ok(Some(st)) => break st,
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
            Ok(None) => {
                // Kill only the child we spawned, then fail.
                let _ = dump.kill();
                let _ = dump.wait();
                panic!("candump saw no frame 0x321 within 10 s");
            }
            Err(e) => panic!("waiting for candump: {e}"),
        }
    };
    let mut stdout = String::new();
    let mut stderr = String::new();
    if let Some(mut s) = dump.stdout.take() {
        s.read_to_string(&mut stdout).expect("candump stdout");
    }
    if let Some(mut s) = dump.stderr.take() {
        s.read_to_string(&mut stderr).expect("candump stderr");
    }
    assert!(status.success(), "candump exited {status}: {stderr}");
    let line = stdout.lines().next().unwrap_or_default();
    // -L log format: "(seconds.micros) iface ID#DATA"
    let fields: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(fields.len(), 3, "candump -L line {line:?}");
    assert!(
        fields[0].starts_with('(') && fields[0].ends_with(')'),
        "timestamp field in {line:?}"
    );
    assert_eq!(fields[1], ifc, "interface field in {line:?}");
    assert_eq!(fields[2], "321#0102030405060708", "frame field in {line:?}");
}
