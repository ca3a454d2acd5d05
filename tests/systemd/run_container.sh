#!/usr/bin/env bash
# run_container.sh SOURCE_DIR WORK_DIR: magcal's Debian package booted under a real systemd.
#   1. builds the .deb with dpkg-buildpackage from a copy of the tree (build_deb.sh; cached by
#      the tree's hash)
#   2. makes a Debian 12 root with debootstrap (make_rootfs.sh; cached by its package list)
#   3. installs the .deb with apt into a fresh copy of the root, boots it with systemd-nspawn and
#      checks, from outside, what systemd and the HTTP API say.
# Prints the measured figures as "figure: NAME = VALUE". Needs root, debootstrap, systemd-nspawn.
#
# Facts about this host the flags below rely on: the host is not booted with systemd, so nspawn
# can neither register with machined nor make a scope (--register=no --keep-unit); with the
# cgroup-v1 hybrid default the container's systemd silently skips the device and IP policies,
# SYSTEMD_NSPAWN_UNIFIED_HIERARCHY=1 gives it cgroup v2 and --system-call-filter=bpf lets it
# attach the BPF programs that enforce them. The container shares the host's network, so it
# listens on free ports.
set -euo pipefail
src=$(cd "${1:?usage: run_container.sh SOURCE_DIR WORK_DIR}" && pwd)
work=${2:?usage: run_container.sh SOURCE_DIR WORK_DIR}
mkdir -p "$work"
work=$(cd "$work" && pwd)
here=$(dirname "$(readlink -f "$0")")
began=$(date +%s%N)
export SYSTEMD_NSPAWN_UNIFIED_HIERARCHY=1

fail() { echo "FAIL: $*" >&2; exit 1; }
step() { echo "== $* ($(( ($(date +%s%N) - began) / 1000000000 )) s)"; }
figure() { echo "figure: $1 = $2"; }
[[ $(id -u) -eq 0 ]] || fail "needs root (debootstrap, systemd-nspawn)"
for tool in debootstrap systemd-nspawn dpkg-buildpackage nsenter curl python3; do
  command -v "$tool" >/dev/null || fail "$tool is not installed (scripts/install-deps.sh)"
done

# ---------------------------------------------------------------- 1. the package
step "package"
deb=$("$here/build_deb.sh" "$src" "$work")
dpkg-deb -I "$deb" | sed -n 's/^ Depends: /package depends: /p'
# Listed once: `grep -q` on the pipe would end dpkg-deb with SIGPIPE, a failure under pipefail.
contents=$(dpkg-deb -c "$deb" | awk '{print $6}')
for f in ./usr/bin/magcald ./usr/bin/magcal ./usr/bin/magcal-sim ./usr/libexec/magcal/magcal-client \
  ./lib/systemd/system/magcald.service \
  './lib/systemd/system/magcald@.service' ./usr/lib/udev/rules.d/99-magcal.rules \
  ./usr/lib/modules-load.d/magcal-serial.conf ./etc/magcal/magcald.conf \
  ./usr/share/man/man1/magcald.1.gz ./usr/share/doc/magcal/magcald.md; do
  grep -qxF "$f" <<<"$contents" || fail "the package lacks $f"
done
# Every relative link of the shipped documents resolves among the package's files.
unpacked=$work/unpacked
rm -rf "$unpacked"
dpkg-deb -x "$deb" "$unpacked"
"$src/tests/daemon/check_doc_links.py" "$unpacked/usr/share/doc/magcal" ||
  fail "the shipped documents link to files the package lacks"
rm -rf "$unpacked"
# Every file:// document the packaged unit names is in the package, as named (not only .gz).
unit=$(dpkg-deb --fsys-tarfile "$deb" | tar -xOf - ./lib/systemd/system/magcald.service)
docs=$(grep -o 'file://[^ ]*' <<<"$unit" | sed 's|^file://|.|') ||
  fail "the unit names no file:// document"
for f in $docs; do
  grep -qxF "$f" <<<"$contents" || fail "the unit's Documentation= names ${f#.}, not in the package"
