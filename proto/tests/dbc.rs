//! `vsc.dbc` and the Rust layout table describe the same wire format.
//!
//! The DBC is parsed with can-dbc (an implementation independent of this
//! crate) and compared field by field with `vsc_proto::layout`; then frames
//! made by the codec are decoded with a generic decoder driven only by the
//! parsed DBC, as cantools or SavvyCAN would, and compared with the values
//! that went in.

use can_dbc::{
    AttributeDefinition, AttributeValue, AttributeValueType, ByteOrder, Comment, Dbc, MessageId,
    MultiplexIndicator, NumericValue, Signal, ValueType,
};
use vsc_proto::layout::{FAULTS_START, MESSAGES, MessageDef};
use vsc_proto::{
    CanBase, Counter, DBC, DaemonState, DaemonStatus, Duty, EmuCommand, EmuFault, Faults, Frame,
    MsgKind, Reference, Samples, SendType, StageReport, StageState, StageStatus, encode,
};

fn parse() -> Dbc {
    match Dbc::try_from(DBC) {
        Ok(dbc) => dbc,
        Err(e) => panic!("vsc.dbc does not parse: {e:?}"),
    }
}

fn id_of(def: &MessageDef) -> MessageId {
    MessageId::Standard(CanBase::DEFAULT.get() + def.id_offset)
}

