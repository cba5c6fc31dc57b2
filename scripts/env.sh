#!/usr/bin/env bash
# Creates (once) the project-local virtual environment .venv with the pinned versions of
# requirements.lock and the project installed in it (editable), then builds the interface
# package msg_defs/nsb_transport_msgs from the ROS 2 Jazzy wheels into it (no ROS install
# needed); silent when both are up to date.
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
# nsb_transport_msgs: CMake (the pinned PyPI cmake; ament_cmake, rosidl) configured against the
# wheels in the venv and installed into it (needs the machine's C/C++ compiler and make); rebuilt only when its sources or the installed packages changed.
MSG_SRC="$ROOT/msg_defs/nsb_transport_msgs"
MSG_BUILD="$VENV/build/nsb_transport_msgs"
MSG_STAMP="$VENV/.msgs-stamp"
MSG_WANTED="$( (cd "$MSG_SRC" && cat CMakeLists.txt package.xml msg/*.msg; echo "$WANTED") | sha256sum | cut -d' ' -f1)"
if [[ ! -f "$MSG_STAMP" ]] || [[ "$(cat "$MSG_STAMP")" != "$MSG_WANTED" ]]; then
    echo "nsb_transport: building the nsb_transport_msgs interface package" >&2
    mkdir -p "$MSG_BUILD"
    if ! {
        "$VENV/bin/cmake" -S "$MSG_SRC" -B "$MSG_BUILD" -DCMAKE_INSTALL_PREFIX="$VENV" \
            -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
            -DCMAKE_BUILD_TYPE=Release &&
            "$VENV/bin/cmake" --build "$MSG_BUILD" -j "$(nproc)" &&
            "$VENV/bin/cmake" --install "$MSG_BUILD"
    } >"$MSG_BUILD.log" 2>&1; then
        tail -n 40 "$MSG_BUILD.log" >&2
        echo "nsb_transport: building nsb_transport_msgs failed (full log: $MSG_BUILD.log)" >&2
        exit 1
    fi
    "$VENV/bin/python" -c "from nsb_transport_msgs.msg import ServoCommand" >&2
    echo "$MSG_WANTED" > "$MSG_STAMP"
fi
