//! Encode + decode of one frame, CRC included: the per-frame cost on the
//! daemon's real-time path (target <= 50 ns per frame).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use vsc_proto::{CanBase, Counter, Duty, Message, Samples, decode, encode};

fn bench_codec(c: &mut Criterion) {
    let base = CanBase::DEFAULT;
    let samples = Samples {
        v_s: 311.1,
        i_s: -8.72,
        v_o: 400.3,
        pwm_active: true,
        stage_fault: false,
    };
    let duty = Duty {
        modulation: 0.7771,
        pwm_enable: true,
        sample_counter: Counter::new(9).unwrap_or_default(),
    };

    c.bench_function("samples encode+decode", |b| {
        let mut counter = Counter::ZERO;
        b.iter(|| {
            counter = counter.next();
            let f = encode(black_box(&samples), counter, base).frame;
            match decode(black_box(&f), base) {
                Ok(Message::Samples(s)) => s.v_o,
                _ => f64::NAN,
            }
        })
    });
    c.bench_function("duty encode+decode", |b| {
        let mut counter = Counter::ZERO;
        b.iter(|| {
            counter = counter.next();
            let f = encode(black_box(&duty), counter, base).frame;
            match decode(black_box(&f), base) {
                Ok(Message::Duty(d)) => d.modulation,
                _ => f64::NAN,
            }
        })
    });
    c.bench_function("samples encode", |b| {
        b.iter(|| encode(black_box(&samples), Counter::ZERO, base).frame)
    });
    let f = encode(&samples, Counter::ZERO, base).frame;
    c.bench_function("samples decode", |b| b.iter(|| decode(black_box(&f), base)));
}

criterion_group!(benches, bench_codec);
criterion_main!(benches);
