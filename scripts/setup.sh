#!/usr/bin/env bash
# Set up everything pbd-bt needs on a fresh Debian machine: system packages, a venv, the package.
# Idempotent: a stamp keyed on pyproject.toml + constraints.txt + this script skips work already done.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
VENV=${PBD_BT_VENV:-$ROOT/.venv}
PY=${PYTHON:-python3}

need_apt=()
# HermiT (the OWL reasoner owlready2 ships) runs on Java.
command -v java >/dev/null 2>&1 || need_apt+=(default-jre-headless)
# graphviz draws trees (pbd-bt show --png).
command -v dot >/dev/null 2>&1 || need_apt+=(graphviz)
# a real headless browser checks the run viewer's HTML (pbd-bt view; tests/test_view.py).
command -v chromium >/dev/null 2>&1 || need_apt+=(chromium)
# cmake and g++ build the real BehaviorTree.CPP for the conformance test (tests/test_btcpp_conformance.py).
command -v cmake >/dev/null 2>&1 || need_apt+=(cmake)
command -v g++ >/dev/null 2>&1 || need_apt+=(g++)
# libyaml's headers, a C compiler and Python's headers build the tree-file reader's C extension
# (pbd_bt/tree/libyaml_compose.pyx, Cython over libyaml).
[ -f /usr/include/yaml.h ] || need_apt+=(libyaml-dev)
command -v gcc >/dev/null 2>&1 || need_apt+=(gcc)
"$PY" -c 'import os, sys, sysconfig; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' \
  || need_apt+=(python3-dev)
# WordNet 3.0's noun hierarchy maps free-text object names to ontology classes (pbd_bt/knowledge/names.py).
[ -f /usr/share/wordnet/data.noun ] || need_apt+=(wordnet-base)
if [ ${#need_apt[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
  echo "[setup] installing system packages: ${need_apt[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

if [ -f scripts/setup_vulkan.sh ]; then
  bash scripts/setup_vulkan.sh
fi

# the C extension is built by the editable install: its sources are part of the key
stamp_key=$(cat pyproject.toml constraints.txt scripts/setup.sh setup.py pbd_bt/tree/*.pyx | sha256sum | cut -c1-16)
stamp="$VENV/.pbd-bt-setup-$stamp_key"
if [ -f "$stamp" ]; then
  exit 0
fi
if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating venv $VENV"
  "$PY" -m venv "$VENV"
fi
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check -q)
echo "[setup] installing pbd-bt and its dependencies (constraints.txt caps numpy<2 for mplib)"
"${PIP[@]}" install -c constraints.txt -e ".[dev,sim,perception,ray]"
# cv2 trap: sapien pulls opencv-python, mediapipe opencv-contrib-python; both write cv2/.
# Reinstall contrib last, at the same version, so cv2 has all its functions.
"${PIP[@]}" install -c constraints.txt --no-deps --force-reinstall "opencv-contrib-python==4.11.0.86"
"$VENV/bin/python" - <<'PY'
import cv2, numpy
assert hasattr(cv2, "imread"), "cv2 is an empty shell (opencv-python/contrib clash)"
assert int(numpy.__version__.split(".")[0]) < 2, "numpy>=2 breaks mplib"
PY
rm -f "$VENV"/.pbd-bt-setup-*
touch "$stamp"
echo "[setup] done"
