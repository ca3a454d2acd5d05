#!/usr/bin/env bash
# Whole-process benchmark with hyperfine: `magcal fit` against the numpy Li-Griffiths script on
# the same files (1e5 and 1e6 lines); peak memory with /usr/bin/time. hyperfine runs one
# program's runs back to back, so on a shared machine a load that changes meanwhile becomes a
# difference between them: fit/README.md "Speed" reports paired.sh, which interleaves the runs.
# Needs hyperfine and python3-numpy (install-deps.sh with MAGCAL_WITH_BENCH=1).
# usage: bench/fit/compare.sh [BUILD_DIR]   (default: build)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
build=${1:-build}
magcal=$build/programs/magcal
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for n in 100000 1000000; do
  /usr/bin/python3 "$here/make_samples.py" "$n" "$work/samples-$n.txt"
done
hyperfine --warmup 2 --runs 15 --export-markdown "$work/1e5.md" \
  -n magcal "$magcal fit $work/samples-100000.txt" \
  -n numpy-li-griffiths "/usr/bin/python3 $here/li_griffiths.py $work/samples-100000.txt"
hyperfine --warmup 1 --runs 10 --export-markdown "$work/1e6.md" \
  -n magcal "$magcal fit $work/samples-1000000.txt" \
  -n numpy-li-griffiths "/usr/bin/python3 $here/li_griffiths.py $work/samples-1000000.txt"
cat "$work/1e5.md" "$work/1e6.md"
for n in 100000 1000000; do
  /usr/bin/time -f "magcal fit $n lines: peak RSS %M KiB, %e s" "$magcal" fit "$work/samples-$n.txt" >/dev/null
  /usr/bin/time -f "numpy $n lines: peak RSS %M KiB, %e s" /usr/bin/python3 "$here/li_griffiths.py" "$work/samples-$n.txt" >/dev/null
done