done
# The postinst loads the serial drivers and triggers udev before debhelper's part starts magcald
# (DeviceAllow= is resolved when it starts).
postinst=$(dpkg-deb -I "$deb" postinst)
line_of() { grep -n -m1 -F -- "$1" <<<"$postinst" | cut -d: -f1; }
modules_at=$(line_of "systemd-modules-load /usr/lib/modules-load.d/magcal-serial.conf")
trigger_at=$(line_of "udevadm trigger --subsystem-match=tty --action=add")
start_at=$(line_of "deb-systemd-invoke \$_dh_action 'magcald.service'")
[[ -n $modules_at && -n $trigger_at && -n $start_at ]] ||
  fail "postinst: modules ${modules_at:-missing}, udev trigger ${trigger_at:-missing}," \
    "start ${start_at:-missing}"
((modules_at < start_at && trigger_at < start_at)) ||
  fail "postinst starts magcald before loading the drivers"
[[ $(dpkg-deb -f "$deb" Depends) == *libstdc++6* ]] || fail "no shlibs dependency on libstdc++6"

# ---------------------------------------------------------------- 2. the root
step "root"
tarball=$("$here/make_rootfs.sh" "$work/cache")
root=$work/root
rm -rf "$root"
mkdir -p "$root"
tar -C "$root" -xf "$tarball"

nspawn_pid=""
leader=""
stop_container() {
  [[ -n $nspawn_pid ]] || return 0
  if kill -0 "$nspawn_pid" 2>/dev/null; then
    kill -TERM "$nspawn_pid" 2>/dev/null || true  # nspawn halts the container's systemd cleanly
    for _ in $(seq 300); do kill -0 "$nspawn_pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$nspawn_pid" 2>/dev/null || true
  fi
  wait "$nspawn_pid" 2>/dev/null || true
  nspawn_pid=""
}
trap 'stop_container; rm -rf "$root"' EXIT

# As on a fresh Debian 12: apt installs the package and downloads what the root lacks of its
# dependencies (cpp-httplib's library and brotli; the container shares the host's network) from
# the root's mirror, whose lists are refreshed first because the cached root may be older than it.
step "apt install ./magcal.deb"
deb_name=magcal_0.1.0_$(dpkg --print-architecture).deb
# Not /tmp: nspawn mounts a fresh tmpfs there.
cp "$deb" "$root/var/cache/$deb_name"
in_root() { systemd-nspawn -q -D "$root" --register=no --keep-unit "$@" >>"$work/apt.log" 2>&1; }
: >"$work/apt.log"
{ in_root apt-get update -qq && in_root apt-get install -y --no-install-recommends "/var/cache/$deb_name"; } ||
  { cat "$work/apt.log" >&2; fail "apt install of the package failed"; }
[[ -L $root/etc/systemd/system/multi-user.target.wants/magcald.service ]] ||
  fail "postinst did not enable magcald.service"

free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
port=$(free_port)
port_a=$(free_port)
port_b=$(free_port)
port_c=$(free_port)
sed -i "s/^listen = .*/listen = 127.0.0.1:$port/" "$root/etc/magcal/magcald.conf"
grep -q "^listen = 127.0.0.1:$port\$" "$root/etc/magcal/magcald.conf" || fail "config has no listen line"
for name in a b; do
  p=port_$name
  printf 'listen = 127.0.0.1:%s\nformat = binary\n' "${!p}" >"$root/etc/magcal/magcal-$name.conf"
done
# The stand-in for a USB-serial bridge is a pty. The unit is used as packaged: systemd lets
# every unit with DevicePolicy=closed use ptys (major 136, "pts") besides its allow list, so the
# pty needs no drop-in, and it also means a pty cannot show the allow list's start-time lookup
# (see the hot-plug step).

