"""The moddm tab in the 3D view's sidebar: generation, the segment list, and editing the motion on the rig."""
import bpy

from . import generation, job, native, operators, preferences, properties, readback
from .native import ModdmError


def _model_dir(context):
    try:
        return generation.resolve_model_dir(preferences.model_dir(context))
    except generation.ModdmError:
        return None


def _segments_on(settings):
    return settings.use_segments and len(settings.segments) > 0


def _follow_model(model_dir):
    """Load the model in the background once the tab is shown; when it is loaded, the fields take its limits
    (on the main thread, from a timer)."""
    if generation.loaded_limits(model_dir) is not None or model_dir in _followed:
        return
    _followed.add(model_dir)
    generation.preload(model_dir)

    def when_loaded():
        limits = generation.loaded_limits(model_dir)
        if limits is None:
            return 0.25 if generation.preloading(model_dir) else None
        properties.use_model_limits(limits)
        for window in bpy.context.window_manager.windows:
            for area in window.screen.areas:
                area.tag_redraw()
        return None
    bpy.app.timers.register(when_loaded, first_interval=0.25)


_followed = set()


def _draw_progress(layout, settings):
    running = job.current()
    if hasattr(layout, "progress"):  # Blender 4.0+
        layout.progress(factor=running.fraction, text=running.status())
    else:  # the bar shows the percentage itself
        layout.prop(settings, "progress", text=running.status(percent=False), slider=True)
    layout.label(text="Esc or undo cancels")


class MODDM_PT_generate(bpy.types.Panel):
    bl_label = "Text to Motion"
    bl_idname = "MODDM_PT_generate"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "moddm"

    def draw(self, context):
        settings = context.scene.moddm
        layout = self.layout
        segments = _segments_on(settings)
        model_dir = _model_dir(context)
        if model_dir is not None:
            _follow_model(model_dir)
        column = layout.column(align=True)
        column.enabled = not segments
        column.prop(settings, "prompt", text="")
        limits = generation.loaded_limits(model_dir) if model_dir is not None else None
        from_text = not segments and generation.lengths_from_text(settings.lengths_from_text, limits)
        if not segments and model_dir is not None:
            parts = generation.clauses(model_dir, settings.prompt, "auto" if from_text else settings.seconds)
            if parts and (len(parts) > 1 or from_text):  # how a chained prompt is generated, clause by clause
                hint = layout.column(align=True)
                hint.scale_y = 0.7
                for i, (caption, seconds) in enumerate(parts, start=1):
                    hint.label(text=f"{i}. {caption} ({seconds:.1f} s)", icon='BLANK1' if i > 1 else 'INFO')
        column = layout.column(align=True)
        if segments:
            total = sum(row.seconds for row in settings.segments)
            count = len(settings.segments)
            column.label(text=f"{count} segment{'s' if count != 1 else ''}, {total:.1f} s", icon='SEQ_STRIP_DUPLICATE')
        else:
            row = column.row(align=True)
            row.enabled = not from_text
            row.prop(settings, "seconds")
            if limits is not None and limits["reads_sentences"]:
                column.prop(settings, "lengths_from_text")
        total = sum(row.seconds for row in settings.segments) if segments else settings.seconds
        in_range = limits is not None and limits["min_seconds"] - 1e-4 <= total <= limits["max_seconds"] + 1e-4
        if limits is not None and not from_text and not in_range:
            column.label(text=f"Model: {limits['min_seconds']:g}-{limits['max_seconds']:g} s", icon='ERROR')
        column.prop(settings, "variations")
        column.prop(settings, "model_guidance")
        if not settings.model_guidance:
            column.prop(settings, "guidance")
        column.prop(settings, "steps")
        column.prop(settings, "seed")
        rig = layout.column()  # labels in their own column, so they fit a narrow sidebar
        rig.use_property_split = True
        rig.use_property_decorate = False
        rig.prop(settings, "target")
        rig.prop(settings, "rig_preset")
        if settings.rig_preset == 'USER':
            row = rig.row(align=True)
            row.prop(settings, "user_preset")
            row.operator("moddm.check_rig_preset", text="", icon='CHECKMARK')
        layout.prop(settings, "foot_contacts")
        layout.prop(settings, "match_scene_fps")
        if settings.running:
            _draw_progress(layout, settings)
        else:
            layout.operator("moddm.generate", icon='PLAY')
        layout.operator("moddm.create_reference_armature", icon='ARMATURE_DATA')
        layout.operator("moddm.import_vrm", icon='IMPORT')


class MODDM_UL_segments(bpy.types.UIList):
    """One row per segment: caption, seconds."""

    def draw_item(self, _context, layout, _data, item, _icon, _active_data, _active_property, _index=0, _flt_flag=0):
        split = layout.split(factor=0.7, align=True)
        split.prop(item, "caption", text="", emboss=False)
        split.prop(item, "seconds", text="")


