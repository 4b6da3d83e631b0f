#!/usr/bin/env bash
# Installs wam with every extra (and the test tools) into a virtual environment, on a fresh machine.
#
#   bash scripts/install.sh [--venv DIR] [--python PYTHON] [--wheelhouse DIR]
#
# - The environment is .venv in the repository (--venv DIR for another); an existing one is reused.
#   A stock Debian/Ubuntu python3 refuses pip installs into itself (PEP 668), so wam never installs
#   into the Python that runs this script. Python 3.11 or newer.
# - torch: WAM_TORCH_SPEC, default torch==2.13.0. A pin, because with no torch present pip would take
#   the newest release; on Linux x86_64 PyPI's torch is the CUDA build (about 3 GB with its CUDA
#   libraries). For the CPU build, point pip at PyTorch's CPU wheel index, e.g.
#   PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu WAM_TORCH_SPEC="torch==2.13.0+cpu".
# - --wheelhouse DIR installs offline from a folder of wheels (scripts/wheelhouse.sh makes one).
# - open3d needs Debian's libusb-1.0-0 to import; installed when we are root and it is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

venv=${WAM_VENV:-.venv}
python=${PYTHON:-python3}
wheelhouse=""
torch_spec=${WAM_TORCH_SPEC:-torch==2.13.0}

die() { echo "[wam install] error: $*" >&2; exit 1; }
while [ $# -gt 0 ]; do
  case "$1" in
    --venv) [ $# -ge 2 ] || die "--venv needs a folder"; venv=$2; shift 2 ;;
    --python) [ $# -ge 2 ] || die "--python needs an interpreter"; python=$2; shift 2 ;;
    --wheelhouse) [ $# -ge 2 ] || die "--wheelhouse needs a folder"; wheelhouse=$2; shift 2 ;;
    -h|--help) awk 'NR > 1 && !/^#/ {exit} NR > 1 {sub(/^# ?/, ""); print}' "$0"; exit 0 ;;
    *) die "unknown option '$1' (see --help)" ;;
  esac
done
if [ -n "$wheelhouse" ]; then
  [ -d "$wheelhouse" ] || die "wheelhouse '$wheelhouse' is not a folder"
  ls "$wheelhouse"/*.whl >/dev/null 2>&1 || die "wheelhouse '$wheelhouse' holds no .whl files \
(split parts are joined with: bash scripts/wheelhouse.sh join PARTS_DIR DEST)"
  wheelhouse=$(cd "$wheelhouse" && pwd)
fi

as_root_with_apt() { [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; }
apt_updated=""
apt_install() {
  [ -n "$apt_updated" ] || { apt-get update -qq >/dev/null; apt_updated=1; }
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
}

# (grep reads the whole list: grep -q would close the pipe early and fail it under pipefail.)
if ! ldconfig -p 2>/dev/null | grep -c libusb-1.0.so.0 >/dev/null; then
  if as_root_with_apt && [ -z "$wheelhouse" ]; then
    echo "[wam install] installing libusb-1.0-0 (needed by open3d)"
    apt_install libusb-1.0-0
  else
    echo "[wam install] warning: libusb-1.0-0 is missing; open3d (field-log ICP) will not import" >&2
  fi
fi

if [ -x "$venv/bin/python" ] && "$venv/bin/python" -c '' 2>/dev/null; then
  echo "[wam install] reusing the virtual environment $venv ($("$venv/bin/python" -V 2>&1); delete it for another)"
else
  command -v "$python" >/dev/null || die "no '$python' on PATH (--python PYTHON names another)"
  "$python" -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
    || die "$("$python" -V 2>&1) is too old: wam needs Python 3.11 or newer (--python PYTHON)"
  echo "[wam install] creating the virtual environment $venv ($("$python" -V 2>&1))"
  if ! "$python" -m venv "$venv" 2>/dev/null; then
    rm -rf "$venv"
    # Debian and Ubuntu ship venv's pip bootstrap (ensurepip) in a separate package.
    pkg="python$("$python" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')-venv"
    as_root_with_apt && [ -z "$wheelhouse" ] || die "'$python -m venv' failed; install Debian's $pkg"
    echo "[wam install] installing $pkg (venv's pip bootstrap)"
    apt_install "$pkg"
    "$python" -m venv "$venv" || die "'$python -m venv $venv' failed"
  fi
fi

pip_options=(-q --disable-pip-version-check)
[ -z "$wheelhouse" ] || pip_options+=(--no-index --find-links "$wheelhouse")
echo "[wam install] pip install $torch_spec and wam[dev] into $venv${wheelhouse:+ (offline, from $wheelhouse)}"
"$venv/bin/python" -m pip install "${pip_options[@]}" "$torch_spec" -e ".[dev]"

version=$("$venv/bin/python" -c 'import wam, sys; print(f"wam {wam.__version__} on Python {sys.version.split()[0]}")')
"$venv/bin/wam" --help >/dev/null
echo "[wam install] done: $version in $venv"
echo "[wam install] run it as $venv/bin/wam, or activate the environment first: source $venv/bin/activate"
