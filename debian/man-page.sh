#!/bin/sh
# Writes PROGRAM's man page from its --help (help2man), so the page cannot drift from the code.
# A program whose --help lists "commands:" (magcal) gets a section per command holding that
# command's own --help, where its options are: help2man reads only the top-level --help.
#   man-page.sh PROGRAM SUMMARY VERSION OUT.1
# Used by debian/rules and by the test that builds the pages (tests/scripts/man_page_test.cpp).
set -eu
[ $# -eq 4 ] || { echo "usage: $0 PROGRAM SUMMARY VERSION OUT.1" >&2; exit 2; }
program=$1 summary=$2 version=$3 out=$4
include=$out.h2m
included=

# The commands are the indented first words of the lines after "commands:" up to a blank line.
commands=$("$program" --help | sed -n '/^commands:$/,/^$/s/^  \([a-z][a-z0-9-]*\) .*/\1/p')
if [ -n "$commands" ]; then
  included=--include=$include  # help2man refuses an empty include file
  printf '[COMMANDS]\n' >"$include"
  for command in $commands; do
    printf '.SS "%s %s"\n.nf\n' "$(basename "$program")" "$command" >>"$include"
    # Roff: a backslash is \e, and a line may not start with a control character.
    "$program" "$command" --help | sed -e 's/\\/\\e/g' -e "s/^[.']/\\\\\\&&/" >>"$include"
    printf '.fi\n' >>"$include"
  done
fi
help2man --no-info --no-discard-stderr --version-string="$version" --name="$summary" \
  $included --output="$out" "$program"
rm -f "$include"
