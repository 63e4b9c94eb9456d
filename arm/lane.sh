#!/usr/bin/env bash
# arm/lane.sh: the Arm lane. Runs the robot's deploy path (the slim `drift-edge-runtime` install, numpy +
# onnxruntime, no torch) on an emulated Arm CPU (qemu-user, Cortex-A76 by default: the Pi 5 / Jetson Orin
# ISA, NEON + dotprod) on this x86_64 Debian/Ubuntu machine, and checks the x86-exported ONNX artifacts
# there: fp32 parity, int8 top-1 against x86 and int8 accuracy retention on the Arm kernels
# (`drift-edge-deploy crosscheck`, docs/arm.md). Emulation proves outputs, kernels and exit codes; no time
# it gives is a latency.
#
#   arm/lane.sh --exports DIR --out FILE.json [--preset tiny] [--scratch DIR] [--samples N] [--threads N]
#
# DIR holds trained exports (<preset>/<arch>/manifest.json with ONNX artifacts) made by this checkout.
# Exit: 0 every check held; 1 a check failed (crosscheck names it); 2 bad usage or a missing host tool;
# anything else: a step broke (its output says which).
#
# How, and why each piece (facts in docs/arm.md, "The emulated lane"):
#   - Everything it fetches comes from the registries: Debian's packages (through apt with its own state
#     under the scratch folder: nothing is installed on the host, no binfmt handler is registered) and
#     PyPI (inside the emulated tree, as a robot's pip would). Nothing outside the scratch folder changes.
#   - qemu-user from Debian trixie (static, 10.0): unlike bookworm's 7.2 it shows the guest an Arm
#     /proc/cpuinfo, so onnxruntime imports (it segfaults on the host's x86 file) and drift_edge.hostinfo
#     reads the CPU the way it reads a board, with no fake file bound in.
#   - proot (bookworm's 5.1, user-space chroot) under a seccomp filter that answers statx/faccessat2/
#     openat2/clone3 with ENOSYS (arm/nonewsys.c): proot 5.1 does not translate those newer calls.
#   - the arm64 tree is bookworm's python3 (3.11, as on x86) and its libraries, unpacked with dpkg-deb
#     (no maintainer script runs; none is needed to run Python).
#   - run as an unprivileged uid (ARM_UID, 4242) when started as root; proot -0 fakes root inside.
set -euo pipefail

usage() { sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'; }
die() { echo "arm/lane.sh: error: $*" >&2; exit 2; }

REPO=$(cd "$(dirname "$0")/.." && pwd)
EXPORTS="" OUT="" PRESET=tiny SAMPLES="" THREADS=1
SCRATCH=${TMPDIR:-/tmp}/drift-edge-arm-lane
while [ $# -gt 0 ]; do
  case "$1" in
    --exports) EXPORTS=${2:?}; shift 2 ;;
    --out) OUT=${2:?}; shift 2 ;;
    --preset) PRESET=${2:?}; shift 2 ;;
    --scratch) SCRATCH=${2:?}; shift 2 ;;
    --samples) SAMPLES=${2:?}; shift 2 ;;
    --threads) THREADS=${2:?}; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) die "unknown argument $1 (see arm/lane.sh --help)" ;;
  esac
done
CPU=${ARM_CPU:-cortex-a76}
ARM_UID=${ARM_UID:-4242}
PY=${DRIFT_EDGE_PYTHON:-$REPO/.venv/bin/python}      # the x86 full toolkit (README's install)
SUITE_TREE=bookworm                                 # the tree's Python 3.11 matches the x86 venv's
SUITE_QEMU=trixie                                   # qemu-user 10.0: emulates an Arm /proc/cpuinfo

