#!/usr/bin/env bash
# ctest entry of the browser test: installs playwright-core from the committed lock file into
# the build dir (npm ci; skipped when that lock is already installed, so it also runs offline),
# then runs test.mjs against the given magcald.
#   run.sh MAGCALD_PATH MAGCAL_SIM_PATH BUILD_DIR
set -euo pipefail
magcald=$1
magcal_sim=$2
build_dir=$3
src=$(cd "$(dirname "$0")" && pwd)
work=$build_dir/npm
mkdir -p "$work"
cp "$src/package.json" "$src/package-lock.json" "$src/test.mjs" "$work/"
stamp=$work/node_modules/.magcal-installed-lock
if ! cmp -s "$src/package-lock.json" "$stamp"; then
  (cd "$work" && npm ci --prefer-offline --no-audit --no-fund --loglevel=error)
  cp "$src/package-lock.json" "$stamp"
fi
cd "$work"
exec node test.mjs --magcald "$magcald" --magcal-sim "$magcal_sim" --out "$build_dir/artifacts"
