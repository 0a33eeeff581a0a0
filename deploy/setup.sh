#!/usr/bin/env bash
# Idempotent set-up: Debian packages, .venv with the project installed, firmware host build.
# Takes a second or two when nothing changed.
set -euo pipefail
cd "$(dirname "$0")/.."

need=()
ldconfig -p | grep -q 'libusb-1.0.so.0' || need+=(libusb-1.0-0)   # open3d loads it
ldconfig -p | grep -q 'libgomp.so.1' || need+=(libgomp1)           # open3d's OpenMP
command -v cc >/dev/null || need+=(gcc)
command -v make >/dev/null || need+=(make)
command -v ip >/dev/null || need+=(iproute2)                     # the network-namespace tests
# (checked only when .venv is to be made: importing ensurepip costs ~0.1-1 s on every make up)
[ -x .venv/bin/python ] || python3 -c 'import venv, ensurepip' 2>/dev/null || need+=(python3-venv)
if [ ${#need[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${need[*]}"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || { echo "setup: creating .venv"; "$PY" -m venv .venv; }
stamp=.venv/.kinbot-installed
want=$(cat pyproject.toml | sha256sum | cut -c1-16)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup: installing Python packages into .venv"
  { .venv/bin/python -m pip install -q --upgrade pip &&
    .venv/bin/python -m pip install -q -e '.[dev]'; } > .venv/pip.log 2>&1 ||
    { cat .venv/pip.log; echo "setup: pip install failed" >&2; exit 1; }
  echo "$want" > "$stamp"
fi

# the network tests' TCP proxy (once; needs Go): without it only that test skips
deploy/toxiproxy.sh || echo "setup: toxiproxy could not be built; the link-fault test will skip" >&2

if [ -f firmware/Makefile ]; then
  make -s -C firmware lib
fi

# every numba function compiled into its cache now, so no service compiles at start (a stamp
# makes this a no-op when no compiled source changed)
.venv/bin/python -m services.warm

# the split profiles' CA, certificates and client configs (deploy/secrets/, git-ignored), once;
# `python -m services.launch.secrets init --help` reissues them for the robot's real address
[ -f deploy/secrets/ca.pem ] || .venv/bin/python -m services.launch.secrets init
