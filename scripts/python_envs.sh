#!/usr/bin/env bash
# The Pythons beyond Debian's that moddm builds and tests with, from PyPI: pybind11 (Debian's 2.10 predates
# NumPy 2 and CPython 3.13) and one venv per Blender-as-a-module release of the test matrix. Wheels are
# downloaded once into $MODDM_CACHE/wheels (default ~/.cache/moddm) and every venv is made from that cache.
#   scripts/python_envs.sh               sets up what is missing
#   scripts/python_envs.sh --cmake-args  the same, then prints the -D options scripts/build.sh configures with
#   scripts/python_envs.sh --cmake-args --pybind11-only   pybind11 alone (the main job needs no Blender venv)
#   scripts/python_envs.sh --python NAME the same, then prints the interpreter of venv NAME (e.g. bpy-5.2)
# Every pinned version is here.
set -euo pipefail

PYBIND11=2.13.6
# name | pyenv CPython | packages. bpy 4.5 and 5.0 are CPython 3.11 with NumPy 1; 5.2 LTS is 3.13 with NumPy 2
# (the NumPy its Blender bundles) and also runs the module's pytest suites under 3.13. 5.0 is outside Blender's
# LTS window: when PyPI no longer serves it, the matrix goes on without it and says so.
ENVS=(
  "bpy-4.5|3.11.7|bpy==4.5.18 numpy==1.26.4"
  "bpy-5.0|3.11.7|bpy==5.0.1 numpy==1.26.4"
  "bpy-5.2|3.13.0|bpy==5.2.6 numpy==2.3.5 pytest==9.2.0"
)
SECOND_PYTHON_ENV=bpy-5.2  # the interpreter _moddm is also built for (CMake's MODDM_SECOND_PYTHON)

cache="${MODDM_CACHE:-$HOME/.cache/moddm}"
wheels="$cache/wheels"
pyenv_root="${PYENV_ROOT:-$HOME/.pyenv}"
mkdir -p "$wheels" "$cache/venvs"

base_python() {
  local python="$pyenv_root/versions/$1/bin/python${1%.*}"
  [ -x "$python" ] || { echo "python_envs: CPython $1 is missing; install it with \`pyenv install $1\`" >&2; exit 1; }
  echo "$python"
}

# pip install from the cache only, downloading into it first what it lacks: cached_install PYTHON [pip install
# options] -- PACKAGES.
cached_install() {
  local python="$1" options=()
  shift
  while [ "$1" != -- ]; do options+=("$1"); shift; done
  shift
  if ! "$python" -m pip install -q --no-index --find-links "$wheels" "${options[@]}" "$@" 2>/dev/null; then
    "$python" -m pip download -q -d "$wheels" "$@" >&2 || return 1
    "$python" -m pip install -q --no-index --find-links "$wheels" "${options[@]}" "$@" >&2
  fi
}

pybind11_dir="$cache/pybind11-$PYBIND11"
if [ ! -f "$pybind11_dir/.done" ]; then
  echo "python_envs: pybind11 $PYBIND11 -> $pybind11_dir" >&2
  rm -rf "$pybind11_dir"
  cached_install "$(base_python 3.11.7)" --target "$pybind11_dir" -- "pybind11==$PYBIND11"
  touch "$pybind11_dir/.done"
fi

available=()
[ "${2:-}" = --pybind11-only ] && ENVS=()
for entry in "${ENVS[@]}"; do
  IFS='|' read -r name version packages <<<"$entry"
  venv="$cache/venvs/$name"
  # The stamp holds the pins, so that changing one here rebuilds the venv.
  if [ "$(cat "$venv/.pins" 2>/dev/null)" != "$version $packages" ]; then
    echo "python_envs: $name (CPython $version: $packages) -> $venv" >&2
    rm -rf "$venv"
    "$(base_python "$version")" -m venv "$venv"
    # shellcheck disable=SC2086  # one word per package
    if ! cached_install "$venv/bin/python" -- $packages; then
      rm -rf "$venv"
      echo "python_envs: PyPI does not serve $packages for CPython $version; the matrix runs without $name" >&2
      continue
    fi
    echo "$version $packages" >"$venv/.pins"
  fi
  available+=("${name#bpy-}=$venv/bin/python")
done

if [ "${1:-}" = "--python" ]; then
  [ -x "$cache/venvs/$2/bin/python" ] || { echo "python_envs: no venv $2" >&2; exit 1; }
  echo "$cache/venvs/$2/bin/python"
elif [ "${1:-}" = "--cmake-args" ]; then
  echo "-Dpybind11_DIR=$pybind11_dir/pybind11/share/cmake/pybind11"
  [ "${2:-}" = --pybind11-only ] && exit 0  # the venvs a full build configured stay in CMake's cache
  echo "-DMODDM_BPY_PYTHONS=$(IFS=';'; echo "${available[*]}")"
  [ -x "$cache/venvs/$SECOND_PYTHON_ENV/bin/python" ] &&
    echo "-DMODDM_SECOND_PYTHON=$cache/venvs/$SECOND_PYTHON_ENV/bin/python"
fi
