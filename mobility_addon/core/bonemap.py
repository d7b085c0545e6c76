"""Bone mapping: find the legs (and spine, head, arms) of a rig from names, confirm by geometry.

Names are split into a side (left, right or none) and a stem; roles are found by stem keywords,
legs as chains (thigh -> shin -> foot -> toe), and the guess is confirmed by the rest geometry:
each chain is connected, legs hang down, and left is really on the left of the feet's facing.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from itertools import pairwise

import numpy as np

from .clip import Skeleton
from .errors import MobilityError
from .rotations import determinant3

LEG_ROLES = ("thigh", "shin", "foot", "toe")
ARM_ROLES = ("upper_arm", "forearm", "hand")
SIDES = ("l", "r")
SIDE_WORDS = {"l": "left", "r": "right"}
REQUIRED_ROLES = ("hips",) + tuple("%s_%s" % (r, s) for s in SIDES for r in LEG_ROLES[:3])
OPTIONAL_ROLES = ("spine", "neck", "head") + tuple(
    "%s_%s" % (r, s) for s in SIDES for r in ("toe",) + ARM_ROLES
)
ROLES = REQUIRED_ROLES + OPTIONAL_ROLES
# A control rig's controls, the bones results are keyed on (``blender.controls``), Rigify's by
# default; an IK/FK switch is a custom property, as `bone["property"]` (1 = FK, as Rigify's).
CONTROL_ROLES = (
    "root",
    "torso",
    *("%s_%s" % (r, s) for s in SIDES for r in ("foot_ik", "pole", "ik_switch")),
)
RIGIFY_CONTROLS = {
    "root": "root",
    "torso": "torso",
    **{"foot_ik_" + s: "foot_ik." + s.upper() for s in SIDES},
    **{"pole_" + s: "thigh_ik_target." + s.upper() for s in SIDES},
    **{"ik_switch_" + s: 'thigh_parent.%s["IK_FK"]' % s.upper() for s in SIDES},
}
# The deform role each control follows.
CONTROL_FOLLOWS = {
    "torso": "hips",
    **{"foot_ik_" + s: "foot_" + s for s in SIDES},
    **{"pole_" + s: "shin_" + s for s in SIDES},
}
_SWITCH = re.compile(r'^(?P<bone>[^\[]+)\["(?P<prop>[^"]+)"\]$')


def switch_path(text: str) -> tuple[str, str] | None:
    """(bone, property) of an IK/FK switch written `bone["property"]`, or None."""
    m = _SWITCH.match(text.strip())
    return (m.group("bone"), m.group("prop")) if m else None


def resolve_controls(bone_names, user: Mapping[str, str] | None = None) -> dict[str, str]:
    """Control role -> bone (or switch path): the user's where set, else Rigify's name when
    the rig has that bone."""
    names = set(bone_names)
    out = {}
    for role in CONTROL_ROLES:
        value = (user or {}).get(role) or RIGIFY_CONTROLS.get(role, "")
        bone = (switch_path(value) or (value,))[0]
        if value and bone in names:
            out[role] = value
    return out


KEYWORDS = {
    "thigh": ("upleg", "thigh", "upperleg"),
    "shin": ("shin", "calf", "lowerleg", "knee", "leg"),
    "foot": ("foot", "ankle"),
    "toe": ("toe", "ball"),
    "spine": ("spine", "back", "chest", "torso", "abdomen"),
    "neck": ("neck",),
    "head": ("head",),
    "upper_arm": ("upperarm", "arm"),
    "forearm": ("forearm", "lowerarm", "elbow"),
    "hand": ("hand", "wrist"),
}
# Helper bones of control rigs that share the keywords of the deforming ones.
HELPER_TOKENS = (
    "twist",
    "roll",
    "ik",
    "fk",
    "pole",
    "target",
    "tweak",
    "parent",
    "socket",
    "helper",
    "end",
    "nub",
    "ctrl",
    "offset",
    "null",
)
PREFIX_RANK = {"DEF": 0, "": 1, "ORG": 2}

_SIDE_PATTERNS = (
    re.compile(r"^(?P<side>left|right)(?=[^a-z]|$)|(?<=[^a-z])(?P<side2>left|right)$", re.I),
    re.compile(r"^(?P<side>Left|Right)|(?P<side2>Left|Right)(?=[A-Z0-9_.\-]|$)"),
    re.compile(r"[._\- ](?P<side>[LRlr])(?=$|[._\- \d])"),
    re.compile(r"^(?P<side>[LRlr])[._\- ]"),
    re.compile(r"^(?P<side>[LR])(?=[A-Z])"),
)


def split_name(name: str) -> tuple[str, str, str, bool]:
    """(prefix, side, stem, is_helper), e.g. ``'DEF-thigh.L.001'`` -> ``'DEF', 'l', 'thigh001'``."""
    bare = name.rsplit(":", 1)[-1]
    prefix = ""
    m = re.match(r"^(DEF|ORG|MCH)[-_.]", bare)
    if m:
        prefix, bare = m.group(1), bare[m.end() :]
    side = ""
    for pattern in _SIDE_PATTERNS:
        m = pattern.search(bare)
        if m:
            side = (m.group("side") or m.groupdict().get("side2") or "")[0].lower()
            bare = bare[: m.start()] + bare[m.end() :]
            break
    words = re.split(r"[^A-Za-z0-9]+|(?<=[a-z])(?=[A-Z])", bare)
    helper = prefix == "MCH" or any(w.lower() in HELPER_TOKENS for w in words)
    return prefix, side, re.sub(r"[^a-z0-9]", "", bare.lower()), helper


def _matches(stem: str, role: str) -> bool:
    words = KEYWORDS[role]
    if role == "upper_arm" and ("forearm" in stem or "lowerarm" in stem):
        return False
    if role == "shin" and ("upleg" in stem or "upperleg" in stem):
        return False
    return any(w in stem for w in words)


def _depth(sk: Skeleton, i: int) -> int:
    d = 0
    while sk.parents[i] >= 0:
        i, d = int(sk.parents[i]), d + 1
    return d


def _pick(sk: Skeleton, candidates: list[int]) -> int | None:
    """The deforming, shallowest, least-suffixed candidate."""
    if not candidates:
        return None

    def key(i):
        prefix, _, stem, _ = split_name(sk.names[i])
        return (PREFIX_RANK.get(prefix, 3), _depth(sk, i), bool(re.search(r"\d$", stem)), i)

    return min(candidates, key=key)


def guess_bone_map(sk: Skeleton) -> dict[str, str]:
    """Role -> bone name for every role found by name and hierarchy; may be incomplete."""
    parsed = [split_name(n) for n in sk.names]
    usable = [i for i, p in enumerate(parsed) if not p[3]]
    result: dict[str, str] = {}

    def find(role, side, within=None):
        cands = [
            i
            for i in usable
            if parsed[i][1] == side
            and _matches(parsed[i][2], role)
            and (within is None or sk.is_ancestor(within, i))
        ]
        return _pick(sk, cands)

    thighs = {}
    for side in SIDES:
        chain_root = None
        for role in LEG_ROLES:
            found = find(role, side, chain_root)
            if found is None and role == "foot":
                found = find(role, side)  # hanging from another bone: the leg is solved in world
            if found is None:
                break
            result["%s_%s" % (role, side)] = sk.names[found]
            chain_root = found
        if "thigh_" + side in result:
            thighs[side] = sk.index(result["thigh_" + side])
        for role in ARM_ROLES:
            found = find(
                role,
                side,
                sk.index(result["upper_arm_" + side])
                if role != "upper_arm" and "upper_arm_" + side in result
                else None,
            )
            if found is not None:
                result["%s_%s" % (role, side)] = sk.names[found]
    if thighs:  # with one leg, the hips are still its thigh's parent: name what is missing
        legs = list(thighs.values())
        a, b = legs[0], legs[-1]
        hips = _common_ancestor(sk, a, b) if a != b else int(sk.parents[a])
        hips = None if hips is not None and hips < 0 else hips
        if hips is not None:
            result["hips"] = sk.names[hips]
            for role in ("spine", "neck", "head"):
                found = find(role, "", hips)
                if found is not None:
                    result[role] = sk.names[found]
    return result


def _common_ancestor(sk: Skeleton, a: int, b: int) -> int | None:
    ancestors = set()
    while a >= 0:
        a = int(sk.parents[a])
        ancestors.add(a)
    while b >= 0:
        b = int(sk.parents[b])
        if b in ancestors and b >= 0:
            return b
    return None


def check_bone_map(sk: Skeleton, bone_map: Mapping[str, str], pose: np.ndarray) -> list[str]:
    """Problems with a bone map, as sentences; empty when it is usable.

    ``pose`` (F, B, 4, 4) holds world bone matrices on the clip's frames, so 'down' and 'left'
    are the scene's as the clip moves: rest poses can be anything (laid along one axis, A or T).
    """
    missing = [r for r in REQUIRED_ROLES if not bone_map.get(r)]
    if missing:
        return ["missing roles: " + ", ".join(missing)]
    unknown = sorted({v for v in bone_map.values() if v and v not in sk.names})
    if unknown:
        return ["bones not in the armature: " + ", ".join(unknown)]
    idx = {r: sk.index(b) for r, b in bone_map.items() if b}
    problems = []
    for side in SIDES:
        chain = [idx[r + "_" + side] for r in LEG_ROLES if r + "_" + side in idx]
        for parent, child in pairwise(chain):
            if child == idx["foot_" + side]:
                continue  # a foot may hang from another bone: the leg is solved in world space
            if not sk.is_ancestor(parent, child):
                problems.append("%s is not below %s" % (sk.names[child], sk.names[parent]))
        if not sk.is_ancestor(idx["hips"], chain[0]) and idx["hips"] != chain[0]:
            problems.append("%s is not below the hips %s" % (sk.names[chain[0]], bone_map["hips"]))
    if problems:
        return problems
    if np.median(determinant3(pose[:, idx["hips"], :3, :3])) < 0:
        return [
            "the armature is mirrored (a negative scale on the object or a parent); apply the "
            "scale (Object > Apply > Scale) or clear the mirror first"
        ]
    heads, axes = pose[..., :3, 3], pose[..., :3, 1]
    for side in SIDES:
        drop = heads[:, idx["thigh_" + side], 2] - heads[:, idx["foot_" + side], 2]
        if np.median(drop) <= 0:
            problems.append("the %s leg does not hang down from the hips" % SIDE_WORDS[side])
    # Feet point forward: the foot-to-toe direction, or the foot bone's own axis without toes.
    forward = np.zeros(heads.shape[:1] + (3,))
    for side in SIDES:
        foot = idx["foot_" + side]
        toe = idx.get("toe_" + side)
        forward += heads[:, toe] - heads[:, foot] if toe is not None else axes[:, foot]
    forward[:, 2] = 0.0
    right = np.cross(forward, [0.0, 0.0, 1.0])
    across = np.einsum("fi,fi->f", heads[:, idx["thigh_r"]] - heads[:, idx["thigh_l"]], right)
    if np.median(across) <= 0:
        problems.append(
            "left and right look swapped: the left thigh is on the right of the direction "
            "the feet point to"
        )
    return problems


def unmapped_message(obj_name: str, problems: list[str]) -> str:
    return (
        "Cannot map the legs of '%s': %s. Assign the bones in the Mobility panel "
        "(Bone Map) or load a bone-map preset, then run again." % (obj_name, "; ".join(problems))
    )


def resolve_bone_map(
    sk: Skeleton, pose: np.ndarray, obj_name: str, user_map: Mapping[str, str] | None = None
) -> dict[str, str]:
    """The user's map where set, completed by the guess; raises MobilityError if unusable.
    ``pose``: world bone matrices (F, B, 4, 4) on the clip's frames (see check_bone_map)."""
    guess = guess_bone_map(sk)
    merged = {r: (user_map or {}).get(r) or guess.get(r, "") for r in ROLES}
    problems = check_bone_map(sk, merged, pose)
    if problems:
        raise MobilityError(unmapped_message(obj_name, problems))
    return {r: b for r, b in merged.items() if b}


def bone_map_to_json(bone_map: Mapping[str, str]) -> str:
    roles = ROLES + tuple(r for r in CONTROL_ROLES if bone_map.get(r))
    return json.dumps(
        {"mobility_bone_map": 1, "roles": {r: bone_map.get(r, "") for r in roles}}, indent=2
    )


def bone_map_from_json(text: str) -> dict[str, str]:
    try:
        data = json.loads(text)
        roles = data["roles"]
    except (ValueError, KeyError, TypeError) as exc:
        raise MobilityError("not a Mobility bone-map preset (%s)" % exc) from None
    if not isinstance(roles, dict):
        raise MobilityError("not a Mobility bone-map preset (its roles are not a mapping)")
    unknown = sorted(set(roles) - set(ROLES) - set(CONTROL_ROLES))
    if unknown:
        raise MobilityError("bone-map preset has unknown roles: " + ", ".join(unknown))
    return {r: str(b) for r, b in roles.items() if b}
