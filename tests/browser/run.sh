#!/usr/bin/env bash
# ctest entry of the browser test: installs playwright-core from the committed lock file into
# the build dir (npm ci; skipped when that lock is already installed, so it also runs offline),
# then runs test.mjs against the given magcald.
#   run.sh MAGCALD_PATH MAGCAL_SIM_PATH BUILD_DIR
set -euo pipefail
magcald=$1
magcal_sim=$2
build_dir=$3
src=$(cd "${0%/*}" && pwd)
# Not skipped when they are missing (the test command installs them, and a test that quietly does
# not run proves nothing): said, with what installs them.
for need in node npm /usr/bin/chromium; do
  command -v "$need" >/dev/null || {
    echo "browser_page needs $need: Debian's nodejs, npm and chromium, which" \
      "scripts/install-deps.sh installs with MAGCAL_WITH_BROWSER=1 (scripts/test.sh sets it)" >&2
    exit 1
  }
done
work=$build_dir/npm
mkdir -p "$work"
cp "$src/package.json" "$src/package-lock.json" "$src/test.mjs" "$src/pty_bridge.py" "$work/"
stamp=$work/node_modules/.magcal-installed-lock
if ! cmp -s "$src/package-lock.json" "$stamp"; then
  (cd "$work" && npm ci --prefer-offline --no-audit --no-fund --loglevel=error)
  cp "$src/package-lock.json" "$stamp"
fi
cd "$work"
exec node test.mjs --magcald "$magcald" --magcal-sim "$magcal_sim" --out "$build_dir/artifacts"
