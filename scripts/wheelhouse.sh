#!/usr/bin/env bash
# Builds a wheelhouse (every wheel wam[dev] and torch need) for a host without a package index, and
# joins one that was split for transfer.
#
#   bash scripts/wheelhouse.sh build OUT [--python PYTHON] [--platform TAG] [--split-mb N]
#   bash scripts/wheelhouse.sh join PARTS_DIR OUT
#
# build: the target's Python version is that of --python (default python3): pip evaluates the
#   dependencies' environment markers (the zarr line per Python) with the interpreter it runs on, so
#   build with one of the target's version. With no --platform the target is this machine's platform,
#   and packages that publish no wheel for it (pybullet on Python 3.12) are built into wheels here.
#   --platform TAG (e.g. manylinux_2_28_x86_64: glibc 2.28 or newer) takes published wheels only
#   (pip download --only-binary=:all: --python-version --platform), for a host of another platform.
#   torch is WAM_TORCH_SPEC (default torch==2.13.0; on Linux x86_64 PyPI's build is the CUDA one).
#   --split-mb N also packs the wheelhouse into OUT.tar.part-000, -001, ... of at most N MiB each,
#   with OUT.tar.sha256 beside them.
# join: checks the parts in PARTS_DIR against their .sha256 file and unpacks them into OUT.
# Then, on the target: bash scripts/install.sh --wheelhouse OUT
#   (or without the repository: pip install --no-index --find-links OUT "wam[all]" torch).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
die() { echo "[wam wheelhouse] error: $*" >&2; exit 1; }
usage() { awk 'NR > 1 && !/^#/ {exit} NR > 1 {sub(/^# ?/, ""); print}' "$0"; }

join_parts() {
  local parts=$1 out=$2 sums
  sums=$(ls "$parts"/*.tar.sha256 2>/dev/null | head -n 1)
  [ -n "$sums" ] || die "no *.tar.sha256 in '$parts' (made by: wheelhouse.sh build ... --split-mb N)"
  (cd "$parts" && sha256sum --quiet -c "$(basename "$sums")") || die "a part in '$parts' is damaged or missing"
  mkdir -p "$out"
  cat "${sums%.sha256}".part-* | tar -xf - -C "$out"
  echo "[wam wheelhouse] joined $(ls "$out"/*.whl | wc -l) wheels into $out"
}

build() {
  local out="" python=python3 platform="" split_mb=""
  while [ $# -gt 0 ]; do
    case "$1" in
      --python) [ $# -ge 2 ] || die "--python needs an interpreter"; python=$2; shift 2 ;;
      --platform) [ $# -ge 2 ] || die "--platform needs a tag"; platform=$2; shift 2 ;;
      --split-mb) [[ "${2:-}" =~ ^[1-9][0-9]*$ ]] || die "--split-mb needs a whole number of MiB"
                  split_mb=$2; shift 2 ;;
      -*) die "unknown option '$1' (see --help)" ;;
      *) [ -z "$out" ] || die "one output folder only"; out=$1; shift ;;
    esac
  done
  [ -n "$out" ] || die "name the output folder: wheelhouse.sh build OUT"
  command -v "$python" >/dev/null || die "no '$python' on PATH"
  local version torch_spec=${WAM_TORCH_SPEC:-torch==2.13.0}
  version=$("$python" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
  mkdir -p "$out"
  out=$(cd "$out" && pwd)

  # wam itself, as a wheel: the resolver then takes its dependencies from its metadata.
  rm -f "$out"/wam-*.whl
  "$python" -m pip wheel -q --disable-pip-version-check --no-deps -w "$out" "$repo"
  local wam_wheel
  wam_wheel=$(ls "$out"/wam-*.whl)
  # setuptools builds wam's editable install on the target (install.sh installs it with -e).
  local wanted=("wam[dev] @ file://$wam_wheel" "$torch_spec" "setuptools>=68")
  if [ -z "$platform" ]; then
    echo "[wam wheelhouse] Python $version on this machine's platform -> $out"
    "$python" -m pip wheel -q --disable-pip-version-check --prefer-binary -w "$out" "${wanted[@]}"
  else
    [[ "$platform" =~ ^manylinux_2_([0-9]+)_([a-z0-9_]+)$ ]] \
      || die "--platform takes a manylinux_2_N_ARCH tag (e.g. manylinux_2_28_x86_64), not '$platform'"
    local glibc=${BASH_REMATCH[1]} arch=${BASH_REMATCH[2]} platforms=() n
    # pip matches the tags literally: list every older glibc too, and the legacy name of 2.17.
    for ((n = glibc; n >= 17; n--)); do platforms+=(--platform "manylinux_2_${n}_${arch}"); done
    platforms+=(--platform "manylinux2014_${arch}")
    [ "$arch" = "$(uname -m)" ] || echo "[wam wheelhouse] warning: markers on platform_machine are \
evaluated for $(uname -m), not $arch" >&2
    echo "[wam wheelhouse] Python $version on $platform (published wheels only) -> $out"
    "$python" -m pip download -q --disable-pip-version-check --only-binary=:all: \
      --python-version "$version" --implementation cp "${platforms[@]}" -d "$out" "${wanted[@]}" \
      || die "a package has no published wheel for Python $version on $platform (see pip's message \
above); build the wheelhouse on a machine of that platform without --platform"
  fi
  echo "[wam wheelhouse] $(ls "$out"/*.whl | wc -l) wheels, $(du -sm "$out" | cut -f1) MiB in $out"

  if [ -n "$split_mb" ]; then
    rm -f "$out".tar.part-* "$out".tar.sha256
    tar -cf - -C "$out" . | split -b "${split_mb}M" -d -a 3 - "$out.tar.part-"
    (cd "$(dirname "$out")" && sha256sum "$(basename "$out")".tar.part-* > "$(basename "$out").tar.sha256")
    echo "[wam wheelhouse] split into $(ls "$out".tar.part-* | wc -l) parts of at most $split_mb MiB:" \
      "$out.tar.part-* and $out.tar.sha256; join with: bash scripts/wheelhouse.sh join PARTS_DIR OUT"
  fi
}

case "${1:-}" in
  build) shift; build "$@" ;;
  join) [ $# -eq 3 ] || die "usage: wheelhouse.sh join PARTS_DIR OUT"; join_parts "$2" "$3" ;;
  -h|--help) usage ;;
  *) usage >&2; exit 2 ;;
esac
