#!/bin/sh
# help_lists_every_option.sh PROGRAM [ARGS...]: the program's --help lists its options (as the
# option table generates it), and the program accepts every option listed with the value arity
# shown: `--name VALUE --zzz-no-such-option` (or `--name --zzz-...` for a flag) must fail only
# on the unknown option -- exit 2, the unknown option named, the usage line printed. An option
# the program did not know, or whose value arity differed from --help, would be named instead.
# Nothing runs: the options are checked before any is applied.
set -u
bogus=--zzz-no-such-option
help=$("$@" --help) || { echo "FAIL: $* --help exited $?"; exit 1; }
rows=$(printf '%s\n' "$help" | sed -n 's/^  \(-h, \)\{0,1\}--\([a-z0-9-]*\)\( [^ ]*\)\{0,1\}\( .*\)\{0,1\}$/\2\3/p')
count=$(printf '%s\n' "$rows" | grep -c .)
if [ "$count" -lt 2 ]; then
  echo "FAIL: $* --help lists $count options:"; printf '%s\n' "$help"; exit 1
fi
err=$(mktemp)
trap 'rm -f "$err"' EXIT
check() {  # check WHAT ARGS...: exit 2, stderr names $bogus and has the usage line
  what=$1; shift
  "$@" >/dev/null 2>"$err"
  status=$?
  if [ "$status" -ne 2 ] || ! grep -q -- "unknown option '$bogus'" "$err" ||
     ! grep -qi "usage:" "$err"; then
    echo "FAIL: $what: exit $status, stderr:"; cat "$err"; failed=1
  fi
}
failed=0
check "an unknown option" "$@" "$bogus"
printf '%s\n' "$rows" | {
  failed=0
  while read -r name value; do
    if [ -n "$value" ]; then
      check "--$name $value" "$@" "--$name" x "$bogus"
    else
      check "--$name" "$@" "--$name" "$bogus"
    fi
  done
  exit $failed
} || failed=1
[ "$failed" -eq 0 ] && echo "ok: $count options of '$*' accepted as --help lists them"
exit $failed
