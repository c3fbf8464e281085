#!/usr/bin/env bash
# .ci/vcan_vm.sh - run a command inside a small VM that has a real SocketCAN vcan0.
#
# This machine's kernel has no CAN support; a stock Debian kernel has it as
# modules.  We boot that kernel with virtme-ng (qemu, software emulation, no
# KVM) with the host's file system shared in read-only, create vcan0 and run
# the command from the current directory with the host's python3.
#
# Usage:
#   bash .ci/vcan_vm.sh [--install | --no-install] -- <command...>
#   e.g. bash .ci/vcan_vm.sh --install -- python3 -m pytest tests/vm -q -rs </dev/null
#
#   --install      install/refresh the VM prerequisites first (idempotent).
#                  Without it they are installed only if something is missing.
#   --no-install   never install; missing prerequisites -> VCAN VM SKIPPED.
#
# Prerequisites installed (log: $VCAN_VM_LOGDIR/install.log):
#   apt: qemu-system-x86 linux-image-amd64 busybox-static kmod iproute2 can-utils
#   pip: virtme-ng   (into the same python3 that runs the tests)
#
# Inside the VM:
#   modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0
#   cd "$PWD" (the current host directory, mounted read-write into the guest
#   so reports written by the command, e.g. --junitxml, land on the host);
#   PATH starts with the host python3's bin dir (pyenv/venv interpreter and
#   its site-packages); HOUND_VCAN=vcan0; PYTHONPATH passed through;
#   other host variables are passed only if listed in VCAN_VM_PASS_ENV.
#   The rest of the guest file system is the host's, read-only, with
#   throw-away overlays on /tmp, /var, /etc, ...
#
# Exit status:
#   <n>   the VM booted: the inner command's exit status (0 = pass, non-zero =
#         tests failed).  124 if the command overran VCAN_VM_TIMEOUT; 255 if
#         the VM died while the command was running (e.g. kernel panic).
#   0     the VM could NOT boot (prerequisites missing / install failed, no
#         kernel, vng crashed, no sign of the guest within VCAN_VM_BOOT_TIMEOUT,
#         vcan could not be created): a loud "VCAN VM SKIPPED: <reason>" banner
#         is printed.  Project policy: the VM step fails CI when its tests fail
#         and only skips, loudly, when the VM cannot boot.
#   77    same as the previous case but with HOUND_VM_OPTIONAL=0 (make an
#         unbootable VM a hard failure).
#   2     usage error.
#
# Environment knobs:
#   HOUND_VM_OPTIONAL     1 (default): boot failure -> exit 0; 0: -> exit 77
#   VCAN_VM_TIMEOUT       overall limit for the VM in seconds (default 900)
#   VCAN_VM_BOOT_TIMEOUT  seconds until the guest must have started (default 300)
#   VCAN_VM_KERNEL        kernel image to boot (default: newest /boot/vmlinuz-*)
#   VCAN_VM_CPUS / VCAN_VM_MEMORY   (default 2 / 2G)
#   VCAN_VM_LOGDIR        where install.log and vm.log (the last run's VM output)
#                         go (default /tmp/vcan_vm)
#   VCAN_VM_PASS_ENV      space-separated host variable names to export in the guest
#
# Works with no terminal and no stdin (CI: `bash .ci/vcan_vm.sh -- ... </dev/null`).
# Note: vng's qemu re-opens /proc/self/fd/1 and /2 separately; when both point
# at one regular file (`> out.txt 2>&1`) the guest's stderr overwrites its
# stdout.  This script therefore always gives vng a pipe (tee into vm.log).

set -u -o pipefail

APT_PKGS=(qemu-system-x86 linux-image-amd64 busybox-static kmod iproute2 can-utils)
PIP_PKGS=(virtme-ng)

LOGDIR=${VCAN_VM_LOGDIR:-/tmp/vcan_vm}
TOTAL_TIMEOUT=${VCAN_VM_TIMEOUT:-900}
BOOT_TIMEOUT=${VCAN_VM_BOOT_TIMEOUT:-300}
CPUS=${VCAN_VM_CPUS:-2}
MEMORY=${VCAN_VM_MEMORY:-2G}
IFACE=vcan0

log() { printf 'vcan_vm: %s\n' "$*" >&2; }

