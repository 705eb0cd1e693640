#!/usr/bin/env bash
# Installs everything sparsewalk needs on a fresh Debian/Ubuntu machine:
#   - the EGL/OSMesa libraries MuJoCo's offscreen renderer uses (videos, depth oracle), via apt when root;
#   - the package itself (editable), with the test extra (plus the gpu and rsl_rl extras its tests use) when
#     called as `setup.sh test`, the gpu extra (mujoco-warp, warp-lang) as `setup.sh gpu`.
# torch is pinned to 2.13.0 in pyproject.toml (a local CPU wheel on the project's machines).
set -euo pipefail
cd "$(dirname "$0")/.."

need=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup: installing ${need[*]}"
    apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
  else
    echo "setup: missing ${need[*]}; install them (sudo apt-get install ${need[*]}) for offscreen rendering" >&2
  fi
fi

extra=""
[ "${1:-}" = "test" ] && extra="[test,gpu,rsl-rl]"  # the Warp parity tests run on Warp's CPU device; rsl-rl-lib for tests/test_rsl_rl.py
[ "${1:-}" = "gpu" ] && extra="[gpu]"        # MuJoCo Warp for --sim.backend warp
python -m pip install -q -e ".${extra}"