class _SubPanel:
    """Where the sub-panels of the moddm tab sit, closed at first."""
    bl_parent_id = "MODDM_PT_generate"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "moddm"
    bl_options = {'DEFAULT_CLOSED'}


class MODDM_PT_segments(_SubPanel, bpy.types.Panel):
    """Exact control over a chained motion: each row is generated in turn for its seconds"""
    bl_label = "Segments"
    bl_idname = "MODDM_PT_segments"

    def draw_header(self, context):
        self.layout.prop(context.scene.moddm, "use_segments", text="")

    def draw(self, context):
        settings = context.scene.moddm
        layout = self.layout
        row = layout.row()
        row.enabled = settings.use_segments
        row.template_list("MODDM_UL_segments", "", settings, "segments", settings, "segments_index", rows=3)
        buttons = row.column(align=True)
        buttons.operator("moddm.segment_add", icon='ADD', text="")
        buttons.operator("moddm.segment_remove", icon='REMOVE', text="")
        if not len(settings.segments):
            layout.label(text="Empty: the prompt is used", icon='INFO')


class MODDM_PT_edit(_SubPanel, bpy.types.Panel):
    """Continue, in-between or regenerate the rig's motion with the prompt; each makes a new action"""
    bl_label = "Edit motion"
    bl_idname = "MODDM_PT_edit"

    def draw(self, context):
        settings = context.scene.moddm
        layout = self.layout
        layout.enabled = not settings.running
        obj = settings.target or context.active_object
        data = obj.animation_data if obj is not None and obj.type == 'ARMATURE' else None
        action = data.action if data is not None else None
        if action is not None:
            first, last = readback.action_frames(action)
            layout.label(text=f"{action.name} ({first}-{last})", icon='ACTION')
        else:
            layout.label(text="No action on the rig", icon='INFO')
        layout.operator("moddm.continue_action", icon='FORWARD')

        box = layout.box()
        box.row().prop(settings, "gap_mode", expand=True)
        column = box.column(align=True)
        if settings.gap_mode == 'ACTIONS':
            column.prop(settings, "gap_from", text="From")
            column.prop(settings, "gap_to", text="To")
        else:
            column.prop(settings, "range_start", text="After frame")
            column.prop(settings, "range_end", text="Before frame")
        box.operator("moddm.fill_gap", icon='ARROW_LEFTRIGHT')

        box = layout.box()
        column = box.column(align=True)
        column.prop(settings, "range_start", text="From frame")
        column.prop(settings, "range_end", text="To frame")
        box.operator("moddm.regenerate_range", icon='FILE_REFRESH')


class MODDM_PT_rig(_SubPanel, bpy.types.Panel):
    """The joint -> bone map of the target rig, bones picked by hand, presets saved; another rig's action put on it"""
    bl_label = "Bone map and retarget"
    bl_idname = "MODDM_PT_rig"

    def draw(self, context):
        settings = context.scene.moddm
        layout = self.layout
        obj = settings.target or context.active_object
        if obj is None or obj.type != 'ARMATURE':
            layout.label(text="Pick the target armature above", icon='INFO')
            return
        try:
            chosen = operators.binding_for(obj, settings).mapping
            note = f"{len(chosen)}/{len(native.Skeleton().joint_names)} joints mapped"
        except ModdmError:  # Generate reports why in full
            chosen, note = {}, "Not mapped: pick bones below"
        layout.label(text=note, icon='BONE_DATA')
        column = layout.column(align=True)
        edits = {item.joint: item for item in obj.moddm_bones}
        for j, joint in enumerate(native.Skeleton().joint_names):
            split = column.split(factor=0.4, align=True)
            split.label(text=joint)
            if joint in edits:  # the user's bone, else the preset's shown beside an empty field
                row = split.row(align=True)
                row.prop_search(edits[joint], "bone", obj.data, "bones", text="")
                if not edits[joint].bone:
                    row.label(text=chosen.get(j, "-"))
            else:
                split.label(text=chosen.get(j, "-"))
        row = layout.row(align=True)
        if edits:
            row.operator("moddm.bone_map", text="Clear bone map", icon='X').mode = 'CLEAR'
        else:
            row.operator("moddm.bone_map", text="Edit bone map", icon='GREASEPENCIL').mode = 'EDIT'
        row.operator("moddm.save_rig_preset", icon='FILE_TICK')
        layout.operator("moddm.vrm_bone_map", icon='FILEBROWSER')
        box = layout.box()
        box.prop(settings, "retarget_source")
        box.operator("moddm.retarget_action", icon='ACTION_TWEAK')


classes = (MODDM_UL_segments, MODDM_PT_generate, MODDM_PT_segments, MODDM_PT_edit, MODDM_PT_rig)
