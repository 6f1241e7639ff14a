"""Every difference between the Blender releases moddm supports (3.4 to 5.x) that its code meets, in one place:
the add-on and its tests go through these instead of checking versions themselves."""
import bpy
import numpy

# 4.4 introduced slotted (layered) actions; 5.0 removed Action.fcurves, Action.groups and Action.id_root.
SLOTTED_ACTIONS = bpy.app.version >= (4, 4, 0)
# 5.0 always uses nodes for materials and worlds, deprecating their use_nodes switch (new ones still get the
# default Principled BSDF and Background nodes in 5.0.1 and 5.2.6).
ALWAYS_NODES = bpy.app.version >= (5, 0, 0)


def action_fcurves(action):
    """All F-curves of an action, in every slot."""
    if not SLOTTED_ACTIONS:
        return list(action.fcurves)
    return [curve for layer in action.layers for strip in layer.strips for slot in action.slots
            for curve in getattr(strip.channelbag(slot), "fcurves", ())]


def assign_action(animation_data, action, slot=None):
    """Put an action on an ID's animation data, with `slot` (else the action's first) where actions have slots."""
    animation_data.action = action
    if SLOTTED_ACTIONS and action is not None and len(action.slots):
        animation_data.action_slot = slot or action.slots[0]


def action_slot(animation_data):
    """The assigned slot, None before slotted actions."""
    return animation_data.action_slot if SLOTTED_ACTIONS else None


def node_tree(owner):
    """The node tree of a material or world, switched on where that is still a switch."""
    if not ALWAYS_NODES:
        owner.use_nodes = True
    return owner.node_tree


def import_gltf(filepath):
    """Blender's glTF importer. 3.4's uses numpy.bool, which NumPy 1.24 removed and NumPy 2 brought back."""
    if not hasattr(numpy, "bool"):
        numpy.bool = bool
    return bpy.ops.import_scene.gltf(filepath=filepath)


def gltf_animation_options():
    """The glTF exporter's option for "the active action only": export_animation_mode since 3.6, where
    export_nla_strips became a no-op."""
    options = bpy.ops.export_scene.gltf.get_rna_type().properties
    if "export_animation_mode" in options:
        return {"export_animation_mode": 'ACTIVE_ACTIONS'}
    return {"export_nla_strips": False}
