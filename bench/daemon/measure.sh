#!/usr/bin/env bash
# magcald's figures, as reported in the daemon's notes (not a CI test: speed is measured, never
# asserted):
#   1. CPU use at 160 Hz: /proc/PID/stat utime+stime over CPU_SECONDS of a collecting session
#   2. wrk against /status and /result while the simulator streams at 160 Hz, then at full speed
#      (rate=0: as fast as the pty takes frames); sequence_gaps must stay 0
# Usage: bench/daemon/measure.sh BUILD_DIR   (CPU_SECONDS=60 WRK_SECONDS=20 by default)
set -euo pipefail
build=${1:?usage: $0 BUILD_DIR}
magcald=$build/daemon/magcald
cpu_seconds=${CPU_SECONDS:-60}
wrk_seconds=${WRK_SECONDS:-20}
state=$(mktemp -d)
pid=
trap '[[ -n $pid ]] && kill $pid 2>/dev/null; rm -rf "$state"' EXIT

start() {  # start DEVICE PORT
  "$magcald" --device "$1" --listen "127.0.0.1:$2" --state-dir "$state/$2" 2>"$state/$2.log" &
  pid=$!
  for _ in $(seq 50); do curl -sf "127.0.0.1:$2/health" >/dev/null && return; sleep 0.1; done
  cat "$state/$2.log" >&2; exit 1
}
counters() { curl -s "127.0.0.1:$1/status" | python3 -c 'import json,sys; c=json.load(sys.stdin)["counters"]; print("frames_ok", c["frames_ok"], " sequence_gaps", c["sequence_gaps"], " bad_crc", c["bad_crc"])'; }

port=18790
start sim:rate=160 $port
curl -sf -X POST "127.0.0.1:$port/start" >/dev/null
sleep 1
ticks=$(getconf CLK_TCK)
before=$(awk '{print $14 + $15}' /proc/$pid/stat)
sleep "$cpu_seconds"
after=$(awk '{print $14 + $15}' /proc/$pid/stat)
echo "== CPU at 160 Hz: $(python3 -c "print(f'{100 * ($after - $before) / $ticks / $cpu_seconds:.2f}')") % of a core over $cpu_seconds s (load average: $(cut -d' ' -f1-3 /proc/loadavg))"
grep VmRSS /proc/$pid/status
curl -sf -X POST "127.0.0.1:$port/fit" >/dev/null
for path in /status /result; do
  echo "== wrk $path, sim at 160 Hz"
  wrk -t2 -c16 -d"${wrk_seconds}s" --latency "http://127.0.0.1:$port$path" | grep -E "Requests/sec|50%|99%|Non-2xx|Socket errors"
done
counters $port
kill $pid; wait $pid 2>/dev/null || true; pid=

port=18791
start sim:rate=0 $port
echo "== wrk /status, sim at full speed (rate=0)"
wrk -t2 -c16 -d"${wrk_seconds}s" --latency "http://127.0.0.1:$port/status" | grep -E "Requests/sec|50%|99%|Non-2xx|Socket errors"
counters $port
