#!/bin/sh
# One two-process rig run on CAN (vcan0, or the real CAN pair), then its
# checker in ../rig_checks.rs. `cargo xtask vcan` (tools/xtask/src/vm/rigs.rs,
# `rig_specs`) writes the run's configuration and exports what to run:
#
#   RIG_NAME         the run's name and directory under $VSC_RUN_DIR
#   RIG_ON_PAIR      1: vscd on the first controller of $VSC_CAN_PAIR and
#                    vsc-emu on the second; else both on $VSC_VCAN_IF
#   RIG_CLOCK        lockstep (vscd --timing sample --stage-sequence,
#                    vsc-emu --clock lockstep --sequence, $RIG_LOCKSTEP_END_S)
#                    or realtime (--timing timer, --clock realtime, 3 s, no
#                    load steps)
#   RIG_EMU_ARGS     extra vsc-emu arguments (word-split)
#   RIG_CANDUMP      1: candump -L records the daemon's interface into run.log
#   RIG_BAD_FRAME    a frame cansend injects once the run is under way
#                    (with RIG_CANDUMP), or empty
#   RIG_CHECKER      the ignored checker of rig_checks that judges the run
#   RIG_TWIN         a run whose record this one must equal, or empty
#   RIG_EXAMPLE      the design example (lockstep vcan runs), or empty
#   RIG_BASE         the CAN id base
#   VSC_VSCD_BIN, VSC_EMU_BIN, VSC_RIG_CHECKS_BIN   the binaries
#
# Files in $VSC_RUN_DIR/$RIG_NAME/: config.toml (written before), vscd.out,
# vscd.err, emu.out, record.csv, summary.json, run.log (candump), check.out,
# link-*.txt. Only processes this script started are stopped, by PID.
set -u
d="$VSC_RUN_DIR/$RIG_NAME"
cfg="$d/config.toml"
[ -s "$cfg" ] || { echo "FAIL: no $cfg"; exit 1; }
vpid= epid= dpid=

