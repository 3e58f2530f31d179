#!/usr/bin/env python3
"""vsc.dbc seen by cantools, a DBC reader nobody here wrote.

Two checks, each run with the project's venv (``cargo xtask clients``):

``cantools_check.py dbc DBC EXPECT.json``
    Loads the DBC with ``cantools.database.load_file(..., strict=True)`` and
    compares every message with EXPECT.json, which ``proto/tests/dbc.rs``
    writes from the Rust layout table: frame id, length, sender, cycle time
    (``Message.cycle_time``, from ``GenMsgCycleTime``), send type
    (``GenMsgSendType``), the E2E attributes, every signal's bits and
    scaling; then decodes the frames the Rust codec made and compares them
    with the values that went in, and checks each frame's CRC with the
    reference CRC below.

``cantools_check.py candump DBC LOG [--topology full|split] [--bad-frame ID#HEX] [--min-frames N]``
    Decodes every frame of a ``candump -L`` log (a lockstep run over vcan in
    the microVM, ``tools/xtask/src/vm.rs``) with cantools, checks every
    frame's CRC with the reference CRC and every message's alive counter
    (each frame exactly one step after the previous one of its id, 14 -> 0),
    that Duty / Reference echo the counter of the last Samples /
    StageReport, that each signal lies in its DBC range, and that exactly
    the injected ``--bad-frame`` (if any) fails its CRC.

The CRC is written here from its specification (CRC-8 SAE J1850: width 8,
polynomial 0x1D, init 0xFF, no reflection, xor-out 0xFF; AUTOSAR E2E profile
1, data-ID mode both: the CRC runs over the data ID's low byte, its high
byte, then bytes 1..7 of the frame, and is sent in byte 0); the data IDs,
the CRC and counter signals come from the DBC's E2E attributes. Nothing of
the Rust code is called.

Exit status 0 when every check passes; the last line says what was checked.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter as Tally

import cantools

COUNTER_MODULO = 15  # alive counter 0..14; 15 is invalid


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850, bit by bit (poly 0x1D, init 0xFF, xor-out 0xFF)."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def e2e_crc(data_id: int, frame: bytes) -> int:
    """Profile 1, data-ID mode both: over id low, id high, bytes 1..7."""
    return crc8_sae_j1850(bytes([data_id & 0xFF, data_id >> 8]) + frame[1:])


def self_test() -> None:
    # The catalogue's check value and AUTOSAR SWS CRC Library vectors.
    vectors = [
        (b"123456789", 0x4B),
        (bytes([0x00, 0x00, 0x00, 0x00]), 0x59),
        (bytes([0xF2, 0x01, 0x83]), 0x37),
        (bytes([0x0F, 0xAA, 0x00, 0x55]), 0x79),
        (bytes([0x00, 0xFF, 0x55, 0x11]), 0xB8),
        (bytes([0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF]), 0xCB),
        (bytes([0x92, 0x6B, 0x55]), 0x8C),
        (bytes([0xFF, 0xFF, 0xFF, 0xFF]), 0x74),
    ]
    for data, want in vectors:
        got = crc8_sae_j1850(data)
        if got != want:
            fail(f"reference CRC-8 of {data.hex()} is {got:#04x}, the spec says {want:#04x}")


def fail(msg: str) -> None:
    print(f"FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def load(path: str) -> cantools.database.can.Database:
    # strict=True: overlapping signals, signals outside the frame and the
    # like are errors, not warnings.
    db = cantools.database.load_file(path, database_format="dbc", strict=True)
    if not isinstance(db, cantools.database.can.Database):
        fail(f"{path} is not a CAN database")
    return db


def attr(msg, name: str):
    a = msg.dbc.attributes.get(name)
    if a is None:
        fail(f"{msg.name} has no {name} attribute")
    return a.value


def attr_enum(db, msg, name: str) -> str:
    definition = db.dbc.attribute_definitions[name]
    return definition.choices[int(attr(msg, name))]


class E2e:
    """One message's E2E description, read from its DBC attributes."""

    def __init__(self, db, msg):
        if attr_enum(db, msg, "E2E_Profile") != "Profile1":
            fail(f"{msg.name}: E2E_Profile is not Profile1")
        if attr_enum(db, msg, "E2E_DataIDMode") != "Both":
            fail(f"{msg.name}: E2E_DataIDMode is not Both")
        self.data_id = int(attr(msg, "E2E_DataID"))
        crc = msg.get_signal_by_name(attr(msg, "E2E_CRCSignal"))
        counter = msg.get_signal_by_name(attr(msg, "E2E_CounterSignal"))
        # The header this checker (and profile 1) assumes: CRC in byte 0,
        # counter in the low nibble of byte 1, Intel order.
        if (crc.start, crc.length, crc.byte_order) != (0, 8, "little_endian"):
            fail(f"{msg.name}: CRC signal {crc.name} is not byte 0")
        if (counter.start, counter.length, counter.byte_order) != (8, 4, "little_endian"):
            fail(f"{msg.name}: counter signal {counter.name} is not bits 8..11")
        self.crc_signal = crc.name
        self.counter_signal = counter.name

    def crc_ok(self, data: bytes) -> bool:
        return data[0] == e2e_crc(self.data_id, data)


