"""Add-on preferences: where the model lives."""
import bpy
from bpy.props import StringProperty

from .generation import default_model_dir
from .native import load_problem


class MODDM_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    model_dir: StringProperty(name="Model directory", subtype='DIR_PATH', default="",
                              description="Folder with the trained model; empty: the model shipped with the add-on")

    def draw(self, _context):
        problem = load_problem()
        if problem:
            self.layout.label(text=problem, icon='ERROR')
        self.layout.prop(self, "model_dir")
        if not self.model_dir:
            self.layout.label(text=f"Using {default_model_dir()}")


def model_dir(context):
    addon = context.preferences.addons.get(__package__)
    return addon.preferences.model_dir if addon is not None else ""


classes = (MODDM_AP_preferences,)
