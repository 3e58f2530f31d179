#!/bin/sh
# Runs the test list that `cargo xtask vcan` wrote into a run directory. The same
# script runs natively (kernel with vcan) and inside the microVM's chroot of the
# host root, so a test sees the same paths and tools either way.
#
# Run directory layout (written by tools/xtask/src/vm.rs):
#   env.sh              exports for every test (VSC_VCAN_IF, VSC_RUN_DIR, VSC_IN_VM,
#                       VSC_CAN_PAIR "canA,canB" or empty, VSC_CAN_BITRATE)
#   tests/N.sh          test N as a shell snippet (cds to its directory itself)
#   tests/N.name        its name;  tests/N.timeout  its timeout in seconds
# Results:
#   results/N.log       stdout+stderr of test N
#   results/N.rc        "<exit code> <elapsed ns>", written after the test ends
#   results/done        the number of tests run, written last
# Markers on stdout start with "VSC-VM:"; the host streams them.
set -u
run=$1
. "$run/env.sh"

say() { echo "VSC-VM: $*"; }
ifc=${VSC_VCAN_IF:-vcan0}

if [ ! -e "/sys/class/net/$ifc" ]; then
	ip link add dev "$ifc" type vcan || { say "FATAL cannot create $ifc"; exit 1; }
fi
ip link set up dev "$ifc" || { say "FATAL cannot bring $ifc up"; exit 1; }
# Loopback is down in a fresh guest; daemon tests talk over 127.0.0.1.
ip link set up dev lo 2>/dev/null || true
say "interface $ifc up"

# The real CAN pair (two SJA1000 on one emulated bus in the VM). In the VM it
# is set up here for every test: 1 Mbit/s, automatic restart 100 ms after a
# bus-off, and a transmit queue of 1000 (the default 10 makes a burst of
# writes fail with ENOBUFS). Natively the pair is the host's own
# (VSC_CAN_PAIR): only checked, its owner configures it.
if [ -n "${VSC_CAN_PAIR:-}" ]; then
	for c in $(echo "$VSC_CAN_PAIR" | tr , ' '); do
		[ -e "/sys/class/net/$c" ] || { say "FATAL no CAN interface $c (VSC_CAN_PAIR=$VSC_CAN_PAIR)"; exit 1; }
		if [ "${VSC_IN_VM:-0}" = 1 ]; then
			ip link set dev "$c" down &&
				ip link set dev "$c" type can bitrate "$VSC_CAN_BITRATE" restart-ms 100 &&
				ip link set dev "$c" txqueuelen 1000 &&
				ip link set dev "$c" up || { say "FATAL cannot set up $c"; exit 1; }
		fi
		st=$(ip -details link show dev "$c" | grep -o 'state [A-Z-]*' | tail -n 1)
		say "interface $c up ($st)"
	done
fi

mkdir -p "$run/results"
i=0
while [ -e "$run/tests/$i.sh" ]; do
	name=$(cat "$run/tests/$i.name")
	t=$(cat "$run/tests/$i.timeout")
	say "test $name started"
	start=$(date +%s%N)
	# timeout signals the whole process group, so a test may start several
	# processes (daemon + emulator) and still be stopped cleanly; -k escalates.
	timeout -k 5 "$t" sh "$run/tests/$i.sh" >"$run/results/$i.log" 2>&1 </dev/null
	rc=$?
	end=$(date +%s%N)
	echo "$rc $((end - start))" >"$run/results/$i.rc"
	say "test $name exit $rc"
	i=$((i + 1))
done
echo "$i" >"$run/results/done"
sync
say "all done"
