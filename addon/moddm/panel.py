"""The moddm tab in the 3D view's sidebar."""
import bpy


class MODDM_PT_generate(bpy.types.Panel):
    bl_label = "Text to Motion"
    bl_idname = "MODDM_PT_generate"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "moddm"

    def draw(self, context):
        settings = context.scene.moddm
        layout = self.layout
        layout.prop(settings, "prompt", text="")
        column = layout.column(align=True)
        column.prop(settings, "seconds")
        column.prop(settings, "variations")
        column.prop(settings, "model_guidance")
        if not settings.model_guidance:
            column.prop(settings, "guidance")
        column.prop(settings, "steps")
        column.prop(settings, "seed")
        layout.prop(settings, "target")
        layout.prop(settings, "rig_preset")
        layout.prop(settings, "foot_contacts")
        layout.prop(settings, "match_scene_fps")
        if settings.running:
            if hasattr(layout, "progress"):  # Blender 4.0+
                layout.progress(factor=settings.progress, text=settings.status)
            else:
                layout.prop(settings, "progress", text=settings.status or "Generating")
            layout.label(text="Esc cancels")
        else:
            layout.operator("moddm.generate", icon='PLAY')
        layout.operator("moddm.create_reference_armature", icon='ARMATURE_DATA')


classes = (MODDM_PT_generate,)
