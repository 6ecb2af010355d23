#!/bin/busybox sh
# PID 1 of the cpgwalk test guest (packed into build/guest/initramfs-*.cpio by tests/guest/initramfs.py).
#
# Contract with the host (tests/guest/runner.py):
#   virtio-9p tag "hostroot": the host's /, mounted read-only as the guest's root (via chroot);
#   virtio-9p tag "job":      a writable host temp dir holding config.sh (the `share` lines) and
#                             cmd.sh (cd + env + the command, run by the host's /bin/sh); we write
#                             stdout, stderr, started, status (and fatal on failure) back into it;
#   virtio-9p tags "rw<N>":   writable host dirs, mounted at the same path as on the host;
#   virtio-9p tags "ro<N>":   read-only host dirs under a path the guest covers with a tmpfs
#                             (a checkout under /tmp), mounted at the same path as on the host.
# Every failure ends in a console line starting with "cpgwalk-guest:" and a power-off, so the host
# never waits on a guest that silently gave up (panic=-1 + -no-reboot covers PID 1 dying).
/bin/busybox --install -s /bin
export PATH=/bin

say() { echo "cpgwalk-guest: $*" > /dev/console; }
die() {
    say "FATAL: $*"
    grep -q ' /job 9p ' /proc/mounts 2>/dev/null && echo "$*" > /job/fatal 2>/dev/null
    sync
    poweroff -f
    sleep 5
    exit 1  # PID 1 exiting panics the kernel; panic=-1 reboots; -no-reboot ends QEMU
}

mount -t proc proc /proc || die "mount /proc"
mount -t sysfs sysfs /sys || die "mount /sys"
mount -t devtmpfs devtmpfs /dev || die "mount /dev"

# 'cpgwalk.trace' on the kernel command line (CPGWALK_GUEST_VERBOSE=1) prints the uptime per stage
case " $(cat /proc/cmdline) " in
    *" cpgwalk.trace "*) stage() { read -r up _ < /proc/uptime; say "t=${up}s $*"; } ;;
    *) stage() { :; } ;;
esac
stage "init started"

# Modules in dependency order, resolved on the host from modules.dep (one path per line).
while read -r ko; do
    [ -n "$ko" ] || continue
    insmod "/lib/modules/$ko" 2> /tmp.insmod || {
        grep -q 'File exists' /tmp.insmod || die "insmod $ko: $(cat /tmp.insmod)"
    }
done < /etc/guest-modules
stage "modules loaded"

# 9p in 6.1: msize up to 512 KiB over virtio; cache=loose on the read-only root caches metadata and
# pages (fewer round trips for Python's imports); cache=mmap on writable shares writes through, so
# the host sees every write at once.
P9="trans=virtio,version=9p2000.L,msize=524288"
mkdir -p /job /newroot
mount -t 9p -o "$P9,cache=mmap" job /job || die "mount job share (9p tag 'job')"
[ -r /job/config.sh ] || die "no config.sh in the job share"
mount -t 9p -o "$P9,ro,cache=loose" hostroot /newroot || die "mount host root (9p tag 'hostroot')"

R=/newroot
mount -t proc proc $R/proc || die "mount $R/proc"
mount -t sysfs sysfs $R/sys || die "mount $R/sys"
mount -t devtmpfs devtmpfs $R/dev || die "mount $R/dev"
mkdir -p $R/dev/pts $R/dev/shm 2>/dev/null
mount -t devpts devpts $R/dev/pts 2>/dev/null
mount -t tmpfs -o mode=1777 shm $R/dev/shm || die "mount $R/dev/shm"
mount -t tmpfs -o mode=1777 tmp $R/tmp || die "mount tmpfs on $R/tmp"
mount -t tmpfs -o mode=755 run $R/run || die "mount tmpfs on $R/run"

# share TAG PATH: a writable host dir at the same path as on the host. A mount point under a tmpfs
# (e.g. /tmp/...) is created here; elsewhere the host created it before the boot.
share() {
    [ -d "$R$2" ] || mkdir -p "$R$2" 2>/dev/null || die "mount point $2 missing (read-only root)"
    mount -t 9p -o "$P9,cache=mmap" "$1" "$R$2" || die "mount writable share $1 at $2"
}
# share_ro TAG PATH: the same, read-only (the host's / is hidden there by a tmpfs)
share_ro() {
    [ -d "$R$2" ] || mkdir -p "$R$2" 2>/dev/null || die "mount point $2 missing (read-only root)"
    mount -t 9p -o "$P9,ro,cache=loose" "$1" "$R$2" || die "mount read-only share $1 at $2"
}
. /job/config.sh

stage "filesystems mounted"
ip link set lo up || die "ip link set lo up"
ip link add dev vcan0 type vcan || die "ip link add dev vcan0 type vcan"
ip link set up vcan0 || die "ip link set up vcan0"

stage "vcan0 up"
touch /job/started
# The command runs with the host's own /bin/sh inside the host root; stdin is empty.
chroot $R /bin/sh -c "$(cat /job/cmd.sh)" < /dev/null > /job/stdout 2> /job/stderr
rc=$?
stage "command done"
echo "$rc" > /job/status.tmp && mv /job/status.tmp /job/status || die "cannot write the exit status"
sync
say "exit status $rc"
poweroff -f
sleep 5
exit 1
