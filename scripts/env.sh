#!/usr/bin/env bash
# Creates (once) the project-local virtual environment .venv with the pinned versions of
# requirements.lock and the project installed in it (editable), then builds the interface
# package msg_defs/nsb_transport_msgs from the ROS 2 Jazzy wheels into it (no ROS install
# needed), and tf2_msgs where no ROS install provides it; silent when all are up to date.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMP="$VENV/.installed-stamp"
PYTHON="${PYTHON:-python3}"
WANTED="$(cat "$ROOT/requirements.lock" "$ROOT/setup.py" "$ROOT/setup.cfg" | sha256sum | cut -d' ' -f1)"
if [[ ! -x "$VENV/bin/python" ]]; then
    echo "nsb_transport: creating $VENV" >&2
    "$PYTHON" -m venv "$VENV"
fi
if [[ ! -f "$STAMP" ]] || [[ "$(cat "$STAMP")" != "$WANTED" ]]; then
    echo "nsb_transport: installing pinned dependencies (requirements.lock)" >&2
    "$VENV/bin/python" -m pip install --quiet -r "$ROOT/requirements.lock" >&2
    "$VENV/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e "$ROOT" >&2
    # ament_python puts console scripts in lib/<package> (for `ros2 run`); expose them in bin.
    for script in "$VENV"/lib/nsb_transport/*; do
        [[ -e "$script" ]] && ln -sf "$script" "$VENV/bin/$(basename "$script")"
    done
    echo "$WANTED" > "$STAMP"
fi
# Interface packages: CMake (the pinned PyPI cmake; ament_cmake, rosidl) configured against the
# wheels in the venv and installed into it (needs the machine's C/C++ compiler and make); each
# rebuilt only when its sources or the installed packages changed.
build_msgs() {  # build_msgs PACKAGE PYTHON_IMPORT_CHECK
    local pkg="$1" check="$2"
    local src="$ROOT/msg_defs/$pkg" build="$VENV/build/$pkg" stamp="$VENV/.msgs-stamp-$pkg"
    [[ "$pkg" == nsb_transport_msgs ]] && stamp="$VENV/.msgs-stamp"
    local wanted
    wanted="$( (cd "$src" && cat CMakeLists.txt package.xml msg/*.msg; echo "$WANTED") | sha256sum | cut -d' ' -f1)"
    if [[ -f "$stamp" ]] && [[ "$(cat "$stamp")" == "$wanted" ]]; then
        return
    fi
    echo "nsb_transport: building the $pkg interface package" >&2
    mkdir -p "$build"
    if ! {
        "$VENV/bin/cmake" -S "$src" -B "$build" -DCMAKE_INSTALL_PREFIX="$VENV" \
            -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
            -DCMAKE_BUILD_TYPE=Release &&
            "$VENV/bin/cmake" --build "$build" -j "$(nproc)" &&
            "$VENV/bin/cmake" --install "$build"
    } >"$build.log" 2>&1; then
        tail -n 40 "$build.log" >&2
        echo "nsb_transport: building $pkg failed (full log: $build.log)" >&2
        exit 1
    fi
    "$VENV/bin/python" -c "$check" >&2
    echo "$wanted" > "$stamp"
}
build_msgs nsb_transport_msgs "from nsb_transport_msgs.msg import ActuatorCommand, VehicleState"
# tf2_msgs (/tf, /tf_static) has no PyPI wheel: its TFMessage is built from its Jazzy definition
# (msg_defs/tf2_msgs) only where none is installed; a ROS install's own (or one this set-up did
# not build) is left alone.
TF2_CHECK="from tf2_msgs.msg import TFMessage"
if [[ -f "$VENV/.msgs-stamp-tf2_msgs" ]] || ! "$VENV/bin/python" -c "$TF2_CHECK" 2>/dev/null; then
    build_msgs tf2_msgs "$TF2_CHECK"
fi
# Numba kernels: compiled into their on-disk caches (the __pycache__ folders) here, once per change
# of the library's sources, so that the first run after set-up goes at warm speed (issue 12).
WARM_STAMP="$VENV/.numba-warm-stamp"
WARM_WANTED="$( (cd "$ROOT" && find nsb_transport -name '*.py' -print0 | sort -z | xargs -0 cat; echo "$WANTED") | sha256sum | cut -d' ' -f1)"
if [[ ! -f "$WARM_STAMP" ]] || [[ "$(cat "$WARM_STAMP")" != "$WARM_WANTED" ]]; then
    echo "nsb_transport: compiling the numba kernels into their caches (once per source change)" >&2
    (cd "$ROOT" && "$VENV/bin/python" -m nsb_transport.warm)  # the X-Cell and quadrotor paper runs
    echo "$WARM_WANTED" > "$WARM_STAMP"
fi
