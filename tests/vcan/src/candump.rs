//! The `candump -L` log format (can-utils' `lib.c`, also read by `canplayer`
//! and `log2asc`): one frame per line, `(seconds.micros) IFACE ID#DATA`, the
//! id in hex (3 digits standard, 8 digits extended), the data as hex byte
//! pairs. Only classic data frames are accepted: a remote frame (`ID#R`) or a
//! CAN FD frame (`ID##F...`) is an error, since the vsc wire format has
//! neither.

/// One logged frame.
#[derive(Clone, Debug, PartialEq)]
pub struct LogFrame {
    /// Receive time \[s\] (candump's timestamp, wall clock).
    pub t_s: f64,
    /// Interface name.
    pub iface: String,
    /// Identifier (11 or 29 bits).
    pub id: u32,
    /// Extended (29-bit) identifier.
    pub extended: bool,
    /// Payload, 0..=8 bytes.
    pub data: Vec<u8>,
}

/// A line that is not a classic `candump -L` data frame.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("candump -L line {line_no}: {what} in {line:?}")]
pub struct CandumpError {
    /// 1-based line number.
    pub line_no: usize,
    /// The offending line.
    pub line: String,
    /// What is wrong with it.
    pub what: &'static str,
}

/// Parses one line (`line_no` only goes into the error).
pub fn parse_line(line: &str, line_no: usize) -> Result<LogFrame, CandumpError> {
    let err = |what| CandumpError {
        line_no,
        line: line.to_owned(),
        what,
    };
    let mut fields = line.split_whitespace();
    let (Some(ts), Some(iface), Some(frame), None) =
        (fields.next(), fields.next(), fields.next(), fields.next())
    else {
        return Err(err("expected 3 fields"));
    };
    let t_s: f64 = ts
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .and_then(|t| t.parse().ok())
        .ok_or_else(|| err("bad timestamp"))?;
    let (id_hex, data_hex) = frame.split_once('#').ok_or_else(|| err("no '#'"))?;
    if data_hex.starts_with('#') {
        return Err(err("CAN FD frame"));
    }
    if data_hex.starts_with('R') {
        return Err(err("remote frame"));
    }
    let extended = match id_hex.len() {
        3 => false,
        8 => true,
        _ => return Err(err("id must have 3 or 8 hex digits")),
    };
    let id = u32::from_str_radix(id_hex, 16).map_err(|_| err("bad id"))?;
    if (!extended && id > 0x7FF) || id > 0x1FFF_FFFF {
        return Err(err("id out of range"));
    }
    if data_hex.len() % 2 != 0 || data_hex.len() > 16 {
        return Err(err("data must be 0..=8 hex byte pairs"));
    }
    let data = (0..data_hex.len() / 2)
        .map(|i| u8::from_str_radix(&data_hex[2 * i..2 * i + 2], 16))
        .collect::<Result<Vec<u8>, _>>()
        .map_err(|_| err("bad data hex"))?;
    Ok(LogFrame {
        t_s,
        iface: iface.to_owned(),
        id,
        extended,
        data,
    })
}

/// Parses a whole log; empty lines are skipped.
pub fn parse_log(text: &str) -> Result<Vec<LogFrame>, CandumpError> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| parse_line(l, i + 1))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_and_extended_frames_parse() {
        let f = parse_line("(1734180000.123456) vcan0 100#373B3BC31D18834E", 1).expect("valid");
        assert_eq!(f.id, 0x100);
        assert!(!f.extended);
        assert_eq!(f.iface, "vcan0");
        assert_eq!(f.data, [0x37, 0x3B, 0x3B, 0xC3, 0x1D, 0x18, 0x83, 0x4E]);
        assert!((f.t_s - 1_734_180_000.123_456).abs() < 1e-5);
        let e = parse_line("(0.000001) can1 1ABCDEF0#", 2).expect("valid");
        assert!(e.extended && e.id == 0x1ABC_DEF0 && e.data.is_empty());
    }

    #[test]
    fn malformed_lines_are_errors_naming_the_line() {
        for (line, what) in [
            ("(1.0) vcan0 100#R", "remote frame"),
            ("(1.0) vcan0 100##0112233", "CAN FD frame"),
            ("(1.0) vcan0 800#00", "id out of range"),
            ("(1.0) vcan0 10#00", "id must have 3 or 8 hex digits"),
            ("(1.0) vcan0 100#0", "data must be 0..=8 hex byte pairs"),
            (
                "(1.0) vcan0 100#001122334455667788",
                "data must be 0..=8 hex byte pairs",
            ),
            ("(1.0) vcan0 100#zz", "bad data hex"),
            ("1.0 vcan0 100#00", "bad timestamp"),
            ("(1.0) vcan0", "expected 3 fields"),
        ] {
            let e = parse_line(line, 7).expect_err(line);
            assert_eq!((e.what, e.line_no), (what, 7), "{line}");
        }
        let e = parse_log("(1.0) vcan0 100#00\n\n(x) vcan0 100#00\n").expect_err("line 3");
        assert_eq!(e.line_no, 3);
    }
}
