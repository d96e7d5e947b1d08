#!/bin/bash
# PID 1 of the kernel guest, on the host's read-only root (see harness.py).
# Loads the hwsim radios, says "ready", then runs each script the host drops into
# $JOB/req/NNNN.sh, one at a time, writing NNNN.out, NNNN.err and NNNN.rc beside it.
JOB=/run/kwjob
arg() { sed -n "s/.*dw\.$1=\([^ ]*\).*/\1/p" /proc/cmdline; }
MODDIR=$(arg moddir)
KVER=$(arg kver)
RADIOS=$(arg radios)
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin HOME=/root
export DW_MODDIR=$MODDIR DW_KVER=$KVER

mkdir -p /run/hostapd /run/lock /dev/pts /dev/shm
# under systemd (systemd_init.sh) these are mounted already
mountpoint -q /dev/pts || mount -t devpts devpts /dev/pts
mountpoint -q /dev/shm || mount -t tmpfs shm /dev/shm
ip link set lo up
if ! modprobe -d "$MODDIR" -S "$KVER" mac80211_hwsim radios="$RADIOS" >"$JOB/modprobe.log" 2>&1; then
    echo "guest: modprobe mac80211_hwsim failed: $(tail -1 "$JOB/modprobe.log")"
    echo o >/proc/sysrq-trigger
fi
for _ in $(seq 50); do [ -e /sys/class/net/wlan$((RADIOS - 1)) ] && break; sleep 0.1; done
for dev in /sys/class/net/wlan*; do ip link set "${dev##*/}" up; done
{ uname -r; cut -d' ' -f1 /proc/uptime; } >"$JOB/ready"
echo "guest: ready"

cd "$JOB" || exit 1
while true; do
    [ -e req/poweroff ] && break
    for script in req/*.sh; do
        [ -e "$script" ] || continue
        base=${script%.sh}
        [ -e "$base.rc" ] && continue
        limit=$(sed -n '1s/# timeout //p' "$script")
        timeout -k 5 "${limit:-120}" bash "$script" >"$base.out" 2>"$base.err" </dev/null
        echo $? >"$base.rc.tmp" && mv "$base.rc.tmp" "$base.rc"
    done
    sleep 0.1
done
sync
echo o >/proc/sysrq-trigger
sleep 10
