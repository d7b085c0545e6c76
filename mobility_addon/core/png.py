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
START_LABEL = "start pose: the cycle's first frame, facing up"
END_LABEL = "undeformed end: no stretch, turn or orientation"
EMPTY_LABEL = "white: no deformation ends there"
# A 5 x 7 pixel font with two rows of descenders (one glyph per line: the character, then its
# rows), enough for the pictures' labels without a font library; others draw as "?".
_GLYPHS = """
A .###. #...# #...# ##### #...# #...# #...#
B ####. #...# #...# ####. #...# #...# ####.
C .###. #...# #.... #.... #.... #...# .###.
D ####. #...# #...# #...# #...# #...# ####.
E ##### #.... #.... ####. #.... #.... #####
F ##### #.... #.... ####. #.... #.... #....
G .###. #...# #.... #.### #...# #...# .####
H #...# #...# #...# ##### #...# #...# #...#
I .###. ..#.. ..#.. ..#.. ..#.. ..#.. .###.
J ..### ...#. ...#. ...#. ...#. #..#. .##..
K #...# #..#. #.#.. ##... #.#.. #..#. #...#
L #.... #.... #.... #.... #.... #.... #####
M #...# ##.## #.#.# #.#.# #...# #...# #...#
N #...# #...# ##..# #.#.# #..## #...# #...#
O .###. #...# #...# #...# #...# #...# .###.
P ####. #...# #...# ####. #.... #.... #....
Q .###. #...# #...# #...# #.#.# #..#. .##.#
R ####. #...# #...# ####. #.#.. #..#. #...#
S .#### #.... #.... .###. ....# ....# ####.
T ##### ..#.. ..#.. ..#.. ..#.. ..#.. ..#..
U #...# #...# #...# #...# #...# #...# .###.
V #...# #...# #...# #...# #...# .#.#. ..#..
W #...# #...# #...# #.#.# #.#.# #.#.# .#.#.
X #...# #...# .#.#. ..#.. .#.#. #...# #...#
Y #...# #...# .#.#. ..#.. ..#.. ..#.. ..#..
Z ##### ....# ...#. ..#.. .#... #.... #####
a ..... ..... .###. ....# .#### #...# .####
b #.... #.... #.##. ##..# #...# #...# ####.
c ..... ..... .###. #.... #.... #...# .###.
d ....# ....# .##.# #..## #...# #...# .####
e ..... ..... .###. #...# ##### #.... .###.
f ..##. .#..# .#... ###.. .#... .#... .#...
g ..... ..... .#### #...# #...# #...# .#### ....# .###.
h #.... #.... #.##. ##..# #...# #...# #...#
i ..#.. ..... .##.. ..#.. ..#.. ..#.. .###.
j ...#. ..... ..##. ...#. ...#. ...#. ...#. #..#. .##..
k #.... #.... #..#. #.#.. ##... #.#.. #..#.
l .##.. ..#.. ..#.. ..#.. ..#.. ..#.. .###.
m ..... ..... ##.#. #.#.# #.#.# #...# #...#
n ..... ..... #.##. ##..# #...# #...# #...#
o ..... ..... .###. #...# #...# #...# .###.
p ..... ..... ####. #...# #...# #...# ####. #.... #....
q ..... ..... .#### #...# #...# #...# .#### ....# ....#
r ..... ..... #.##. ##..# #.... #.... #....
s ..... ..... .###. #.... .###. ....# ####.
t .#... .#... ###.. .#... .#... .#..# ..##.
u ..... ..... #...# #...# #...# #..## .##.#
v ..... ..... #...# #...# #...# .#.#. ..#..
w ..... ..... #...# #...# #.#.# #.#.# .#.#.
x ..... ..... #...# .#.#. ..#.. .#.#. #...#
y ..... ..... #...# #...# #...# #...# .#### ....# .###.
z ..... ..... ##### ...#. ..#.. .#... #####
0 .###. #...# #..## #.#.# ##..# #...# .###.
1 ..#.. .##.. ..#.. ..#.. ..#.. ..#.. .###.
2 .###. #...# ....# ...#. ..#.. .#... #####
3 ##### ...#. ..#.. ...#. ....# #...# .###.
4 ...#. ..##. .#.#. #..#. ##### ...#. ...#.
5 ##### #.... ####. ....# ....# #...# .###.
6 ..##. .#... #.... ####. #...# #...# .###.
7 ##### ....# ...#. ..#.. .#... .#... .#...
8 .###. #...# #...# .###. #...# #...# .###.
9 .###. #...# #...# .#### ....# ...#. .##..
. ..... ..... ..... ..... ..... .##.. .##..
, ..... ..... ..... ..... ..... .##.. .##.. ..#.. .#...
% ##... ##..# ...#. ..#.. .#... #..## ...##
( ...#. ..#.. .#... .#... .#... ..#.. ...#.
) .#... ..#.. ...#. ...#. ...#. ..#.. .#...
- ..... ..... ..... ##### ..... ..... .....
+ ..... ..#.. ..#.. ##### ..#.. ..#.. .....
: ..... .##.. .##.. ..... .##.. .##.. .....
/ ..... ....# ...#. ..#.. .#... #.... .....
' ..#.. ..#.. .#... ..... ..... ..... .....
= ..... ..... ##### ..... ##### ..... .....
< ...#. ..#.. .#... #.... .#... ..#.. ...#.
> .#... ..#.. ...#. ....# ...#. ..#.. .#...
? .###. #...# ....# ...#. ..#.. ..... ..#..
"""
GLYPH_W, GLYPH_H = 6, 9  # advance (a column of space) and height, in font pixels
FONT = {
    line[0]: np.array([[c == "#" for c in row] for row in line[2:].split()])
    for line in _GLYPHS.strip().splitlines()
}
FONT = {c: np.vstack([g, np.zeros((GLYPH_H - len(g), 5), bool)]) for c, g in FONT.items()}
FONT[" "] = np.zeros((GLYPH_H, 5), dtype=bool)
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


