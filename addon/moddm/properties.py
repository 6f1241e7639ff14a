"""Generation settings, stored on the Scene (saved with the .blend)."""
import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from .retarget import PRESETS


def _is_armature(_self, obj):
    return obj.type == 'ARMATURE'


class MODDM_PG_settings(bpy.types.PropertyGroup):
    prompt: StringProperty(name="Prompt", description="What the character does", default="a person walks forward")
    seconds: FloatProperty(name="Duration", description="Length of the motion", default=4.0, min=0.0,
                           soft_min=2.0, soft_max=9.8, unit='TIME_ABSOLUTE')
    variations: IntProperty(name="Variations", description="Motions to generate (one action each)",
                            default=1, min=1, max=16)
    model_guidance: BoolProperty(name="Model's guidance", default=True,
                                 description="Use the guidance scale the model was tuned with")
    guidance: FloatProperty(name="Guidance", description="Classifier-free guidance scale (1 = none)", default=4.0,
                            min=0.0, soft_max=10.0)
    steps: IntProperty(name="Steps", description="Diffusion steps", default=100, min=1, soft_max=200)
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
    running: BoolProperty(default=False, options={'SKIP_SAVE'})
    progress: FloatProperty(default=0.0, min=0.0, max=1.0, subtype='FACTOR', options={'SKIP_SAVE'})
    status: StringProperty(default="", options={'SKIP_SAVE'})


classes = (MODDM_PG_settings,)


def register():
    bpy.types.Scene.moddm = PointerProperty(type=MODDM_PG_settings)


def unregister():
    del bpy.types.Scene.moddm
