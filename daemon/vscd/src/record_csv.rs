//! The CSV `vscd --record FILE` writes and the tests read back: a header
//! [`HEADER`] and one row per control tick ([`TickRecord`]), floats in Rust's
//! shortest round-trip form, so a parsed value is bit for bit the one the
//! daemon used. Writer and reader live side by side so the format cannot
//! drift. The daemon writes the file as it runs ([`CsvSink`], on the hub
//! thread), so its memory does not grow with the run.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

use crate::r#loop::TickRecord;

/// The header line.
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

/// One row of `r` (with its newline) appended to `text`.
fn push_row(text: &mut String, r: &TickRecord) {
    let _ = writeln!(
        text,
        "{},{},{},{},{},{},{},{}",
        r.seq, r.t_ns, r.v_s, r.i_s, r.v_o, r.ip_ref, r.m, r.state
    );
}

/// The whole file for `records`.
pub fn to_csv(records: &[TickRecord]) -> String {
    let mut text = String::with_capacity(64 * (records.len() + 1));
    text.push_str(HEADER);
    text.push('\n');
    for r in records {
        push_row(&mut text, r);
    }
    text
}

/// The record file written one row at a time (`vscd --record FILE`).
/// A write error ends the writing, is kept, and is reported by
/// [`CsvSink::finish`] with the rows written until then.
#[derive(Debug)]
pub struct CsvSink {
    w: std::io::BufWriter<std::fs::File>,
    line: String,
    rows: u64,
    error: Option<String>,
}

impl CsvSink {
    /// Creates (truncates) `path` and writes the header.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(w, "{HEADER}")?;
        Ok(Self {
            w,
            line: String::with_capacity(160),
            rows: 0,
            error: None,
        })
    }

    /// Appends one row.
    pub fn push(&mut self, r: &TickRecord) {
        if self.error.is_some() {
            return;
        }
        self.line.clear();
        push_row(&mut self.line, r);
        match self.w.write_all(self.line.as_bytes()) {
            Ok(()) => self.rows += 1,
            Err(e) => self.error = Some(e.to_string()),
        }
    }

    /// Flushes: the rows written, or the first error (and how many rows
    /// made it before it).
    pub fn finish(mut self) -> Result<u64, String> {
        if let Some(e) = self.error.take() {
            return Err(format!("{e} after {} rows", self.rows));
        }
        self.w
            .flush()
            .and_then(|()| self.w.get_ref().sync_all())
            .map(|()| self.rows)
            .map_err(|e| format!("{e} after {} rows", self.rows))
    }
}

fn row(line: &str) -> Option<TickRecord> {
    let f: Vec<&str> = line.split(',').collect();
    if f.len() != 8 {
        return None;
    }
    Some(TickRecord {
        seq: f[0].parse().ok()?,
        t_ns: f[1].parse().ok()?,
        v_s: f[2].parse().ok()?,
        i_s: f[3].parse().ok()?,
        v_o: f[4].parse().ok()?,
        ip_ref: f[5].parse().ok()?,
        m: f[6].parse().ok()?,
        state: f[7].parse().ok()?,
        ..TickRecord::default()
    })
}

/// Parses a whole record file.
pub fn parse(text: &str) -> Result<Vec<TickRecord>, RecordError> {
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
    fn written_records_parse_back_bit_for_bit() {
        let r = TickRecord {
            seq: 7,
            t_ns: 123,
            v_s: 0.1 + 0.2,
            i_s: -1.5,
            v_o: 400.0,
            ip_ref: 0.25,
            m: -0.999969482421875,
            state: 3,
            ..TickRecord::default()
        };
        let back = parse(&to_csv(&[r, r])).expect("valid");
        assert_eq!(back, vec![r, r]);
        assert_eq!(back[0].v_s.to_bits(), r.v_s.to_bits());
    }

    #[test]
    fn the_sink_writes_what_to_csv_writes() {
        let recs: Vec<TickRecord> = (0..1000u64)
            .map(|k| TickRecord {
                seq: k,
                v_o: 400.0 + (k as f64 * 0.37).sin(),
                i_s: 0.1 * k as f64,
                ..TickRecord::default()
            })
            .collect();
        let path = std::env::temp_dir().join(format!("vscd-csv-sink-{}.csv", std::process::id()));
        let mut sink = CsvSink::create(&path).expect("created");
        for r in &recs {
            sink.push(r);
        }
        assert_eq!(sink.finish(), Ok(1000));
        let text = std::fs::read_to_string(&path).expect("read back");
        let _ = std::fs::remove_file(&path);
        assert_eq!(text, to_csv(&recs));
    }

    #[test]
    fn rows_round_trip_the_daemon_s_float_format() {
        let v: f64 = 0.1 + 0.2;
        let text = format!("{HEADER}\n7,123,{v},-1.5,400,0.25,-0.999969482421875,3\n");
        let rows = parse(&text).expect("valid");
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].v_s.to_bits(), v.to_bits());
        assert_eq!((rows[0].seq, rows[0].t_ns, rows[0].state), (7, 123, 3));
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
