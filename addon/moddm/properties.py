"""Generation settings, stored on the Scene (saved with the .blend)."""
import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)

from . import job
from .retarget import preset_items


def _is_armature(_self, obj):
    return obj.type == 'ARMATURE'


# Blender keeps only pointers to a dynamic enum's strings: the items must outlive the callback.
_PRESET_ITEMS = []


def _rig_presets(_self, _context):
    _PRESET_ITEMS[:] = preset_items()
    return _PRESET_ITEMS


def _duration(limits=None):
    """The Duration field; with the model's limits (generation.limits) it runs from one token to the longest
    timeline and drags no shorter than the shortest motion (typing less stays possible: the new part of an edit
    may be shorter, the motion around it counts)."""
    bounds = dict(min=0.0) if limits is None else dict(min=limits["frames_per_token"] / limits["fps"],
                                                       soft_min=limits["min_seconds"], max=limits["max_seconds"])
    return FloatProperty(name="Duration", description="Length of the motion", default=4.0, unit='TIME_ABSOLUTE',
                         **bounds)


def _steps(limits=None):
    bounds = {} if limits is None else dict(max=limits["steps"])
    return IntProperty(name="Steps", default=0, min=0, **bounds,
                       description="Diffusion steps; 0 takes all of the model's (fewer jump with a stride: faster)")


def use_model_limits(limits):
    """Give the Duration and Steps fields the loaded model's range (main thread only: this redefines them; the
    values stored in the Scene are kept)."""
    if MODDM_PG_settings.is_registered:
        MODDM_PG_settings.seconds = _duration(limits)
        MODDM_PG_settings.steps = _steps(limits)


class MODDM_PG_segment(bpy.types.PropertyGroup):
    caption: StringProperty(name="Caption", description="What the character does in this segment",
                            default="a person walks forward")
    seconds: FloatProperty(name="Seconds", description="Length of this segment", default=3.0, min=0.0,
                           soft_max=30.0, step=10, precision=1, unit='TIME_ABSOLUTE')


class MODDM_PG_bone(bpy.types.PropertyGroup):
    """One joint of a rig's bone map: the bone the user chose for it ("" keeps the preset's)."""
    joint: StringProperty(name="Joint")
    bone: StringProperty(name="Bone", description="Bone playing this joint; empty: the preset's choice")


class MODDM_PG_settings(bpy.types.PropertyGroup):
    prompt: StringProperty(name="Prompt", description="What the character does", default="a person walks forward")
    seconds: _duration()
    lengths_from_text: BoolProperty(name="Length from the text", default=False,
                                    description="Each clause as long as the training motions near it (a jog about "
                                                "3 s, a wave about 7 s) instead of the duration; models that read "
                                                "sentences")
    variations: IntProperty(name="Variations", description="Motions to generate (one action each)",
                            default=1, min=1, max=16)
    model_guidance: BoolProperty(name="Model's guidance", default=True,
                                 description="Use the guidance scale the model was tuned with")
    guidance: FloatProperty(name="Guidance", description="Classifier-free guidance scale (1 = none)", default=4.0,
                            min=0.0, soft_max=10.0)
    steps: _steps()
    seed: IntProperty(name="Seed", description="Random seed", default=0, min=0)
    target: PointerProperty(name="Armature", type=bpy.types.Object, poll=_is_armature,
                            description="Rig to key; empty: the active object")
    rig_preset: EnumProperty(name="Rig preset", items=_rig_presets,
                             description="How the rig's bones map onto the skeleton's joints")
    user_preset: StringProperty(name="Preset file", subtype='FILE_PATH',
                                description="Your own rig preset (.json, the schema of native/data/presets/README.md)")
    retarget_source: PointerProperty(name="From", type=bpy.types.Object, poll=_is_armature,
                                     description="Rig whose current action is put onto the target")
    foot_contacts: BoolProperty(name="Foot contact cleanup", default=True,
                                description="Hold planted feet still (no sliding) using the contact channels")
    match_scene_fps: BoolProperty(name="Set scene to 20 fps", default=True,
                                  description="Key one frame per motion frame at 20 fps; off: resample "
                                              "the motion to the scene's frame rate")
    segments: CollectionProperty(type=MODDM_PG_segment)
    segments_index: IntProperty(default=0, min=0)
    use_segments: BoolProperty(name="Use segments", default=True,
                               description="Generate the listed segments in order instead of the prompt")
    gap_mode: EnumProperty(name="Gap", default='ACTIONS', items=(
        ('ACTIONS', "Actions", "Between the end of one action and the start of another"),
        ('FRAMES', "Frames", "Between two frames of the current action")))
    gap_from: PointerProperty(name="From", type=bpy.types.Action, description="The action before the gap")
    gap_to: PointerProperty(name="To", type=bpy.types.Action, description="The action after the gap")
    range_start: IntProperty(name="From", default=1, description="First frame (scene frames) of the range")
    range_end: IntProperty(name="To", default=40, description="Last frame (scene frames) of the range")
    # The background job's state (job.py), read-only here: undo restores Scene data, not these.
    running: BoolProperty(name="Running", get=lambda _self: job.current() is not None)
    progress: FloatProperty(name="Progress", subtype='PERCENTAGE', min=0.0, max=100.0, precision=0,
                            get=lambda _self: 100.0 * job.current().fraction if job.current() else 0.0)
    status: StringProperty(name="Status", get=lambda _self: job.current().status() if job.current() else "")


classes = (MODDM_PG_segment, MODDM_PG_bone, MODDM_PG_settings)


def register():
    bpy.types.Scene.moddm = PointerProperty(type=MODDM_PG_settings)
    # The user's bone choices live on the rig, so they travel with it.
    bpy.types.Object.moddm_bones = CollectionProperty(type=MODDM_PG_bone)


def unregister():
    del bpy.types.Object.moddm_bones
    del bpy.types.Scene.moddm
