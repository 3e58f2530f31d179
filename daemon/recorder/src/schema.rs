//! The four MCAP channels of a recording: topic, schema name and the JSON
//! Schema (draft 2020-12) each message follows, so Foxglove lists every
//! field for plotting without configuration.

/// Schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";
/// Metadata record of the run (configuration keys).
pub const META_RUN: &str = "vsc.run";
/// Metadata record of the controller gains.
pub const META_GAINS: &str = "vsc.gains";
/// Metadata record of the file itself (index in the run, recorder version).
pub const META_FILE: &str = "vsc.file";
/// Name of the configuration attachment.
pub const CONFIG_ATTACHMENT: &str = "config.toml";

/// A channel of a recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Chan {
    /// `/samples`: one message per tick.
    Samples,
    /// `/state`.
    State,
    /// `/deadline`.
    Deadline,
    /// `/events`.
    Events,
}

impl Chan {
    /// Every channel, in file order.
    pub const ALL: [Chan; 4] = [Chan::Samples, Chan::State, Chan::Deadline, Chan::Events];

    /// Index 0..4.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The MCAP topic.
    pub const fn topic(self) -> &'static str {
        match self {
            Chan::Samples => "/samples",
            Chan::State => "/state",
            Chan::Deadline => "/deadline",
            Chan::Events => "/events",
        }
    }

    /// The channel of a topic.
    pub fn from_topic(topic: &str) -> Option<Chan> {
        Chan::ALL.into_iter().find(|c| c.topic() == topic)
    }

    /// The schema name.
    pub const fn schema_name(self) -> &'static str {
        match self {
            Chan::Samples => "vsc.sample.v1",
            Chan::State => "vsc.state.v1",
            Chan::Deadline => "vsc.deadline.v1",
            Chan::Events => "vsc.event.v1",
        }
    }

    /// The JSON Schema text.
    pub fn json_schema(self) -> String {
        let (title, props, required): (&str, &[(&str, &str, &str)], bool) = match self {
            Chan::Samples => ("One control tick (20 kHz)", SAMPLE_FIELDS, true),
            Chan::State => ("Daemon state over the last window", STATE_FIELDS, true),
            Chan::Deadline => ("RT loop deadline statistics", DEADLINE_FIELDS, true),
            Chan::Events => ("Supervisor transition", EVENT_FIELDS, true),
        };
        let mut s = String::from("{\"$schema\":\"https://json-schema.org/draft/2020-12/schema\",");
        s += &format!(
            "\"$id\":\"{}\",\"title\":\"{}\",\"type\":\"object\",\"properties\":{{",
            self.schema_name(),
            title
        );
        for (i, (name, ty, desc)) in props.iter().enumerate() {
            if i > 0 {
                s.push(',');
            }
            s += &format!("\"{name}\":{{{ty},\"description\":\"{desc}\"}}");
        }
        s.push('}');
        if required {
            s += ",\"required\":[";
            for (i, (name, _, _)) in props.iter().enumerate() {
                if i > 0 {
                    s.push(',');
                }
                s += &format!("\"{name}\"");
            }
            s.push(']');
        }
        s.push('}');
        s
    }
}

const INT: &str = "\"type\":\"integer\",\"minimum\":0";
const NUM: &str = "\"type\":[\"number\",\"null\"]";
const OPT_NUM: &str = "\"type\":[\"number\",\"null\"]";
const STR: &str = "\"type\":\"string\"";
const BOOL: &str = "\"type\":\"boolean\"";
const STRS: &str = "\"type\":\"array\",\"items\":{\"type\":\"string\"}";

