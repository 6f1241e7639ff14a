"""Write a keyed armature's current action to BVH, FBX, glTF binary or .blend, with the action's timing."""
import os

import bpy

from .compat import gltf_animation_options
from .native import ModdmError

FORMATS = ("bvh", "fbx", "glb", "blend")


def _select_only(context, objects):
    for other in context.view_layer.objects:
        other.select_set(False)
    for obj in objects:
        obj.select_set(True)
    context.view_layer.objects.active = objects[0]


def _export_fbx(armature, path):
    """One take named after the action (the prompt) whose time 0 is the action's first frame, so an importer puts
    it at its scene's start (Blender's puts time 0 at frame 1). The exporter names a take after the scene unless
    it exports NLA strips, which also start at 0: the action goes out as a strip of its own, for this export only;
    the rig's own tracks are muted meanwhile."""
    data = armature.animation_data
    action = data.action
    muted = [track for track in data.nla_tracks if not track.mute]
    for track in muted:
        track.mute = True
    track = data.nla_tracks.new()
    try:
        start = action.frame_range[0]
        track.name = action.name
        track.strips.new(action.name, int(round(start)), action).name = action.name
        return bpy.ops.export_scene.fbx(filepath=path, use_selection=True, object_types={'ARMATURE', 'MESH'},
                                        add_leaf_bones=False, bake_anim=True, bake_anim_use_all_actions=False,
                                        bake_anim_use_nla_strips=True, bake_anim_force_startend_keying=True,
                                        bake_anim_simplify_factor=0.0)
    finally:
        data.nla_tracks.remove(track)
        for other in muted:
            other.mute = False
        data.action = action


def export(context, armature, path, file_format, fps):
    """Export armature (and its skinned children) over the scene's frame range; the scene is set to `fps`
    first because every exporter takes frame timing from the scene."""
    if file_format not in FORMATS:
        raise ModdmError(f"unknown export format '{file_format}': use one of {', '.join(FORMATS)}")
    if armature is None or armature.type != 'ARMATURE' or armature.animation_data is None \
            or armature.animation_data.action is None:
        raise ModdmError("export needs an armature with a generated action")
    scene = context.scene
    scene.render.fps, scene.render.fps_base = int(fps), 1.0
    start, end = (int(round(f)) for f in armature.animation_data.action.frame_range)
    scene.frame_start, scene.frame_end = start, end
    path = os.path.abspath(path)  # save_as_mainfile refuses relative paths
    os.makedirs(os.path.dirname(path), exist_ok=True)
    _select_only(context, [armature] + [child for child in armature.children if child.type == 'MESH'])
    if file_format == "bvh":
        result = bpy.ops.export_anim.bvh(filepath=path, frame_start=start, frame_end=end, rotate_mode='NATIVE',
                                         root_transform_only=False)
    elif file_format == "fbx":
        result = _export_fbx(armature, path)
    elif file_format == "glb":
        result = bpy.ops.export_scene.gltf(filepath=path, export_format='GLB', use_selection=True,
                                           export_animations=True, export_frame_range=True,
                                           export_force_sampling=True, export_anim_single_armature=False,
                                           # a key per motion frame, as in 3.4 (4.x drops repeated keys by default)
                                           export_optimize_animation_size=False, **gltf_animation_options())
    else:
        result = bpy.ops.wm.save_as_mainfile(filepath=path, copy=True)
    if 'FINISHED' not in result or not os.path.isfile(path):
        raise ModdmError(f"the {file_format} exporter did not write '{path}'")
    return path
