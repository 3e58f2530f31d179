//! `vsc-record-probe DIR [SECONDS] [zstd|lz4|none]`: records a synthetic
//! run in real time (20 kHz ticks in batches of 100, states at 10 Hz,
//! deadlines at 2 Hz) into DIR for SECONDS (default 30), printing
//! `file PATH` first and then `sent N` once a second (N: ticks the recorder
//! accepted so far). The SIGKILL test kills it mid-run and recovers the file.

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use vsc_recorder::synthetic::{self, PERIOD_NS, T0_NS};
use vsc_recorder::{Compression, Item, Recorder, RecorderSettings};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(dir) = args.first() else {
        eprintln!("usage: vsc-record-probe DIR [SECONDS] [zstd|lz4|none]");
        return ExitCode::from(2);
    };
    let seconds: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(30.0);
    let compression = args
        .get(2)
        .and_then(|s| Compression::from_label(s))
        .unwrap_or_default();
    let settings = RecorderSettings {
        dir: dir.into(),
        prefix: "probe".into(),
        max_file_bytes: 0,
        max_file_s: 0.0,
        compression,
        flush_s: 1.0,
    };
    let rec = match Recorder::start(settings, synthetic::meta("probe")) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("vsc-record-probe: {e}");
            return ExitCode::from(1);
        }
    };
    let mut out = std::io::stdout().lock();
    let files = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.path())
                .collect::<Vec<_>>()
        })
        .unwrap_or_default();
    for f in files {
        let _ = writeln!(out, "file {}", f.display());
    }
    let _ = out.flush();
    for e in synthetic::events(false) {
        rec.send(Item::Event(e));
    }
    let start = Instant::now();
    let (mut next, mut sent, mut k_state, mut k_dl, mut next_print) = (0u64, 0u64, 0u64, 0u64, 1);
    while start.elapsed().as_secs_f64() < seconds {
        std::thread::sleep(Duration::from_millis(5));
        let due = start.elapsed().as_nanos() as u64 / PERIOD_NS;
        while next < due {
            let to = (next + 100).min(due);
            if rec.send(Item::Ticks(synthetic::ticks(next, to))) {
                sent += to - next;
            }
            next = to;
        }
        let t_ns = T0_NS + next * PERIOD_NS;
        while (k_state + 1) * 100_000_000 <= next * PERIOD_NS {
            k_state += 1;
            rec.send(Item::State(synthetic::state(k_state, t_ns)));
        }
        while (k_dl + 1) * 500_000_000 <= next * PERIOD_NS {
            k_dl += 1;
            rec.send(Item::Deadline(synthetic::deadline(k_dl, t_ns)));
        }
        if start.elapsed().as_secs() >= next_print {
            let _ = writeln!(out, "sent {sent}");
            let _ = out.flush();
            next_print += 1;
        }
    }
    match rec.finish() {
        Ok(s) => {
            let _ = writeln!(out, "finished {} samples", s.messages.samples);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("vsc-record-probe: {e}");
            ExitCode::from(1)
        }
    }
}
