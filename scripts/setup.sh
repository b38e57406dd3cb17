#!/usr/bin/env bash
# One command from a fresh clone to a working venv:  bash scripts/setup.sh
#
#   1. .venv at the repository root (python3 -m venv)
#   2. the pinned Python packages of requirements.txt (ROS 2 Jazzy wheels, build tools for
#      messages, numpy/scipy/numba/rerun/...; see requirements.in)
#   3. the interface package interfaces/copd_twin_msgs (types from msg/*.msg) built with CMake
#      and installed into the venv prefix, so `import copd_twin_msgs.msg` works from
#      .venv/bin/python with no environment variables
#   4. `pip install -e .` of the copd_twin Python package
#
# Idempotent: every step writes a stamp (.venv/.setup-stamps/<step>) holding a hash of its inputs
# and is skipped while the hash is unchanged, so a second run takes seconds. Deleting .venv starts
# over. Environment: PYTHON=python3.X picks the interpreter (default python3); SETUP_VERBOSE=1
# shows the output of pip and CMake instead of keeping it in .venv/.setup-stamps/*.log.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMPS="$VENV/.setup-stamps"
BUILD="$VENV/.build/copd_twin_msgs"
PYTHON="${PYTHON:-python3}"
VERBOSE="${SETUP_VERBOSE:-0}"
JOBS="$(nproc 2>/dev/null || echo 2)"
T0=$SECONDS
export PIP_NO_INPUT=1

say() { printf 'setup: %s\n' "$*"; }
die() { printf 'setup: ERROR: %s\n' "$*" >&2; exit 1; }

# Run a step's command, its output going to a log (shown in full with SETUP_VERBOSE=1, and its
# tail on failure). pip's warnings about this machine's local index folders are noise: dropped.
run_logged() {
  local log="$1"; shift
  if [ "$VERBOSE" = 1 ]; then
    "$@" 2>&1 | tee "$log"
    return "${PIPESTATUS[0]}"
  fi
  if ! "$@" >"$log" 2>&1; then
    grep -v "^WARNING: Location 'file:" "$log" | tail -n 40 >&2
    die "step failed: $* (full log: $log)"
  fi
}

# Hash of files' names and contents (missing files hash as their name alone).
hash_files() {
  local f
  for f in "$@"; do
    printf '%s\n' "${f#"$ROOT"/}"
    if [ -f "$f" ]; then cat "$f"; fi
  done | sha256sum | cut -d' ' -f1
}
stamp_ok() { [ -f "$STAMPS/$1" ] && [ "$(cat "$STAMPS/$1")" = "$2" ]; }
stamp_set() { mkdir -p "$STAMPS"; printf '%s\n' "$2" > "$STAMPS/$1"; }

# --- 0. tools this needs from the machine -------------------------------------------------------
command -v "$PYTHON" >/dev/null || die "$PYTHON not found (set PYTHON=python3.11)"
command -v cmake >/dev/null || die "cmake not found (Debian: apt-get install cmake)"
command -v c++ >/dev/null || command -v g++ >/dev/null || die "no C++ compiler (Debian: apt-get install g++)"
PYVER="$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
case "$PYVER" in
  3.10|3.11|3.12|3.13) ;;
  *) die "Python $PYVER: the ROS 2 Jazzy wheels exist for Python 3.10-3.13 only" ;;
esac
[ "$PYVER" = 3.11 ] || say "warning: requirements.txt was locked on Python 3.11, this is $PYVER"
"$PYTHON" -c 'import sysconfig, os, sys; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' \
  || die "Python headers missing for $PYTHON (Debian: apt-get install python3-dev)"
[ -f "$ROOT/requirements.txt" ] || die "requirements.txt missing"
compgen -G "$ROOT/msg/*.msg" >/dev/null || die "no msg/*.msg files in $ROOT/msg"

# --- 1. venv ------------------------------------------------------------------------------------
if [ ! -x "$VENV/bin/python" ]; then
  say "creating .venv with $("$PYTHON" -V)"
  "$PYTHON" -m venv "$VENV"
else
  VENV_VER="$("$VENV/bin/python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
  [ "$VENV_VER" = "$PYVER" ] || die ".venv has Python $VENV_VER, $PYTHON is $PYVER: delete .venv"
fi
VPY="$VENV/bin/python"
mkdir -p "$STAMPS"

# --- 2. Python packages -------------------------------------------------------------------------
KEY_PIP="$(hash_files "$ROOT/requirements.txt" "$ROOT/scripts/setup.sh"; echo "$PYVER")"
if stamp_ok pip "$KEY_PIP"; then
  say "python packages: up to date"
