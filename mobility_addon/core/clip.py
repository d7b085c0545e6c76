"""Clip model: a skeleton and its per-frame local channels, and forward kinematics.

FK reproduces Blender's pose evaluation for bones with full inheritance:
``pose[b] = pose[parent] @ (rest[parent]^-1 @ rest[b]) @ basis[b]`` with
``basis = T(location) @ R(rotation) @ S(scale)``, and ``world = object_matrix @ pose``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .errors import MobilityError
from .rotations import ROTATION_MODES, affine_inverse, channels_to_matrix


@dataclass(frozen=True)
class Skeleton:
    names: tuple[str, ...]
    parents: np.ndarray  # (B,) parent index, -1 for a root; parents come before children
    rest: np.ndarray  # (B, 4, 4) bone.matrix_local, armature space
    rotation_modes: tuple[str, ...]
    # (B,) bool, connected bones ignore location; default: none connected
    connected: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    # (B,) rest length head to tail, armature units; default: unknown (NaN)
    lengths: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        n = len(self.names)
        if not len(self.connected):
            object.__setattr__(self, "connected", np.zeros(n, dtype=bool))
        if not len(self.lengths):
            object.__setattr__(self, "lengths", np.full(n, np.nan))
        if self.parents.shape != (n,) or self.rest.shape != (n, 4, 4):
            raise MobilityError("skeleton arrays do not match its %d bones" % n)
        if any(p >= i for i, p in enumerate(self.parents)):
            raise MobilityError("skeleton bones must be ordered parents first")
        bad = [m for m in self.rotation_modes if m not in ROTATION_MODES]
        if bad:
            raise MobilityError("unknown rotation modes: " + ", ".join(sorted(set(bad))))

    def index(self, name: str) -> int:
        return self.names.index(name)

    def heads_rest(self) -> np.ndarray:
        """Rest head positions (B, 3) in armature space."""
        return self.rest[:, :3, 3]

    def is_ancestor(self, ancestor: int, bone: int) -> bool:
        while bone >= 0:
            bone = int(self.parents[bone])
            if bone == ancestor:
                return True
        return False


@dataclass(frozen=True)
class Clip:
    name: str
    skeleton: Skeleton
    frames: np.ndarray  # (N,) scene frame numbers sampled
    fps: float
    location: np.ndarray  # (N, B, 3)
    rotation: np.ndarray  # (N, B, 4) channel values in each bone's rotation mode
    scale: np.ndarray  # (N, B, 3)
    object_matrix: np.ndarray  # (N, 4, 4) armature object world matrix per frame

    def __post_init__(self):
        n, b = len(self.frames), len(self.skeleton.names)
        for label, arr, shape in (
            ("location", self.location, (n, b, 3)),
            ("rotation", self.rotation, (n, b, 4)),
            ("scale", self.scale, (n, b, 3)),
            ("object_matrix", self.object_matrix, (n, 4, 4)),
        ):
            if arr.shape != shape:
                raise MobilityError("clip %s has shape %s, expected %s" % (label, arr.shape, shape))
        for label, arr in (
            ("location", self.location),
            ("rotation", self.rotation),
            ("scale", self.scale),
            ("object matrix", self.object_matrix),
        ):
            if not np.all(np.isfinite(arr)):
                raise MobilityError(
                    "clip %r has non-finite %s values; fix the keys" % (self.name, label)
                )
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise MobilityError("clip %r has no valid frame rate (%r)" % (self.name, self.fps))

    @property
    def frame_count(self) -> int:
        return len(self.frames)

    @property
    def duration(self) -> float:
        return (self.frames[-1] - self.frames[0]) / self.fps


def basis_matrices(clip: Clip) -> np.ndarray:
    """Local ``matrix_basis`` (N, B, 4, 4) of every bone on every frame."""
    sk = clip.skeleton
    n, b = clip.frame_count, len(sk.names)
    basis = np.zeros((n, b, 4, 4))
    modes = np.array(sk.rotation_modes)
    for mode in set(sk.rotation_modes):
        sel = modes == mode
        basis[:, sel, :3, :3] = channels_to_matrix(clip.rotation[:, sel], mode)
    basis[..., :3, :3] *= clip.scale[:, :, None, :]
    basis[..., :3, 3] = np.where(sk.connected[None, :, None], 0.0, clip.location)
    basis[..., 3, 3] = 1.0
    return basis


def rest_offsets(sk: Skeleton) -> np.ndarray:
    """Each bone's rest matrix relative to its parent's (B, 4, 4); roots: the rest itself."""
    offsets = sk.rest.copy()
    has_parent = sk.parents >= 0
    offsets[has_parent] = affine_inverse(sk.rest[sk.parents[has_parent]]) @ sk.rest[has_parent]
    return offsets


def pose_from_basis(sk: Skeleton, basis: np.ndarray) -> np.ndarray:
    """Armature-space pose matrices from basis matrices (..., B, 4, 4).

    A loop over bones (tens), vectorised over all leading axes (frames, samples).
    """
    local = rest_offsets(sk) @ basis
    pose = np.empty_like(local)
    for i, p in enumerate(sk.parents):
        pose[..., i, :, :] = (
            local[..., i, :, :] if p < 0 else pose[..., p, :, :] @ local[..., i, :, :]
        )
    return pose


def forward_kinematics(clip: Clip) -> np.ndarray:
    """World matrices (N, B, 4, 4) of every bone on every frame."""
    return clip.object_matrix[:, None] @ pose_from_basis(clip.skeleton, basis_matrices(clip))


def subclip(clip: Clip, start: int, end: int) -> Clip:
    """Frames start..end (indices, inclusive) of a clip."""
    part = slice(start, end + 1)
    return replace(
        clip,
        frames=clip.frames[part],
        location=clip.location[part],
        rotation=clip.rotation[part],
        scale=clip.scale[part],
        object_matrix=clip.object_matrix[part],
    )
