"""A zenoh subscriber nobody in vsc-hil wrote, for `tests/zenoh/python_late_joiner.rs`:
eclipse-zenoh from PyPI and the reference batch decoder `proto/python/vsc_batch.py`
(no Rust of the project).

It listens on one loopback endpoint as a zenoh peer (multicast scouting off),
subscribes to a rig's sample batches, events and liveliness token, prints
`READY` once declared, and then waits for the daemon (which connects to it).
Once it has seen --history-after batches and a state message it asks, like a late joiner, for the
run's past: `get` on the events key (consolidation NONE: every event so far)
and on the state key (the last state message). When the rig's liveliness
token has gone and no batch came for --quiet-s, it prints one JSON report on
stdout and exits 0 (exit 2 when the daemon never came within --timeout-s).
"""

import argparse
import json
import os
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "..", "..", "proto", "python"))

import vsc_batch  # noqa: E402
import zenoh  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--listen", required=True, help="zenoh endpoint, tcp/127.0.0.1:PORT")
    ap.add_argument("--rig", required=True)
    ap.add_argument("--history-after", type=int, default=20)
    ap.add_argument("--quiet-s", type=float, default=1.0)
    ap.add_argument("--timeout-s", type=float, default=60.0)
    a = ap.parse_args()
    if not a.listen.startswith("tcp/127.0.0.1:"):
        print(f"refusing a non-loopback endpoint {a.listen}", file=sys.stderr)
        return 3

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([a.listen]))
    conf.insert_json5("connect/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)

    lock = threading.Lock()
    payloads = []  # (bytes, has_timestamp, encoding)
    events = []  # live events, JSON
    alive = []  # (t, "put" | "delete")
    states = [0]
    last_batch_t = [0.0]

    def on_sample(s):
        b = s.payload.to_bytes()
        with lock:
            payloads.append((b, s.timestamp is not None, str(s.encoding)))
            last_batch_t[0] = time.monotonic()

    def on_event(s):
        with lock:
            events.append(
                {"msg": json.loads(s.payload.to_bytes()), "timestamp": s.timestamp is not None}
            )

    def on_state(s):
        with lock:
            states[0] += 1

    def on_alive(s):
        with lock:
            alive.append((time.monotonic(), "put" if s.kind == zenoh.SampleKind.PUT else "delete"))

    prefix = f"vsc/{a.rig}"
    subs = [
        session.declare_subscriber(f"{prefix}/telemetry/samples", on_sample),
        session.declare_subscriber(f"{prefix}/events", on_event),
        session.declare_subscriber(f"{prefix}/telemetry/state", on_state),
        session.liveliness().declare_subscriber(f"{prefix}/alive", on_alive, history=True),
    ]
    print("READY", flush=True)

    t0 = time.monotonic()
    history = None
    while True:
        time.sleep(0.02)
        now = time.monotonic()
        with lock:
            n = len(payloads)
            n_states = states[0]
            gone = any(k == "delete" for _, k in alive)
            quiet = now - last_batch_t[0]
        if history is None and n >= a.history_after and n_states >= 1:
            past = []
            for r in session.get(
                f"{prefix}/events", consolidation=zenoh.ConsolidationMode.NONE, timeout=5.0
            ):
                if r.ok is not None:
                    past.append(json.loads(r.ok.payload.to_bytes()))
                else:
                    past.append({"error": r.err.payload.to_string()})
            state = [
                json.loads(r.ok.payload.to_bytes())
                for r in session.get(f"{prefix}/telemetry/state", timeout=5.0)
                if r.ok is not None
            ]
            run = [
                json.loads(r.ok.payload.to_bytes())
                for r in session.get(f"{prefix}/run", timeout=5.0)
                if r.ok is not None
            ]
            history = {"events": past, "state": state, "run": run, "after_batches": n}
        if gone and quiet >= a.quiet_s:
            break
        if n == 0 and now - t0 > a.timeout_s:
            print(json.dumps({"error": "no batch within the timeout"}))
            return 2
        if now - t0 > a.timeout_s * 4:
            break

    check = vsc_batch.SeqCheck()
    errors = []
    with lock:
        got = list(payloads)
        evs = list(events)
        lv = [k for _, k in alive]
    for b, _, _ in got:
        try:
            check.feed(vsc_batch.decode(b))
        except vsc_batch.BatchError as e:
            errors.append(str(e))
    report = {
        "batches": check.batches,
        "records": check.records,
        "first_batch_seq": check.first_batch_seq,
        "last_batch_seq": check._last_batch,
        "lost_batches": check.lost_batches,
        "skipped_ticks": check.skipped_ticks,
        "out_of_order": check.out_of_order,
        "first_seq": check.first_seq,
        "last_seq": check.last_seq,
        "decode_errors": errors,
        "timestamped": sum(1 for _, t, _ in got if t),
        "encodings": sorted({e for _, _, e in got}),
        "events": evs,
        "alive": lv,
        "history": history,
    }
    print(json.dumps(report), flush=True)
    for s in subs:
        s.undeclare()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