def check_dbc(dbc_path: str, expect_path: str) -> None:
    db = load(dbc_path)
    with open(expect_path, encoding="utf-8") as f:
        expect = json.load(f)
    if len(db.messages) != len(expect["messages"]):
        fail(f"cantools reads {len(db.messages)} messages, the layout has {len(expect['messages'])}")
    for want in expect["messages"]:
        msg = db.get_message_by_frame_id(want["id"])
        name = want["name"]
        if msg.name != name:
            fail(f"id {want['id']:#x} is {msg.name} in cantools, {name} in the layout")
        if msg.length != want["len"] or msg.senders != [want["sender"]]:
            fail(f"{name}: length {msg.length} senders {msg.senders}")
        # cycle_time is GenMsgCycleTime [ms], None when 0 (sent on event).
        want_cycle = want["gen_msg_cycle_time_ms"] or None
        if msg.cycle_time != want_cycle:
            fail(f"{name}: cantools cycle_time {msg.cycle_time!r}, expected {want_cycle!r}")
        if msg.send_type != want["send_type"]:
            fail(f"{name}: cantools send_type {msg.send_type!r}, expected {want['send_type']!r}")
        if int(attr(msg, "VSC_CycleTimeUs")) != want["cycle_us"]:
            fail(f"{name}: VSC_CycleTimeUs {attr(msg, 'VSC_CycleTimeUs')}")
        e2e = E2e(db, msg)
        if e2e.data_id != want["data_id"]:
            fail(f"{name}: E2E_DataID {e2e.data_id:#06x}, layout {want['data_id']:#06x}")
        names = [s.name for s in msg.signals]
        if sorted(names) != sorted(s["name"] for s in want["signals"]):
            fail(f"{name}: signals {names}")
        for ws in want["signals"]:
            s = msg.get_signal_by_name(ws["name"])
            got = (s.start, s.length, s.is_signed, float(s.scale), float(s.offset),
                   float(s.minimum), float(s.maximum), s.unit or "")
            exp = (ws["start"], ws["len"], ws["signed"], ws["factor"], ws["offset"],
                   ws["min"], ws["max"], ws["unit"])
            if got != exp:
                fail(f"{name}.{s.name}: cantools {got}, layout {exp}")
    frames = 0
    for f in expect["frames"]:
        data = bytes.fromhex(f["data"])
        msg = db.get_message_by_frame_id(f["id"])
        e2e = E2e(db, msg)
        if not e2e.crc_ok(data):
            fail(f"{msg.name} frame {f['data']}: CRC {data[0]:#04x}, reference {e2e_crc(e2e.data_id, data):#04x}")
        decoded = db.decode_message(f["id"], data, decode_choices=False)
        for sig, value in f["values"].items():
            s = msg.get_signal_by_name(sig)
            if abs(decoded[sig] - value) > s.scale / 2 + 1e-9:
                fail(f"{msg.name}.{sig}: cantools decodes {decoded[sig]}, the codec was given {value}")
        if set(decoded) != set(f["values"]):
            fail(f"{msg.name}: decoded {sorted(decoded)}, expected {sorted(f['values'])}")
        frames += 1
    print(f"cantools {cantools.__version__} (strict): {len(db.messages)} messages match the layout "
          f"(cycle_time, send_type, E2E attributes, signals); {frames} codec frames decode, CRCs check")


