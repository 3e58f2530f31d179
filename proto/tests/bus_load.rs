//! Bus-load budget against the capacity figures of classic CAN, CAN FD and vcan.

use vsc_proto::busload::{
    Bitrate, BusLoadError, DEFAULT_MAX_BUS_LOAD, MsgRate, Stuffing, bus_load, check_loop_rate,
    classic_frame_bits, fd_frame_bits, frame_time_s, loop_traffic, max_frame_rate, max_loop_rate,
};

const CLASSIC_1M: Bitrate = Bitrate::Classic { bps: 1_000_000 };
const FD_1_5: Bitrate = Bitrate::Fd {
    nominal_bps: 1_000_000,
    data_bps: 5_000_000,
};

#[test]
fn classic_frame_lengths() {
    // 8n + 44 + floor((34 + 8n - 1) / 4) + 3 (Davis et al. 2007, with intermission).
    assert_eq!(classic_frame_bits(8, Stuffing::WorstCase), 135);
    assert_eq!(classic_frame_bits(0, Stuffing::WorstCase), 55);
    assert_eq!(classic_frame_bits(8, Stuffing::None), 111);
    assert_eq!(
        classic_frame_bits(200, Stuffing::WorstCase),
        135,
        "clamped to 8 bytes"
    );
}

#[test]
fn classic_1m_carries_7_4k_to_9k_eight_byte_frames() {
    let worst = max_frame_rate(CLASSIC_1M, 8, Stuffing::WorstCase);
    let best = max_frame_rate(CLASSIC_1M, 8, Stuffing::None);
    assert!((worst - 1e6 / 135.0).abs() < 1e-6, "{worst}");
    assert!((7_350.0..7_450.0).contains(&worst), "{worst}");
    assert!((8_950.0..9_050.0).contains(&best), "{best}");
}

#[test]
fn fd_1_5_carries_18k_to_21k_eight_byte_frames() {
    let w = fd_frame_bits(8, Stuffing::WorstCase);
    assert_eq!((w.nominal, w.data), (34, 113));
    let n = fd_frame_bits(8, Stuffing::None);
    assert_eq!((n.nominal, n.data), (30, 96));
    let worst = max_frame_rate(FD_1_5, 8, Stuffing::WorstCase);
    let best = max_frame_rate(FD_1_5, 8, Stuffing::None);
    assert!((worst - 1.0 / (34e-6 + 113.0 / 5e6)).abs() < 1e-6);
    assert!((17_500.0..18_500.0).contains(&worst), "{worst}");
    assert!((20_000.0..21_000.0).contains(&best), "{best}");
    // Longer FD payloads switch to CRC-21 with 7 fixed stuff bits.
    let long = fd_frame_bits(64, Stuffing::None);
    assert_eq!(long.data, 5 + 512 + 4 + 21 + 7);
    assert_eq!(
        fd_frame_bits(9, Stuffing::None),
        fd_frame_bits(12, Stuffing::None)
    );
    // FD at equal rates is no faster than classic for 8 bytes (longer header).
    let fd_slow = Bitrate::Fd {
        nominal_bps: 1_000_000,
        data_bps: 1_000_000,
    };
    assert!(
        frame_time_s(fd_slow, 8, Stuffing::WorstCase)
            > frame_time_s(CLASSIC_1M, 8, Stuffing::WorstCase)
    );
}