fn num(v: &NumericValue) -> f64 {
    match *v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

fn attr_int(dbc: &Dbc, id: MessageId, name: &str) -> i64 {
    match dbc.resolved_message_attribute(id, name) {
        Some(AttributeValue::Uint(u)) => *u as i64,
        Some(AttributeValue::Int(i)) => *i,
        other => panic!("attribute {name} of {id:?}: {other:?}"),
    }
}

/// The label of an ENUM attribute (its `BA_` value is the index).
fn attr_enum(dbc: &Dbc, id: MessageId, name: &str) -> String {
    let index = attr_int(dbc, id, name);
    let def = dbc
        .attribute_definitions
        .iter()
        .find_map(|d| match d {
            AttributeDefinition::Message(n, AttributeValueType::Enum(labels)) if n == name => {
                Some(labels)
            }
            _ => None,
        })
        .unwrap_or_else(|| panic!("no ENUM message attribute {name}"));
    def.get(usize::try_from(index).expect("index >= 0"))
        .unwrap_or_else(|| panic!("{name} of {id:?}: index {index} outside {def:?}"))
        .clone()
}

fn attr_str(dbc: &Dbc, id: MessageId, name: &str) -> String {
    match dbc.resolved_message_attribute(id, name) {
        Some(AttributeValue::String(s)) => s.clone(),
        other => panic!("attribute {name} of {id:?}: {other:?}"),
    }
}

#[test]
fn nodes_are_the_three_parties() {
    let dbc = parse();
    let nodes: Vec<&str> = dbc.nodes.iter().map(|n| n.0.as_str()).collect();
    assert_eq!(nodes, ["VSCD", "STAGE", "RIG"]);
}

#[test]
fn every_message_matches_the_layout_table() {
    let dbc = parse();
    assert_eq!(dbc.messages.len(), MESSAGES.len());
    for def in &MESSAGES {
        let id = id_of(def);
        let msg = dbc
            .messages
            .iter()
            .find(|m| m.id == id)
            .unwrap_or_else(|| panic!("{} ({id:?}) missing from the DBC", def.name));
        assert_eq!(msg.name, def.name);
        assert_eq!(msg.size, u64::from(def.len), "{} dlc", def.name);
        assert_eq!(
            msg.transmitter.as_deref(),
            Some(def.sender),
            "{} sender",
            def.name
        );
        assert_eq!(
            msg.signals.len(),
            def.signals.len(),
            "{} signal count",
            def.name
        );
        for s in def.signals {
            let d = msg
                .signals
                .iter()
                .find(|d| d.name == s.name)
                .unwrap_or_else(|| panic!("{}.{} missing from the DBC", def.name, s.name));
            let at = format!("{}.{}", def.name, s.name);
            assert_eq!(d.start_bit, u64::from(s.start), "{at} start bit");
            assert_eq!(d.size, u64::from(s.len), "{at} length");
            assert_eq!(d.byte_order, ByteOrder::LittleEndian, "{at} byte order");
            let vt = if s.signed {
                ValueType::Signed
            } else {
                ValueType::Unsigned
            };
            assert_eq!(d.value_type, vt, "{at} signedness");
            assert_eq!(d.factor, s.factor, "{at} factor");
            assert_eq!(d.offset, s.offset, "{at} offset");
            assert_eq!(num(&d.min), s.min, "{at} min");
            assert_eq!(num(&d.max), s.max, "{at} max");
            assert_eq!(d.unit, s.unit, "{at} unit");
            assert_eq!(d.multiplexer_indicator, MultiplexIndicator::Plain, "{at}");
            assert_eq!(d.receivers, def.receivers, "{at} receivers");
        }
    }
}

#[test]
fn e2e_data_ids_offsets_and_cycle_times_match() {
    let dbc = parse();
    for def in &MESSAGES {
        let id = id_of(def);
        assert_eq!(
            attr_int(&dbc, id, "E2E_DataID"),
            i64::from(def.data_id),
            "{}",
            def.name
        );
        assert_eq!(
            attr_int(&dbc, id, "VSC_IdOffset"),
            i64::from(def.id_offset),
            "{}",
            def.name
        );
        assert_eq!(
            attr_int(&dbc, id, "VSC_CycleTimeUs"),
            i64::from(def.cycle_us),
            "{}",
            def.name
        );
        // The standard attribute is whole milliseconds, rounded up: every
        // periodic message has one (50 us and 500 us -> 1 ms), events 0.
        let ms = def.gen_msg_cycle_time_ms();
        assert_eq!(
            attr_int(&dbc, id, "GenMsgCycleTime"),
            i64::from(ms),
            "{}",
            def.name
        );
        assert_eq!(ms == 0, def.cycle_us == 0, "{}", def.name);
        assert!(
            u64::from(ms) * 1000 >= u64::from(def.cycle_us)
                && u64::from(ms) * 1000 < u64::from(def.cycle_us) + 1000,
            "{}: {ms} ms is not {} us rounded up",
            def.name,
            def.cycle_us
        );
        assert_eq!(
            attr_enum(&dbc, id, "GenMsgSendType"),
            def.send_type().label(),
            "{}",
            def.name
        );
        assert_eq!(
            attr_enum(&dbc, id, "E2E_Profile"),
            "Profile1",
            "{}",
            def.name
        );
        assert_eq!(
            attr_enum(&dbc, id, "E2E_DataIDMode"),
            "Both",
            "{}",
            def.name
        );
        assert_eq!(attr_str(&dbc, id, "E2E_CRCSignal"), "crc", "{}", def.name);
        assert_eq!(
            attr_str(&dbc, id, "E2E_CounterSignal"),
            "counter",
            "{}",
            def.name
        );
        // The signals they name are the E2E header: CRC byte 0, counter the
        // low nibble of byte 1.
        let crc = def.signal("crc").expect("crc signal");
        let counter = def.signal("counter").expect("counter signal");
        assert_eq!((crc.start, crc.len), (0, 8), "{}", def.name);
        assert_eq!((counter.start, counter.len), (8, 4), "{}", def.name);
    }
    // The samples and duty frames are the 50 us ones the issue names.
    assert_eq!(MsgKind::Samples.def().gen_msg_cycle_time_ms(), 1);
    assert_eq!(MsgKind::EmuCommand.def().send_type(), SendType::Spontaneous);
    let mut ids: Vec<u16> = MESSAGES.iter().map(|m| m.data_id).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), MESSAGES.len(), "data IDs must be distinct");
}

#[test]
fn value_tables_match_the_enums() {
    let dbc = parse();
    for def in &MESSAGES {
        for s in def.signals {
            let got = dbc.value_descriptions_for_signal(id_of(def), s.name);
            let got: Vec<(i64, &str)> = got
                .unwrap_or_default()
                .iter()
                .map(|v| (v.id, v.description.as_str()))
                .collect();
            let want: Vec<(i64, &str)> = s.values.iter().map(|&(v, l)| (i64::from(v), l)).collect();
            assert_eq!(got, want, "{}.{} VAL_", def.name, s.name);
        }
    }
    // And the layout's tables are the enums' (so all three agree).
    assert_eq!(
        MsgKind::StageStatus.def().signal("state").map(|s| s.values),
        Some(StageState::TABLE)
    );
    assert_eq!(
        MsgKind::DaemonStatus
            .def()
            .signal("state")
            .map(|s| s.values),
        Some(DaemonState::TABLE)
    );
    assert_eq!(
        MsgKind::EmuCommand
            .def()
            .signal("fault_sel")
            .map(|s| s.values),
        Some(EmuFault::TABLE)
    );
}

