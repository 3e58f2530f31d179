//! Rotation by size and by (record) time: several files, each finished and
//! readable with the metadata and the attachment, the messages split
//! without loss or duplication.

mod support;

use vsc_recorder::{Compression, RecorderSettings, read_run, synthetic};

fn check_split(files: &[std::path::PathBuf], n_ticks: u64) -> Vec<u64> {
    let mut next_seq = 0;
    let mut per_file = vec![];
    let (mut states, mut deadlines, mut events) = (0, 0, 0);
    for (i, f) in files.iter().enumerate() {
        let name = f.file_name().unwrap().to_str().unwrap();
        assert!(name.ends_with(&format!("-{i:03}.mcap")), "{name}");
        let counts = support::check_finished(f, "rig-7");
        let run = read_run(f).unwrap();
        assert!(run.complete);
        assert_eq!(run.metadata["vsc.file"]["index"], i.to_string());
        for r in &run.ticks {
            assert_eq!(r.seq, next_seq, "{name}: tick lost or repeated");
            assert_eq!(*r, synthetic::tick(r.seq));
            next_seq += 1;
        }
        assert_eq!(
            counts.get("/samples").copied().unwrap_or(0),
            run.ticks.len() as u64
        );
        per_file.push(run.ticks.len() as u64);
        states += run.states.len();
        deadlines += run.deadlines.len();
        events += run.events.len();
    }
    assert_eq!(next_seq, n_ticks);
    assert_eq!((states, deadlines, events), (20, 4, 5));
    per_file
}

#[test]
fn rotation_by_size() {
    let dir = support::tmp_dir("rot-size");
    let s = RecorderSettings {
        dir: dir.clone(),
        prefix: "rig-7".into(),
        max_file_bytes: 256 * 1024,
        max_file_s: 0.0,
        compression: Compression::Zstd,
        flush_s: 1.0,
    };
    let (summary, _) = support::record(s, 40_000);
    let n = summary.files.len();
    assert!(n >= 3, "{n} files");
    let per_file = check_split(&summary.files, 40_000);
    // Every file but the last reached the limit and not much more
    // (at most a chunk, 64 KiB uncompressed, plus the summary).
    for f in &summary.files[..n - 1] {
        let len = std::fs::metadata(f).unwrap().len();
        assert!((256 * 1024..256 * 1024 + 96 * 1024).contains(&len), "{len}");
    }
    eprintln!("size rotation: {n} files, ticks per file {per_file:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn rotation_by_time() {
    let dir = support::tmp_dir("rot-time");
    let s = RecorderSettings {
        dir: dir.clone(),
        prefix: "rig-7".into(),
        max_file_bytes: 0,
        max_file_s: 0.5,
        compression: Compression::Lz4,
        flush_s: 1.0,
    };
    let (summary, _) = support::record(s, 40_000);
    // 0.5 s of ticks per file; the state and deadline messages stamped at
    // 2.0 s (the end of the last batch) open a fifth file.
    assert_eq!(summary.files.len(), 5);
    let per_file = check_split(&summary.files, 40_000);
    assert_eq!(per_file, vec![10_000, 10_000, 10_000, 10_000, 0]);
    std::fs::remove_dir_all(&dir).unwrap();
}