# fail MESSAGE: stops the processes started here and exits 1.
fail() {
	echo "FAIL: $*"
	for p in $epid $vpid $dpid; do kill -TERM "$p" 2>/dev/null; done
	for f in "$d"/*.out "$d"/*.err; do [ -f "$f" ] && { echo "--- $f"; tail -n 40 "$f"; }; done
	exit 1
}

if [ "${RIG_ON_PAIR:-0}" = 1 ]; then
	ifa=${VSC_CAN_PAIR%,*} ifb=${VSC_CAN_PAIR#*,}
	[ -n "$ifa" ] && [ -n "$ifb" ] && [ "$ifa" != "$ifb" ] || fail "VSC_CAN_PAIR=$VSC_CAN_PAIR is not a pair"
else
	ifa=$VSC_VCAN_IF ifb=$VSC_VCAN_IF
fi
ip -details -statistics link show dev "$ifa" >"$d/link-before.txt" || fail "no $ifa"
ip -details -statistics link show dev "$ifb" >>"$d/link-before.txt" || fail "no $ifb"

# candump is a third process on 2 vCPUs: a large receive buffer (-r,
# SO_RCVBUFFORCE as root) rides out its scheduling gaps, -d reports any drop
# in the log (rejected below and by the checkers), and the log goes to the
# guest's tmpfs rather than the 9p run directory until the end.
if [ "${RIG_CANDUMP:-0}" = 1 ]; then
	log="/tmp/vsc-candump-$$.log"
	candump -d -r 16777216 -L "$ifa" >"$log" 2>"$d/candump.err" &
	dpid=$!
fi

case $RIG_CLOCK in
lockstep) timing=sample seq=--stage-sequence ;;
realtime) timing=timer seq= ;;
*) fail "RIG_CLOCK=$RIG_CLOCK" ;;
esac
# vscd first; its first line on stderr says its RT set-up is done (its
# socket is bound then), so it sees the stage's first sample.
"$VSC_VSCD_BIN" --interface "$ifa" "$cfg" --timing $timing $seq \
	--record "$d/record.csv" --json "$d/summary.json" -q --no-telemetry >"$d/vscd.out" 2>"$d/vscd.err" &
vpid=$!
n=0
while [ ! -s "$d/vscd.err" ]; do
	kill -0 $vpid 2>/dev/null || fail "vscd exited at start"
	n=$((n + 1)); [ $n -gt 600 ] && fail "vscd did not start within 60 s"
	sleep 0.1
done
sleep 0.2
kill -0 $vpid 2>/dev/null || fail "vscd exited at start"
cat "$d/vscd.err"

t0=$(date +%s%N)
rt=
if [ "$RIG_CLOCK" = lockstep ]; then
	clock="--clock lockstep --sequence --duration-s $RIG_LOCKSTEP_END_S --pwm-timeout-ms 5000"
else
	# The PWM watchdog at 20 ms (the hypervisor stalls the guest for up to
	# ~15 ms, which a real rig would not see); no load steps: a stall of the
	# guest (up to 0.6 s seen under host load) leaves the stage on a stale
	# duty or trips its watchdog, which under load would sag the bus
	# whatever the controller does. The stage is the "hardware": SCHED_FIFO
	# just below the daemon's 80 where allowed (root in the VM).
	clock="--clock realtime --duration-s 3.0 --pwm-timeout-ms 20"
	chrt -f 1 true 2>/dev/null && rt="chrt -f 70"
fi
# shellcheck disable=SC2086 # word-split on purpose
$rt "$VSC_EMU_BIN" --interface "$ifb" --config "$cfg" ${RIG_EMU_ARGS:-} $clock --base "$RIG_BASE" >"$d/emu.out" 2>&1 &
epid=$!

if [ -n "${RIG_BAD_FRAME:-}" ]; then
	# Inject once the run is well under way (64 kB of log, ~1400 frames).
	n=0
	while [ "$(wc -c <"$log")" -lt 65536 ]; do
		n=$((n + 1)); [ $n -gt 600 ] && fail "candump logged under 64 kB in 60 s"
		kill -0 $epid 2>/dev/null || fail "vsc-emu ended before the injection"
		sleep 0.1
	done
	cansend "$ifa" "$RIG_BAD_FRAME" || fail "cansend failed"
	echo "injected $RIG_BAD_FRAME with cansend"
fi

emu_rc=0
wait $epid || emu_rc=$?
epid=
t1=$(date +%s%N)
# SIGTERM: vscd prints its summary and writes its files at exit.
kill -TERM $vpid
vrc=0
wait $vpid || vrc=$?
vpid=

if [ -n "$dpid" ]; then
	sleep 0.5
	kill -TERM $dpid
	wait $dpid || true
	dpid=
	mv "$log" "$d/run.log" || fail "moving the candump log"
	echo "candump logged $(wc -l <"$d/run.log") frames"
	cat "$d/candump.err"
	grep DROPCOUNT "$d/run.log" && fail "candump dropped frames"
fi

ip -details -statistics link show dev "$ifa" >"$d/link-after.txt"
ip -details -statistics link show dev "$ifb" >>"$d/link-after.txt"
cat "$d/emu.out" "$d/vscd.out" "$d/link-after.txt"
echo "two-process $RIG_CLOCK run over $ifa/$ifb: $(((t1 - t0) / 1000000)) ms wall; vsc-emu exit $emu_rc, vscd exit $vrc"
[ $emu_rc -eq 0 ] && [ $vrc -eq 0 ] || fail "vsc-emu or vscd failed"
if [ "${RIG_ON_PAIR:-0}" = 1 ]; then
	[ "$(grep -c 'can state ERROR-ACTIVE' "$d/link-after.txt")" -eq 2 ] || fail "a controller left ERROR-ACTIVE"
fi

# The checker, which must report exactly one test passed (a renamed
# checker cannot pass by running nothing).
export VSC_CHECK_CONFIG="$cfg" VSC_CHECK_JSON="$d/summary.json" VSC_CHECK_RECORD="$d/record.csv"
export VSC_CHECK_EMU_OUT="$d/emu.out" VSC_CHECK_LOG="$d/run.log" VSC_CHECK_BAD_FRAME="${RIG_BAD_FRAME:-}"
[ -n "${RIG_EXAMPLE:-}" ] && export VSC_CHECK_EXAMPLE="$RIG_EXAMPLE"
[ -n "${RIG_TWIN:-}" ] && export VSC_CHECK_TWIN_RECORD="$VSC_RUN_DIR/$RIG_TWIN/record.csv"
c0=$(date +%s%N)
crc=0
"$VSC_RIG_CHECKS_BIN" --ignored --exact "$RIG_CHECKER" --nocapture >"$d/check.out" 2>&1 || crc=$?
cat "$d/check.out"
echo "checker $RIG_CHECKER: exit $crc in $((($(date +%s%N) - c0) / 1000000)) ms"
[ $crc -eq 0 ] || exit 1
grep -q "test result: ok. 1 passed" "$d/check.out" || fail "checker $RIG_CHECKER did not run"