skip() {
    local reason=$1 code=0
    [ "${HOUND_VM_OPTIONAL:-1}" = 0 ] && code=77
    {
        echo
        echo "########################################################################"
        echo "########################################################################"
        echo "###"
        echo "###  VCAN VM SKIPPED: $reason"
        echo "###"
        echo "###  The vcan VM could not boot, so the real-SocketCAN tests did NOT run."
        echo "###  Logs: $LOGDIR/  (exit $code; HOUND_VM_OPTIONAL=${HOUND_VM_OPTIONAL:-1})"
        echo "###"
        echo "########################################################################"
        echo "########################################################################"
        echo
    } >&2
    exit "$code"
}

usage() { sed -n '2,20p' "$0" >&2; exit 2; }

# ---------------------------------------------------------------- arguments
do_install=auto
while [ $# -gt 0 ]; do
    case $1 in
        --install) do_install=yes; shift ;;
        --no-install) do_install=no; shift ;;
        -h|--help) usage ;;
        --) shift; break ;;
        *) log "unknown option: $1"; usage ;;
    esac
done
[ $# -gt 0 ] || { log "no command given"; usage; }

mkdir -p "$LOGDIR" || { echo "vcan_vm: cannot create $LOGDIR" >&2; exit 2; }

PYTHON=${VCAN_VM_PYTHON:-python3}
PY_EXE=$("$PYTHON" -c 'import sys; print(sys.executable)' 2>/dev/null) \
    || skip "no working $PYTHON on the host"
PY_BIN=$(dirname "$PY_EXE")

# ------------------------------------------------------------- prerequisites
have_kernel() { compgen -G '/boot/vmlinuz-*' >/dev/null; }

missing_prereqs() {
    local miss=() p
    for p in "${APT_PKGS[@]}"; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || miss+=("$p")
    done
    command -v vng >/dev/null 2>&1 || [ -x "$PY_BIN/vng" ] || miss+=(virtme-ng)
    have_kernel || miss+=("/boot/vmlinuz-*")
    echo "${miss[*]}"
}

install_prereqs() {
    local t0=$SECONDS ilog=$LOGDIR/install.log
    : >"$ilog"
    export DEBIAN_FRONTEND=noninteractive
    local need_apt=()
    for p in "${APT_PKGS[@]}"; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || need_apt+=("$p")
    done
    if [ ${#need_apt[@]} -gt 0 ]; then
        if ! command -v apt-get >/dev/null 2>&1; then
            echo "apt-get not available" >>"$ilog"; return 1
        fi
        { apt-get update -q && apt-get install -y -q "${APT_PKGS[@]}"; } </dev/null >>"$ilog" 2>&1 || return 1
    fi
    "$PYTHON" -m pip install -q --disable-pip-version-check "${PIP_PKGS[@]}" </dev/null >>"$ilog" 2>&1 || return 1
    echo "vcan_vm: prerequisites ok in $((SECONDS - t0))s (apt: ${need_apt[*]:-nothing new}; pip: ${PIP_PKGS[*]}; log $ilog)" >&2
}

missing=$(missing_prereqs)
if [ "$do_install" = yes ] || { [ "$do_install" = auto ] && [ -n "$missing" ]; }; then
    install_prereqs || skip "installing prerequisites failed (see $LOGDIR/install.log; missing: ${missing:-none})"
    missing=$(missing_prereqs)
fi
[ -z "$missing" ] || skip "prerequisites missing: $missing"

VNG=$(command -v vng 2>/dev/null || echo "$PY_BIN/vng")
# vng's helpers (virtme-run, virtme-ng-init...) live next to it.
PATH=$(dirname "$VNG"):$PATH

# -------------------------------------------------------------------- kernel
KERNEL=${VCAN_VM_KERNEL:-}
if [ -z "$KERNEL" ]; then
    KERNEL=$(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -V | tail -n1)
fi
[ -n "$KERNEL" ] && [ -r "$KERNEL" ] || skip "no readable kernel image (/boot/vmlinuz-*)"
KVER=${KERNEL#/boot/vmlinuz-}
[ -d "/lib/modules/$KVER" ] || skip "no modules for $KERNEL (/lib/modules/$KVER missing)"

# ---------------------------------------------------------- guest script
TOKEN="$$-$RANDOM$RANDOM"
M_START="VCAN_VM_GUEST_STARTED $TOKEN"
M_READY="VCAN_VM_VCAN_READY $TOKEN"
M_NOVCAN="VCAN_VM_VCAN_FAILED $TOKEN"
M_DONE="VCAN_VM_COMMAND_DONE $TOKEN rc="
VCAN_FAIL_RC=213

WORKDIR=$(mktemp -d /tmp/vcan_vm.XXXXXX) || skip "mktemp failed"
GUEST_SH=$WORKDIR/guest.sh
VMLOG=$WORKDIR/vm.log   # private per run; copied to $LOGDIR/vm.log at exit
trap 'cp -f "$VMLOG" "$LOGDIR/vm.log" 2>/dev/null; rm -rf "$WORKDIR"' EXIT

{
    echo '#!/bin/bash'
    echo "echo '$M_START'"
    echo "if ! { modprobe vcan && ip link add dev $IFACE type vcan && ip link set up $IFACE; } >&2; then"
    echo "    echo '$M_NOVCAN'; exit $VCAN_FAIL_RC"
    echo "fi"
    echo "echo '$M_READY'"
    printf 'export PATH=%q\n' "$PY_BIN:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
    echo "export HOUND_VCAN=$IFACE HOME=\${HOME:-/root}"
    [ -n "${PYTHONPATH:-}" ] && printf 'export PYTHONPATH=%q\n' "$PYTHONPATH"
    for v in ${VCAN_VM_PASS_ENV:-}; do
        [ -n "${!v+x}" ] && printf 'export %s=%q\n' "$v" "${!v}"
    done
    printf 'cd %q || exit 1\n' "$PWD"
    printf '%q ' "$@"; echo
    echo 'rc=$?'
    echo "echo '$M_DONE'\$rc"
    echo 'exit $rc'
} >"$GUEST_SH"

# ------------------------------------------------------------------- boot
log "booting $KERNEL (cpus=$CPUS mem=$MEMORY, no KVM) to run: $*"
: >"$VMLOG"
t0=$SECONDS
# stdin from /dev/null, stdout+stderr into a pipe (see note above); timeout
# kills the whole process group (vng -> virtme-run -> qemu). The host's file
# system goes in over virtiofs (qemu's virtiofsd; vng falls back to 9p without
# it): under emulation a process's imports took 2-3x as long over 9p
# (`import numpy` 49 s cold against 18 s, 2026-12-21).
timeout -k 15 "$TOTAL_TIMEOUT" \
    "$VNG" --disable-kvm --cpus "$CPUS" --memory "$MEMORY" \
    --run "$KERNEL" --user root --rwdir "$PWD" \
    --exec "bash $GUEST_SH" \
    </dev/null > >(tee -a "$VMLOG") 2>&1 &
vm_pid=$!

boot_timed_out=0
until grep -qF "$M_START" "$VMLOG" 2>/dev/null; do
    kill -0 "$vm_pid" 2>/dev/null || break
    if [ $((SECONDS - t0)) -ge "$BOOT_TIMEOUT" ]; then
        boot_timed_out=1
        kill -TERM "$vm_pid" 2>/dev/null
        break
    fi
    sleep 1
done
wait "$vm_pid"
rc=$?
sleep 0.2  # let tee flush the last lines into vm.log
elapsed=$((SECONDS - t0))

if [ "$boot_timed_out" = 1 ]; then
    skip "the guest did not start within ${BOOT_TIMEOUT}s (VCAN_VM_BOOT_TIMEOUT)"
fi
if ! grep -qF "$M_START" "$VMLOG"; then
    [ "$rc" = 124 ] && skip "VM timed out after ${TOTAL_TIMEOUT}s before the guest started"
    skip "VM did not boot (vng exit $rc after ${elapsed}s; its output is above and in $LOGDIR/vm.log)"
fi
if grep -qF "$M_NOVCAN" "$VMLOG" || ! grep -qF "$M_READY" "$VMLOG"; then
    skip "VM booted but $IFACE could not be created (modprobe vcan / ip link failed)"
fi
if [ "$rc" = 124 ] && ! grep -qF "$M_DONE" "$VMLOG"; then
    log "FAILED: command timed out after ${TOTAL_TIMEOUT}s inside the VM (exit 124)"
    exit 124
fi
if ! grep -qF "$M_DONE" "$VMLOG"; then
    log "FAILED: the VM died while the command was running (vng exit $rc after ${elapsed}s)"
    [ "$rc" = 0 ] && rc=255
    exit "$rc"
fi
inner=$(grep -aF "$M_DONE" "$VMLOG" | tail -n1 | sed 's/.*rc=\([0-9]*\).*/\1/')
if [ -n "$inner" ] && [ "$inner" != "$rc" ]; then
    log "warning: vng exit $rc differs from the command's exit $inner; using $inner"
    rc=$inner
fi
log "VM finished in ${elapsed}s: command exit $rc"
exit "$rc"
