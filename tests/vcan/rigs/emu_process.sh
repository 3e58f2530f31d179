#!/bin/sh
# Two processes on vcan: the vsc-emu binary in lockstep (design example 2,
# base 0x500) and the emu_lockstep test binary's ignored
# `controller_process_drives_the_vsc_emu_binary` (../emu_lockstep.rs) as its
# controller, which checks the frames against the reference loop. The
# emulator is then stopped with SIGTERM and must exit 0 and print its
# counters. `cargo xtask vcan` exports VSC_EMU_BIN, VSC_EMU_PEER_BIN and
# VSC_EMU_CONFIG. Only processes this script started are stopped, by PID.
set -u
out="$VSC_RUN_DIR/vsc-emu.out"
"$VSC_EMU_PEER_BIN" --ignored --exact controller_process_drives_the_vsc_emu_binary --nocapture &
peer_pid=$!
# The controller listens first, so it sees Samples 0.
sleep 2
"$VSC_EMU_BIN" --interface "$VSC_VCAN_IF" --clock lockstep --config "$VSC_EMU_CONFIG" --base 0x500 \
	--pwm-timeout-ms 5000 >"$out" 2>&1 &
emu_pid=$!
peer_rc=0
wait $peer_pid || peer_rc=$?
kill -TERM $emu_pid
emu_rc=0
wait $emu_pid || emu_rc=$?
cat "$out"
echo "controller exit $peer_rc, vsc-emu exit $emu_rc after SIGTERM"
[ $peer_rc -eq 0 ] && [ $emu_rc -eq 0 ] && grep -q '^vsc-emu: periods' "$out"
