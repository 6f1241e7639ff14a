"""Generation settings, stored on the Scene (saved with the .blend)."""
import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)

from .retarget import PRESETS


def _is_armature(_self, obj):
    return obj.type == 'ARMATURE'


class MODDM_PG_segment(bpy.types.PropertyGroup):
    caption: StringProperty(name="Caption", description="What the character does in this segment",
                            default="a person walks forward")
    seconds: FloatProperty(name="Seconds", description="Length of this segment", default=3.0, min=0.0,
                           soft_max=30.0, step=10, precision=1, unit='TIME_ABSOLUTE')


class MODDM_PG_settings(bpy.types.PropertyGroup):
    prompt: StringProperty(name="Prompt", description="What the character does", default="a person walks forward")
    seconds: FloatProperty(name="Duration", description="Length of the motion", default=4.0, min=0.0,
                           unit='TIME_ABSOLUTE')  # the model's limits are checked on use (gen.info)
    variations: IntProperty(name="Variations", description="Motions to generate (one action each)",
                            default=1, min=1, max=16)
    model_guidance: BoolProperty(name="Model's guidance", default=True,
                                 description="Use the guidance scale the model was tuned with")
    guidance: FloatProperty(name="Guidance", description="Classifier-free guidance scale (1 = none)", default=4.0,
                            min=0.0, soft_max=10.0)
    steps: IntProperty(name="Steps", default=0, min=0,
                       description="Diffusion steps; 0 takes all of the model's (fewer jump with a stride: faster)")
    seed: IntProperty(name="Seed", description="Random seed", default=0, min=0)
    target: PointerProperty(name="Armature", type=bpy.types.Object, poll=_is_armature,
                            description="Rig to key; empty: the active object")
    rig_preset: EnumProperty(name="Bone names", items=PRESETS, default='AUTO',
                             description="How the rig's bones map onto the skeleton's joints")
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
    running: BoolProperty(default=False, options={'SKIP_SAVE'})
    progress: FloatProperty(default=0.0, min=0.0, max=1.0, subtype='FACTOR', options={'SKIP_SAVE'})
    status: StringProperty(default="", options={'SKIP_SAVE'})


classes = (MODDM_PG_segment, MODDM_PG_settings)


def register():
    bpy.types.Scene.moddm = PointerProperty(type=MODDM_PG_settings)


def unregister():
    del bpy.types.Scene.moddm
