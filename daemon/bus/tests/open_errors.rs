//! Opening a SocketCAN bus fails with the error that says what to do.
//!
//! On the dev/CI kernels (no `CONFIG_CAN`, DESIGN.md §5) the first check is
//! the one that runs; on a kernel with CAN (the vcan microVM, a rig) the
//! second one does. Either way the test asserts a specific error.

use vsc_bus::{BusError, SocketCanBus, SocketCanOptions};

fn kernel_has_can() -> bool {
    // net/can/proc.c creates /proc/net/can when the CAN core is loaded.
    std::path::Path::new("/proc/net/can").exists()
}

#[test]
fn kernel_without_can_is_reported_as_such() {
    if kernel_has_can() {
        return; // covered by the test below
    }
    let err = SocketCanBus::open("vcan0", &SocketCanOptions::default())
        .expect_err("this kernel has no CAN: opening must fail");
    assert_eq!(err, BusError::NoCanInKernel);
    let msg = err.to_string();
    assert!(msg.contains("EAFNOSUPPORT"), "{msg}");
    assert!(msg.contains("modprobe vcan"), "{msg}");
    assert!(msg.contains("--emulate"), "{msg}");
}

#[test]
fn missing_interface_is_named_when_the_kernel_has_can() {
    if !kernel_has_can() {
        // Without CAN the socket cannot even be created: still the CAN error.
        assert_eq!(
            SocketCanBus::open("vscnone0", &SocketCanOptions::default()).err(),
            Some(BusError::NoCanInKernel)
        );
        return;
    }
    let err = SocketCanBus::open("vscnone0", &SocketCanOptions::default())
        .expect_err("no such interface");
    assert!(
        matches!(err, BusError::NoSuchInterface(n) if n.as_str() == "vscnone0"),
        "{err:?}"
    );
    assert_eq!(err.to_string(), "no CAN interface named vscnone0");
}