#[test]
fn fault_bits_are_named_in_bit_order_in_both_status_messages() {
    let dbc = parse();
    for kind in [MsgKind::StageStatus, MsgKind::DaemonStatus] {
        let def = kind.def();
        for (i, name) in Faults::NAMES.iter().enumerate() {
            let s = dbc
                .signal_by_name(id_of(def), name)
                .unwrap_or_else(|| panic!("{kind}.{name}"));
            assert_eq!(s.start_bit, u64::from(FAULTS_START) + i as u64);
            assert_eq!(s.size, 1);
        }
    }
}

#[test]
fn every_message_and_signal_is_commented() {
    let dbc = parse();
    for def in &MESSAGES {
        let id = id_of(def);
        let c = dbc.message_comment(id).unwrap_or_default();
        assert!(c.len() > 10, "{} has no comment", def.name);
        for s in def.signals {
            let c = dbc.signal_comment(id, s.name).unwrap_or_default();
            assert!(c.len() > 10, "{}.{} has no comment", def.name, s.name);
        }
    }
    for node in ["VSCD", "STAGE", "RIG"] {
        assert!(
            dbc.comments
                .iter()
                .any(|c| matches!(c, Comment::Node { name, .. } if name == node)),
            "node {node} has no comment"
        );
    }
}

/// Decodes one signal from the parsed DBC's description alone.
fn dbc_decode(sig: &Signal, frame: &Frame) -> f64 {
    assert_eq!(sig.byte_order, ByteOrder::LittleEndian);
    let word = u64::from_le_bytes(frame.data);
    let mask = if sig.size == 64 {
        u64::MAX
    } else {
        (1u64 << sig.size) - 1
    };
    let bits = (word >> sig.start_bit) & mask;
    let raw = if sig.value_type == ValueType::Signed && bits >> (sig.size - 1) == 1 {
        bits as i64 - (1i64 << sig.size)
    } else {
        bits as i64
    };
    raw as f64 * sig.factor + sig.offset
}

fn check_against_dbc(dbc: &Dbc, frame: &Frame, want: &[(&str, f64)]) {
    let msg = dbc
        .messages
        .iter()
        .find(|m| m.id == MessageId::Standard(frame.id))
        .unwrap_or_else(|| panic!("id {:#x} not in DBC", frame.id));
    // Every signal of the message is checked, none forgotten.
    let mut named: Vec<&str> = want.iter().map(|(n, _)| *n).collect();
    named.sort_unstable();
    let mut all: Vec<&str> = msg.signals.iter().map(|s| s.name.as_str()).collect();
    all.sort_unstable();
    assert_eq!(
        named, all,
        "{}: expected values must cover every signal",
        msg.name
    );
    for (name, value) in want {
        let sig = msg
            .signals
            .iter()
            .find(|s| s.name == *name)
            .expect("listed above");
        let got = dbc_decode(sig, frame);
        assert!(
            (got - value).abs() <= sig.factor / 2.0 + 1e-12,
            "{}.{name}: DBC decodes {got}, codec was given {value}",
            msg.name
        );
    }
}

fn crc_of(f: &Frame) -> f64 {
    f64::from(f.data[0])
}