# --- every flag and host tool checked before the first piece of work ---
[ -n "$EXPORTS" ] && [ -n "$OUT" ] || { usage >&2; die "--exports and --out are required"; }
[ -d "$EXPORTS/$PRESET" ] || die "no $EXPORTS/$PRESET/ (export the $PRESET preset first: drift-edge export --preset $PRESET --formats onnx --quantize static --out $EXPORTS)"
case "$SAMPLES" in ''|*[!0-9]*) [ -z "$SAMPLES" ] || die "--samples must be a positive integer" ;; esac
case "$THREADS" in ''|*[!0-9]*|0) die "--threads must be a positive integer" ;; esac
[ -d "$(dirname "$OUT")" ] || die "the folder of --out $OUT does not exist"
[ "$(uname -m)" = x86_64 ] || die "this lane emulates Arm on an x86_64 host; on an Arm board run the slim install directly (docs/arm.md)"
[ -x "$PY" ] || die "no x86 toolkit at $PY (run the README's install, or set DRIFT_EDGE_PYTHON)"
for t in apt-get apt-cache dpkg-deb gcc tar; do command -v $t >/dev/null || die "needs $t (a Debian or Ubuntu host)"; done
KEYRING=/usr/share/keyrings/debian-archive-keyring.gpg
[ -r "$KEYRING" ] || die "needs Debian's archive keyring at $KEYRING (package debian-archive-keyring)"
MIRROR=${MIRROR:-$(awk '/^URIs:/ && $2 ~ /debian\/?$/ {print $2; exit}' /etc/apt/sources.list.d/*.sources 2>/dev/null || true)}
MIRROR=${MIRROR:-http://deb.debian.org/debian}
if [ -e "$SCRATCH" ] && [ ! -f "$SCRATCH/.drift-edge-arm-lane" ]; then
  [ -z "$(ls -A "$SCRATCH" 2>/dev/null)" ] || die "--scratch $SCRATCH exists and was not made by this lane; give another folder"
fi
AS_USER=()
if [ "$(id -u)" = 0 ]; then
  command -v setpriv >/dev/null || die "running as root needs setpriv (util-linux) to drop to uid $ARM_UID"
  AS_USER=(setpriv --reuid="$ARM_UID" --regid="$ARM_UID" --clear-groups)
fi

mkdir -p "$SCRATCH" && touch "$SCRATCH/.drift-edge-arm-lane"
SCRATCH=$(cd "$SCRATCH" && pwd)
ROOT=$SCRATCH/rootfs TOOLS=$SCRATCH/tools SHARE=$SCRATCH/share
t0=$SECONDS
step() { echo "== arm lane [$((SECONDS - t0)) s] $*"; }

# aptx NAME ARCH SUITE ARGS...: apt-get/apt-cache against a scratch state of its own (never the host's)
aptx() {
  local name=$1 arch=$2 suite=$3 tool=apt-get; shift 3
  [ "$1" = cache ] && { tool=apt-cache; shift; }
  local d=$SCRATCH/apt/$name
  mkdir -p "$d/lists/partial" "$d/archives/partial"
  [ -f "$d/status" ] || : > "$d/status"
  echo "deb [signed-by=$KEYRING] $MIRROR $suite main" > "$d/sources.list"
  "$tool" -qq -o Dir::Etc::SourceList="$d/sources.list" -o Dir::Etc::SourceParts=/dev/null \
    -o Dir::Etc::Preferences=/dev/null -o Dir::Etc::PreferencesParts=/dev/null -o Dir::State::Lists="$d/lists" \
    -o Dir::State::status="$d/status" -o Dir::Cache="$d" -o Dir::Cache::Archives="$d/archives" \
    -o APT::Architecture="$arch" -o APT::Architectures="$arch" -o Debug::NoLocking=1 \
    -o APT::Sandbox::User="$(id -un)" "$@"
}

step "1. host tools into $TOOLS (qemu-user $SUITE_QEMU, proot $SUITE_TREE, the seccomp helper)"
if [ ! -x "$TOOLS/qemu-aarch64" ] || [ ! -x "$TOOLS/usr/bin/proot" ] || [ ! -x "$TOOLS/nonewsys" ]; then
  rm -rf "$TOOLS" && mkdir -p "$TOOLS/debs"
  aptx qemu amd64 "$SUITE_QEMU" update
  aptx tools amd64 "$SUITE_TREE" update
  (cd "$TOOLS/debs" && aptx qemu amd64 "$SUITE_QEMU" download qemu-user && aptx tools amd64 "$SUITE_TREE" download proot libtalloc2)
  dpkg-deb --fsys-tarfile "$TOOLS"/debs/qemu-user_*.deb | tar -x -C "$TOOLS" --strip-components=3 ./usr/bin/qemu-aarch64
  for d in "$TOOLS"/debs/proot_*.deb "$TOOLS"/debs/libtalloc2_*.deb; do dpkg-deb -x "$d" "$TOOLS"; done
  gcc -O2 -Wall -o "$TOOLS/nonewsys" "$REPO/arm/nonewsys.c"
  rm -rf "$TOOLS/debs"
fi
"$TOOLS/qemu-aarch64" --version | head -1

step "2. arm64 $SUITE_TREE tree at $ROOT (python3 and its libraries, unpacked)"
if [ ! -x "$ROOT/usr/bin/python3" ]; then
  rm -rf "$ROOT" && mkdir -p "$ROOT"
  aptx tree arm64 "$SUITE_TREE" update
  aptx tree arm64 "$SUITE_TREE" install --download-only -y --no-install-recommends \
    python3 python3-venv libstdc++6 libgomp1 ca-certificates
  for d in "$SCRATCH"/apt/tree/archives/*.deb; do dpkg-deb -x "$d" "$ROOT"; done
  mkdir -p "$ROOT/etc/ssl/certs" "$ROOT/root" "$ROOT/tmp" "$ROOT/opt"
  printf 'root:x:0:0:root:/root:/bin/sh\n' > "$ROOT/etc/passwd"
  printf 'root:x:0:\n' > "$ROOT/etc/group"
  cp /etc/resolv.conf "$ROOT/etc/resolv.conf"
  # the host's CA bundle: it holds the CA of any TLS proxy between this machine and PyPI
  cp /etc/ssl/certs/ca-certificates.crt "$ROOT/etc/ssl/certs/ca-certificates.crt"
  rm -rf "$SCRATCH/apt/tree/archives"
fi

step "3. x86: the slim wheel and the reference bundle (full toolkit, this host's logits)"
rm -rf "$SHARE" && mkdir -p "$SHARE/dist" "$SHARE/exports" "$SCRATCH/build"
rm -rf "$SCRATCH/build/src" && mkdir -p "$SCRATCH/build/src"
cp -r "$REPO/deploy" "$SCRATCH/build/src/deploy"                     # built outside the checkout:
(cd "$REPO" && tar -c --exclude=__pycache__ drift_edge) | tar -x -C "$SCRATCH/build/src"   # nothing lands in it
"$PY" -m pip wheel -q --no-deps --no-build-isolation "$SCRATCH/build/src/deploy" -w "$SHARE/dist"
WHEEL=$(cd "$SHARE/dist" && ls drift_edge_runtime-*.whl)
cp -r "$EXPORTS/$PRESET" "$SHARE/exports/$PRESET"
REF_ARGS=(--exports "$SHARE/exports" --preset "$PRESET" --out "$SHARE/reference")
[ -z "$SAMPLES" ] || REF_ARGS+=(--samples "$SAMPLES")
"$(dirname "$PY")/drift-edge" reference "${REF_ARGS[@]}"
# the same onnxruntime and numpy as x86, so a difference is the CPU's, not a version's
"$PY" - > "$SHARE/constraints.txt" <<'PY'
from importlib.metadata import version
for d in ("onnxruntime", "numpy"):
    print(f"{d}=={version(d)}")
PY
[ "$(id -u)" != 0 ] || chown -R "$ARM_UID:$ARM_UID" "$SCRATCH"

# arm CMD...: CMD in the tree, emulated, unprivileged, with a clean environment
arm() {
  "${AS_USER[@]}" env -i HOME=/root PATH=/opt/venv/bin:/usr/bin:/bin LANG=C.UTF-8 TERM=dumb QEMU_CPU="$CPU" \
    PROOT_TMP_DIR="$SCRATCH/proot-tmp" LD_LIBRARY_PATH="$TOOLS/usr/lib/x86_64-linux-gnu" \
    "$TOOLS/nonewsys" "$TOOLS/usr/bin/proot" -0 -q "$TOOLS/qemu-aarch64" -r "$ROOT" \
    -b /dev -b /proc -b /sys -b "$SHARE:/share" -w /share "$@"
}
mkdir -p "$SCRATCH/proot-tmp"; [ "$(id -u)" != 0 ] || chown "$ARM_UID:$ARM_UID" "$SCRATCH/proot-tmp"

step "4. emulated $CPU: the robot's install (python3 -m venv; pip install the slim wheel, deps from PyPI)"
[ -x "$ROOT/opt/venv/bin/python" ] || arm /usr/bin/python3 -m venv /opt/venv
arm /opt/venv/bin/pip install -q --progress-bar off --disable-pip-version-check -c /share/constraints.txt \
  --force-reinstall "/share/dist/$WHEEL"
arm /opt/venv/bin/pip list --disable-pip-version-check --format=freeze > "$SHARE/pip-freeze.txt"
if grep -Eiq '^(torch|onnx|openvino|nncf|onnxscript|executorch)==' "$SHARE/pip-freeze.txt"; then
  echo "arm lane: FAILED: the deploy install pulled the full toolkit's dependencies:" >&2; cat "$SHARE/pip-freeze.txt" >&2; exit 1
fi
du -sh "$ROOT/opt/venv/lib/python3.11/site-packages" | awk '{print "deploy install: site-packages " $1 " (aarch64)"}'

step "5. emulated: drift-edge-deploy host"
arm /opt/venv/bin/drift-edge-deploy host --json /share/host.json
"$PY" - "$SHARE/host.json" "$CPU" <<'PY'
import json, sys
host, cpu = json.load(open(sys.argv[1])), sys.argv[2]
want = {"cortex-a76": "neon_dotprod", "cortex-a78": "neon_dotprod", "neoverse-n1": "neon_dotprod",
        "cortex-a72": "neon", "cortex-a53": "neon", "neoverse-v1": "sve"}.get(cpu)
problems = []
if host.get("emulated") is not True:
    problems.append("drift_edge.hostinfo did not detect the emulator: an emulated time could pass for a board's")
if want and host.get("host_class") != want:
    problems.append(f"host class {host.get('host_class')!r} for {cpu}, expected {want!r}")
if problems:
    sys.exit("arm lane: FAILED: " + "; ".join(problems))
print(f"hostinfo: {host.get('cpu_model')}, host class {host.get('host_class')}, emulated by "
      f"{host.get('emulator')} ({'; '.join(host.get('emulation_evidence') or [])})")
PY

step "6. emulated: drift-edge-deploy crosscheck (parity, int8 top-1 and retention on the Arm kernels)"
set +e
arm /opt/venv/bin/drift-edge-deploy crosscheck --exports /share/exports --reference /share/reference \
  --threads "$THREADS" --json /share/crosscheck.json
rc=$?
set -e
[ -f "$SHARE/crosscheck.json" ] || { echo "arm lane: crosscheck wrote no results (exit $rc)" >&2; exit $(( rc ? rc : 3 )); }
cp "$SHARE/crosscheck.json" "$OUT.tmp.$$" && mv -f "$OUT.tmp.$$" "$OUT"
step "done: results in $OUT (exit $rc; emulated: correctness only, no time here is a latency)"
exit $rc
