#!/usr/bin/env bash
# Soak test of magcald (not in CI): SOAK_SECONDS (default an hour) of the built-in simulator at
# 160 Hz with the page open in headless Chromium (tests/browser/hold_page.mjs: the real page,
# its /events stream, the new samples every 2 s (/samples?from=N), its redraws; it fails if the page
# errs or stops following) and a rig script polling /status every second, in sessions of
# SOAK_SESSION_SECONDS, each fitted at its end. Every 10 s the daemon's RSS, open fds and CPU
# time go into a CSV. At the end: sequence gaps must be 0, every session must have collected at
# the simulator's rate (within 2 %), every fit must succeed, and the min/max of RSS and fds are
# printed. The fd count may differ by the polling clients' in-flight connections (at most 2).
#
# A session keeps its samples in memory while it is the newest (24 bytes each, ~14 MB for an
# hour at 160 Hz), so within one session RSS grows by design; "flat" is judged across sessions,
# on the RSS at each session's start. glibc gives each HTTP worker thread (8) its own malloc
# arena, and each arena keeps the high-water mark of the /samples and /fit buffers that ran on
# it, so the first sessions step RSS up until every worker has served a big request (measured:
# +6 MB over 10 one-minute sessions, flat after the 7th; with MALLOC_ARENA_MAX=1, +1 MB after
# the first and flat). So the check is on the second half of the sessions: their start RSS
# must not grow by more than SOAK_RSS_GROWTH_KB (default 4096). Frames received per second
# (frames_ok over the run) must be the simulator's rate within 1 %.
#
#   SOAK_SECONDS=600 SOAK_SESSION_SECONDS=120 scripts/soak.sh
# Environment: MAGCALD (binary; default: build it in build/soak), SOAK_DIR (work dir, kept;
# default a fresh mktemp dir), SOAK_RATE_HZ (160), SOAK_PORT (0 = any free port), SOAK_PAGE
# (browser: needs /usr/bin/chromium, node and npm, as MAGCAL_WITH_BROWSER=1
# scripts/install-deps.sh installs them; curl: imitate the page's requests instead; default
# browser when chromium and node are there). MALLOC_ARENA_MAX=2 as in the unit, unless set.
set -euo pipefail
cd "$(dirname "$0")/.."

seconds=${SOAK_SECONDS:-3600}
session_seconds=${SOAK_SESSION_SECONDS:-600}
rate_hz=${SOAK_RATE_HZ:-160}
sample_period_s=10
rss_growth_limit_kb=${SOAK_RSS_GROWTH_KB:-4096}
work=${SOAK_DIR:-$(mktemp -d /tmp/magcal-soak-XXXXXX)}
mkdir -p "$work"

if [[ -z ${MAGCALD:-} ]]; then
  cmake -S . -B build/soak -DCMAKE_BUILD_TYPE=RelWithDebInfo -DMAGCAL_BUILD_TESTS=OFF \
    -DMAGCAL_BUILD_BENCH=OFF >/dev/null
  cmake --build build/soak --target magcald -j "${MAGCAL_JOBS:-2}" >/dev/null
  MAGCALD=build/soak/daemon/magcald
fi

pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
}
trap cleanup EXIT

MALLOC_ARENA_MAX=${MALLOC_ARENA_MAX:-2} "$MAGCALD" --device "sim:rate=$rate_hz" --state-dir "$work/state" \
  --listen "127.0.0.1:${SOAK_PORT:-0}" >"$work/magcald.log" 2>&1 &
daemon=$!
pids+=("$daemon")
port=
for _ in $(seq 100); do
  port=$(sed -n 's/.*listening on http:\/\/[^ ]*:\([0-9]*\).*/\1/p' "$work/magcald.log" | head -n1)
  [[ -n $port ]] && curl -fsS "http://127.0.0.1:$port/health" >/dev/null 2>&1 && break
  port=
  sleep 0.1
done
[[ -n $port ]] || { echo "magcald did not come up:" >&2; cat "$work/magcald.log" >&2; exit 1; }
base=http://127.0.0.1:$port
echo "soak: magcald pid $daemon on $base, ${seconds} s at ${rate_hz} Hz, sessions of" \
  "${session_seconds} s; work dir $work"

