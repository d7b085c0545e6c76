"""The steering and target-preview overlays in the 3D viewport: POST_VIEW draw handlers with
the gpu module. Imported only when Blender has a UI (``bpy.app.background`` is false)."""

from __future__ import annotations

import bpy
import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

FOOTPRINT = (0.95, 0.95, 0.95, 0.9)
FOOTHOLD = (1.0, 0.6, 0.1, 1.0)
HIPS = (0.2, 0.9, 0.4, 0.9)
REACH = (0.1, 0.25, 0.8, 1.0)  # the maps' dark blue
END = (1.0, 1.0, 0.2, 1.0)


def _crosses(points: np.ndarray, size: float) -> np.ndarray:
    """(2 * 2 * K, 3) line ends of a flat cross at each point."""
    arms = np.array([[-size, 0, 0], [size, 0, 0], [0, -size, 0], [0, size, 0]])
    return (points[:, None, :] + arms[None]).reshape(-1, 3)


def _line_shader():
    """The polyline shader for this viewport, blending on, over everything (no depth test)."""
    shader = gpu.shader.from_builtin("POLYLINE_UNIFORM_COLOR")
    _, _, width, height = gpu.state.viewport_get()
    shader.uniform_float("viewportSize", (width, height))
    gpu.state.blend_set("ALPHA")
    gpu.state.depth_test_set("NONE")
    return shader


def _draw_lines(shader, parts) -> None:
    """(primitive, points (K, 3), RGBA, width) polylines, each with at least two points."""
    for kind, points, rgba, line in parts:
        if len(points) < 2:
            continue
        batch = batch_for_shader(shader, kind, {"pos": points.astype(np.float32).tolist()})
        shader.uniform_float("lineWidth", line)
        shader.uniform_float("color", rgba)
        batch.draw(shader)


class SteerOverlay:
    """Draws what `geometry()` (core.steering.OverlayGeometry) gives, in every 3D view."""

    def __init__(self, geometry):
        self.geometry = geometry
        self.handle = None

    def add(self) -> None:
        self.handle = bpy.types.SpaceView3D.draw_handler_add(self._draw, (), "WINDOW", "POST_VIEW")

    def remove(self) -> None:
        if self.handle is not None:
            bpy.types.SpaceView3D.draw_handler_remove(self.handle, "WINDOW")
            self.handle = None

    def _draw(self) -> None:
        g = self.geometry()
        shader = _line_shader()
        lift = np.array([0.0, 0.0, 0.003])  # over a map on the floor
        parts = (
            ("LINES", g.reach.reshape(-1, 3) + lift, REACH, 2.0),
            ("LINE_STRIP", g.hips + lift, HIPS, 2.0),
            ("LINES", _crosses(g.footprints + lift, 0.04), FOOTPRINT, 2.0),
            ("LINES", _crosses(g.footholds + lift, 0.06), FOOTHOLD, 3.0),
            ("LINES", _crosses(g.end[None] + lift, 0.08), END, 3.0),
        )
        _draw_lines(shader, parts)
        gpu.state.blend_set("NONE")


class PreviewOverlay(SteerOverlay):
    """Preview Target: crosses where the feet would touch down, and a square of the map's
    class colour under the target (its outline alone when there is no map cell there);
    `geometry()` gives (footprints (K, 3), target (3,) or None, RGBA or None), world."""

    def _draw(self) -> None:
        footprints, target, colour = self.geometry()
        shader = _line_shader()
        lift = np.array([0.0, 0.0, 0.003])  # over a map on the floor
        parts = [("LINES", _crosses(footprints + lift, 0.05), FOOTHOLD, 3.0)]
        if target is not None:
            corners = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0], [-1, -1, 0]])
            square = target + lift + 0.15 * corners
            parts.append(("LINE_STRIP", square, END if colour is None else tuple(colour), 6.0))
        _draw_lines(shader, parts)
        if target is not None and colour is not None:  # the cell's colour, filled
            fill = gpu.shader.from_builtin("UNIFORM_COLOR")
            tris = (
                target
                + lift
                + 0.15
                * np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, -1, 0], [1, 1, 0], [-1, 1, 0]])
            )
            batch = batch_for_shader(fill, "TRIS", {"pos": tris.astype(np.float32).tolist()})
            fill.uniform_float("color", tuple(colour))
            batch.draw(fill)
        gpu.state.blend_set("NONE")
