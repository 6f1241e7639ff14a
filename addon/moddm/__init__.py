"""moddm: text-to-motion for Blender (MoDDM discrete diffusion over motion tokens)."""

bl_info = {
    "name": "moddm: text to motion",
    "author": "moddm contributors",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "3D Viewport > Sidebar > moddm",
    "description": "Generate character animation from a sentence and key it onto an armature",
    "category": "Animation",
}

import bpy

from . import job, native, operators, panel, preferences, properties

_modules = (properties, preferences, operators, panel)


def register():
    for module in _modules:
        for cls in module.classes:
            bpy.utils.register_class(cls)
    properties.register()
    job.register()
    # The add-on stays enabled without its compiled core (say LibTorch is missing), saying what to install; the
    # preferences show it too, and every operator reports it.
    problem = native.load_problem()
    if problem:
        print(f"moddm: {problem}")


def unregister():
    job.unregister()
    properties.unregister()
    for module in reversed(_modules):
        for cls in reversed(module.classes):
            bpy.utils.unregister_class(cls)
