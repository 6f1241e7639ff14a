#!/usr/bin/env bash
# Packages the add-on as a Blender extension, built and validated by Blender's own extension tool (blender_ext.py of
# the bpy 5.2 venv, what `blender --command extension build|validate` runs):
#   dist/moddm-<version>-linux-x64.zip   the manifest, the add-on, _moddm for CPython 3.11 and 3.13, the skeleton
#                                        presets and phrase tables (data/) and the shipped model (models/default)
#   scripts/build_extension.sh [--no-model] [--out DIR]
# --no-model leaves the 25 MB model out (set Preferences > Add-ons > moddm > Model directory then); --out writes the
# zip into DIR instead of dist/.
set -euo pipefail
cd "$(dirname "$0")/.."
with_model=1; out=dist
while [ $# -gt 0 ]; do
  case "$1" in
    --no-model) with_model=0 ;;
    --out) out="$2"; shift ;;
    *) sed -n '2,8p' "$0" >&2; exit 2 ;;
  esac
  shift
done

version="$(sed -n 's/^version = "\(.*\)"$/\1/p' addon/moddm/blender_manifest.toml)"
for python in 311 313; do
  [ -f "addon/moddm/_moddm.cpython-$python-x86_64-linux-gnu.so" ] ||
    { echo "build_extension: addon/moddm/_moddm.cpython-$python-x86_64-linux-gnu.so is missing: run scripts/build.sh" >&2; exit 1; }
done

stage="$(mktemp -d "${TMPDIR:-/tmp}/moddm_extension_XXXXXX")"
trap 'rm -rf "$stage"' EXIT
mkdir -p "$out"
cp addon/moddm/*.py addon/moddm/README.md addon/moddm/blender_manifest.toml addon/moddm/_moddm.cpython-3*.so "$stage/"
cp -r native/data "$stage/data"  # native.py points the module at it
if [ "$with_model" = 1 ]; then
  mkdir -p "$stage/models/default"
  cp models/default/*.json models/default/*.pt models/default/README.md "$stage/models/default/"  # the card: its licence
fi

python="$(scripts/python_envs.sh --python bpy-5.2)"
blender_ext="$(ls "$(dirname "$python")"/../lib/python3*/site-packages/bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py)"
zip="$out/moddm-$version-linux-x64.zip"
rm -f "$zip"
"$python" "$blender_ext" build --source-dir "$stage" --output-filepath "$zip"
"$python" "$blender_ext" validate "$zip"
echo "build_extension: $zip ($(du -h "$zip" | cut -f1))"
