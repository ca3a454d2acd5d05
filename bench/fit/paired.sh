#!/usr/bin/env bash
# Paired, interleaved whole-process benchmark of `magcal fit` against the numpy Li-Griffiths
# script, a plain C least-squares program (plain_lsq.c, compiled here with `cc -O2`) and, when
# given, an older magcal binary, on the same files. Each round runs every program once, in an
# order that rotates per round, so a shared machine's load falls on all of them alike; the
# figures are medians over the rounds of /usr/bin/time's wall, CPU (user + sys, 10 ms steps) and
# peak RSS, and, when perf is installed, perf stat's task-clock of the program alone (CPU in ms,
# a second run right after), with the load average before and after. hyperfine (compare.sh)
# runs one program's runs back to back, which a load that changes by the minute turns into a
# difference.
# Needs python3-numpy (install-deps.sh with MAGCAL_WITH_BENCH=1). Figures: fit/README.md "Speed".
# usage: bench/fit/paired.sh [BUILD_DIR] [ROUNDS] [OLD_MAGCAL]   (default: build 11)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
build=${1:-build}
rounds=${2:-11}
old=${3:-}
magcal=$build/programs/magcal
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
py=/usr/bin/python3  # Debian's, which has python3-numpy
perf=$(command -v perf || true)
# The plain C peer built as its user would: the system compiler, -O2, no other flags.
"${CC:-cc}" -std=c11 -O2 -o "$work/plain_lsq" "$here/plain_lsq.c" -lm

names=(magcal numpy plainc)
[[ -n "$old" ]] && names+=(magcal-old)
# Sets `cmd` to the command line of program `name` on `file` (an array: paths may hold spaces).
command_of() {  # name file
  case $1 in
    magcal) cmd=("$magcal" fit "$2") ;;
    magcal-old) cmd=("$old" fit "$2") ;;
    numpy) cmd=("$py" "$here/li_griffiths.py" "$2") ;;
    plainc) cmd=("$work/plain_lsq" "$2") ;;
  esac
}

median() { sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }

for n in 100000 1000000; do
  file=$work/samples-$n.txt
  "$py" "$here/make_samples.py" "$n" "$file"
  for name in "${names[@]}"; do  # warm the cache
    command_of "$name" "$file"
    "${cmd[@]}" >/dev/null
  done
  load_before=$(cut -d' ' -f1-3 /proc/loadavg)
  for ((round = 0; round < rounds; round++)); do
    count=${#names[@]}
    for ((k = 0; k < count; k++)); do
      name=${names[$(((round + k) % count))]}
      command_of "$name" "$file"
      /usr/bin/time -f "%e %U %S %M" -o "$work/t" "${cmd[@]}" >/dev/null
      if [[ -n "$perf" ]]; then
        # The program alone, run again: /usr/bin/time under perf adds its own ~3 ms.
        "$perf" stat -x, -e task-clock -o "$work/p" -- "${cmd[@]}" >/dev/null
        awk -F, '/task-clock/ {print $1}' "$work/p" >>"$work/$name-$n.task"
      fi
      read -r wall user sys rss <"$work/t"
      echo "$wall" >>"$work/$name-$n.wall"
      echo "$user $sys" | awk '{print $1 + $2}' >>"$work/$name-$n.cpu"
      echo "$rss" >>"$work/$name-$n.rss"
    done
    for peer in numpy plainc; do
      paste <(tail -n1 "$work/magcal-$n.wall") <(tail -n1 "$work/$peer-$n.wall") |
        awk '{print ($2 > 0) ? $1 / $2 : "inf"}' >>"$work/ratio-$peer-$n"
    done
  done
  load_after=$(cut -d' ' -f1-3 /proc/loadavg)
  echo "== $n lines, $rounds rounds, load average before $load_before, after $load_after"
  for name in "${names[@]}"; do
    printf '%-11s wall %6.3f s  cpu %6.3f s  peak RSS %6.1f MB\n' "$name" \
      "$(median <"$work/$name-$n.wall")" "$(median <"$work/$name-$n.cpu")" \
      "$(median <"$work/$name-$n.rss" | awk '{print $1 / 1024}')"
    if [[ -n "$perf" ]]; then
      printf '%-11s task-clock %.1f ms\n' "$name" "$(median <"$work/$name-$n.task")"
    fi
  done
  for peer in numpy plainc; do
    awk -v p="$peer" -v a="$(median <"$work/magcal-$n.wall")" -v b="$(median <"$work/$peer-$n.wall")" \
      -v c="$(median <"$work/magcal-$n.cpu")" -v d="$(median <"$work/$peer-$n.cpu")" \
      -v r="$(median <"$work/ratio-$peer-$n")" \
      'BEGIN {printf "magcal / %s: wall %.3f (median of the rounds\x27 ratios %.3f), cpu %.3f\n", p, a / b, r, c / d}'
    # task-clock in ms: the only figure finer than /usr/bin/time's 10 ms steps at 1e5 lines.
    if [[ -n "$perf" ]]; then
      awk -v p="$peer" -v a="$(median <"$work/magcal-$n.task")" -v b="$(median <"$work/$peer-$n.task")" \
        'BEGIN {printf "magcal / %s: task-clock %.3f\n", p, a / b}'
    fi
  done
done