def text_mask(text: str, size: int = 1) -> np.ndarray:
    """(9 size, 6 size len(text)) pixels of `text` in the font, each font pixel a `size` x
    `size` block."""
    gap = np.zeros((GLYPH_H, 1), dtype=bool)
    empty = [np.zeros((GLYPH_H, 0), bool)]
    parts = [np.hstack([FONT.get(c, FONT["?"]), gap]) for c in text] or empty
    return np.kron(np.hstack(parts), np.ones((size, size), dtype=bool)).astype(bool)


def draw_text(img: np.ndarray, text: str, left: int, top: int, size: int = 1, colour=MARK):
    """Draw `text` with its top left corner at pixel (left, top), clipped to the image."""
    mask = text_mask(text, size)
    h = min(mask.shape[0], img.shape[0] - top)
    w = min(mask.shape[1], img.shape[1] - left)
    if h > 0 and w > 0:
        img[top : top + h, left : left + w][mask[:h, :w]] = colour


def _arrow(xx, yy, px, py, size):
    """Pixels of the start pose's arrow (an isosceles triangle pointing up) at (px, py)."""
    u, v = (xx - px) / size, (py - yy) / size  # v up
    return (v >= -0.5) & (v <= 1.0) & (np.abs(u) <= 0.45 * (1.0 - v) / 1.5)


def _dot(xx, yy, px, py, size):
    return (xx - px) ** 2 + (yy - py) ** 2 <= (0.35 * size) ** 2


def nice_length(most: float) -> float:
    """The longest 1, 2 or 5 times a power of ten metres that is at most `most` metres."""
    power = 10.0 ** np.floor(np.log10(most))
    return float(max(k * power for k in (1.0, 2.0, 5.0) if k * power <= most * (1 + 1e-9)))


def metre_label(length: float) -> str:
    return ("%.0f cm" % (100 * length)) if length < 1 else ("%g m" % length)


