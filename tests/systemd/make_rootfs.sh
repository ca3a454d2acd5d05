#!/usr/bin/env bash
# make_rootfs.sh CACHE_DIR -> prints the path of a Debian 12 root tarball for systemd-nspawn.
# The root is made once with debootstrap (minutes) and cached as a tarball named by the hash of
# its package list and suite, so a changed list makes a new root and an unchanged one is reused.
# The mirror is the one apt on this machine is configured with (no host is named here).
set -euo pipefail
cache=${1:?usage: make_rootfs.sh CACHE_DIR}
suite=bookworm
# What the booted system needs beyond minbase: systemd as PID 1, dbus for systemctl, and the
# runtime libraries a magcal .deb depends on arrive through apt install ./magcal_*.deb itself.
packages=systemd,systemd-sysv,dbus,libstdc++6,procps
key=$(printf '%s\n' "$suite" "$packages" | sha256sum | cut -c1-16)
tarball=$cache/debian12-$key.tar
if [[ -s $tarball ]]; then
  echo "$tarball"
  exit 0
fi

mirror() {  # first http(s) URI of a deb line for Debian (not -security) in apt's sources
  local uri
  uri=$(awk '/^URIs:/ {for (i = 2; i <= NF; i++) print $i}' /etc/apt/sources.list.d/*.sources 2>/dev/null |
    grep -v security | head -n 1 || true)
  if [[ -z $uri && -r /etc/apt/sources.list ]]; then
    uri=$(awk '$1 == "deb" && $0 !~ /security/ {for (i = 2; i <= NF; i++) if ($i ~ /^https?:/) {print $i; exit}}' \
      /etc/apt/sources.list)
  fi
  [[ -n $uri ]] || { echo "make_rootfs: no Debian mirror found in apt's sources" >&2; exit 1; }
  echo "$uri"
}

mkdir -p "$cache"
work=$(mktemp -d "$cache/rootfs.XXXXXX")
trap 'rm -rf "$work"' EXIT
echo "make_rootfs: debootstrap $suite from $(mirror) (a few minutes; cached as $tarball)" >&2
debootstrap --variant=minbase --include="$packages" "$suite" "$work/root" "$(mirror)" >"$work/log" 2>&1 ||
  { tail -n 30 "$work/log" >&2; exit 1; }
# The container shares the host's network: no networkd/resolved to start, and a machine-id made
# at first boot.
rm -f "$work/root/etc/machine-id"
tar -C "$work/root" -cf "$work/root.tar" .
mv "$work/root.tar" "$tarball"
echo "$tarball"
