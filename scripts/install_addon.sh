#!/usr/bin/env bash
# Install the moddm add-on into a Blender user scripts folder by linking addon/moddm (with the built
# _moddm module) into <scripts>/addons/moddm, then enable it in Blender's preferences.
#   scripts/install_addon.sh [SCRIPTS_DIR|auto] [--copy] [--no-enable]
# SCRIPTS_DIR is what Blender calls BLENDER_USER_SCRIPTS; "auto" (default) asks Blender for its own and
# also enables the add-on in the user's preferences (start Blender with BLENDER_USER_SCRIPTS=SCRIPTS_DIR
# otherwise). --copy copies instead of linking (set the model directory in the add-on preferences then,
# unless a models/ folder is put next to the copied add-on).
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
target="auto"; mode="link"; enable=""
for arg in "$@"; do
  case "$arg" in
    --copy) mode="copy" ;;
    --no-enable) enable=0 ;;
    -h|--help) sed -n '2,6p' "$0"; exit 0 ;;
    *) target="$arg" ;;
  esac
done
blender="${BLENDER:-blender}"

if ! ls "$repo"/addon/moddm/_moddm*.so >/dev/null 2>&1; then
  echo "install_addon: the compiled module is missing; build it first:" >&2
  echo "  cmake --build <build dir> --target _moddm" >&2
  exit 1
fi
if [ "$target" = "auto" ]; then
  enable="${enable:-1}"
  target="$("$blender" -b --factory-startup --python-expr \
    "import bpy; print('SCRIPTS=' + bpy.utils.user_resource('SCRIPTS'))" 2>/dev/null | sed -n 's/^SCRIPTS=//p')"
  [ -n "$target" ] || { echo "install_addon: could not ask $blender for its scripts folder; pass it" >&2; exit 1; }
fi

mkdir -p "$target/addons"
dest="$target/addons/moddm"
rm -rf "$dest"
if [ "$mode" = "copy" ]; then
  cp -r "$repo/addon/moddm" "$dest"
  rm -rf "$dest/__pycache__"
else
  ln -s "$repo/addon/moddm" "$dest"
fi
echo "install_addon: $mode $repo/addon/moddm -> $dest"

if [ "$enable" = 1 ]; then
  BLENDER_USER_SCRIPTS="$target" "$blender" -b --python-exit-code 1 --python-expr \
    "import addon_utils, bpy; addon_utils.enable('moddm', default_set=True, handle_error=None); \
assert hasattr(bpy.ops.moddm, 'generate'); bpy.ops.wm.save_userpref(); print('install_addon: enabled moddm')" \
    >/dev/null || { echo "install_addon: Blender could not enable the add-on" >&2; exit 1; }
  echo "install_addon: enabled in Blender's preferences (3D View > Sidebar > moddm)"
fi