#[test]
fn twenty_khz_loop_does_not_fit_classic_1m_and_the_error_names_2_9_khz() {
    let err = check_loop_rate(CLASSIC_1M, 20_000.0, DEFAULT_MAX_BUS_LOAD);
    let Err(BusLoadError::TooHigh {
        load,
        max,
        rate_hz,
        max_rate_hz,
    }) = err
    else {
        panic!("20 kHz must not fit 1 Mbit/s classic: {err:?}");
    };
    // 2 x 20k x 135 bits + 2 x 100 x 135 bits per second on 1 Mbit/s.
    let want_load = (2.0 * 20_000.0 + 200.0) * 135e-6;
    assert!((load - want_load).abs() < 1e-9, "{load}");
    assert_eq!((max, rate_hz), (0.8, 20_000.0));
    // (0.8 - 200 x 135 us) / (2 x 135 us) = 2862.96 Hz.
    let want_rate = (0.8 - 200.0 * 135e-6) / (2.0 * 135e-6);
    assert!((max_rate_hz - want_rate).abs() < 1e-6, "{max_rate_hz}");
    assert!((2_800.0..3_000.0).contains(&max_rate_hz));
    let msg = err.map(|_| ()).expect_err("checked above").to_string();
    assert!(msg.contains("2863 Hz"), "{msg}");
    assert!(msg.contains("20000 Hz"), "{msg}");

    // The rate it names does fit, and a little more does not.
    assert!(check_loop_rate(CLASSIC_1M, max_rate_hz, 0.8).is_ok());
    assert!(check_loop_rate(CLASSIC_1M, max_rate_hz * 1.001, 0.8).is_err());
    // The paper's 4 kHz DC-bus loop rate would not fit either; 2.5 kHz does.
    assert!(check_loop_rate(CLASSIC_1M, 4_000.0, 0.8).is_err());
    assert!(check_loop_rate(CLASSIC_1M, 2_500.0, 0.8).is_ok());
}

#[test]
fn fd_1_5_tops_out_near_7k_samples_per_second() {
    let r = max_loop_rate(FD_1_5, 0.8).expect("valid ceiling");
    let t = 34e-6 + 113.0 / 5e6;
    assert!((r - (0.8 - 200.0 * t) / (2.0 * t)).abs() < 1e-6, "{r}");
    assert!(check_loop_rate(FD_1_5, 20_000.0, 0.8).is_err());
    // A fast FD data phase still cannot carry 20 kHz request/response at 1 Mbit/s
    // arbitration: the nominal-rate part alone is 2 x 20k x 34 bits = 1.36 Mbit/s.
    let fast = Bitrate::Fd {
        nominal_bps: 1_000_000,
        data_bps: 8_000_000,
    };
    assert!(max_loop_rate(fast, 1.0).expect("valid") < 20_000.0);
}

#[test]
fn vcan_fits_anything() {
    let load = check_loop_rate(Bitrate::Virtual, 1e9, 0.8).expect("vcan is unlimited");
    assert_eq!(load.load, 0.0);
    assert_eq!(load.frames_per_s, 2e9 + 200.0);
    assert_eq!(max_loop_rate(Bitrate::Virtual, 0.8), Ok(f64::INFINITY));
}

#[test]
fn bus_load_adds_up_and_heartbeats_come_from_the_table() {
    let traffic = loop_traffic(1_000.0);
    assert_eq!(traffic.map(|m| m.rate_hz), [1_000.0, 1_000.0, 100.0, 100.0]);
    let l = bus_load(CLASSIC_1M, &traffic);
    assert!((l.load - 2_200.0 * 135e-6).abs() < 1e-12);
    let mixed = [
        MsgRate {
            len: 0,
            rate_hz: 1000.0,
        },
        MsgRate {
            len: 8,
            rate_hz: 1000.0,
        },
    ];
    assert!((bus_load(CLASSIC_1M, &mixed).load - (55.0 + 135.0) * 1e-3).abs() < 1e-12);
}

#[test]
fn invalid_ceiling_is_an_error() {
    for max in [0.0, -0.5, 1.5, f64::NAN] {
        assert!(matches!(
            max_loop_rate(CLASSIC_1M, max),
            Err(BusLoadError::InvalidMaxLoad { .. })
        ));
        assert!(matches!(
            check_loop_rate(CLASSIC_1M, 1.0, max),
            Err(BusLoadError::InvalidMaxLoad { .. })
        ));
    }
    // Heartbeats alone over the ceiling: no sampling rate fits.
    let slow = Bitrate::Classic { bps: 10_000 };
    assert_eq!(max_loop_rate(slow, 0.5), Ok(0.0));
}