def parse_candump(path: str):
    """(line number, id, data) of a `candump -L` log, in timestamp order.

    Two processes send on vcan from two CPUs, so candump may print a frame
    a few microseconds before one that the kernel timestamped earlier (seen:
    a Duty printed before the Samples it answers). The receive timestamps
    are taken on the send path, before any socket sees the frame, so their
    order is the causal one; a stable sort keeps equal stamps in log order.
    On a controller pair (SJA1000) the capturing interface's own frames are
    stamped when their transmission completes, which can be after the
    other side's answer to them has been received: see `REORDER_S`.
    """
    frames = []
    with open(path, encoding="ascii") as f:
        for n, line in enumerate(f, 1):
            parts = line.split()
            if not parts:
                continue
            if len(parts) != 3 or not (parts[0].startswith("(") and parts[0].endswith(")")):
                fail(f"{path}:{n}: not a candump -L line: {line!r}")
            ident, _, hexdata = parts[2].partition("#")
            if "#" in hexdata or not ident:
                fail(f"{path}:{n}: not a classic CAN frame: {parts[2]!r}")
            frames.append((float(parts[0][1:-1]), n, int(ident, 16), bytes.fromhex(hexdata)))
    frames.sort(key=lambda f: f[0])
    return frames


#: Longest inversion of cause and effect a capture may show [s]: an answer
#: stamped after the next request it made possible, that request being the
#: capturing controller's own frame, stamped at its transmit-complete
#: interrupt (seen on the emulated SJA1000 pair of a loaded host: a
#: Reference stamped 5 us after the StageReport the stage sent once it had
#: the Reference; the stage itself counted no stale Reference). Such an
#: answer is accepted for the request before, counted and printed.
REORDER_S = 100e-6


