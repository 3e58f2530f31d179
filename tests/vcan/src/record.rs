//! The CSV `vscd --record FILE` writes: a header
//! `seq,t_rx_ns,v_s,i_s,v_o,ip_ref,m,state` and one row per control tick,
//! floats in Rust's shortest round-trip form, so a parsed value is bit for
//! bit the one the daemon used.

/// One recorded tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Row {
    /// Sample sequence number (0 = the first sample the daemon saw).
    pub seq: u64,
    /// Receive time \[ns\].
    pub t_rx_ns: u64,
    /// Grid voltage \[V\].
    pub v_s: f64,
    /// Line current \[A\].
    pub i_s: f64,
    /// Bus voltage \[V\].
    pub v_o: f64,
    /// i_p,ref \[A\].
    pub ip_ref: f64,
    /// Modulation index sent (before wire quantisation).
    pub m: f64,
    /// Daemon state (DaemonState wire value).
    pub state: u8,
}

/// The header `vscd` writes.
pub const HEADER: &str = "seq,t_rx_ns,v_s,i_s,v_o,ip_ref,m,state";

/// A record file that is not what `vscd --record` writes.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RecordError {
    /// First line differs from [`HEADER`].
    #[error("record header {0:?}, expected {HEADER:?}")]
    Header(String),
    /// A row does not parse.
    #[error("record line {line_no}: {line:?}")]
    Row {
        /// 1-based line number.
        line_no: usize,
        /// The line.
        line: String,
    },
}

fn row(line: &str) -> Option<Row> {
    let f: Vec<&str> = line.split(',').collect();
    if f.len() != 8 {
        return None;
    }
    Some(Row {
        seq: f[0].parse().ok()?,
        t_rx_ns: f[1].parse().ok()?,
        v_s: f[2].parse().ok()?,
        i_s: f[3].parse().ok()?,
        v_o: f[4].parse().ok()?,
        ip_ref: f[5].parse().ok()?,
        m: f[6].parse().ok()?,
        state: f[7].parse().ok()?,
    })
}

/// Parses a whole record file.
pub fn parse(text: &str) -> Result<Vec<Row>, RecordError> {
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    if header != HEADER {
        return Err(RecordError::Header(header.to_owned()));
    }
    lines
        .enumerate()
        .map(|(i, l)| {
            row(l).ok_or_else(|| RecordError::Row {
                line_no: i + 2,
                line: l.to_owned(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip_the_daemon_s_float_format() {
        let v: f64 = 0.1 + 0.2;
        let text = format!("{HEADER}\n7,123,{v},-1.5,400,0.25,-0.999969482421875,3\n");
        let rows = parse(&text).expect("valid");
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].v_s.to_bits(), v.to_bits());
        assert_eq!((rows[0].seq, rows[0].t_rx_ns, rows[0].state), (7, 123, 3));
        assert_eq!(rows[0].m, -0.999969482421875);
    }

    #[test]
    fn wrong_header_and_short_rows_are_errors() {
        assert!(matches!(parse("seq,v\n"), Err(RecordError::Header(_))));
        let e = parse(&format!("{HEADER}\n1,2,3\n")).expect_err("short row");
        assert_eq!(
            e,
            RecordError::Row {
                line_no: 2,
                line: "1,2,3".into()
            }
        );
    }
}