page_mode=${SOAK_PAGE:-}
if [[ -z $page_mode ]]; then
  if [[ -x /usr/bin/chromium ]] && command -v node >/dev/null && command -v npm >/dev/null; then
    page_mode=browser
  else
    page_mode=curl
    echo "soak: no chromium/node here: imitating the page with curl (SOAK_PAGE=curl)"
  fi
fi
page_pid=
case $page_mode in
  browser)
    # playwright-core from the browser test's lock file, installed once per work dir.
    npm_dir=$work/npm
    mkdir -p "$npm_dir"
    cp tests/browser/package.json tests/browser/package-lock.json tests/browser/hold_page.mjs \
      "$npm_dir/"
    [[ -d $npm_dir/node_modules/playwright-core ]] ||
      (cd "$npm_dir" && npm ci --prefer-offline --no-audit --no-fund --loglevel=error)
    node "$npm_dir/hold_page.mjs" --url "$base/" --seconds "$((seconds + 5))" \
      --report "$work/page.json" >"$work/page.log" 2>&1 &
    page_pid=$!
    pids+=("$page_pid")
    ;;
  curl)
    # The page's requests: one /events stream held open (reopened if it ends), /samples every 3 s.
    (while kill -0 "$daemon" 2>/dev/null; do
      curl -sN "$base/events" >/dev/null 2>&1 || true
      sleep 1
    done) &
    pids+=($!)
    (while sleep 3; do
      curl -fsS "$base/samples" -o /dev/null 2>>"$work/client-errors.log" ||
        echo "$(date -u +%FT%TZ) /samples failed" >>"$work/client-errors.log"
    done) &
    pids+=($!)
    ;;
  *)
    echo "soak: SOAK_PAGE must be browser or curl, not '$page_mode'" >&2
    exit 2
    ;;
esac
echo "soak: page: $page_mode"
# A rig script: /status every second.
(while sleep 1; do
  curl -fsS "$base/status" -o /dev/null 2>>"$work/client-errors.log" ||
    echo "$(date -u +%FT%TZ) /status failed" >>"$work/client-errors.log"
done) &
pids+=($!)

csv=$work/soak.csv
echo "elapsed_s,rss_kb,fds,cpu_s,session_samples,frames_ok,sequence_gaps" >"$csv"
clock_ticks=$(getconf CLK_TCK)
sample() {  # one CSV row from /proc and /status
  local elapsed=$1 rss fds ticks status
  rss=$(awk '/^VmRSS:/ {print $2}' "/proc/$daemon/status")
  fds=$(ls "/proc/$daemon/fd" | wc -l)
  ticks=$(awk '{sub(/.*\) /, ""); print $12 + $13}' "/proc/$daemon/stat")
  status=$(curl -fsS "$base/status")
  python3 - "$elapsed" "$rss" "$fds" "$ticks" "$clock_ticks" "$status" >>"$csv" <<'EOF'
import json, sys
elapsed, rss, fds, ticks, hz, text = sys.argv[1:]
s = json.loads(text)
session = s["session"] or {}
print(f'{elapsed},{rss},{fds},{int(ticks) / int(hz):.2f},{session.get("samples", 0)},'
      f'{s["counters"]["frames_ok"]},{s["counters"]["sequence_gaps"]}')
EOF
}

session_rss=$work/session-start-rss.txt
: >"$session_rss"
start_time=$(date +%s)
next_sample=0
session_started=-1
while true; do
  now=$(date +%s)
  elapsed=$((now - start_time))
  if ! kill -0 "$daemon" 2>/dev/null; then
    echo "soak: FAIL magcald died after ${elapsed} s" >&2
    tail -n 20 "$work/magcald.log" >&2
    exit 1
  fi
  if ((session_started >= 0 && (elapsed - session_started >= session_seconds || elapsed >= seconds))); then
    curl -fsS -X POST "$base/stop" >>"$work/sessions.jsonl" && echo >>"$work/sessions.jsonl"
    curl -sS -X POST "$base/fit" -o "$work/fit-$elapsed.json" -w '%{http_code}\n' >>"$work/fits.txt"
    session_started=-1
  fi
  ((elapsed >= seconds)) && break
  if ((session_started < 0)); then
    echo "$(awk '/^VmRSS:/ {print $2}' "/proc/$daemon/status")" >>"$session_rss"
    curl -fsS -X POST "$base/start" -d "{\"label\": \"soak $elapsed s\"}" -o /dev/null
    session_started=$elapsed
  fi
  if ((elapsed >= next_sample)); then
    sample "$elapsed"
    next_sample=$((next_sample + sample_period_s))
  fi
  sleep 1
