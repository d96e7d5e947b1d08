# Sourced by every script the harness runs in the guest: access points and radios.
set -u
DW=${DW_VENV:?}/bin/driverwom
PY=$DW_VENV/bin/python
# a Python that stops answering SIGTERM is sent SIGABRT by stop_pid: with the fault handler
# on, its stderr then says where every thread was (a hang in the guest cannot be attached to)
export PYTHONFAULTHANDLER=1

# start_ap IFACE CHANNEL [LINE...]: hostapd on IFACE (each LINE added to its config, e.g.
# ftm_responder=1), waits until it beacons
start_ap() {
    local ifc=$1 ch=$2
    shift 2
    cat >"/tmp/hostapd-$ifc.conf" <<CONF
interface=$ifc
driver=nl80211
ssid=dw-$ifc
hw_mode=g
channel=$ch
beacon_int=100
ctrl_interface=/run/hostapd
CONF
    local line
    for line in "$@"; do echo "$line" >>"/tmp/hostapd-$ifc.conf"; done
    rm -f "/tmp/hostapd-$ifc.log"
    hostapd -B -P "/run/hostapd-$ifc.pid" -f "/tmp/hostapd-$ifc.log" "/tmp/hostapd-$ifc.conf" >/dev/null
    for _ in $(seq 100); do
        grep -q AP-ENABLED "/tmp/hostapd-$ifc.log" 2>/dev/null && return 0
        sleep 0.1
    done
    echo "hostapd on $ifc never enabled: $(tail -3 /tmp/hostapd-$ifc.log)" >&2
    return 1
}

# stop_ap IFACE: hostapd gone (its interface back to managed mode)
stop_ap() {
    local pidf=/run/hostapd-$1.pid
    [ -e "$pidf" ] || return 0
    local pid
    pid=$(cat "$pidf")
    kill "$pid" 2>/dev/null
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    rm -f "$pidf"
}

stop_all_aps() { for f in /run/hostapd-*.pid; do [ -e "$f" ] && stop_ap "$(basename "$f" .pid | cut -d- -f2)"; done; return 0; }

# set_power IFACE DBM: what a scanner hears becomes -50 + DBM (hwsim without a medium)
set_power() { iw dev "$1" set txpower fixed "$(($2 * 100))"; }

mac_of() { tr a-z A-Z <"/sys/class/net/$1/address"; }

# wait_count FILE PATTERN N SECONDS: until FILE has N lines matching PATTERN (or time is up);
# polls 4 times a second: each grep is a fork and exec, dear on the emulated CPU
wait_count() {
    for _ in $(seq $(($4 * 4))); do
        local n
        n=$(grep -c "$2" "$1" 2>/dev/null)
        [ "${n:-0}" -ge "$3" ] && return 0
        sleep 0.25
    done
    return 1
}

# say WHAT: one line on stderr stamped with the guest's uptime, so a slow job shows where it was
say() { echo "[$(cut -d' ' -f1 /proc/uptime)] $*" >&2; }

# alive PID: the process runs (a zombie, exited but not yet reaped, does not count)
alive() {
    local state
    state=$(cut -d' ' -f3 "/proc/$1/stat" 2>/dev/null) || return 1
    [ "$state" != Z ]
}

# stop_pid PID NAME [SECONDS]: SIGTERM; if still running after SECONDS (default 10), SIGABRT
# (a Python dumps its threads' stacks to its stderr, PYTHONFAULTHANDLER) and SIGKILL 2 s
# later if that did not end it; says how it ended. Prints the exit code on stdout as
# "NAME exit RC".
stop_pid() {
    local pid=$1 name=$2 limit=${3:-10} rc
    kill -TERM "$pid" 2>/dev/null
    for _ in $(seq $((limit * 4))); do alive "$pid" || break; sleep 0.25; done
    if alive "$pid"; then
        say "$name did not stop within $limit s of SIGTERM: SIGABRT (stacks to its stderr)"
        kill -ABRT "$pid" 2>/dev/null
        for _ in $(seq 8); do alive "$pid" || break; sleep 0.25; done
    fi
    if alive "$pid"; then
        say "$name still running: SIGKILL"
        kill -KILL "$pid" 2>/dev/null
    fi
    wait "$pid"
    rc=$?
    say "$name exit $rc"
    echo "$name exit $rc"
}
