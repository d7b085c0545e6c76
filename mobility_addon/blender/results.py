"""Result actions: what each was made from (the user's source action, the operator's kind,
the armature it was made for), found again so that re-running an operator replaces its own
result only, and kept with the file whatever is assigned (a fake user)."""

from __future__ import annotations

import logging

import bpy

from . import compat

RESULT_TAG = "mobility_source_action"  # custom property: the action a result was made from
RESULT_KIND = "mobility_result"
SOURCE_SLOT = "mobility_source_slot"  # custom property: the identifier of the source's slot
RESULT_OBJECT = "mobility_object"  # custom property: the armature object a result was made for
log = logging.getLogger(__name__)


def source_of(action):
    """The user's source action behind `action` (itself unless it is one of our results)."""
    source = action.get(RESULT_TAG)
    return source if isinstance(source, bpy.types.Action) else action


def results_of(source, obj=None):
    """Our result actions made from `source` (for the armature `obj`, when given)."""
    made = [a for a in bpy.data.actions if a.get(RESULT_TAG) == source]
    return made if obj is None else [a for a in made if _made_for(a, obj, source)]


def _made_for(result, obj, source) -> bool:
    """Whether `result` is the armature `obj`'s: made for an object of its name, or for one
    renamed since (no object has the name it was made for) when `obj` is the one armature
    playing `source` (through it or a result of it) or picking it as its clip. The name, not
    an ID pointer: a pointer would keep a deleted armature in the file."""
    name = result.get(RESULT_OBJECT) or ""
    if name == obj.name:
        return True
    if bpy.data.objects.get(name) is not None:
        return False
    players = [
        o
        for o in bpy.data.objects
        if o.type == "ARMATURE"
        and (
            o.mobility.action == source
            or (o.animation_data and o.animation_data.action
                and source_of(o.animation_data.action) == source)
        )
    ]  # fmt: skip
    return players == [obj]


def result_name(source, kind: str) -> str:
    return "%s [%s]" % (source.name, kind)


def prepare_result_action(obj, source, kind: str, source_slot=None):
    """The result action of `kind` for `source`: the previous one emptied, else a new one;
    assigned to `obj` with a slot named as the source's. Returns (action, slot)."""
    name = result_name(source, kind)
    old = next((a for a in results_of(source, obj) if a.get(RESULT_KIND) == kind), None)
    if old is not None:
        log.debug("replacing '%s'", old.name)
        bpy.data.actions.remove(old)
    action, slot = compat.new_action_for(obj, name, source_slot)
    action[RESULT_TAG] = source  # a real reference: saving the file keeps the source
    action[RESULT_KIND] = kind
    action[RESULT_OBJECT] = obj.name
    # kept with the file whatever is assigned: the user can assign another action, or another
    # result, and save (README, "Nothing lost")
    action.use_fake_user = True
    return action, slot
