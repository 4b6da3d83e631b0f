#!/usr/bin/env bash
# Installs wam with every extra into the current Python, on a fresh machine.
# - torch: the CPU build that lies on this workplace's disk (an unpinned torch would pull a multi-GB
#   CUDA build); override with WAM_TORCH_SPEC, e.g. WAM_TORCH_SPEC="torch==2.11.0".
# - open3d 0.20 needs Debian's libusb-1.0-0 to import; installed when we are root and it is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}

if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0.so.0; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "[wam install] installing libusb-1.0-0 (needed by open3d)"
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "[wam install] warning: libusb-1.0-0 is missing; open3d (field-log ICP) will not import" >&2
  fi
fi

echo "[wam install] pip install ${WAM_TORCH_SPEC:-torch==2.13.0} and wam[dev]"
"$PY" -m pip install -q --disable-pip-version-check "${WAM_TORCH_SPEC:-torch==2.13.0}" -e ".[dev]"
echo "[wam install] done: $("$PY" -c 'import wam; print("wam", wam.__version__)')"