def check_candump(args) -> None:
    db = load(args.dbc)
    e2e = {m.frame_id: E2e(db, m) for m in db.messages}
    bad_want = None
    if args.bad_frame:
        i, _, d = args.bad_frame.partition("#")
        bad_want = (int(i, 16), bytes.fromhex(d))
    last_counter: dict[int, int] = {}
    counts: Tally[str] = Tally()
    bad_seen = []
    samples = db.get_message_by_name("Samples").frame_id
    duty = db.get_message_by_name("Duty").frame_id
    report = db.get_message_by_name("StageReport").frame_id
    reference = db.get_message_by_name("Reference").frame_id
    # answer -> (the frame it answers, the echoed counter, its enable signal)
    echoes = {duty: (samples, "sample_counter", "pwm_enable"),
              reference: (report, "report_counter", "enable")}
    unanswered = {samples: False, report: False}
    # The request before the newest: its counter, whether it was still
    # unanswered when the newest came, and the newest one's time.
    before: dict[int, tuple[int, bool, float]] = {}
    reordered: Tally[str] = Tally()
    answers: Tally[str] = Tally()
    holds: Tally[str] = Tally()
    for t, n, ident, data in parse_candump(args.log):
        where = f"{args.log}:{n}"
        if ident not in e2e:
            fail(f"{where}: id {ident:#x} is not in the DBC")
        msg = db.get_message_by_frame_id(ident)
        if len(data) != msg.length:
            fail(f"{where}: {msg.name} with {len(data)} bytes")
        p = e2e[ident]
        if not p.crc_ok(data):
            bad_seen.append((n, ident, data))
            continue  # an E2E receiver discards it: its counter does not count
        values = db.decode_message(ident, data, decode_choices=False)
        for s in msg.signals:
            v = values[s.name]
            if not (s.minimum - s.scale / 2 <= v <= s.maximum + s.scale / 2):
                fail(f"{where}: {msg.name}.{s.name} = {v} outside [{s.minimum}, {s.maximum}]")
        c = int(values[p.counter_signal])
        if c >= COUNTER_MODULO:
            fail(f"{where}: {msg.name} counter {c} (15 is invalid)")
        prev = last_counter.get(ident)
        if prev is not None and (c - prev) % COUNTER_MODULO != 1:
            fail(f"{where}: {msg.name} counter {prev} -> {c}: "
                 f"{(c - prev) % COUNTER_MODULO - 1} frames lost or repeated")
        if ident in unanswered:
            if prev is not None:
                before[ident] = (prev, unanswered[ident], t)
            unanswered[ident] = True
        last_counter[ident] = c
        if ident in echoes:
            src, field, enable = echoes[ident]
            if src not in last_counter:
                fail(f"{where}: {msg.name} before any {db.get_message_by_frame_id(src).name}")
            echoed = int(values[field])
            if echoed != last_counter[src]:
                prev_c, prev_open, newest_t = before.get(src, (None, False, 0.0))
                if echoed == prev_c and prev_open and t - newest_t <= REORDER_S:
                    # Stamped after the request it made possible.
                    before[src] = (prev_c, False, newest_t)
                    reordered[msg.name] += 1
                    answers[msg.name] += 1
                    counts[msg.name] += 1
                    continue
                fail(f"{where}: {msg.name}.{field} = {echoed}, "
                     f"the last {db.get_message_by_frame_id(src).name} had counter {last_counter[src]}")
            if unanswered[src]:
                unanswered[src] = False
                answers[msg.name] += 1
            elif values[enable]:
                # A second answer to one frame is only the safe-state hold
                # (PWM-off frames at the period while no sample comes).
                fail(f"{where}: {msg.name} repeats an answer with {enable} = 1")
            else:
                holds[msg.name] += 1
        counts[msg.name] += 1
    if bad_want is None:
        if bad_seen:
            fail(f"{len(bad_seen)} frames fail their CRC, first at line {bad_seen[0][0]}")
    elif [(i, d) for _, i, d in bad_seen] != [bad_want]:
        fail(f"expected exactly the injected {args.bad_frame} to fail its CRC, got {bad_seen[:5]}")
    fast = ("Samples", "Duty") if args.topology == "full" else ("StageReport", "Reference")
    other = ("StageReport", "Reference") if args.topology == "full" else ("Samples", "Duty")
    for name in fast:
        if counts[name] < args.min_frames:
            fail(f"{counts[name]} {name} frames, expected at least {args.min_frames}")
    if not 0 <= counts[fast[0]] - answers[fast[1]] <= 1:
        fail(f"{counts[fast[0]]} {fast[0]} but {answers[fast[1]]} {fast[1]} answering them: "
             f"one answers each")
    for name in other:
        if counts[name]:
            fail(f"{counts[name]} {name} frames in a {args.topology}-topology run")
    for name in ("StageStatus", "DaemonStatus"):
        if not counts[name]:
            fail(f"no {name} frame")
    total = sum(counts.values())
    summary = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    print(f"cantools {cantools.__version__} (strict), {args.topology} topology: {total} frames decode, "
          f"every CRC and alive counter checks ({summary}; {answers[fast[1]]} {fast[1]} answer "
          f"one {fast[0]} each, {holds[fast[1]]} more are the PWM-off hold, "
          f"{reordered[fast[1]]} stamped after the next {fast[0]}); "
          f"{len(bad_seen)} injected frame rejected for its CRC")


def main() -> None:
    self_test()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("dbc")
    a.add_argument("dbc")
    a.add_argument("expect")
    b = sub.add_parser("candump")
    b.add_argument("dbc")
    b.add_argument("log")
    b.add_argument("--topology", choices=["full", "split"], default="full")
    b.add_argument("--bad-frame")
    b.add_argument("--min-frames", type=int, default=1000)
    args = ap.parse_args()
    if args.cmd == "dbc":
        check_dbc(args.dbc, args.expect)
    else:
        check_candump(args)


if __name__ == "__main__":
    main()