# ---------------------------------------------------------------- 3. boot and check
# The container's PID 1: nspawn's first child is a short-lived helper in the host's PID
# namespace that forks the container's init and exits; taking whichever child pgrep saw first
# raced with that exit. The init is the child in another PID namespace.
container_init() {
  local host_ns p ns
  host_ns=$(readlink /proc/self/ns/pid)
  for p in $(pgrep -P "$nspawn_pid" || true); do
    ns=$(readlink "/proc/$p/ns/pid" 2>/dev/null) || continue  # gone since pgrep saw it
    [[ $ns != "$host_ns" ]] && { echo "$p"; return 0; }
  done
  return 0
}
boot() {
  systemd-nspawn -q -D "$root" --register=no --keep-unit --system-call-filter=bpf --boot \
    --console=passive >>"$work/console.log" 2>&1 &
  nspawn_pid=$!
  local t0 deadline
  t0=$(date +%s%N)
  deadline=$((SECONDS + 60))
  leader=""
  until [[ -n $leader ]] && [[ $(ct systemctl is-system-running --wait 2>/dev/null) =~ ^(running|degraded)$ ]]; do
    [[ -n $leader && -e /proc/$leader/ns/pid ]] || leader=$(container_init)
    kill -0 "$nspawn_pid" 2>/dev/null || { cat "$work/console.log" >&2; fail "the container exited"; }
    ((SECONDS < deadline)) || {
      echo "container init: ${leader:-none found}" >&2
      [[ -z $leader ]] || ct systemctl --failed --no-pager >&2 || true
      tail -n 40 "$work/console.log" >&2
      fail "boot did not finish in 60 s"
    }
    sleep 0.1
  done
  figure "boot_to_running_s" "$(python3 -c "print(f'{($(date +%s%N) - $t0) / 1e9:.2f}')")"
}
ct() { nsenter -t "$leader" -a "$@"; }
prop() { ct systemctl show -P "$2" "$1"; }
api() { curl -sS --max-time 5 "$@"; }
json() {  # json URL PYTHON-EXPR (of j); prints the value or nothing
  api "$1" 2>/dev/null | python3 -c "import json, sys
try:
    j = json.load(sys.stdin); print($2)
except Exception:
    pass" || true
}
wait_for() {  # wait_for SECONDS DESCRIPTION COMMAND...
  local limit=$1 what=$2
  shift 2
  local deadline=$((SECONDS + limit))
  until "$@"; do
    ((SECONDS < deadline)) || {
      ct journalctl -b --no-pager -n 60 >&2 || true
      echo "GET /status on $port:" >&2
      api "http://127.0.0.1:$port/status" >&2 || true
      fail "$what (waited ${limit} s)"
    }
    sleep 0.1
  done
}
mono_us() { python3 -c 'import time; print(int(time.monotonic() * 1e6))'; }
seconds() { python3 -c "print(f'{$1 / 1e6:.2f}')"; }
status_of() { json "http://127.0.0.1:$1/status" "$2"; }
# gives WANT COMMAND...: the command's output is WANT (for wait_for, which reruns it each time).
gives() { local want=$1; shift; [[ $("$@") == "$want" ]]; }
is_active() { [[ $(prop "$1" ActiveState) == active ]]; }

# A simulated bridge on a pty inside the container, shown as udev would: group dialout, 0660,
# behind a symlink. Prints nothing; the link appears when the pty exists.
plug_bridge() {  # plug_bridge NAME LINK
  ct rm -f "/run/$1.path"
  ct systemd-run -q --unit="$1" -p StandardOutput="file:/run/$1.path" -p StandardError=journal \
    /usr/bin/magcal-sim --pty --rate 50
  wait_for 10 "$1 made no pty" ct sh -c "test -s /run/$1.path"
  local slave
  slave=$(ct head -n 1 "/run/$1.path")
  ct chgrp dialout "$slave"
  ct chmod 0660 "$slave"
  ct ln -sfn "$slave" "$2"
}

step "boot"
boot
wait_for 20 "magcald not active after boot" is_active magcald
[[ $(prop magcald Type) == notify ]] || fail "not Type=notify"
status_text=$(prop magcald StatusText)
echo "STATUS= $status_text"
[[ $status_text == "device /dev/magcal-bridge disconnected, idle" ]] || fail "STATUS= text: '$status_text'"
ct journalctl -u magcald -p warning -b --no-pager | grep -q "waiting for the device" ||
  fail "the absent bridge was not logged at warning priority"

step "time to READY"
ct systemctl restart magcald
ready_us=$(( $(prop magcald ActiveEnterTimestampMonotonic) - $(prop magcald ExecMainStartTimestampMonotonic) ))
figure "exec_to_ready_s" "$(seconds "$ready_us")"

step "device policy is enforced (positive control)"
if ct systemd-run -q --wait --pipe -p DevicePolicy=strict /usr/bin/head -c 1 /dev/zero >/dev/null 2>"$work/strict.err"; then
  fail "DevicePolicy=strict did not stop a read of /dev/zero: device checks below would prove nothing"
fi
grep -q "Operation not permitted" "$work/strict.err" || fail "strict policy failed for another reason: $(cat "$work/strict.err")"
ct systemd-run -q --wait --pipe -p DevicePolicy=closed /usr/bin/head -c 1 /dev/zero >/dev/null ||
  fail "DevicePolicy=closed must still allow /dev/zero (the control's other side)"

