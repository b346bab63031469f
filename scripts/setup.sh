#!/usr/bin/env bash
# Set up a fresh machine: Debian GL packages for offscreen rendering (if missing), a new .venv,
# torch's CPU wheel first (torch==2.13.0), then the project with its dev, ray and rl extras.
set -euo pipefail
cd "$(dirname "$0")/.."

have_gl() {
  ldconfig -p | grep -q 'libEGL.so.1' && ldconfig -p | grep -q 'libEGL_mesa.so.0' \
    && ldconfig -p | grep -q 'libOpenGL.so.0' && ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1
}
if ! have_gl; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libopengl0 libegl-mesa0 \
      libgl1-mesa-dri >/dev/null
  else
    echo "setup: offscreen rendering needs: apt-get install libegl1 libopengl0 libegl-mesa0" \
      "libgl1-mesa-dri (videos only; everything else works without)" >&2
  fi
fi

rm -rf .venv
python3 -m venv .venv
.venv/bin/pip install -q --upgrade pip
.venv/bin/pip install -q torch==2.13.0
.venv/bin/pip install -q -e '.[dev,ray,rl]'
echo "setup: done; the CLI is .venv/bin/scn-mujoco"
