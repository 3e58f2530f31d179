//! The reference Python decoder (`proto/python/vsc_batch.py`) and the spec
//! (`proto/SAMPLE_BATCH.md`) name the same state wire values and fault bits
//! as the Rust types, and the same header and record layouts as
//! `telemetry::batch`: the tables cannot drift apart. (That the decoder
//! reads what the daemon sends is `daemon/vscd/tests/zenoh/python_late_joiner.rs`.)

use vsc_payload::batch;
use vsc_proto::{DaemonState, Faults};

fn read(rel: &str) -> String {
    std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(rel))
        .unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// The lines between `start` and the next line that is exactly `end`.
fn block<'a>(text: &'a str, start: &str, end: &str) -> Vec<&'a str> {
    text.lines()
        .skip_while(|l| !l.starts_with(start))
        .skip(1)
        .take_while(|l| l.trim() != end)
        .collect()
}

#[test]
fn states_and_faults_agree_with_the_rust_types() {
    let py = read("../python/vsc_batch.py");
    let states: Vec<(u8, String)> = block(&py, "STATES = {", "}")
        .iter()
        .map(|l| {
            let (n, label) = l.trim().trim_end_matches(',').split_once(':').unwrap();
            (
                n.trim().parse().unwrap(),
                label.trim().trim_matches('"').to_string(),
            )
        })
        .collect();
    assert!(states.len() >= 7, "{states:?}");
    for (n, label) in &states {
        let s = DaemonState::from_raw(*n).unwrap_or_else(|| panic!("no state {n}"));
        assert_eq!(s.label(), label, "state {n}");
    }
    assert_eq!(
        DaemonState::from_raw(states.len() as u8),
        None,
        "a state missing"
    );

    let faults: Vec<String> = block(&py, "FAULTS = [", "]")
        .iter()
        .map(|l| l.trim().trim_end_matches(',').trim_matches('"').to_string())
        .collect();
    assert_eq!(faults, Faults::NAMES, "fault bits, bit 0 first");

    let spec = read("../SAMPLE_BATCH.md");
    let spec_faults = Faults::NAMES.join(", ");
    assert!(spec.contains(&spec_faults), "SAMPLE_BATCH.md's fault list");
    let spec_states: Vec<String> = states.iter().map(|(n, l)| format!("{n} {l}")).collect();
    assert!(
        spec.contains(&spec_states.join(", ")),
        "SAMPLE_BATCH.md's states"
    );
}

#[test]
fn the_layouts_are_the_same() {
    let py = read("../python/vsc_batch.py");
    // struct formats: magic version count rec_len hdr_len reserved batch_seq
    // first_seq = 4+2+2+2+2+4+8+8; seq t_ns 11 x f64 faults state pwm reserved.
    assert!(py.contains(r#"_HEADER = struct.Struct("<4sHHHHIQQ")"#));
    assert!(py.contains(r#"_RECORD = struct.Struct("<QQ11dHBBI")"#));
    assert!(py.contains(&format!("HEADER_LEN = {}", batch::HEADER_LEN)));
    assert!(py.contains(&format!("RECORD_LEN = {}", batch::RECORD_LEN)));
    assert!(py.contains(&format!("VERSION = {}", batch::VERSION)));
    let spec = read("../SAMPLE_BATCH.md");
    assert!(spec.starts_with(&format!("# Sample batch, version {}", batch::VERSION)));
    assert!(spec.contains(&format!("## 1. Header ({} bytes)", batch::HEADER_LEN)));
    assert!(spec.contains(&format!("## 2. Record ({} bytes)", batch::RECORD_LEN)));
}
