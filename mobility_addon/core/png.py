"""Pictures of maps: the class colours (``CLASS_COLOURS``, indexed by ``quality``'s class
codes), ``map_image`` draws a map as RGBA pixels, ``write_png`` stores them as an 8-bit RGBA
PNG with the standard library only (zlib, struct)."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from .errors import MobilityError

BACKGROUND = (255, 255, 255, 255)
MARK = (0, 0, 0, 255)
# RGBA in [0, 1], indexed by class code: the paper's dark blue, lighter blues, green, yellow,
# orange, red.
CLASS_COLOURS = np.array(
    [
        (0.02, 0.11, 0.50, 1.0),
        (0.13, 0.38, 0.82, 1.0),
        (0.38, 0.62, 0.95, 1.0),
        (0.66, 0.82, 1.00, 1.0),
        (0.16, 0.70, 0.22, 1.0),
        (1.00, 0.88, 0.10, 1.0),
        (1.00, 0.55, 0.05, 1.0),
        (0.86, 0.06, 0.06, 1.0),
    ]
)
NOT_COVERED_COLOUR = np.array((1.0, 1.0, 1.0, 0.0))  # white, see-through (PNG and scene alike)


def class_colours(classes) -> np.ndarray:
    """RGBA (..., 4) of class codes; NOT_COVERED (-1) is transparent."""
    classes = np.asarray(classes)
    table = np.vstack([CLASS_COLOURS, NOT_COVERED_COLOUR])  # index -1 = not covered
    return table[np.where(classes < 0, -1, classes)]


def map_image(cmap, scale: int | None = None, end=None) -> np.ndarray:
    """RGBA uint8 picture (H, W, 4): cells (forward up), the start pose as a black arrow at the
    origin facing +y, the undeformed end `end` (x, y) as a black dot, and a legend of colour
    swatches on the right (one per class, top = best). A volume shows its psi = 0 layer (or
    the nearest)."""
    shown = cmap.picture
    colours = shown.cell_colours()
    grid = shown.grid
    scale = scale or int(max(2, min(16, 480 // max(grid.rows, grid.cols))))
    h, w = grid.rows * scale, grid.cols * scale
    swatch = max(12, scale * 2)
    legend = cmap.legend()
    height = max(h, len(legend) * swatch * 3 // 2 + swatch)
    img = np.empty((height, w + swatch * 3, 4), dtype=np.uint8)
    img[:] = BACKGROUND
    cells = np.repeat(np.repeat(colours[::-1], scale, axis=0), scale, axis=1)  # forward up
    alpha = cells[..., 3:4]
    img[:h, :w] = np.round(255 * (alpha * cells + (1 - alpha) * np.array(BACKGROUND) / 255))
    img[:h, :w, 3] = 255

    def to_pixel(x, y):
        top = grid.y0 + grid.rows * grid.cell
        return (x - grid.x0) / grid.cell * scale, (top - y) / grid.cell * scale

    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    size = max(2.0 * scale, 8.0)
    px, py = to_pixel(0.0, 0.0)
    # the start pose: an arrow (isosceles triangle) at the origin pointing forward (up)
    u, v = (xx - px) / size, (py - yy) / size  # v up
    arrow = (v >= -0.5) & (v <= 1.0) & (np.abs(u) <= 0.45 * (1.0 - v) / 1.5)
    img[:h, :w][arrow] = MARK
    if end is not None:
        ex, ey = to_pixel(float(end[0]), float(end[1]))
        dot = (xx - ex) ** 2 + (yy - ey) ** 2 <= (0.35 * size) ** 2
        img[:h, :w][dot] = MARK
    # legend: swatches top-down in code order, framed in black
    for k, (_, rgba) in enumerate(legend):
        top = swatch // 2 + k * (swatch * 3 // 2)
        left = w + swatch
        img[top : top + swatch, left : left + swatch] = MARK
        img[top + 1 : top + swatch - 1, left + 1 : left + swatch - 1] = np.round(255 * rgba)
    return img


def png_bytes(image: np.ndarray) -> bytes:
    """A PNG (8-bit RGBA, no filtering) of an (H, W, 4) uint8 image."""
    image = np.ascontiguousarray(image, dtype=np.uint8)
    if image.ndim != 3 or image.shape[2] != 4:
        raise MobilityError("a PNG image must be (height, width, 4) RGBA")
    h, w = image.shape[:2]
    raw = np.concatenate([np.zeros((h, 1), dtype=np.uint8), image.reshape(h, w * 4)], axis=1)

    def chunk(tag: bytes, data: bytes) -> bytes:
        body = tag + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    header = struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
        + chunk(b"IEND", b"")
    )


def write_png(path, image: np.ndarray) -> Path:
    path = Path(path)
    path.write_bytes(png_bytes(image))
    return path
