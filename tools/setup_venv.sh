#!/usr/bin/env bash
# Create or reuse .venv: pinned dependencies, msg_defs built into it, the project installed.
# Each step is skipped when its inputs have not changed since it last succeeded (stamps in
# .venv/.stamps), so a second run with nothing changed takes a second or two.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
venv=$root/.venv
py=$venv/bin/python
stamps=$venv/.stamps
PYTHON=${PYTHON:-python3}

digest() { cat "$@" | sha256sum | cut -d' ' -f1; }
fresh() { [ -f "$stamps/$1" ] && [ "$(cat "$stamps/$1")" = "$2" ]; }
mark() { mkdir -p "$stamps"; echo "$2" > "$stamps/$1"; }

if [ ! -x "$py" ]; then
  echo "setup: creating .venv with $($PYTHON --version)"
  "$PYTHON" -m venv "$venv"
fi

deps=$(digest requirements.txt constraints.txt requirements-test-nodeps.txt)
if ! fresh deps "$deps"; then
  echo "setup: installing pinned dependencies (first time: a few minutes)"
  # A known pip first: older ones ignore --config-settings for the editable install below.
  "$py" -m pip install -q --disable-pip-version-check "pip==26.3"
  "$py" -m pip install -q --disable-pip-version-check -r requirements.txt -c constraints.txt
  # pyGCodeDecode declares pyvista/VTK, but its simulator needs only numpy and pyyaml.
  "$py" -m pip install -q --disable-pip-version-check --no-deps -r requirements-test-nodeps.txt
  "$py" tools/fix_ros_cmake_paths.py "$venv"
  rm -f "$stamps/msgs"
  mark deps "$deps"
fi

msgs=$(digest $(find msg_defs -type f | sort))
if ! fresh msgs "$msgs"; then
  echo "setup: building msg_defs (motion_control_msgs) into .venv"
  build=$root/build/msg_defs
  rm -rf "$build"; mkdir -p "$build"
  export CMAKE_PREFIX_PATH=$venv AMENT_PREFIX_PATH=$venv
  cmake -S msg_defs -B "$build" -DCMAKE_INSTALL_PREFIX="$venv" -DPython3_EXECUTABLE="$py" \
    -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release > "$build.log" 2>&1 \
    || { cat "$build.log"; exit 1; }
  cmake --build "$build" -j2 >> "$build.log" 2>&1 || { tail -50 "$build.log"; exit 1; }
  cmake --install "$build" >> "$build.log" 2>&1 || { tail -50 "$build.log"; exit 1; }
  "$py" -c "import motion_control_msgs.msg" || { echo "setup: motion_control_msgs did not import"; exit 1; }
  mark msgs "$msgs"
fi

project=$(digest setup.py setup.cfg package.xml)
if ! fresh project "$project"; then
  echo "setup: installing motion_control (editable) into .venv"
  "$py" -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation --config-settings editable_mode=compat -e .
  mark project "$project"
fi
