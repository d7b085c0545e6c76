"""Balance: the body's centre of mass from a published segment-mass table over the mapped bones,
and its distance from the support polygon of the planted feet (issue 24).

Segment masses and centre-of-mass positions are D. A. Winter, *Biomechanics and Motor Control of
Human Movement*, 4th ed. (Wiley, 2009), Table 4.1: fractions of the body mass, and the centre of
each segment as a fraction of its length from the proximal end. The rig's joints stand for
Winter's landmarks: the thigh heads for the greater trochanters, the upper arms' heads for the
glenohumeral joints, the head bone's head for the ear canal (the head and neck's centre), the
ankle and the ball of the foot for the malleolus and the second metatarsal's head. The trunk
(greater trochanter to glenohumeral joint) has its centre half way; a rig without arms keeps
their mass there, one without a head bone puts the head at its neck's end or, failing that, above
the shoulders by a fifth of the trunk. Everything else (fingers, props) weighs nothing.

At rest balance is static: the centre of mass over the support. Walking is not: the centre of
mass passes across a double support at walking speed, and what says whether the feet can still
catch the body is the extrapolated centre of mass of A. L. Hof, M. G. J. Gazendam and W. E.
Sinke, "The condition for dynamic stability", *J. Biomechanics* 38 (2005) 1-8: ``XCoM = CoM +
v / omega0`` with ``omega0 = sqrt(g / l)``, the inverted pendulum of leg length ``l``.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

# Winter (2009), Table 4.1: (mass fraction, centre from the proximal end)
HAND = (0.006, 0.506)
FOREARM = (0.016, 0.430)
UPPER_ARM = (0.028, 0.436)
FOOT = (0.0145, 0.50)
SHANK = (0.0465, 0.433)
THIGH = (0.100, 0.433)
HEAD_NECK = 0.081  # centre at the ear canal (1.000 of C7 to the ear canal)
TRUNK = (0.497, 0.50)  # greater trochanter to glenohumeral joint
LEG_MASS = FOOT[0] + SHANK[0] + THIGH[0]
GRAVITY = 9.81  # m/s^2


def extrapolated_centre(centre, velocity, leg_length: float):
    """Hof et al. (2005)'s extrapolated centre of mass ``centre + velocity / sqrt(g / l)`` of
    floor points and velocities (m, m/s, any matching shapes) for a leg of `leg_length` m."""
    return centre + velocity * np.sqrt(leg_length / GRAVITY)


def upper_body_centre(world: np.ndarray, skeleton, bone_map: dict) -> np.ndarray:
    """(N, 3) the mass-weighted sum (Winter's fractions) of everything above the legs, in the
    capture's world: divide by ``1 - 2 LEG_MASS`` for its centre of mass."""

    def mapped(role) -> bool:
        return bool(bone_map.get(role))

    def head(role) -> np.ndarray:
        """The mapped bone's head (N, 3)."""
        return world[:, skeleton.index(bone_map[role]), :3, 3]

    def tail(role) -> np.ndarray:
        """The mapped bone's tail (N, 3): its head plus its rest length along its Y axis."""
        b = skeleton.index(bone_map[role])
        return world[:, b, :3, 3] + float(skeleton.lengths[b]) * _unit(world[:, b, :3, 1])

    hips = 0.5 * (head("thigh_l") + head("thigh_r"))
    if mapped("upper_arm_l") and mapped("upper_arm_r"):
        shoulders = 0.5 * (head("upper_arm_l") + head("upper_arm_r"))
    elif mapped("neck") or mapped("head"):
        shoulders = head("neck") if mapped("neck") else head("head")
    else:
        shoulders = tail("spine") if mapped("spine") else tail("hips")
    trunk = hips + TRUNK[1] * (shoulders - hips)
    if mapped("head"):
        top = head("head")
    else:
        top = tail("neck") if mapped("neck") else shoulders + 0.2 * (shoulders - hips)
    total = TRUNK[0] * trunk + HEAD_NECK * top
    for side in ("l", "r"):
        roles = [r + "_" + side for r in ("upper_arm", "forearm", "hand")]
        if not all(mapped(r) for r in roles):
            total = total + (HAND[0] + FOREARM[0] + UPPER_ARM[0]) * trunk
            continue
        ends = [head(r) for r in roles] + [tail(roles[-1])]
        for (mass, at), a, b in zip((UPPER_ARM, FOREARM, HAND), ends[:-1], ends[1:]):
            total = total + mass * (a + at * (b - a))
    return total


def leg_centre(hip, knee, ankle, ball):
    """The mass-weighted sum of one leg's thigh, shank and foot, points component-first
    (3, ...) broadcasting: the foot runs from the ankle to the ball."""
    return (
        THIGH[0] * (hip + THIGH[1] * (knee - hip))
        + SHANK[0] * (knee + SHANK[1] * (ankle - knee))
        + FOOT[0] * (ankle + FOOT[1] * (ball - ankle))
    )


# numbers (pairs x corners x points) up to which ``support_distance`` takes every pair in one
# numpy call: a Deform's one sample, where the calls are what cost; above, pair by pair (a map's
# chunk: the pairs' temporaries together cost more than the calls)
TOGETHER = 1 << 13


def support_distance(point, corners) -> np.ndarray:
    """Signed distance (...) of floor points `point` (2, ...) from the convex hull of floor
    points `corners` (2, K, ...): positive outside (the distance to the hull), negative inside
    (minus the distance to its nearest edge). Every pair of corners is a candidate edge; a pair
    with all corners on one side of its line is a hull edge (Graham's criterion), so no sort."""
    k = corners.shape[1]
    nearest = np.full(np.broadcast_shapes(point.shape[1:], corners.shape[2:]), np.inf)
    deepest = np.full(nearest.shape, -np.inf)
    flat = np.zeros(nearest.shape, dtype=bool)  # all corners on one line: no inside
    pairs = list(combinations(range(k), 2))
    together = bool(pairs) and len(pairs) * k * nearest.size <= TOGETHER
    if together:  # the pairs on a new first axis
        groups = [tuple(np.array(pairs, dtype=np.int64).T)]
    else:
        groups = [(slice(a, a + 1), slice(b, b + 1)) for a, b in pairs]  # views

    def over_pairs(x, reduce):
        return reduce(x, axis=0) if together else x[0]

    for a, b in groups:
        pa, pb = corners[:, a], corners[:, b]
        e = pb - pa
        length2 = e[0] ** 2 + e[1] ** 2
        size = np.sqrt(np.maximum(length2, 1e-18))
        nx, ny = e[1] / size, -e[0] / size
        rel = corners[:, None] - pa[:, :, None]
        side = nx[:, None] * rel[0] + ny[:, None] * rel[1]  # (pairs, K, ...)
        eps = 1e-9
        right, left = (side <= eps).all(axis=1), (side >= -eps).all(axis=1)
        qx, qy = point[0] - pa[0], point[1] - pa[1]
        t = nx * qx + ny * qy
        t = np.where(right, t, -t)  # along the outward normal
        deepest = np.maximum(deepest, over_pairs(np.where(right | left, t, -np.inf), np.max))
        flat |= over_pairs(right & left & (length2 > 1e-18), np.any)
        u = np.clip((qx * e[0] + qy * e[1]) / np.maximum(length2, 1e-18), 0.0, 1.0)
        nearest = np.minimum(nearest, over_pairs(np.hypot(qx - u * e[0], qy - u * e[1]), np.min))
    inside = np.isfinite(deepest) & (deepest <= 0) & ~flat
    return np.where(inside, deepest, nearest)


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