#[test]
fn dbc_driven_decoder_reads_what_the_codec_wrote() {
    let dbc = parse();
    let base = CanBase::DEFAULT;

    let s = Samples {
        v_s: -311.13,
        i_s: 12.345,
        v_o: 401.97,
        pwm_active: true,
        stage_fault: true,
    };
    let f = encode(&s, Counter::new(11).expect("valid"), base).frame;
    check_against_dbc(
        &dbc,
        &f,
        &[
            ("crc", crc_of(&f)),
            ("counter", 11.0),
            ("pwm_active", 1.0),
            ("stage_fault", 1.0),
            ("v_s", s.v_s),
            ("i_s", s.i_s),
            ("v_o", s.v_o),
        ],
    );

    let d = Duty {
        modulation: -0.61803,
        pwm_enable: true,
        sample_counter: Counter::new(13).expect("valid"),
    };
    let f = encode(&d, Counter::new(2).expect("valid"), base).frame;
    check_against_dbc(
        &dbc,
        &f,
        &[
            ("crc", crc_of(&f)),
            ("counter", 2.0),
            ("sample_counter", 13.0),
            ("modulation", d.modulation),
            ("pwm_enable", 1.0),
        ],
    );

    let faults = Faults::OVERCURRENT | Faults::BUS_OFF | Faults::INTERNAL;
    let st = StageStatus {
        state: StageState::Precharge,
        faults,
        duty_rx_errors: 4321,
        stale_duty: 65535,
    };
    let f = encode(&st, Counter::new(14).expect("valid"), base).frame;
    let mut want = vec![
        ("crc", crc_of(&f)),
        ("counter", 14.0),
        ("state", 2.0),
        ("duty_rx_errors", 4321.0),
        ("stale_duty", 65535.0),
    ];
    let fault_values: Vec<(&str, f64)> = Faults::NAMES
        .iter()
        .enumerate()
        .map(|(i, n)| (*n, f64::from((faults.bits() >> i) & 1)))
        .collect();
    want.extend(fault_values.iter().copied());
    check_against_dbc(&dbc, &f, &want);

    let faults = Faults::PLL_UNLOCKED | Faults::DEADLINE_OVERRUN;
    let ds = DaemonStatus {
        state: DaemonState::WaitGrid,
        faults,
        sample_rx_errors: 7,
        deadline_misses: 300,
    };
    let f = encode(&ds, Counter::ZERO, base).frame;
    let mut want = vec![
        ("crc", crc_of(&f)),
        ("counter", 0.0),
        ("state", 2.0),
        ("sample_rx_errors", 7.0),
        ("deadline_misses", 300.0),
    ];
    let fault_values: Vec<(&str, f64)> = Faults::NAMES
        .iter()
        .enumerate()
        .map(|(i, n)| (*n, f64::from((faults.bits() >> i) & 1)))
        .collect();
    want.extend(fault_values.iter().copied());
    check_against_dbc(&dbc, &f, &want);

    let e = EmuCommand {
        load_connect: true,
        load_resistance: 166.67,
        grid_sag: -0.25, // a swell: the signed signal's sign bit set
        freq_step: -1.25,
        fault: EmuFault::ShortCircuit,
        fault_param: 5,
    };
    let f = encode(&e, Counter::new(5).expect("valid"), base).frame;
    check_against_dbc(
        &dbc,
        &f,
        &[
            ("crc", crc_of(&f)),
            ("counter", 5.0),
            ("fault_sel", 10.0),
            ("load_resistance", 166.67),
            ("load_connect", 1.0),
            ("grid_sag", -0.25),
            ("freq_step", -1.25),
            ("fault_param", 5.0),
        ],
    );

    let r = StageReport {
        pwm_active: true,
        stage_fault: false,
        pll_locked: true,
        ref_timeout: true,
        v_o: 398.46,
        v1: 324.9,
        grid_freq_hz: 49.87, // the 30 Hz offset must be applied by the DBC decoder
        is_peak: 13.7,
    };
    let f = encode(&r, Counter::new(9).expect("valid"), base).frame;
    check_against_dbc(
        &dbc,
        &f,
        &[
            ("crc", crc_of(&f)),
            ("counter", 9.0),
            ("pwm_active", 1.0),
            ("stage_fault", 0.0),
            ("pll_locked", 1.0),
            ("ref_timeout", 1.0),
            ("v_o", r.v_o),
            ("v1", r.v1),
            ("grid_freq", r.grid_freq_hz),
            ("is_peak", r.is_peak),
        ],
    );

    let q = Reference {
        report_counter: Counter::new(9).expect("valid"),
        ip_ref: -7.654, // the signed signal's sign bit set
        iq_ref: 0.321,
        enable: true,
    };
    let f = encode(&q, Counter::new(3).expect("valid"), base).frame;
    check_against_dbc(
        &dbc,
        &f,
        &[
            ("crc", crc_of(&f)),
            ("counter", 3.0),
            ("report_counter", 9.0),
            ("ip_ref", q.ip_ref),
            ("iq_ref", q.iq_ref),
            ("enable", 1.0),
        ],
    );
}

