//! `zenoh_config` forces multicast scouting off even when a config file
//! enables it, and applies the settings over the file.

use vsc_telemetry::{Mode, ZenohSettings, zenoh_config};

#[test]
fn multicast_scouting_is_forced_off_even_when_the_file_enables_it() {
    let path = std::env::temp_dir().join(format!(
        "vsc-telemetry-zenoh-config-{}.json5",
        std::process::id()
    ));
    std::fs::write(
        &path,
        r#"{
          // a lab file that asks for multicast scouting
          mode: "router",
          scouting: { multicast: { enabled: true, address: "224.0.0.224:7446" } },
          listen: { endpoints: ["tcp/127.0.0.1:17447"] },
        }"#,
    )
    .unwrap();
    // The file alone does enable it.
    let file_only = zenoh::Config::from_json5(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(
        file_only.get_json("scouting/multicast/enabled").unwrap(),
        "true"
    );

    let s = ZenohSettings {
        mode: Mode::Peer,
        listen: Vec::new(),
        connect: vec!["tcp/127.0.0.1:17448".into()],
        config_file: Some(path.clone()),
    };
    let c = zenoh_config(&s);
    std::fs::remove_file(&path).unwrap();
    let c = c.unwrap();
    assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
    // mode from the settings; listen kept from the file (settings empty);
    // connect from the settings.
    assert_eq!(c.get_json("mode").unwrap(), "\"peer\"");
    assert_eq!(
        c.get_json("listen/endpoints").unwrap(),
        r#"["tcp/127.0.0.1:17447"]"#
    );
    assert_eq!(
        c.get_json("connect/endpoints").unwrap(),
        r#"["tcp/127.0.0.1:17448"]"#
    );
}
