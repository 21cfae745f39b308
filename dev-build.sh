#!/usr/bin/env bash
# Developer loop: build the extension in place (pip install . is what CI and users run).
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-python3}
cmake -S . -B build -G Ninja -DPython_EXECUTABLE="$(command -v "$PY")" -DMDI_BUILD_TESTS=ON >/dev/null
cmake --build build
cp build/_core*.so mdi_comp/
