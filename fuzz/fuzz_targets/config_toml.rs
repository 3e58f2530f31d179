//! Fuzz target: arbitrary UTF-8 into the configuration parsers
//! (`vsc_config::parse_str` for simulation/rig files and
//! `vsc_config::daemon::parse_daemon_str` for daemon files).
//!
//! Checks: neither panics; an error has a non-empty message; whatever they
//! accept is inside the documented ranges of `config/README.md` (the checks
//! of `daemon/config/tests/support/invariants.rs`, shared with the property
//! tests), and a daemon file's `bus.base_id` is a valid vsc-proto `CanBase`.
//! Seed it with `config/*.toml` and `fuzz/config_toml.dict` (see README.md).

#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../../daemon/config/tests/support/invariants.rs"]
mod invariants;

fuzz_target!(|input: &[u8]| {
    let Ok(text) = std::str::from_utf8(input) else {
        return;
    };
    match vsc_config::parse_str(text, "fuzz") {
        Ok(c) => {
            if let Err(e) = invariants::check_sim(&c) {
                panic!("parse_str accepted an invalid value: {e}");
            }
        }
        Err(e) => assert!(!e.to_string().trim().is_empty(), "empty message: {e:?}"),
    }
    match vsc_config::daemon::parse_daemon_str(text, "fuzz") {
        Ok(f) => {
            if let Err(e) = invariants::check_daemon(&f) {
                panic!("parse_daemon_str accepted an invalid value: {e}");
            }
            assert!(
                vsc_proto::CanBase::new(f.bus.base_id).is_ok(),
                "{:#x}",
                f.bus.base_id
            );
        }
        Err(e) => assert!(!e.to_string().trim().is_empty(), "empty message: {e:?}"),
    }
});
