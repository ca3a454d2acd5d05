#!/usr/bin/env bash
# The arm64 .deb, built and checked (the last step of scripts/arm64-stage.sh):
#   scripts/arm64-deb.sh BUILD_DIR          (the arm64 stage's: BUILD_DIR/sysroot, its compiles)
# dpkg-buildpackage -a arm64 on a copy of the tree (tests/systemd/build_deb.sh), against the
# sysroot and its own dpkg database (scripts/arm64-sysroot.sh), never :arm64 packages installed
# here. Then it fails loudly unless:
#   - the package's Architecture is arm64 and every ELF file in it is AArch64;
#   - its Depends names the same packages as the amd64 .deb's (versions may differ);
#   - every library each program NEEDS, and its loader, is a file of a Depends package in the
#     sysroot's database;
#   - its man pages (help2man, which ran the arm64 programs under qemu) equal the amd64 ones;
#   - the packaged magcald, magcal, magcal-client (itself and through `magcal run`) and
#     magcal-sim answer --help and --version under qemu with the sysroot.
# The amd64 .deb is the systemd stage's (cached in build/ci/tests/systemd), or made here.
set -euo pipefail
cd "$(dirname "$0")/.."
build=$(realpath "${1:?usage: arm64-deb.sh BUILD_DIR}")
sysroot=$build/sysroot/root
admin=$sysroot/var/lib/dpkg
fail() {
  echo "arm64-deb: $*" >&2
  exit 1
}

began=$SECONDS
deb=$(MAGCAL_ARM64_SYSROOT=$sysroot tests/systemd/build_deb.sh "$PWD" "$build/deb" arm64)
amd64_deb=$(tests/systemd/build_deb.sh "$PWD" build/ci/tests/systemd)
echo "arm64-deb: $deb ($((SECONDS - began)) s)"

arch=$(dpkg-deb -f "$deb" Architecture)
[[ $arch == arm64 ]] || fail "Architecture is '$arch', not arm64"

unpacked=$(mktemp -d)
trap 'rm -rf "$unpacked"' EXIT
mkdir "$unpacked"/{arm64,amd64}
dpkg-deb -x "$deb" "$unpacked/arm64"
dpkg-deb -x "$amd64_deb" "$unpacked/amd64"

# The ELF files by their magic number, whatever their name or place.
elves=()
while IFS= read -r -d '' f; do
  [[ $(head -c 4 "$f" | od -An -c | tr -d ' ') == 177ELF ]] && elves+=("$f")
done < <(find "$unpacked/arm64" -type f -print0)
((${#elves[@]} >= 4)) || fail "only ${#elves[@]} ELF files in the package (magcald, magcal, magcal-client, magcal-sim)"
for f in "${elves[@]}"; do
  machine=$(readelf -h "$f" | sed -n 's/^ *Machine: *//p')
  [[ $machine == AArch64 ]] || fail "${f#"$unpacked"/arm64} is for '$machine', not AArch64"
done

# Package names of a Depends field: alternatives split, versions and arch qualifiers dropped.
names() { tr ',|' '\n' | sed -e 's/(.*)//' -e 's/:.*//' -e 's/ //g' | sed '/^$/d' | sort -u; }
depends=$(dpkg-deb -f "$deb" Depends | names)
amd64_depends=$(dpkg-deb -f "$amd64_deb" Depends | names)
if [[ $depends != "$amd64_depends" ]]; then
  diff -u <(echo "$amd64_depends") <(echo "$depends") >&2 || true
  fail "Depends names other packages than the amd64 .deb's (above: amd64 -, arm64 +)"
fi

# Which packages of the sysroot's database hold a file (dpkg-query --search PATTERN).
owners() { DPKG_ADMINDIR=$admin dpkg-query --search "$1" 2>/dev/null | sed 's/: .*//' | names; }
for f in "${elves[@]}"; do
  wanted=$(readelf -d "$f" | sed -n 's/.*(NEEDED).*\[\(.*\)\]/\1/p')
  loader=$(readelf -l "$f" | sed -n 's/.*interpreter: \(.*\)\]/\1/p')
  for lib in $wanted ${loader:+"$sysroot$loader"}; do
    [[ $lib == /* ]] || lib="*/$lib"
    providers=$(owners "$lib")
    [[ -n $providers ]] || fail "${f#"$unpacked"/arm64} needs $lib, which no sysroot package holds"
    comm -12 <(echo "$providers") <(echo "$depends") | grep -q . ||
      fail "${f#"$unpacked"/arm64} needs $lib, from $(echo "$providers" | xargs), which Depends lacks"
  done
done

man=usr/share/man/man1
for page in "$unpacked/amd64/$man"/*.1.gz; do
  name=${page##*/}
  [[ -f $unpacked/arm64/$man/$name ]] || fail "no $man/$name in the arm64 package"
  diff -u <(zcat "$page") <(zcat "$unpacked/arm64/$man/$name") >&2 ||
    fail "$man/$name differs from the amd64 package's (above)"
done

run() { scripts/qemu-arm64-run.sh "$sysroot" "$@"; }
bin=$unpacked/arm64/usr/bin
for program in "$bin/magcald" "$bin/magcal" "$bin/magcal-sim"; do
  version=$(run "$program" --version) || fail "${program##*/} --version failed under qemu"
  [[ $version == *"$(dpkg-deb -f "$deb" Version)"* ]] ||
    fail "${program##*/} --version says '$version', the package is $(dpkg-deb -f "$deb" Version)"
  run "$program" --help >/dev/null || fail "${program##*/} --help failed under qemu"
done
# magcal execs magcal-client from the package's libexec: the one program linking cpp-httplib.
run "$bin/magcal" run --help >/dev/null || fail "magcal run --help (magcal-client) failed under qemu"
client=$(find "$unpacked/arm64" -name magcal-client -type f | head -n1)
[[ -n $client ]] || fail "no magcal-client in the arm64 package"
version=$(run "$client" --version) || fail "magcal-client --version failed under qemu"
[[ $version == *"$(dpkg-deb -f "$deb" Version)"* ]] ||
  fail "magcal-client --version says '$version', the package is $(dpkg-deb -f "$deb" Version)"
run "$client" --help >/dev/null || fail "magcal-client --help failed under qemu"

echo "arm64-deb: Architecture arm64, ${#elves[@]} AArch64 ELF files, Depends as amd64's:" \
  "$(echo "$depends" | xargs); every NEEDED library in a Depends package; man pages as amd64's;" \
  "magcald, magcal, magcal-client, magcal-sim run under qemu"
