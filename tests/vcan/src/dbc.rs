//! A decoder driven only by `proto/vsc.dbc` (parsed by the can-dbc crate,
//! independent of vsc-proto's codec), as cantools or SavvyCAN would decode a
//! log: a signal's raw bits by its start bit, length and signedness (Intel
//! byte order), times its factor plus its offset.
//!
//! Invariant: nothing here uses vsc-proto's layout table or codec, only the
//! DBC text it ships (`vsc_proto::DBC`), so a checker comparing the two
//! catches a drift between the DBC and the code.

use can_dbc::{ByteOrder, Dbc, MessageId, Signal, ValueType};

/// The DBC could not be used.
#[derive(Debug, thiserror::Error)]
pub enum DbcError {
    /// can-dbc rejected the text.
    #[error("vsc.dbc does not parse: {0}")]
    Parse(String),
    /// A signal uses a feature this decoder does not implement.
    #[error("{message}.{signal}: {what} is not supported")]
    Unsupported {
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
        /// The feature.
        what: &'static str,
    },
}

/// The parsed DBC.
#[derive(Debug)]
pub struct DbcDecoder {
    dbc: Dbc,
}

/// One decoded signal.
#[derive(Clone, Debug, PartialEq)]
pub struct SignalValue {
    /// Signal name.
    pub name: String,
    /// Physical value.
    pub value: f64,
    /// The DBC's factor (the resolution).
    pub factor: f64,
}

fn decode_signal(sig: &Signal, data: &[u8]) -> f64 {
    let mut word = [0u8; 8];
    let n = data.len().min(8);
    word[..n].copy_from_slice(&data[..n]);
    let word = u64::from_le_bytes(word);
    let mask = if sig.size >= 64 {
        u64::MAX
    } else {
        (1u64 << sig.size) - 1
    };
    let bits = (word >> sig.start_bit) & mask;
    let raw = if sig.value_type == ValueType::Signed && sig.size < 64 && bits >> (sig.size - 1) == 1
    {
        bits as i64 - (1i64 << sig.size)
    } else {
        bits as i64
    };
    raw as f64 * sig.factor + sig.offset
}

impl DbcDecoder {
    /// Parses `vsc_proto::DBC` and checks every signal is decodable here.
    pub fn new() -> Result<Self, DbcError> {
        let dbc = Dbc::try_from(vsc_proto::DBC).map_err(|e| DbcError::Parse(format!("{e:?}")))?;
        for m in &dbc.messages {
            for s in &m.signals {
                let what = if s.byte_order != ByteOrder::LittleEndian {
                    Some("Motorola byte order")
                } else if s.size == 0 || s.size > 64 || s.start_bit + s.size > 64 {
                    Some("a signal outside the 8 bytes")
                } else {
                    None
                };
                if let Some(what) = what {
                    return Err(DbcError::Unsupported {
                        message: m.name.clone(),
                        signal: s.name.clone(),
                        what,
                    });
                }
            }
        }
        Ok(Self { dbc })
    }

    /// The message name and every signal of a frame whose identifier, moved
    /// to the DBC's base 0x100, is `dbc_id`; `None` for an id not in the DBC.
    pub fn decode(&self, dbc_id: u32, data: &[u8]) -> Option<(&str, Vec<SignalValue>)> {
        let m = self
            .dbc
            .messages
            .iter()
            .find(|m| m.id == MessageId::Standard(dbc_id as u16))?;
        let values = m
            .signals
            .iter()
            .map(|s| SignalValue {
                name: s.name.clone(),
                value: decode_signal(s, data),
                factor: s.factor,
            })
            .collect();
        Some((m.name.as_str(), values))
    }
}

/// The value of signal `name` in `values`.
pub fn value_of(values: &[SignalValue], name: &str) -> Option<f64> {
    values.iter().find(|v| v.name == name).map(|v| v.value)
}

/// The factor (resolution) of signal `name` in `values`.
pub fn factor_of(values: &[SignalValue], name: &str) -> Option<f64> {
    values.iter().find(|v| v.name == name).map(|v| v.factor)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_the_readme_samples_frame_as_cantools_does() {
        // proto/README.md: cantools decodes 0x100 373b3bc31d18834e as
        // crc 55, counter 11, pwm_active 1, stage_fault 1, v_s -311.14,
        // i_s 12.346, v_o 401.98.
        let d = DbcDecoder::new().expect("vsc.dbc parses");
        let data = [0x37, 0x3b, 0x3b, 0xc3, 0x1d, 0x18, 0x83, 0x4e];
        let (name, v) = d.decode(0x100, &data).expect("Samples is in the DBC");
        assert_eq!(name, "Samples");
        for (sig, want) in [
            ("crc", 55.0),
            ("counter", 11.0),
            ("pwm_active", 1.0),
            ("stage_fault", 1.0),
            ("v_s", -311.14),
            ("i_s", 12.346),
            ("v_o", 401.98),
        ] {
            let got = value_of(&v, sig).expect("signal present");
            assert!((got - want).abs() < 1e-9, "{sig}: {got} vs {want}");
        }
        assert_eq!(factor_of(&v, "v_o"), Some(0.02));
        assert!(d.decode(0x7FF, &data).is_none());
    }

    #[test]
    fn decodes_the_codec_s_duty_frame() {
        use vsc_proto::{CanBase, Counter, Duty, encode};
        let d = DbcDecoder::new().expect("vsc.dbc parses");
        let duty = Duty {
            modulation: -0.61803,
            pwm_enable: true,
            sample_counter: Counter::new(13).expect("valid"),
        };
        let f = encode(&duty, Counter::new(2).expect("valid"), CanBase::DEFAULT).frame;
        let (name, v) = d.decode(u32::from(f.id), &f.data).expect("Duty");
        assert_eq!(name, "Duty");
        let m = value_of(&v, "modulation").expect("modulation");
        assert!((m - duty.modulation).abs() <= 0.5 / 32767.0 + 1e-12, "{m}");
        assert_eq!(value_of(&v, "sample_counter"), Some(13.0));
        assert_eq!(value_of(&v, "counter"), Some(2.0));
        assert_eq!(value_of(&v, "pwm_enable"), Some(1.0));
    }
}