else
  say "python packages: installing requirements.txt (into a new venv: 1-3 min)"
  PIP_PIN="$(grep -m1 -i '^pip==' "$ROOT/requirements.txt" || echo pip)"
  run_logged "$STAMPS/pip-self.log" "$VPY" -m pip install --disable-pip-version-check "$PIP_PIN"
  run_logged "$STAMPS/pip.log" "$VPY" -m pip install --disable-pip-version-check -r "$ROOT/requirements.txt"
  run_logged "$STAMPS/pip-check.log" "$VPY" -m pip check
  stamp_set pip "$KEY_PIP"
  rm -f "$STAMPS/msgs" "$STAMPS/project"  # the ROS packages may have changed: rebuild on top
fi

# --- 3. interface package copd_twin_msgs --------------------------------------------------------
IFACE="$ROOT/interfaces/copd_twin_msgs"
KEY_MSGS="$(hash_files "$ROOT"/msg/*.msg "$IFACE/package.xml" "$IFACE/CMakeLists.txt" \
  "$ROOT/requirements.txt" "$ROOT/scripts/setup.sh")"
if stamp_ok msgs "$KEY_MSGS" && [ -f "$VENV/share/copd_twin_msgs/package.xml" ]; then
  say "copd_twin_msgs: up to date"
else
  say "copd_twin_msgs: building $(ls "$ROOT"/msg/*.msg | wc -l) message types with CMake"
  # Remove what a previous build installed, so removed or renamed messages do not linger.
  if [ -f "$BUILD/install_manifest.txt" ]; then
    while IFS= read -r f; do rm -f -- "$f"; done < "$BUILD/install_manifest.txt"
  fi
  rm -rf "$VENV"/lib/python3.*/site-packages/copd_twin_msgs  # and their __pycache__
  rm -rf "$BUILD"
  mkdir -p "$BUILD"
  # Only the venv: an inherited ROS environment (a sourced /opt/ros/...) must not leak in.
  BUILD_ENV=(env -u PYTHONPATH -u LD_LIBRARY_PATH -u COLCON_PREFIX_PATH
    PATH="$VENV/bin:$PATH" AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV")
  run_logged "$STAMPS/msgs-configure.log" "${BUILD_ENV[@]}" cmake -S "$IFACE" -B "$BUILD" \
    -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX="$VENV" -DBUILD_TESTING=OFF \
    -DPython3_EXECUTABLE="$VPY"
  run_logged "$STAMPS/msgs-build.log" "${BUILD_ENV[@]}" cmake --build "$BUILD" -j "$JOBS"
  run_logged "$STAMPS/msgs-install.log" "${BUILD_ENV[@]}" cmake --install "$BUILD"
  stamp_set msgs "$KEY_MSGS"
fi

# --- 4. the copd_twin package (editable) --------------------------------------------------------
KEY_PROJECT="$(hash_files "$ROOT/setup.py" "$ROOT/setup.cfg" "$ROOT/package.xml" \
  "$ROOT/requirements.txt" "$ROOT/scripts/setup.sh")"
if stamp_ok project "$KEY_PROJECT" && [ -x "$VENV/bin/copd-twin" ]; then
  say "copd_twin (editable): up to date"
else
  say "copd_twin: pip install -e ."
  # Dependencies are already pinned and installed (step 2): no resolution, no build isolation.
  run_logged "$STAMPS/project.log" "$VPY" -m pip install --disable-pip-version-check \
    --no-deps --no-build-isolation -e "$ROOT"
  run_logged "$STAMPS/pip-check.log" "$VPY" -m pip check
  # Editable installs skip setup.py's data_files (setuptools issue 3399). Lay them out as
  # `colcon build --symlink-install` would, so ament_index finds copd_twin in the venv prefix
  # (with AMENT_PREFIX_PATH=.venv) and share/copd_twin/config is the repository's config/.
  mkdir -p "$VENV/share/ament_index/resource_index/packages" "$VENV/share/copd_twin"
  ln -sfn "$ROOT/resource/copd_twin" "$VENV/share/ament_index/resource_index/packages/copd_twin"
  ln -sfn "$ROOT/package.xml" "$VENV/share/copd_twin/package.xml"
  ln -sfn "$ROOT/config" "$VENV/share/copd_twin/config"
  stamp_set project "$KEY_PROJECT"
fi

# --- 5. check, with no environment at all -------------------------------------------------------
if ! CHECK_OUT="$(cd / && env -i PATH=/usr/bin:/bin HOME="${HOME:-/root}" "$VPY" -c \
    'import importlib.util, rclpy, copd_twin_msgs.msg, numba, rerun
assert importlib.util.find_spec("copd_twin"), "copd_twin is not installed"' 2>&1)"; then
  printf '%s\n' "$CHECK_OUT" >&2
  rm -f "$STAMPS/msgs" "$STAMPS/project"
  die "import check failed (stamps cleared: run again to rebuild)"
fi
say "ok: rclpy, copd_twin_msgs.msg, numba and rerun import from .venv/bin/python, copd_twin is installed ($((SECONDS - T0)) s)"