step "hot-plug: a bridge that appears after start"
# magcald started with no bridge; the pty and its link appear now.
plug_bridge bridge-main /dev/magcal-bridge
# A tty whose major the allow list does not name is refused (EPERM): the state a hot-plugged
# ttyUSB was left in when usbserial loaded after magcald started. Shown with DevicePolicy=strict,
# the one policy that does not add ptys to the list by itself.
if ct systemd-run -q --wait --pipe -p DevicePolicy=strict -p "DeviceAllow=char-ttyUSB rw" \
  /bin/sh -c 'exec 3<>/dev/magcal-bridge' 2>"$work/unlisted.err"; then
  fail "a pty opened under DevicePolicy=strict although only char-ttyUSB was allowed"
fi
grep -q "Operation not permitted" "$work/unlisted.err" || fail "unexpected: $(cat "$work/unlisted.err")"
# The lookup itself, with a real ttyUSB device number (major 188, the number usbserial registers;
# Documentation/admin-guide/devices.txt): char-ttyUSB is looked up in /proc/devices (the host
# kernel's) when a unit starts. Without the driver there it allows nothing, and the node gets the
# policy's EPERM; allowed by path the same node gets past the policy to the kernel, whose answer
# (no driver) is ENXIO or ENODEV. With the driver registered, char-ttyUSB lets it through too.
ct mknod -m 0660 /dev/ttyUSB7 c 188 7
open_under() {  # open_under DEVICEALLOW: the error of opening /dev/ttyUSB7 under DevicePolicy=closed
  ct systemd-run -q --wait --pipe -p DevicePolicy=closed -p "DeviceAllow=$1" \
    /bin/sh -c 'exec 3<>/dev/ttyUSB7' 2>&1 || true
}
by_name=$(open_under "char-ttyUSB rw")
by_path=$(open_under "/dev/ttyUSB7 rw")
echo "ttyUSB7 under char-ttyUSB: ${by_name:-opened}; under its path: ${by_path:-opened}"
[[ $by_path != *"Operation not permitted"* ]] || fail "DeviceAllow by path did not let major 188 through: $by_path"
if grep -qE '^ *188 ttyUSB$' /proc/devices; then
  [[ $by_name != *"Operation not permitted"* ]] || fail "char-ttyUSB refused major 188 with usbserial loaded"
else
  [[ $by_name == *"Operation not permitted"* ]] ||
    fail "char-ttyUSB let major 188 through although no ttyUSB driver was registered: $by_name"
fi
ct rm -f /dev/ttyUSB7
# Why the fix (modules-load.d/magcal-serial.conf) cannot be seen working here: no module loading
# in a container, so systemd skips the service that would read it.
[[ $(prop systemd-modules-load.service ConditionTimestampMonotonic) != 0 &&
  $(prop systemd-modules-load.service ConditionResult) == no ]] ||
  fail "systemd-modules-load.service was not skipped at boot: the hot-plug fix may be testable here"
wait_for 15 "magcald did not open the hot-plugged bridge" \
  gives True status_of "$port" 'j["device"]["connected"]'
ct stat -L -c '%G %a' /dev/magcal-bridge | grep -qx "dialout 660" || fail "bridge is not dialout 0660"
[[ $(prop magcald DynamicUser) == yes && $(prop magcald PrivateUsers) == yes ]] || fail "not under the full hardening"
session=$(api -X POST -H 'Content-Type: application/json' -d '{"label":"container"}' \
  "http://127.0.0.1:$port/start" | python3 -c 'import json, sys; print(json.load(sys.stdin)["id"])')
wait_for 15 "no samples arrive" gives True status_of "$port" 'j["session"]["samples"] > 100'
wait_for 10 "STATUS= does not say collecting" sh -c "nsenter -t $leader -a systemctl show -P StatusText magcald | grep -q 'connected, collecting'"

step "systemd-analyze security (booted)"
exposure=$(ct systemd-analyze security magcald.service --no-pager | sed -n 's/.*Overall exposure level for magcald.service: \([0-9.]*\).*/\1/p')
figure "exposure" "$exposure"
python3 -c "import sys; sys.exit(0 if float('$exposure') <= 2.0 else 1)" || fail "exposure $exposure > 2.0"

