#!/bin/busybox sh
# /init of the vcan microVM (packed into the initramfs by `cargo xtask vcan`,
# see tools/xtask/src/vm.rs). Runs as PID 1 from a busybox-static initramfs:
#   1. insmod the CAN and 9p modules listed in /modules/order (dependency order),
#   2. mount the host root read-only (9p tag "host"), fresh tmpfs over /tmp,
#      /run and /var/tmp, the workspace read-only again at its own path (9p tag
#      "ws": it may live under /tmp), cargo's target directory read-only at its
#      own path when it is outside the workspace under /tmp (9p tag "tgt",
#      vsc_tgt=), and the per-run output directory writable (9p tag "out") over
#      its own path inside the target directory,
#   3. chroot into the host root and run "$run/guest-run.sh $run",
#   4. power off. Every failure prints "VSC-VM: FATAL ..." and powers off, so the
#      host harness sees the reason on the console instead of a hang.
# The run directory and the workspace come from vsc_run= and vsc_ws= on the
# kernel command line. The modules include sja1000 + kvaser_pci, which bind
# the two emulated Kvaser PCIcan boards (can0, can1); guest-run.sh sets them up.

/bin/busybox mkdir -p /bin /dev /proc /sys /host
/bin/busybox --install -s /bin
export PATH=/bin

mount -t devtmpfs devtmpfs /dev
exec </dev/console >/dev/console 2>&1
mount -t proc proc /proc
mount -t sysfs sysfs /sys

say() { echo "VSC-VM: $*"; }
fatal() {
	say "FATAL $*"
	sync
	poweroff -f
	# Not reached unless poweroff failed: PID 1 exiting panics the kernel, and
	# panic=-1 plus qemu's -no-reboot turn that into a qemu exit.
	exit 1
}

say "init started"
while read -r m; do
	insmod "/modules/$m" || fatal "insmod $m failed"
done </modules/order

run=""
ws=""
tgt=""
for arg in $(cat /proc/cmdline); do
	case "$arg" in
	vsc_run=*) run="${arg#vsc_run=}" ;;
	vsc_ws=*) ws="${arg#vsc_ws=}" ;;
	vsc_tgt=*) tgt="${arg#vsc_tgt=}" ;;
	esac
done
[ -n "$run" ] || fatal "no vsc_run= on the kernel command line"
[ -n "$ws" ] || fatal "no vsc_ws= on the kernel command line"

# cache=loose on the read-only root: the host does not change the binaries
# while the guest runs, and uncached 9p makes every exec and page fault a round trip.
mount -t 9p -o trans=virtio,version=9p2000.L,ro,cache=loose,msize=262144 host /host ||
	fatal "mounting the host root (9p tag host) failed"

mount -t proc proc /host/proc || fatal "mount /proc in chroot"
mount -t sysfs sysfs /host/sys || fatal "mount /sys in chroot"
mount -t devtmpfs devtmpfs /host/dev || fatal "mount /dev in chroot"
mkdir -p /host/dev/pts /host/dev/shm
mount -t devpts devpts /host/dev/pts
mount -t tmpfs tmpfs /host/dev/shm
# The host root is read-only: give programs the writable scratch places they
# expect (GUEST_TMPFS in tools/xtask/src/vm.rs must list the same directories).
for d in /tmp /run /var/tmp; do
	[ -d "/host$d" ] && mount -t tmpfs tmpfs "/host$d"
done
# The workspace on top, at its own path (it may live under one of those), and
# the writable run directory inside it.
[ -d "/host$ws" ] || mkdir -p "/host$ws" || fatal "creating $ws"
mount -t 9p -o trans=virtio,version=9p2000.L,ro,cache=loose,msize=262144 ws "/host$ws" ||
	fatal "mounting the workspace (9p tag ws) on $ws failed"
if [ -n "$tgt" ]; then
	mkdir -p "/host$tgt" || fatal "creating $tgt"
	mount -t 9p -o trans=virtio,version=9p2000.L,ro,cache=loose,msize=262144 tgt "/host$tgt" ||
		fatal "mounting the target directory (9p tag tgt) on $tgt failed"
fi
mount -t 9p -o trans=virtio,version=9p2000.L,msize=262144 out "/host$run" ||
	fatal "mounting the output share (9p tag out) on $run failed"

say "booted"
chroot /host /usr/bin/env -i \
	PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
	HOME=/tmp TERM=dumb LANG=C.UTF-8 \
	/bin/sh "$run/guest-run.sh" "$run"
say "runner exited $?"
sync
umount "/host$run"
poweroff -f
exit 1
