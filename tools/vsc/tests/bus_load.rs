//! `vsc bus-load`: the worst-case CAN load of the loop's traffic (DESIGN.md
//! section 5: an 8-byte classic frame is 135 bits with worst-case stuffing,
//! 1 Mbit/s carries 7407 frames/s; 20 kHz needs 40 000 + 200 frames/s).

use std::path::PathBuf;
use std::process::Command;

fn vscd_toml() -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/vscd.toml");
    std::fs::read_to_string(p).expect("config/vscd.toml")
}

fn run(text: &str, tag: &str) -> (i32, String, String) {
    let dir = std::env::temp_dir().join(format!("vsc-bus-load-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(format!("{tag}.toml"));
    std::fs::write(&path, text).expect("write");
    let out = Command::new(env!("CARGO_BIN_EXE_vsc"))
        .args(["bus-load", "--json"])
        .arg(&path)
        .output()
        .expect("run vsc");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn field(json: &str, key: &str) -> f64 {
    let v: serde_json::Value = serde_json::from_str(json).expect("json");
    v[key].as_f64().unwrap_or(f64::NAN)
}

#[test]
fn vcan_carries_the_paper_rate() {
    let (code, out, err) = run(&vscd_toml(), "vcan");
    assert_eq!(code, 0, "{err}");
    assert_eq!(field(&out, "load"), 0.0);
    assert_eq!(field(&out, "frames_per_s"), 40_200.0);
}

#[test]
fn classic_1m_refuses_20_khz_and_names_the_rate_that_fits() {
    let text = vscd_toml().replace("\nbitrate = 0", "\nbitrate = 1000000");
    assert_ne!(text, vscd_toml(), "config/vscd.toml has `bitrate = 0`");
    let (code, out, err) = run(&text, "classic");
    assert_eq!(code, 2, "{err}");
    // 40 000 frames/s x 135 bits + 200 heartbeats x 135 bits over 1e6 bit/s.
    let load = field(&out, "load");
    assert!((load - 40_200.0 * 135.0 / 1e6).abs() < 1e-9, "load {load}");
    // (0.8 - 200 x 135e-6) / (2 x 135e-6) = 2862.96 Hz.
    let max = field(&out, "max_sampling_rate_hz");
    assert!((max - 2862.96).abs() < 0.01, "max rate {max}");
    assert!(
        err.contains("2863 Hz") && err.contains("bus.max_bus_load"),
        "{err}"
    );
}

#[test]
fn split_at_2_khz_fits_classic_1m_and_4_khz_fits_only_fd() {
    let split = |divider: u32, bitrate: u32, fd: u32| {
        vscd_toml()
            .replace("[control]\n", "[control]\ntopology = \"split\"\n")
            .replace(
                "\nvoltage_divider = 5",
                &format!("\nvoltage_divider = {divider}"),
            )
            .replace("\nbitrate = 0", &format!("\nbitrate = {bitrate}"))
            .replace(
                "\nfd_data_bitrate = 0",
                &format!("\nfd_data_bitrate = {fd}"),
            )
    };
    let text = split(10, 1_000_000, 0);
    assert!(
        text.contains("topology = \"split\""),
        "config/vscd.toml has [control]"
    );
    let (code, out, err) = run(&text, "split2k");
    assert_eq!(code, 0, "{err}");
    // 2 x 2000 reports/references + 200 heartbeats, 135 bits each, at 1 Mbit/s.
    let load = field(&out, "load");
    assert!((load - 4_200.0 * 135.0 / 1e6).abs() < 1e-9, "load {load}");
    assert_eq!(field(&out, "sampling_rate_hz"), 2000.0);
    let (code, _, err) = run(&split(5, 1_000_000, 0), "split4k");
    assert_eq!(code, 2, "4 kHz split on classic 1 Mbit/s must be refused");
    assert!(err.contains("2863 Hz") && err.contains("split"), "{err}");
    let (code, out, err) = run(&split(5, 1_000_000, 5_000_000), "split4kfd");
    assert_eq!(code, 0, "{err}");
    assert!(field(&out, "load") < 0.8);
}
