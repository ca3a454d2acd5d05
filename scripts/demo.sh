#!/usr/bin/env bash
# The main job, start to finish: installs what it needs, builds, starts magcald on its built-in
# simulated sensor (a bridge behind a pseudo-tty, so the real serial path runs), runs a session
# while the simulated device is turned, stops, fits, and prints the result.
#   MAGCAL_DEMO_SECONDS  how long to collect (default 20)
#   MAGCAL_DEMO_PORT     HTTP port (default: a free one, which magcald picks and logs)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${MAGCAL_DEMO_SECONDS:-20}
# Unasked, port 0: the kernel picks a free port as magcald binds it, so the demo never meets the
# packaged service (8750) or anyone else's daemon, and no check-then-bind race is left.
port=${MAGCAL_DEMO_PORT:-0}
# An asked port someone already listens on: say so before installing or building anything (bash's
# /dev/tcp connects and closes, it sends no request to that listener).
if [[ $port != 0 ]] && (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null; then
  echo "demo: port $port on 127.0.0.1 is already taken by another program; the demo needs its" \
    "own daemon: set MAGCAL_DEMO_PORT to a free port, or leave it unset to get one" >&2
  exit 1
fi
scripts/install-deps.sh demo
echo "== building (first time: a few minutes)" >&2
mkdir -p build
if ! { cmake -S . -B build/demo -DCMAKE_BUILD_TYPE=Release -DMAGCAL_BUILD_TESTS=OFF -DMAGCAL_BUILD_BENCH=OFF &&
  cmake --build build/demo -j "$(nproc)" --target magcald magcal; } >build/demo.log 2>&1; then
  tail -n 40 build/demo.log >&2
  echo "build failed; the whole log is build/demo.log" >&2
  exit 1
fi

state=$(mktemp -d)
# The simulated HMC5883L at its default gain (1090 LSB/G) in a 48 µT field, a mid-latitude Earth's.
build/demo/daemon/magcald --device sim:rate=160 --listen "127.0.0.1:$port" --state-dir "$state" \
  2>"$state/magcald.log" &
daemon=$!
trap 'kill $daemon 2>/dev/null; wait $daemon 2>/dev/null; rm -rf "$state"' EXIT
# Up means: our daemon still runs, it said where it listens, and the daemon answering there serves
# our state dir (another one could hold the port, or take it after ours failed to bind).
ours='import json, sys
sys.exit(json.load(sys.stdin)["storage"]["state_dir"] != sys.argv[1])'
api=""
for _ in $(seq 100); do
  if ! kill -0 "$daemon" 2>/dev/null; then
    echo "demo: magcald exited before serving (its log follows)" >&2
    cat "$state/magcald.log" >&2
    exit 1
  fi
  if [[ -z $api ]]; then
    bound=$(grep -o 'listening on http://127\.0\.0\.1:[0-9]*' "$state/magcald.log" | head -n 1 || true)
    [[ -n $bound ]] && api=${bound#listening on }
  fi
  if [[ -n $api ]] && curl -sf "$api/status" | python3 -c "$ours" "$state" 2>/dev/null; then
    break
  fi
  sleep 0.1
done
if [[ -z $api ]] || ! curl -sf "$api/status" | python3 -c "$ours" "$state" 2>/dev/null; then
  echo "demo: no answer from our own magcald (state dir $state) on ${api:-its port}" >&2
  cat "$state/magcald.log" >&2
  exit 1
fi

echo "== magcald is up on $api (simulated HMC5883L at 160 Hz); starting a session" >&2
curl -sf -X POST "$api/start" -d '{"label": "demo"}' >/dev/null
progress='import json, sys
s = json.load(sys.stdin)["session"]
print("  %6d samples  %6.1f Hz  coverage %5.1f %%" % (s["samples"], s["rate_hz"], 100 * s["coverage"]["fraction"]))'
for ((i = 1; i <= seconds; i++)); do
  sleep 1
  curl -sf "$api/status" | python3 -c "$progress" >&2
done
curl -sf -X POST "$api/stop" >/dev/null
echo "== stopped; fitting" >&2
code=$(curl -s -X POST "$api/fit" -o "$state/fit.json" -w '%{http_code}')
if [[ $code != 200 ]]; then
  echo "== the fit was refused (HTTP $code):" >&2
  cat "$state/fit.json" >&2
  exit 1
fi
curl -sf "$api/result" | python3 -m json.tool
python3 - "$state/fit.json" <<'PY' >&2
import json, sys
r = json.load(open(sys.argv[1]))
c, v, q = r["calibration"], r["verification"], r["quality"]
print("== calibrated C = K (m - b)")
units = r.get("units", "counts")
print("   b =", [round(x, 3) for x in c["b"]], units, f"   field {c['field_radius']:.2f} {units}")
for row in c["K"]:
    print("   K |", "  ".join(f"{x: .3e}" for x in row))
print(f"   verification: center {[round(x, 4) for x in v['center']]}, radius {v['radius']:.4f}, radius std {v['radius_std']:.2e}")
print(f"   verdict: {q['verdict']}", "".join(f"\n   - {i['code']}: {i['message']}" for i in q["issues"]))
PY