done
sample "$elapsed"
final_status=$(curl -fsS "$base/status")
sessions=$(curl -fsS "$base/sessions")

python3 - "$csv" "$session_rss" "$final_status" "$work/sessions.jsonl" "$work/fits.txt" \
  "$rate_hz" "$rss_growth_limit_kb" <<'EOF'
import csv, json, sys
csv_path, rss_path, status_text, sessions_path, fits_path, rate, rss_limit = sys.argv[1:]
rows = list(csv.DictReader(open(csv_path)))
rss = [int(r["rss_kb"]) for r in rows]
fds = [int(r["fds"]) for r in rows]
status = json.loads(status_text)
gaps = status["counters"]["sequence_gaps"]
cpu_s = float(rows[-1]["cpu_s"])
elapsed = max(1, int(rows[-1]["elapsed_s"]))
starts = [int(line) for line in open(rss_path) if line.strip()]
stopped = [json.loads(line) for line in open(sessions_path) if line.strip()]
fits = [line.strip() for line in open(fits_path) if line.strip()]
print(f"soak: {elapsed} s, {len(rows)} samples of the daemon every 10 s")
print(f"soak: RSS min {min(rss)} kB, max {max(rss)} kB; fds min {min(fds)}, max {max(fds)}")
print(f"soak: RSS at each session start (kB): {starts}")
print(f"soak: CPU {cpu_s:.1f} s = {100 * cpu_s / elapsed:.2f} % of a core")
print(f"soak: frames_ok {status['counters']['frames_ok']}, sequence_gaps {gaps}, "
      f"bad_crc {status['counters']['bad_crc']}, bytes_discarded {status['counters']['bytes_discarded']}")
for s in stopped:
    print(f"soak: session {s['id']}: {s['samples']} samples at {s['rate_hz']} Hz")
print(f"soak: fits: {fits}")
failures = []
if gaps != 0: failures.append(f"sequence_gaps = {gaps}")
if max(fds) - min(fds) > 2: failures.append(f"fd count moved: {min(fds)}..{max(fds)}")
late = starts[len(starts) // 2:]
if len(late) > 1 and max(late) - late[0] > int(rss_limit):
    failures.append(f"RSS at session start grew by {max(late) - late[0]} kB over the second half")
span = int(rows[-1]["elapsed_s"]) - int(rows[0]["elapsed_s"])
received_hz = (int(rows[-1]["frames_ok"]) - int(rows[0]["frames_ok"])) / max(1, span)
print(f"soak: frames received {received_hz:.2f} per second (simulator {rate} Hz)")
if abs(received_hz - float(rate)) > 0.01 * float(rate):
    failures.append(f"received {received_hz:.2f} frames/s, not {rate}")
if any(code != "200" for code in fits): failures.append(f"a fit failed: {fits}")
for s in stopped:
    if abs(s["rate_hz"] - float(rate)) > 0.02 * float(rate):
        failures.append(f"session {s['id']} ran at {s['rate_hz']} Hz, not {rate}")
if failures:
    print("soak: FAIL " + "; ".join(failures))
    sys.exit(1)
print("soak: PASS")
EOF
if [[ -n $page_pid ]]; then
  # The page holder ends by itself 5 s after the soak's last step and judges what it saw.
  if ! wait "$page_pid"; then
    echo "soak: FAIL the page: $(cat "$work/page.log")"
    exit 1
  fi
  echo "soak: page: $(cat "$work/page.log")"
fi
if [[ -s $work/client-errors.log ]]; then
  echo "soak: client errors:" && cat "$work/client-errors.log"
  exit 1
fi
