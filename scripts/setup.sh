#!/usr/bin/env bash
# Sets up ForestFuel in ./.venv on Debian/Ubuntu with Python 3.11.
#   bash scripts/setup.sh          engine + test tools
#   bash scripts/setup.sh --qgis   also QGIS 3.22 from Debian packages (for the plugin tests)
#   bash scripts/setup.sh [--qgis] --apt-packages   print the Debian packages it needs, and stop
# The venv sees the system site-packages so that Debian's QGIS bindings import in it.
# Re-running is cheap: nothing is reinstalled while pyproject.toml is unchanged.
set -euo pipefail
cd "$(dirname "$0")/.."

with_qgis=0
list_only=0
for arg in "$@"; do
  case "$arg" in
    --qgis) with_qgis=1 ;;
    --apt-packages) list_only=1 ;;
    *) echo "setup.sh: unknown option $arg" >&2; exit 2 ;;
  esac
done

# The native wheels link against these system libraries (libusb-1.0-0 for open3d is not on a
# new Debian); scripts/native_libs.py lists them from the installed wheels.
mapfile -t runtime_packages < <(awk '!/^#/ && NF { print $2 }' \
  forestfuel_core/data/debian_runtime.txt | sort -u)
apt_packages=(python3-venv python3-pip python3-dev "${runtime_packages[@]}")
[ "$with_qgis" = 1 ] && apt_packages+=(qgis python3-qgis python3-gdal)
if [ "$list_only" = 1 ]; then
  echo "${apt_packages[*]}"
  exit 0
fi

missing=()
for pkg in "${apt_packages[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then
    echo "setup.sh: installing Debian packages: ${missing[*]}" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "setup.sh: missing Debian packages: ${missing[*]}" >&2
    echo "          run: sudo apt-get install ${missing[*]}" >&2
    if [ "$with_qgis" = 1 ]; then
      echo "          (without QGIS the plugin tests are skipped)" >&2
    fi
  fi
fi

python=/usr/bin/python3
"$python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null || python=$(command -v python3.11)
[ -x .venv/bin/python ] || "$python" -m venv --system-site-packages .venv

# pytest-qgis imports qgis as soon as pytest loads it, so without QGIS it would break every
# test run: it stays installed only where QGIS imports (tests/qgis then skip, or fail in CI).
have_qgis=0
.venv/bin/python -c 'import qgis.core' 2>/dev/null && have_qgis=1
stamp=$({ sha256sum pyproject.toml scripts/setup.sh; echo "qgis=$have_qgis"; } | sha256sum | cut -c1-16)
if [ "$(cat .venv/.setup-stamp 2>/dev/null)" != "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  # torch 2.13.0 is the CPU build; an unpinned torch would pull a multi-GB CUDA build.
  .venv/bin/python -m pip install -q "torch==2.13.0"
  .venv/bin/python -m pip install -q -e ".[test]"
  if [ "$have_qgis" = 0 ]; then
    echo "setup.sh: QGIS is not importable; removing pytest-qgis (the QGIS tests will skip)" >&2
    .venv/bin/python -m pip uninstall -q -y pytest-qgis
  fi
  echo "$stamp" > .venv/.setup-stamp
fi