#[test]
fn split_topology_messages_have_the_planned_ids_and_data_ids() {
    let dbc = parse();
    for (name, id, data_id, sender) in [
        ("StageReport", 0x102u16, 6659i64, "STAGE"),
        ("Reference", 0x103, 6660, "VSCD"),
    ] {
        let msg = dbc
            .messages
            .iter()
            .find(|m| m.name == name)
            .unwrap_or_else(|| panic!("{name} missing from the DBC"));
        assert_eq!(msg.id, MessageId::Standard(id), "{name} id");
        assert_eq!(msg.transmitter.as_deref(), Some(sender), "{name} sender");
        assert_eq!(
            attr_int(&dbc, msg.id, "E2E_DataID"),
            data_id,
            "{name} data ID"
        );
    }
    let grid_freq = dbc
        .signal_by_name(MessageId::Standard(0x102), "grid_freq")
        .expect("StageReport.grid_freq in the DBC");
    assert_eq!((grid_freq.factor, grid_freq.offset), (0.02, 30.0));
}

/// The project's client venv (`cargo xtask clients`): `<target>/clients/py`.
fn client_python() -> std::path::PathBuf {
    let target = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .expect("CARGO_TARGET_TMPDIR is <target>/tmp")
        .to_path_buf();
    let py = target.join("clients/py/bin/python");
    // Fails, never skips: CI installs the venv before the tests.
    assert!(
        py.exists(),
        "no Python venv with cantools at {}: `cargo xtask clients` installs it \
         (tools/clients/requirements.txt)",
        py.display()
    );
    py
}