step "reload (SIGHUP)"
pid_before=$(prop magcald MainPID)
ct systemctl reload magcald
[[ $(prop magcald MainPID) == "$pid_before" ]] || fail "reload restarted the daemon"
wait_for 10 "reload not logged" sh -c "nsenter -t $leader -a journalctl -u magcald -b --no-pager | grep -q 'reloaded: log level'"
is_active magcald || fail "not active after reload"
[[ $(status_of "$port" 'j["session"]["id"]') == "$session" ]] || fail "session lost on reload"

restart_figure() {  # restart_figure NAME T0_US OLD_PID: waits until a new main process is READY
  local old=$3
  wait_for 60 "$1: not restarted" sh -c "
    [ \"\$(nsenter -t $leader -a systemctl show -P MainPID magcald)\" != $old ] &&
    [ \"\$(nsenter -t $leader -a systemctl show -P MainPID magcald)\" != 0 ] &&
    [ \"\$(nsenter -t $leader -a systemctl show -P ActiveState magcald)\" = active ]"
  figure "$1" "$(seconds $(( $(prop magcald ActiveEnterTimestampMonotonic) - $2 )))"
}

step "watchdog: SIGSTOP"
pid=$(prop magcald MainPID)
t0=$(mono_us)
ct kill -STOP "$pid"
restart_figure sigstop_to_ready_again_s "$t0" "$pid"
ct journalctl -u magcald -b --no-pager | grep -q "Watchdog timeout" || fail "not restarted by the watchdog"

step "kill -9"
# The killed magcald never cleared its TIOCEXCL, and a pty keeps that flag while its master is
# open (a ttyUSB drops it at its last close, when the killed process's descriptor goes): every
# later open by a process without CAP_SYS_ADMIN gets EBUSY. So the bridge is replugged, as a USB
# one would be seen after its last close.
ct systemctl stop bridge-main
plug_bridge bridge-main /dev/magcal-bridge
wait_for 15 "device not reconnected after the watchdog restart" \
  gives True status_of "$port" 'j["device"]["connected"]'
samples_seen=$(json "http://127.0.0.1:$port/sessions/$session" 'j["samples"]')
pid=$(prop magcald MainPID)
t0=$(mono_us)
ct kill -KILL "$pid"
restart_figure kill9_to_ready_again_s "$t0" "$pid"
recovered=$(json "http://127.0.0.1:$port/sessions/$session" 'j["state"] + " " + j["stop_reason"] + " " + str(j["samples"])')
echo "session after kill -9: $recovered (had $samples_seen before)"
read -r state reason count <<<"$recovered"
[[ $state == stopped && $reason == daemon_restart ]] || fail "session not recovered: $recovered"
((count >= samples_seen)) || fail "samples lost: $count < $samples_seen"

step "stop"
ct systemctl reset-failed magcald  # the restarts above count towards StartLimitBurst
t0=$(date +%s%N)
ct systemctl stop magcald
stop_ns=$(( $(date +%s%N) - t0 ))
figure "systemctl_stop_s" "$(python3 -c "print(f'{$stop_ns / 1e9:.2f}')")"
((stop_ns < 2000000000)) || fail "systemctl stop took more than 2 s"
[[ $(prop magcald ExecMainStatus) == 0 && $(prop magcald Result) == success ]] ||
  fail "stop: status $(prop magcald ExecMainStatus), result $(prop magcald Result)"

step "persistence across restart"
ct systemctl start magcald
wait_for 15 "session gone after restart" \
  gives "$session" json "http://127.0.0.1:$port/sessions/$session" 'j["id"]'

step "upgrade: the package installed again over itself"
# The postinst's driver loading and udev trigger run where they cannot act (no CAP_SYS_MODULE,
# no udevd) without failing it, and its restart ends a collecting session as any restart does.
upgrade_session=$(api -X POST -H 'Content-Type: application/json' -d '{"label":"upgrade"}' \
  "http://127.0.0.1:$port/start" | python3 -c 'import json, sys; print(json.load(sys.stdin)["id"])')
[[ $(json "http://127.0.0.1:$port/sessions/$upgrade_session" 'j["state"]') == collecting ]] ||
  fail "the upgrade's session is not collecting"
pid_before=$(prop magcald MainPID)
ct dpkg --force-confold -i "/var/cache/$deb_name" >>"$work/apt.log" 2>&1 ||
  { tail -n 30 "$work/apt.log" >&2; fail "dpkg -i over the installed package failed"; }
[[ $(prop magcald MainPID) != "$pid_before" ]] || fail "the upgrade did not restart magcald"
wait_for 20 "magcald not active after the upgrade" is_active magcald
wait_for 15 "the session collecting across the upgrade was not stopped by the restart" \
  gives "stopped daemon_restart" json "http://127.0.0.1:$port/sessions/$upgrade_session" \
  'j["state"] + " " + j["stop_reason"]'
grep -qx "listen = 127.0.0.1:$port" "$root/etc/magcal/magcald.conf" ||
  fail "the upgrade replaced the edited config"

step "template unit, two instances"
plug_bridge bridge-a /dev/magcal-a
plug_bridge bridge-b /dev/magcal-b
ct systemctl start magcald@magcal-a.service magcald@magcal-b.service
for name in a b; do
  p=port_$name
  wait_for 15 "magcald@magcal-$name not connected" \
    gives True status_of "${!p}" 'j["device"]["connected"]'
  [[ $(status_of "${!p}" 'j["device"]["path"]') == /dev/magcal-$name ]] || fail "instance $name reads the wrong device"
  api -X POST -H 'Content-Type: application/json' -d "{\"label\":\"rig-$name\"}" "http://127.0.0.1:${!p}/start" >/dev/null
  ct test -d "/var/lib/magcal-magcal-$name/sessions" || fail "instance $name has no state dir of its own"
done
is_active magcald || fail "the main unit stopped when the instances started"

step "token as a credential: root-only, passed by LoadCredential="
# The packaged unit's DynamicUser cannot open a root-only file; systemd reads it and passes a
# copy. The boot above already started magcald.service with LoadCredential=magcal-token and no
# /etc/credstore/magcal-token: an absent credential does not stop a unit that names no token.
# magcald@magcal-c (no bridge) names it; first there is none to pass.
printf 'listen = 127.0.0.1:%s\ntoken-credential = magcal-token\n' "$port_c" >"$root/etc/magcal/magcal-c.conf"
ct systemctl start --no-block magcald@magcal-c.service
wait_for 15 "the missing credential was not refused naming LoadCredential=" sh -c \
  "nsenter -t $leader -a journalctl -u magcald@magcal-c -b --no-pager | grep -q 'systemd passed none.*LoadCredential=magcal-token'"
ct systemctl stop magcald@magcal-c.service
ct systemctl reset-failed magcald@magcal-c.service 2>/dev/null || true
ct install -d -m 0700 /etc/credstore
ct sh -c 'umask 077; echo container-token >/etc/credstore/magcal-token'
[[ $(ct stat -c '%U %a' /etc/credstore/magcal-token) == "root 600" ]] || fail "the credential file is not root's 0600"
ct systemctl start magcald@magcal-c.service
wait_for 15 "magcald@magcal-c not active with the credential" is_active magcald@magcal-c
code() { api -o /dev/null -w '%{http_code}' "$@" "http://127.0.0.1:$port_c/status"; }
[[ $(code) == 401 ]] || fail "a request without the token was not refused: $(code)"
[[ $(code -H 'Authorization: Bearer container-token') == 200 ]] ||
  fail "the credential's token was not taken: $(code -H 'Authorization: Bearer container-token')"
ct systemctl stop magcald@magcal-c.service

step "persistence across a container reboot"
ct systemctl poweroff --no-block
for _ in $(seq 300); do kill -0 "$nspawn_pid" 2>/dev/null || break; sleep 0.1; done
kill -0 "$nspawn_pid" 2>/dev/null && fail "the container did not power off in 30 s"
wait "$nspawn_pid" || true
nspawn_pid=""
boot
wait_for 20 "magcald not active after the reboot" is_active magcald
wait_for 15 "session gone after the reboot" \
  gives "$session" json "http://127.0.0.1:$port/sessions/$session" 'j["id"]'

step "purge keeps the sessions"
ct apt-get purge -y magcal >"$work/purge.log" 2>&1 ||
  { cat "$work/purge.log" >&2; fail "purge failed"; }
ct test ! -e /lib/systemd/system/magcald.service || fail "purge left the unit"
ct test ! -e /etc/magcal/magcald.conf || fail "purge left the conffile"
ct test -s "/var/lib/private/magcal/sessions/$session/session.json" ||
  fail "purge removed the sessions"
grep -q "kept the calibration sessions in /var/lib/private/magcal " "$work/purge.log" ||
  fail "purge did not say where the sessions were kept: $(cat "$work/purge.log")"

stop_container
figure "stage_s" "$(( ($(date +%s%N) - began) / 1000000000 ))"
echo "systemd container test passed"
