#!/usr/bin/env bash
# Runs a command in which arm64 programs execute like native ones, including the ones it starts
# itself (the end-to-end tests exec magcald, magcal and magcal-sim):
#   scripts/qemu-arm64-run.sh SYSROOT COMMAND [ARGS...]
# The command runs in a private user and mount namespace with its own binfmt_misc (Linux >= 6.7
# lets a user namespace mount one), where aarch64 ELF files are handed to qemu-aarch64-static and
# QEMU_LD_PREFIX points qemu at the sysroot's loader and libraries. The host's binfmt setup is
# neither needed nor touched, so this works in a CI container without it.
set -euo pipefail
sysroot=$(realpath "${1:?usage: qemu-arm64-run.sh SYSROOT COMMAND [ARGS...]}")
shift
qemu=$(command -v qemu-aarch64-static) || {
  echo "qemu-arm64-run: qemu-aarch64-static not found (Debian package qemu-user-static)" >&2
  exit 1
}
[[ -e $sysroot/lib/ld-linux-aarch64.so.1 ]] || {
  echo "qemu-arm64-run: $sysroot has no arm64 loader (lib/ld-linux-aarch64.so.1)" >&2
  exit 1
}

# The ELF header of a little-endian 64-bit aarch64 executable or shared object (e_machine 0xb7),
# and which of its bytes are compared; the same magic as Debian's /usr/lib/binfmt.d/qemu-aarch64.conf.
magic='\x7f\x45\x4c\x46\x02\x01\x01\x00\x00\x00\x00\x00\x00\x00\x00\x00\x02\x00\xb7\x00'
mask='\xff\xff\xff\xff\xff\xff\xff\x00\xff\xff\xff\xff\xff\xff\xff\xff\xfe\xff\xff\xff'
# F: the kernel opens qemu now, so it is found whatever the command's mount view later is.
rule=":magcal-aarch64:M::$magic:$mask:$qemu:F"

export QEMU_LD_PREFIX=$sysroot
# Inside: root of the new user namespace, free to mount binfmt_misc.
inside='
  set -euo pipefail
  mount -t binfmt_misc binfmt_misc /proc/sys/fs/binfmt_misc || {
    echo "qemu-arm64-run: cannot mount a private binfmt_misc (needs Linux >= 6.7 and user namespaces)" >&2
    exit 1
  }
  printf "%s" "$1" >/proc/sys/fs/binfmt_misc/register
  shift
  exec "$@"
'
if [[ $(id -u) -ne 0 ]]; then
  exec unshare --user --map-root-user --mount --fork -- bash -c "$inside" qemu-arm64-run "$rule" "$@"
fi
# As root, ids 0-65535 are mapped onto themselves rather than root alone, so that the tests that
# drop to nobody (setpriv, chown to 65534) can inside. util-linux's --map-users needs newuidmap
# (package uidmap); root may write the maps itself. The namespace is the unshare process's; its
# child waits for the maps (a /proc file's size is 0: it reads a line), then execs again, because an exec while its uid was still unmapped
# dropped its capabilities and one as the mapped root regains them.
unshare --user --mount --fork -- bash -c '
  until read -r _ </proc/self/uid_map && read -r _ </proc/self/gid_map; do sleep 0.01; done
  exec bash -c "$@"' qemu-arm64-run "$inside" qemu-arm64-run "$rule" "$@" &
holder=$!
own_ns=$(readlink /proc/self/ns/user)
until [[ $(readlink "/proc/$holder/ns/user" 2>/dev/null || echo gone) != "$own_ns" ]]; do
  kill -0 "$holder" 2>/dev/null || { wait "$holder"; exit; }
  sleep 0.01
done
echo "0 0 65536" >"/proc/$holder/uid_map"
echo "0 0 65536" >"/proc/$holder/gid_map"
wait "$holder"
