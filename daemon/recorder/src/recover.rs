//! Recovery of a file whose recorder was killed (SIGKILL, power cut): it
//! has no data end, summary or footer and may end in a torn chunk. The
//! input is read linearly up to its last complete record (chunks whole) and
//! everything readable (header, schemas, channels with their ids, messages
//! in order, metadata, attachments) is written into a new, finished file.
//!
//! Procedure: `vsc log KILLED.mcap --recover FIXED.mcap` (or
//! [`recover`]`(input, output)`), then open `FIXED.mcap`.

use std::collections::BTreeMap;
use std::fs::OpenOptions;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use mcap::Attachment;
use serde::Serialize;

use crate::file::write_options;
use crate::read::{Rec, check_magic, scan};
use crate::schema::Chan;
use crate::{ChannelCounts, Compression, RecordError};

/// What [`recover`] found and wrote.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RecoverReport {
    /// The file written.
    pub output: PathBuf,
    /// The input lacked its summary/footer or ended in a torn record.
    pub truncated: bool,
    /// Why the linear read stopped (for a truncated input).
    pub problem: Option<String>,
    /// Messages recovered on the four recorder channels.
    pub messages: ChannelCounts,
    /// Messages recovered per topic (all topics).
    pub per_topic: BTreeMap<String, u64>,
    /// Largest `log_time` recovered \[Unix ns\].
    pub last_log_time: Option<u64>,
    /// Metadata records recovered.
    pub metadata: u32,
    /// Attachments recovered.
    pub attachments: u32,
    /// Size of the input \[bytes\].
    pub input_bytes: u64,
    /// Size of the output \[bytes\].
    pub output_bytes: u64,
}

/// Reads `input` up to its last complete record and writes a finished copy
/// to `output` (which must not exist yet or is replaced; it must not be the
/// input). A complete input is copied too (`truncated` false).
pub fn recover(input: &Path, output: &Path) -> Result<RecoverReport, RecordError> {
    let same = match (input.canonicalize(), output.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(RecordError::SameFile(output.to_path_buf()));
    }
    let buf = std::fs::read(input).map_err(|e| RecordError::io("reading", input, e))?;
    check_magic(input, &buf)?;
    let compression = first_chunk_compression(&buf);
    let f = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .open(output)
        .map_err(|e| RecordError::io("creating", output, e))?;
    let m = |e| RecordError::mcap(output, e);
    let mut w = write_options(compression, 1 << 20)
        .create(BufWriter::with_capacity(256 * 1024, f))
        .map_err(m)?;
    let mut report = RecoverReport {
        output: output.to_path_buf(),
        input_bytes: buf.len() as u64,
        ..RecoverReport::default()
    };
    let mut topics: BTreeMap<u16, String> = BTreeMap::new();
    let end = scan(input, &buf, |r| {
        match r {
            // The output's header is the writer's own.
            Rec::Header(_) => {}
            Rec::Schema {
                id,
                name,
                encoding,
                data,
            } => {
                w.add_schema_with_id(id, &name, &encoding, &data)
                    .map_err(m)?;
            }
            Rec::Channel(c) => {
                w.add_channel_with_id(
                    c.id,
                    c.schema_id,
                    &c.topic,
                    &c.message_encoding,
                    &c.metadata,
                )
                .map_err(m)?;
                topics.insert(c.id, c.topic);
            }
            Rec::Message { header, data } => {
                w.write_to_known_channel(&header, &data).map_err(m)?;
                let topic = topics.get(&header.channel_id).cloned().unwrap_or_default();
                if let Some(ch) = Chan::from_topic(&topic) {
                    report.messages.add(ch, 1);
                }
                *report.per_topic.entry(topic).or_default() += 1;
                report.last_log_time = Some(
                    report
                        .last_log_time
                        .map_or(header.log_time, |t| t.max(header.log_time)),
                );
            }
            Rec::Metadata(md) => {
                w.write_metadata(&md).map_err(m)?;
                report.metadata += 1;
            }
            Rec::Attachment { header, data } => {
                w.attach(&Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
                .map_err(m)?;
                report.attachments += 1;
            }
        }
        Ok(())
    })?;
    w.finish().map_err(m)?;
    let mut inner = w.into_inner();
    inner
        .flush()
        .map_err(|e| RecordError::io("writing", output, e))?;
    drop(inner);
    report.truncated = !(end.data_end && end.footer && buf.ends_with(mcap::MAGIC));
    report.problem = end.problem;
    report.output_bytes = std::fs::metadata(output)
        .map_err(|e| RecordError::io("reading", output, e))?
        .len();
    Ok(report)
}

/// The compression of the first chunk of `buf` (zstd when there is none),
/// kept for the output.
fn first_chunk_compression(buf: &[u8]) -> Compression {
    let Ok(reader) =
        mcap::read::LinearReader::new_with_options(buf, mcap::read::Options::IgnoreEndMagic.into())
    else {
        return Compression::Zstd;
    };
    for r in reader {
        match r {
            Ok(mcap::records::Record::Chunk { header, .. }) => {
                return match header.compression.as_str() {
                    "lz4" => Compression::Lz4,
                    "" => Compression::None,
                    _ => Compression::Zstd,
                };
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    Compression::Zstd
}
