#!/usr/bin/env bash
# Generate and install the ROS message type support the PyPI ROS wheels lack (tf2_msgs: the vendors' /tf and
# /tf_static), with the rosidl generators from PyPI:   interfaces/build.sh [PREFIX]   (default: .venv)
# The generators go into a separate venv, PREFIX/rosidl (kept for rebuilds); the packages in interfaces/*/
# are configured with CMake, built (needs cmake, a C/C++ compiler) and installed into PREFIX, where the
# wheels' runtime finds them (PREFIX/lib on the loader path, the Python package in site-packages).
# On a robot PC with ROS 2 Jazzy from apt none of this is needed: tf2_msgs is part of ros-jazzy-ros-base.
set -euo pipefail
cd "$(dirname "$0")/.."
PREFIX=$(realpath "${1:-.venv}")
PY="$PREFIX/bin/python"
TOOLS="$PREFIX/rosidl"
BUILD="${VTDP_INTERFACES_BUILD:-build/interfaces}"
for tool in cmake c++ cc; do
  command -v "$tool" >/dev/null || { echo "interfaces/build.sh: error: $tool not found (apt-get install cmake g++)" >&2; exit 2; }
done
[ -x "$PY" ] || { echo "interfaces/build.sh: error: no Python environment at $PREFIX" >&2; exit 2; }
mkdir -p "$BUILD"
[ -x "$TOOLS/bin/python" ] || "$PY" -m venv "$TOOLS"
"$TOOLS/bin/python" -m pip install -q -r interfaces/requirements-rosidl.txt
# The wheels' exported CMake targets carry the include paths of the machine that built them
# (/opt/python/cp311-cp311/...); point them at this interpreter's, or CMake refuses the targets.
INCLUDE=$("$TOOLS/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['include'])")
SITE=$("$TOOLS/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
# (grep finds nothing once patched: not an error)
{ grep -rl --include='*.cmake' /opt/python/cp311-cp311 "$TOOLS/share" 2>/dev/null || true; } | xargs -r sed -i \
  -e "s#/opt/python/cp311-cp311/include/python3.11#$INCLUDE#g" \
  -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages#$SITE#g"
for manifest in interfaces/*/package.xml; do
  package=$(basename "$(dirname "$manifest")")
  env PATH="$TOOLS/bin:$PATH" AMENT_PREFIX_PATH="$TOOLS" CMAKE_PREFIX_PATH="$TOOLS" \
    cmake -S "interfaces/$package" -B "$BUILD/$package" -DCMAKE_INSTALL_PREFIX="$PREFIX" \
    -DPython3_EXECUTABLE="$TOOLS/bin/python" -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release > "$BUILD.$package.log" 2>&1 \
    || { echo "interfaces/build.sh: error: cmake configure of $package failed, see $BUILD.$package.log" >&2; exit 1; }
  env PATH="$TOOLS/bin:$PATH" cmake --build "$BUILD/$package" -j "${VTDP_BUILD_JOBS:-2}" >> "$BUILD.$package.log" 2>&1 \
    && cmake --install "$BUILD/$package" >> "$BUILD.$package.log" 2>&1 \
    || { echo "interfaces/build.sh: error: building $package failed, see $BUILD.$package.log" >&2; exit 1; }
  echo "interfaces/build.sh: $package installed into $PREFIX"
done
"$PY" -c "from tf2_msgs.msg import TFMessage; TFMessage()" && echo "interfaces/build.sh: tf2_msgs imports in $PY"
