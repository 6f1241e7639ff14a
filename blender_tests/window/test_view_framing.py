"""In a real Blender window (Xvfb): "Create reference armature" run from the moddm sidebar panel leaves the new
character selected and framed in the 3D view that ran it, clear of the default cube. Saves a screenshot of the
window (MODDM_SCREENSHOT, else the build directory) for the test log."""
import os
import sys
import traceback

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import bpy  # noqa: E402
from bpy_extras.view3d_utils import location_3d_to_region_2d  # noqa: E402
from harness import SOURCE_DIR  # noqa: E402  (enables the add-on from the source tree)
from mathutils import Vector  # noqa: E402

SCREENSHOT = os.environ.get("MODDM_SCREENSHOT") or os.path.join(
    os.environ.get("MODDM_BUILD_DIR", SOURCE_DIR), "blender_window_reference_armature.png")


def view_3d():
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == 'VIEW_3D')
    return window, area, {r.type: r for r in area.regions}


def finish(failure):
    if failure:
        print(f"FAIL test_reference_armature_framed: {failure}")
    print(f"test_view_framing: {0 if failure else 1} passed, {1 if failure else 0} failed, 0 skipped")
    sys.stdout.flush()
    os._exit(1 if failure else 0)


def create_from_the_panel():
    try:
        window, area, regions = view_3d()
        with bpy.context.temp_override(window=window, area=area, region=regions['UI']):
            assert bpy.ops.moddm.create_reference_armature() == {'FINISHED'}
    except Exception:
        finish(traceback.format_exc())
    return None


def check_framed():
    try:
        window, area, regions = view_3d()
        rig = bpy.context.scene.moddm.target
        assert rig is not None and rig.select_get() and bpy.context.view_layer.objects.active == rig
        region, view = regions['WINDOW'], area.spaces.active.region_3d
        corners = [rig.matrix_world @ Vector(c) for obj in [rig] + list(rig.children) for c in obj.bound_box]
        centre = sum(corners, Vector()) / len(corners)
        print(f"  rig's centre {tuple(round(v, 2) for v in centre)}, view centre "
              f"{tuple(round(v, 2) for v in view.view_location)}, view distance {view.view_distance:.2f}")
        assert (view.view_location - centre).length < 0.1 * (max(c.z for c in corners) - min(c.z for c in corners))
        for corner in corners:
            point = location_3d_to_region_2d(region, view, corner)
            assert point is not None and 0 <= point.x <= region.width and 0 <= point.y <= region.height, \
                f"corner {tuple(corner)} of the rig is outside the view ({point}, region {region.width}x{region.height})"
        with bpy.context.temp_override(window=window, area=area, region=region):
            bpy.ops.screen.screenshot(filepath=SCREENSHOT)
        print(f"  screenshot: {SCREENSHOT}")
        print("ok   test_reference_armature_framed")
        finish(None)
    except Exception:
        finish(traceback.format_exc())
    return None


bpy.context.preferences.view.show_splash = False  # read before the splash opens, which would hide the view
# After the window is drawn; the view's smooth transition takes a fraction of a second.
bpy.app.timers.register(create_from_the_panel, first_interval=2.0)
bpy.app.timers.register(check_framed, first_interval=5.0)
