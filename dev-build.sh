#!/usr/bin/env bash
# Developer loop: build the extension in place (pip install . is what CI and users run).
# The .so is renamed into place, never overwritten: a running process keeps its mapping.
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-python3}
cmake -S . -B build -G Ninja -DPython_EXECUTABLE="$(command -v "$PY")" -DMDI_BUILD_TESTS=ON >/dev/null
cmake --build build
for so in build/_core*.so; do
  cp "$so" "mdi_comp/.$(basename "$so").tmp" && mv "mdi_comp/.$(basename "$so").tmp" "mdi_comp/$(basename "$so")"
done
