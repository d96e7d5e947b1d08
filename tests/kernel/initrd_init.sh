#!/bin/busybox sh
/bin/busybox --install -s /bin
mount -t proc proc /proc; mount -t sysfs sys /sys; mount -t devtmpfs dev /dev
for m in $(cat /modules.list); do insmod /lib/modules/$m || echo "initrd: insmod $m failed"; done
mkdir -p /newroot
opts=trans=virtio,version=9p2000.L,msize=512000
mount -t 9p -o $opts,ro,cache=loose hostroot /newroot || { echo "initrd: no hostroot"; poweroff -f; }
mount -t tmpfs -o mode=0755 run /newroot/run
mount -t tmpfs -o mode=1777 tmp /newroot/tmp
mkdir -p /newroot/run/kwjob
mount -t 9p -o $opts kwjob /newroot/run/kwjob || { echo "initrd: no job share"; poweroff -f; }
# the checkout at its host path, over the tmpfs too (a clone under /tmp would be hidden by it)
repo=$(sed -n 's/.*dw.repo=\([^ ]*\).*/\1/p' /proc/cmdline)
mkdir -p "/newroot$repo" 2>/dev/null
mount -t 9p -o $opts,ro,cache=loose kwrepo "/newroot$repo" || { echo "initrd: no repo share"; poweroff -f; }
mount --move /proc /newroot/proc; mount --move /sys /newroot/sys; mount --move /dev /newroot/dev
init=$(sed -n 's/.*dw.init=\([^ ]*\).*/\1/p' /newroot/proc/cmdline)
exec switch_root /newroot "$init"