/// `/samples` fields, in message order (non-finite numbers are `null`).
const SAMPLE_FIELDS: &[(&str, &str, &str)] = &[
    ("seq", INT, "sample sequence number"),
    (
        "t_ns",
        INT,
        "receive time [ns, CLOCK_MONOTONIC of the daemon]",
    ),
    ("v_s", NUM, "grid voltage [V]"),
    ("i_s", NUM, "line current [A]"),
    ("v_o", NUM, "DC-bus voltage [V]"),
    ("ip_ref", NUM, "active current reference i_p,ref [A]"),
    ("iq_ref", NUM, "reactive current reference i_q,ref [A]"),
    ("theta", NUM, "PLL phase [rad]"),
    ("omega", NUM, "PLL frequency [rad/s]"),
    ("v1", NUM, "PLL fundamental amplitude V1 [V]"),
    ("m", NUM, "modulation index sent (-1..1)"),
    ("vo_ref", NUM, "DC-bus reference in use [V]"),
    ("q_ref", NUM, "reactive power reference in use [var]"),
    ("faults", INT, "latched fault bits"),
    ("state", INT, "daemon state (wire value)"),
    ("state_label", STR, "daemon state label"),
    ("pwm", BOOL, "PWM enabled in the Duty sent"),
];

const STATE_FIELDS: &[(&str, &str, &str)] = &[
    (
        "t_ns",
        INT,
        "time of the newest record [ns, CLOCK_MONOTONIC]",
    ),
    ("seq", INT, "newest sample sequence number"),
    ("state", STR, "daemon state label"),
    ("faults", STRS, "latched fault names"),
    ("vo_mean_v", NUM, "mean v_o over the window [V]"),
    ("ip_ref_mean_a", NUM, "mean i_p,ref over the window [A]"),
    (
        "i3_percent",
        OPT_NUM,
        "%I3 of the line current (null: no cycle)",
    ),
    ("v1_v", NUM, "PLL V1 [V]"),
    ("f_hz", NUM, "PLL frequency [Hz]"),
    ("vo_ref_v", NUM, "DC-bus reference in use [V]"),
    ("q_ref_var", NUM, "reactive power reference in use [var]"),
    ("records", INT, "records in the window"),
];

const DEADLINE_FIELDS: &[(&str, &str, &str)] = &[
    ("t_ns", INT, "time [ns, CLOCK_MONOTONIC]"),
    ("ticks", INT, "ticks run"),
    ("wake_p50_ns", INT, "wake latency p50 [ns]"),
    ("wake_p99_ns", INT, "wake latency p99 [ns]"),
    ("wake_max_ns", INT, "wake latency max [ns]"),
    ("exec_p50_ns", INT, "execution time p50 [ns]"),
    ("exec_p99_ns", INT, "execution time p99 [ns]"),
    ("exec_max_ns", INT, "execution time max [ns]"),
    ("response_p99_ns", INT, "response p99 [ns]"),
    ("response_max_ns", INT, "response max [ns]"),
    ("overruns", INT, "overrunning ticks"),
    ("missed_periods", INT, "missed periods"),
    ("stale_samples", INT, "stale samples"),
    (
        "records_dropped",
        INT,
        "tick records dropped by the RT thread",
    ),
    ("events_dropped", INT, "events dropped by the RT thread"),
];

const EVENT_FIELDS: &[(&str, &str, &str)] = &[
    ("t_ns", INT, "time [ns, CLOCK_MONOTONIC]"),
    ("seq", INT, "sample sequence number"),
    ("from", STR, "state left"),
    ("to", STR, "state entered"),
    ("cause", STR, "cause label"),
    ("faults", STRS, "causing faults"),
    ("latched", STRS, "latched faults after it"),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_are_json_objects_listing_every_field() {
        for c in Chan::ALL {
            let v: serde_json::Value = serde_json::from_str(&c.json_schema()).unwrap();
            assert_eq!(v["type"], "object");
            assert_eq!(v["$id"], c.schema_name());
            let props = v["properties"].as_object().unwrap();
            let n = match c {
                Chan::Samples => 17,
                Chan::State => 12,
                Chan::Deadline => 15,
                Chan::Events => 7,
            };
            assert_eq!(props.len(), n, "{c:?}");
            assert_eq!(Chan::from_topic(c.topic()), Some(c));
        }
    }
}