/// cantools (strict) reads vsc.dbc as the layout table has it: cycle times
/// (`GenMsgCycleTime` -> `Message.cycle_time`), send types, the E2E
/// attributes, every signal; and decodes frames of the codec, whose CRCs
/// the script checks with its own CRC-8 (`proto/tests/cantools_check.py`).
#[test]
fn cantools_strict_reads_the_dbc_as_the_layout_table() {
    use serde_json::json;
    let base = CanBase::DEFAULT;
    let messages: Vec<serde_json::Value> = MESSAGES
        .iter()
        .map(|def| {
            json!({
                "name": def.name,
                "id": base.get() + def.id_offset,
                "len": def.len,
                "sender": def.sender,
                "cycle_us": def.cycle_us,
                "gen_msg_cycle_time_ms": def.gen_msg_cycle_time_ms(),
                "send_type": def.send_type().label(),
                "data_id": def.data_id,
                "signals": def.signals.iter().map(|s| json!({
                    "name": s.name, "start": s.start, "len": s.len, "signed": s.signed,
                    "factor": s.factor, "offset": s.offset, "min": s.min, "max": s.max,
                    "unit": s.unit,
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    let c = |n| Counter::new(n).expect("valid");
    let frames: Vec<Frame> = vec![
        encode(
            &Samples {
                v_s: -311.13,
                i_s: 12.345,
                v_o: 401.97,
                pwm_active: true,
                stage_fault: false,
            },
            c(11),
            base,
        )
        .frame,
        encode(
            &Duty {
                modulation: -0.61803,
                pwm_enable: true,
                sample_counter: c(13),
            },
            c(2),
            base,
        )
        .frame,
        encode(
            &StageReport {
                pwm_active: true,
                stage_fault: false,
                pll_locked: true,
                ref_timeout: false,
                v_o: 398.46,
                v1: 324.9,
                grid_freq_hz: 49.87,
                is_peak: 13.7,
            },
            c(9),
            base,
        )
        .frame,
        encode(
            &Reference {
                report_counter: c(9),
                ip_ref: -7.654,
                iq_ref: 0.321,
                enable: true,
            },
            c(14),
            base,
        )
        .frame,
        encode(
            &StageStatus {
                state: StageState::Running,
                faults: Faults::OVERCURRENT | Faults::BUS_OFF,
                duty_rx_errors: 4321,
                stale_duty: 7,
            },
            c(0),
            base,
        )
        .frame,
        encode(
            &DaemonStatus {
                state: DaemonState::Ramp,
                faults: Faults::PLL_UNLOCKED,
                sample_rx_errors: 3,
                deadline_misses: 300,
            },
            c(5),
            base,
        )
        .frame,
        encode(
            &EmuCommand {
                load_connect: true,
                load_resistance: 166.67,
                grid_sag: -0.25,
                freq_step: -1.25,
                fault: EmuFault::StuckSensor,
                fault_param: 2,
            },
            c(7),
            base,
        )
        .frame,
    ];
    // Expected values from the layout table's own bit definitions (what the
    // codec packs through): cantools must read the same from the DBC.
    let frames: Vec<serde_json::Value> = frames
        .iter()
        .map(|f| {
            let def = MESSAGES
                .iter()
                .find(|d| base.get() + d.id_offset == f.id)
                .expect("a message of the table");
            let word = u64::from_le_bytes(f.data);
            let values: serde_json::Map<String, serde_json::Value> = def
                .signals
                .iter()
                .map(|s| {
                    let v = s.get_raw(word) as f64 * s.factor + s.offset;
                    (s.name.to_string(), json!(v))
                })
                .collect();
            let hex: String = f.data.iter().map(|b| format!("{b:02x}")).collect();
            json!({"id": f.id, "data": hex, "values": values})
        })
        .collect();
    let expect = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("cantools-expect.json");
    std::fs::write(
        &expect,
        serde_json::to_string_pretty(&json!({"messages": messages, "frames": frames}))
            .expect("json"),
    )
    .expect("writing the expectation");
    let here = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = std::process::Command::new(client_python())
        .arg(here.join("tests/cantools_check.py"))
        .arg("dbc")
        .arg(here.join("vsc.dbc"))
        .arg(&expect)
        .output()
        .expect("running python");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    assert!(out.status.success(), "cantools check failed:\n{text}");
    assert!(
        text.contains("7 messages match the layout") && text.contains("7 codec frames decode"),
        "{text}"
    );
}

/// A `candump -L` log of a short lockstep exchange made by the codec:
/// `n` Samples each answered by one Duty, the heartbeats every 200 periods,
/// then 5 PWM-off hold frames answering nothing new.
fn synthetic_candump(n: u32) -> Vec<String> {
    let base = CanBase::DEFAULT;
    let line = |t: f64, f: &Frame| {
        let hex: String = f.data.iter().map(|b| format!("{b:02X}")).collect();
        format!("({t:.6}) vcan0 {:03X}#{hex}", f.id)
    };
    let c = |k: u32| Counter::new((k % 15) as u8).expect("valid");
    let mut out = Vec::new();
    let mut last = Counter::ZERO;
    for k in 0..n {
        let t = 1000.0 + f64::from(k) * 50e-6;
        let s = Samples {
            v_s: 325.0 * (f64::from(k) * 0.0157).sin(),
            i_s: 1.5,
            v_o: 400.0,
            pwm_active: true,
            stage_fault: false,
        };
        out.push(line(t, &encode(&s, c(k), base).frame));
        let d = Duty {
            modulation: 0.5,
            pwm_enable: true,
            sample_counter: c(k),
        };
        out.push(line(t + 10e-6, &encode(&d, c(k), base).frame));
        last = c(k);
        if k % 200 == 0 {
            let st = StageStatus {
                state: StageState::Running,
                faults: Faults::NONE,
                duty_rx_errors: 0,
                stale_duty: 0,
            };
            out.push(line(t + 20e-6, &encode(&st, c(k / 200), base).frame));
            let ds = DaemonStatus {
                state: DaemonState::Running,
                faults: Faults::NONE,
                sample_rx_errors: 0,
                deadline_misses: 0,
            };
            out.push(line(t + 30e-6, &encode(&ds, c(k / 200), base).frame));
        }
    }
    for h in 0..5 {
        let d = Duty {
            modulation: 0.0,
            pwm_enable: false,
            sample_counter: last,
        };
        let t = 1000.0 + f64::from(n + h) * 50e-6;
        out.push(line(t, &encode(&d, c(n + h), base).frame));
    }
    out
}

fn run_candump_check(name: &str, lines: &[String]) -> (bool, String) {
    let here = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let log = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}.log"));
    std::fs::write(&log, lines.join("\n") + "\n").expect("writing the log");
    let out = std::process::Command::new(client_python())
        .arg(here.join("tests/cantools_check.py"))
        .arg("candump")
        .arg(here.join("vsc.dbc"))
        .arg(&log)
        .args(["--min-frames", "1000"])
        .output()
        .expect("running python");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

/// The candump checker the vcan run uses (`cargo xtask vcan`, on the
/// rig runs' logs) passes a clean exchange and catches a lost frame, a
/// corrupted one and a Duty answering the wrong sample; a Duty stamped just
/// after the Samples it made possible (a capture's reordering) is accepted
/// and said.
#[test]
fn cantools_candump_check_catches_loss_corruption_and_stale_answers() {
    let good = synthetic_candump(1500);
    let (ok, text) = run_candump_check("candump-good", &good);
    assert!(ok, "{text}");
    assert!(
        text.contains("1500 Duty answer one Samples each, 5 more are the PWM-off hold"),
        "{text}"
    );

    // One period lost: a Samples frame and the Duty answering it.
    let mut lost = good.clone();
    let i = lost
        .iter()
        .enumerate()
        .skip(600)
        .find(|(_, l)| l.contains(" 100#"))
        .map(|(i, _)| i)
        .expect("a Samples line");
    assert!(lost[i + 1].contains(" 101#"), "a Duty follows its Samples");
    lost.drain(i..i + 2);
    let (ok, text) = run_candump_check("candump-lost", &lost);
    assert!(!ok && text.contains("frames lost or repeated"), "{text}");

    // One bit flipped in a Duty frame's modulation.
    let mut bad = good.clone();
    let i = bad
        .iter()
        .position(|l| l.contains(" 101#"))
        .expect("a Duty line");
    let (head, hex) = bad[i].split_once('#').expect("id#data");
    let mut bytes: Vec<u8> = (0..8)
        .map(|k| u8::from_str_radix(&hex[2 * k..2 * k + 2], 16).expect("hex"))
        .collect();
    bytes[3] ^= 0x04;
    let hex: String = bytes.iter().map(|b| format!("{b:02X}")).collect();
    bad[i] = format!("{head}#{hex}");
    let (ok, text) = run_candump_check("candump-crc", &bad);
    assert!(!ok && text.contains("fail their CRC"), "{text}");

    // A Duty answering an older sample (valid CRC, wrong echo).
    let mut stale = good.clone();
    let i = stale
        .iter()
        .enumerate()
        .skip(900)
        .find(|(_, l)| l.contains(" 101#"))
        .map(|(i, _)| i)
        .expect("a Duty line");
    let (head, hex) = stale[i].split_once('#').expect("id#data");
    let counter = u8::from_str_radix(&hex[3..4], 16).expect("counter nibble");
    let d = Duty {
        modulation: 0.5,
        pwm_enable: true,
        sample_counter: Counter::new((counter + 14) % 15).expect("valid"),
    };
    let f = encode(&d, Counter::new(counter).expect("valid"), CanBase::DEFAULT).frame;
    let hex: String = f.data.iter().map(|b| format!("{b:02X}")).collect();
    stale[i] = format!("{head}#{hex}");
    let (ok, text) = run_candump_check("candump-stale", &stale);
    assert!(
        !ok && text.contains("the last Samples had counter"),
        "{text}"
    );

    // A Duty stamped 5 us after the next Samples (a controller pair stamps
    // its own frames at transmit-complete): accepted for the Samples
    // before, and said (the stale answer above, echoing a Samples that had
    // its answer, still fails).
    let shifted = |by_s: f64| -> Vec<String> {
        let mut v = good.clone();
        let i = v
            .iter()
            .enumerate()
            .skip(700)
            .find(|(_, l)| l.contains(" 101#"))
            .map(|(i, _)| i)
            .expect("a Duty line");
        let next_samples = v[i..]
            .iter()
            .find(|l| l.contains(" 100#"))
            .expect("a Samples after it");
        let t: f64 = next_samples[1..next_samples.find(')').expect("(t)")]
            .parse()
            .expect("time");
        let (_, rest) = v[i].split_once(' ').expect("(t) rest");
        v[i] = format!("({:.6}) {rest}", t + by_s);
        v
    };
    let (ok, text) = run_candump_check("candump-reordered", &shifted(5e-6));
    assert!(ok, "{text}");
    assert!(
        text.contains("1500 Duty answer one Samples each")
            && text.contains("1 stamped after the next Samples"),
        "{text}"
    );
}
