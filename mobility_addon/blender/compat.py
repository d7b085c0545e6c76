"""All action access, for Blender 4.5 and 5.0 (layered, slotted actions).

5.0 removed ``Action.fcurves``/``groups``/``id_root``; 4.5 has both APIs and may still hold
legacy actions. Everything else in the add-on goes through these functions.
"""

from __future__ import annotations

import bpy
from bpy_extras import anim_utils

LEGACY_API = bpy.app.version < (5, 0, 0)


def assigned_action(id_data):
    """(action, slot) assigned to an ID, or (None, None)."""
    ad = id_data.animation_data
    if ad is None or ad.action is None:
        return None, None
    return ad.action, ad.action_slot


def assign(id_data, action, slot) -> None:
    """Assign `action` (may be None) through `slot` to an ID, as the Action Editor does."""
    ad = id_data.animation_data or id_data.animation_data_create()
    ad.action = action
    if action is not None and slot is not None and not (LEGACY_API and action.is_action_legacy):
        ad.action_slot = slot


def slot_for(action, id_data, wanted: str = ""):
    """(slot, note) to read `action` through for `id_data`: the slot identified by `wanted`,
    else the one the ID used last, else the action's only slot (with a note saying so); None
    for a legacy action of Blender 4.5 (it has no slots) or when no slot fits."""
    if LEGACY_API and action.is_action_legacy:
        return None, ""
    ad = id_data.animation_data
    last = ad.last_slot_identifier if ad is not None else ""
    for identifier in (wanted, last):
        slot = action.slots.get(identifier) if identifier else None
        if slot is not None:
            return slot, ""
    if len(action.slots) == 1:
        slot = action.slots[0]
        return slot, "action '%s' had no slot assigned to '%s'; using its only slot '%s'" % (
            action.name,
            id_data.name,
            slot.name_display,
        )
    return None, ""


def fcurves(action, slot) -> list:
    """The F-curves animating `slot` in `action` (empty when there are none)."""
    if LEGACY_API and action.is_action_legacy:
        return list(action.fcurves)
    if slot is None:
        return []
    bag = anim_utils.action_get_channelbag_for_slot(action, slot)
    return list(bag.fcurves) if bag is not None else []


def ensure_channelbag(action, slot):
    """The channel bag of `slot` on the action's first layer and strip, created if needed."""
    if not action.layers:
        action.layers.new("Layer")
    layer = action.layers[0]
    if not layer.strips:
        layer.strips.new(type="KEYFRAME")
    return layer.strips[0].channelbag(slot, ensure=True)


def new_action_for(id_data, name: str, like_slot=None):
    """A new, empty action with one slot for `id_data`, assigned to it; returns (action, slot).

    The slot takes the identifier of `like_slot` (the source's), so that switching the ID
    between source and result in the Action Editor keeps a slot assigned both ways."""
    action = bpy.data.actions.new(name)
    slot_name = like_slot.name_display if like_slot is not None else id_data.name
    slot = action.slots.new(id_type=id_data.id_type, name=slot_name)
    ad = id_data.animation_data or id_data.animation_data_create()
    ad.action = action
    ad.action_slot = slot
    return action, slot


def new_fcurve(bag, data_path: str, index: int, group: str = ""):
    """A new F-curve in a channel bag, in the named channel group (made if missing)."""
    if not LEGACY_API:
        return bag.fcurves.new(data_path, index=index, group_name=group)
    fc = bag.fcurves.new(data_path, index=index)  # 4.5 has no group_name argument
    if group:
        fc.group = bag.groups.get(group) or bag.groups.new(group)
    return fc


def copied_fcurve(bag, src):
    """A copy of `src` in the channel bag, made by Blender (keys, handles, modifiers and
    settings), in a group of the source's group name; None where Blender has no such copy
    (4.5)."""
    curves = bag.fcurves
    if not hasattr(curves, "new_from_fcurve"):
        return None
    fc = curves.new_from_fcurve(src)
    if src.group is not None:
        fc.group = bag.groups.get(src.group.name) or bag.groups.new(src.group.name)
    return fc