def map_image(cmap, scale: int | None = None, end=None, legend=None) -> np.ndarray:
    """RGBA uint8 picture (H, W, 4) that reads without the docs: the cells (forward up) from the
    top left corner, the start pose as a black arrow at the origin facing +y, the undeformed end
    `end` (x, y) as a black dot, a metre scale under the cells, and on the right a legend: a
    colour swatch and label per class (`legend`: (label, rgba) pairs, default the map's own,
    top = best) and for the uncovered cells, then the arrow and the dot, named. A volume shows
    its psi = 0 layer (or the nearest)."""
    shown = cmap.picture
    colours = shown.cell_colours()
    grid = shown.grid
    scale = scale or int(max(2, min(16, 480 // max(grid.rows, grid.cols))))
    h, w = grid.rows * scale, grid.cols * scale
    size = max(2.0 * scale, 8.0)  # of the arrow and the dot
    text = 2 if max(h, w) >= 240 else 1  # font pixel size
    line = max(int(size) + 4, (GLYPH_H + 4) * text)  # one legend row
    swatch = line - 4
    entries = list(cmap.legend() if legend is None else legend)
    entries.append((EMPTY_LABEL, np.array(BACKGROUND) / 255))
    labels = [label for label, _ in entries] + [START_LABEL, END_LABEL]
    # a metre scale under the cells: a bar with end ticks, its length written beside it
    per_metre = scale / grid.cell
    length = nice_length(0.5 * w / per_metre)
    bar = max(1, round(length * per_metre))
    bar_label = metre_label(length)
    left_w = max(w, line + bar + GLYPH_W * text * len(bar_label))  # cells and scale
    legend_w = swatch + 2 * line + GLYPH_W * text * max(len(t) for t in labels)
    legend_h = line * (len(entries) + 3) + line // 2
    bar_h = 2 * line
    img = np.empty((max(h + bar_h, legend_h), left_w + legend_w, 4), dtype=np.uint8)
    img[:] = BACKGROUND
    cells = np.repeat(np.repeat(colours[::-1], scale, axis=0), scale, axis=1)  # forward up
    alpha = cells[..., 3:4]
    img[:h, :w] = np.round(255 * (alpha * cells + (1 - alpha) * np.array(BACKGROUND) / 255))
    img[:h, :w, 3] = 255

    def to_pixel(x, y):
        top = grid.y0 + grid.rows * grid.cell
        return (x - grid.x0) / grid.cell * scale, (top - y) / grid.cell * scale

    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]] + 0.5
    on_map = (yy < h) & (xx < w)
    px, py = to_pixel(0.0, 0.0)
    img[on_map & _arrow(xx, yy, px, py, size)] = MARK
    if end is not None:
        ex, ey = to_pixel(float(end[0]), float(end[1]))
        img[on_map & _dot(xx, yy, ex, ey, size)] = MARK
    top, left = h + line // 2, line // 2
    thick = max(2, text)
    img[top : top + thick, left : left + bar] = MARK
    img[top - line // 4 : top + line // 4 + thick, left : left + thick] = MARK
    img[top - line // 4 : top + line // 4 + thick, left + bar - thick : left + bar] = MARK
    draw_text(img, bar_label, left + bar + line // 2, top - GLYPH_H * text // 2, text)
    # the legend: swatches framed in black with their labels, then the two marks
    left = left_w + line
    for k, (label, rgba) in enumerate(entries):
        top = line // 2 + k * line
        img[top : top + swatch, left : left + swatch] = MARK
        img[top + 1 : top + swatch - 1, left + 1 : left + swatch - 1] = np.round(255 * rgba)
        draw_text(img, label, left + swatch + line // 2, top + (swatch - GLYPH_H * text) // 2, text)
    for k, (mark, label) in enumerate(((_arrow, START_LABEL), (_dot, END_LABEL))):
        top = line // 2 + (len(entries) + 1 + k) * line
        centre = (left + swatch / 2, top + swatch / 2)
        img[mark(xx, yy, centre[0], centre[1] + (size / 4 if mark is _arrow else 0), size)] = MARK
        draw_text(img, label, left + swatch + line // 2, top + (swatch - GLYPH_H * text) // 2, text)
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
