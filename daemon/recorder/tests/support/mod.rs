//! Shared helpers of the recorder tests: a fresh temporary folder, a
//! synthetic recording, and a check that a file is a finished MCAP with
//! the run's metadata and attachment.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use vsc_recorder::synthetic::{self, PERIOD_NS, T0_NS};
use vsc_recorder::{Item, RecordSummary, Recorder, RecorderSettings};

/// A new empty folder under the target dir's tmp (removed first if left over).
pub fn tmp_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("vsc-recorder-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Messages a synthetic run of `n_ticks` records.
pub struct Sent {
    pub ticks: u64,
    pub states: u64,
    pub deadlines: u64,
    pub events: u64,
}

/// Records `n_ticks` synthetic ticks (batches of 100) with states at 10 Hz,
/// deadlines at 2 Hz and the events of the sequence (with a fault), never
/// dropping (send_blocking).
pub fn record(s: RecorderSettings, n_ticks: u64) -> (RecordSummary, Sent) {
    let rec = Recorder::start(s, synthetic::meta("rig-7")).unwrap();
    let evs = synthetic::events(true);
    let mut sent = Sent {
        ticks: 0,
        states: 0,
        deadlines: 0,
        events: 0,
    };
    let mut ev_i = 0;
    let mut i = 0;
    while i < n_ticks {
        let to = (i + 100).min(n_ticks);
        assert!(rec.send_blocking(Item::Ticks(synthetic::ticks(i, to))));
        sent.ticks += to - i;
        i = to;
        let span = i * PERIOD_NS;
        let t_ns = T0_NS + span;
        while ev_i < evs.len() && evs[ev_i].t_ns <= t_ns {
            assert!(rec.send_blocking(Item::Event(evs[ev_i].clone())));
            ev_i += 1;
            sent.events += 1;
        }
        if span.is_multiple_of(100_000_000) {
            sent.states += 1;
            assert!(rec.send_blocking(Item::State(synthetic::state(sent.states, t_ns))));
        }
        if span.is_multiple_of(500_000_000) {
            sent.deadlines += 1;
            assert!(rec.send_blocking(Item::Deadline(synthetic::deadline(sent.deadlines, t_ns))));
        }
    }
    let summary = rec.finish().unwrap();
    (summary, sent)
}

/// The file is a finished MCAP (summary, statistics, footer) with the
/// metadata records and the config attachment of `synthetic::meta`;
/// returns its statistics' per-topic message counts.
pub fn check_finished(path: &Path, rig: &str) -> std::collections::BTreeMap<String, u64> {
    let buf = std::fs::read(path).unwrap();
    assert!(
        buf.ends_with(mcap::MAGIC),
        "{} has no end magic",
        path.display()
    );
    let summary = mcap::Summary::read(&buf)
        .unwrap()
        .unwrap_or_else(|| panic!("{} has no summary", path.display()));
    let stats = summary.stats.as_ref().expect("statistics");
    let names: Vec<String> = summary
        .metadata_indexes
        .iter()
        .map(|m| m.name.clone())
        .collect();
    for n in ["vsc.run", "vsc.gains", "vsc.file"] {
        assert!(
            names.iter().any(|x| x == n),
            "{}: no {n} in {names:?}",
            path.display()
        );
    }
    let run = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == "vsc.run")
        .unwrap();
    let run = mcap::read::metadata(&buf, run).unwrap();
    assert_eq!(run.metadata["rig_id"], rig);
    assert_eq!(run.metadata["config_name"], "example2");
    assert_eq!(run.metadata["control.f_sample_hz"], "20000");
    let gains = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == "vsc.gains")
        .unwrap();
    assert_eq!(
        mcap::read::metadata(&buf, gains).unwrap().metadata["kp"],
        "0.0541"
    );
    assert_eq!(summary.attachment_indexes.len(), 1);
    let a = mcap::read::attachment(&buf, &summary.attachment_indexes[0]).unwrap();
    assert_eq!(a.name, "config.toml");
    assert_eq!(a.media_type, "application/toml");
    assert_eq!(&a.data[..], synthetic::meta(rig).config_text.as_bytes());
    let mut per_topic = std::collections::BTreeMap::new();
    for (id, n) in &stats.channel_message_counts {
        per_topic.insert(summary.channels[id].topic.clone(), *n);
    }
    per_topic
}
