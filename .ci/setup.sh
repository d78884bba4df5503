#!/usr/bin/env bash
# One-step, idempotent set-up on a fresh Debian machine: the libraries headless
# rendering needs, chromium (the tests screenshot saved Meshcat pages headless),
# a virtual environment in .venv, and the project with its test extras.
# Re-running it is cheap: it skips what is already in place.
set -euo pipefail
cd "$(dirname "$0")/.."

missing=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri chromium; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]} (headless rendering, headless browser)"
  sudo_cmd=""; [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
  $sudo_cmd apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq "${missing[@]}" >/dev/null
fi

python_bin="${PYTHON:-}"
if [ -z "$python_bin" ]; then
  for candidate in python3.11 python3; do
    if command -v "$candidate" >/dev/null && "$candidate" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      python_bin="$candidate"; break
    fi
  done
fi
if [ -z "$python_bin" ]; then
  echo "setup: Python 3.11 is required (drake 1.51.1 wheels); set PYTHON=/path/to/python3.11" >&2
  exit 1
fi
[ -x .venv/bin/python ] || "$python_bin" -m venv .venv

stamp=.venv/.usn_drake_setup
want="$(sha1sum pyproject.toml | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ] || ! .venv/bin/python -c 'import usn_drake, pydrake, torch' 2>/dev/null; then
  echo "setup: installing Python packages into .venv"
  # torch first and pinned: 2.13.0 is the local CPU build; anything else downloads GBs.
  .venv/bin/python -m pip install -q torch==2.13.0
  .venv/bin/python -m pip install -q -e ".[test]"
  echo "$want" > "$stamp"
fi
# Compile the numba kernels now (a minute, once; cached beside the sources) rather than on the first grasp.
.venv/bin/python -m usn_drake.grasping.compile
