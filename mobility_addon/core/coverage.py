"""Coverage-quality maps (paper, Figures 3 to 6): planar maps, orientation maps and volumes,
with their files (``.npz`` arrays, JSON metadata, a PNG picture).

All maps live in the clip's start frame (origin = root ground point at the first frame of the
cycle, +y = initial facing, +x = the character's right), on a regular grid of square cells.

- Planar map: ``(s, phi)`` sampled on a grid with ``psi`` fixed (0 by default); each sample is
  carried to its end position and rasterised; a cell keeps the best sample that lands in it
  (lowest class, then fewest bad frames, then nearest the cell centre): its class, its numbers
  and its parameters, so the map is also the inverse lookup table placement -> parameters.
  The undeformed sample ``(0, 0, psi)`` is always among the samples.
- Orientation map: per covered cell of a coarse grid, ``psi`` swept from -75 to +75 degrees at
  1 degree with the cell's reaching ``(s, phi)``; the share of fully valid orientations is binned
  into ``ORIENTATION_COLOURS`` (dark blue = all valid ... red = mostly invalid).
- Volume: planar layers for a list of ``psi`` (end positions do not depend on ``psi``, so the
  layers share one grid).

Defaults: stretch in [-60 %, +60 %] of the cycle's path length, turn in [-90, +90] degrees, a
cell of 1/25 of the path length (5.3 cm on the ACCAD walk) clamped to [2, 10] cm, the grid
around every reachable end and the start (the start on a cell centre), and enough samples that
neighbouring samples land less than 0.7 cell apart (no holes inside the region: 45 x 96 on the
ACCAD walk). Orientation maps: 32 x 32 square cells over the same region, bins of the valid
share at 100 %, 90 %, 75 %, 50 %, 25 % (``ORIENTATION_BOUNDS``). Volumes: psi from -60 to +60
degrees every 15.

Files: ``save_map`` writes ``.npz`` (the cell arrays), ``.json`` (kind, clip, add-on version,
grid, ranges, samples, quality settings, class or bin table with counts, and with the
controller its path length, frame rate and undeformed end) and ``.png`` (``map_image``: cells
forward up, the start as a black arrow facing forward, the undeformed end as a black dot, a
legend of colour swatches in class order); ``load_map`` reads them back.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .clip import ClipError
from .quality import (
    CLASS_COLOURS,
    CLASS_LABELS,
    FIELDS,
    NOT_COVERED,
    VALID,
    QualityModel,
    QualitySettings,
    SampleQuality,
)

MAP_FORMAT = 1
STRETCH_FRACTION = 0.6  # default stretch range: +-60 % of the path length
TURN_RANGE = (-np.pi / 2, np.pi / 2)
ORIENTATION_SWEEP = np.radians(np.arange(-75, 76, 1.0))  # 151 orientations
VOLUME_ORIENTATIONS = np.radians(np.arange(-60, 61, 15.0))
ORIENTATION_CELLS = 32
MAX_SAMPLES_PER_AXIS = 256
HOLE_SPACING = 0.7  # neighbouring samples land at most this many cells apart (default counts)

# Orientation map bins: the share of valid orientations at or above each lower bound.
ORIENTATION_BOUNDS = (1.0, 0.9, 0.75, 0.5, 0.25, 0.0)
ORIENTATION_LABELS = (
    "all orientations valid",
    "90 % or more valid",
    "75 % or more valid",
    "half or more valid",
    "a quarter or more valid",
    "mostly invalid (under a quarter valid)",
)
ORIENTATION_COLOURS = np.array(
    [
        (0.02, 0.11, 0.50, 1.0),  # dark blue
        (0.13, 0.38, 0.82, 1.0),  # blue
        (0.38, 0.62, 0.95, 1.0),  # light blue
        (0.16, 0.70, 0.22, 1.0),  # green
        (1.00, 0.55, 0.05, 1.0),  # orange
        (0.86, 0.06, 0.06, 1.0),  # red
    ]
)

Progress = Callable[[int, int], None]


# --- grid -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class MapGrid:
    """Square cells in the start frame; row 0 is the back (lowest y), column 0 the left."""

    x0: float  # left edge of column 0, m
    y0: float  # back edge of row 0, m
    cell: float  # m
    rows: int  # along y (forward)
    cols: int  # along x (right)

    def __post_init__(self):
        if not (self.cell > 0 and self.rows > 0 and self.cols > 0):
            raise ClipError("a map grid needs a positive cell size and at least one cell")

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x min, x max, y min, y max) in m."""
        return (
            self.x0,
            self.x0 + self.cols * self.cell,
            self.y0,
            self.y0 + self.rows * self.cell,
        )

    def centres(self) -> np.ndarray:
        """(rows, cols, 2) cell centres (x, y)."""
        x = self.x0 + (np.arange(self.cols) + 0.5) * self.cell
        y = self.y0 + (np.arange(self.rows) + 0.5) * self.cell
        return np.stack(np.meshgrid(x, y), axis=-1)

    def locate(self, xy) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) of positions (..., 2)."""
        xy = np.asarray(xy, dtype=float)
        col = np.floor((xy[..., 0] - self.x0) / self.cell).astype(int)
        row = np.floor((xy[..., 1] - self.y0) / self.cell).astype(int)
        inside = (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        return row, col, inside

    @classmethod
    def around(cls, xy, cell: float, pad: int = 1) -> MapGrid:
        """The grid of `cell` covering positions (..., 2) and the start (0, 0), with `pad` cells
        of margin; cell centres fall on multiples of `cell`, so the start is a cell centre."""
        pts = np.concatenate([np.asarray(xy, dtype=float).reshape(-1, 2), [[0.0, 0.0]]])
        lo = np.floor(pts.min(axis=0) / cell - 0.5) - pad
        hi = np.ceil(pts.max(axis=0) / cell + 0.5) + pad
        cols, rows = (int(v) for v in hi - lo)
        return cls(float((lo[0] + 0.5) * cell), float((lo[1] + 0.5) * cell), cell, rows, cols)

    @classmethod
    def square(cls, xy, cells: int) -> MapGrid:
        """`cells` x `cells` square cells over positions (..., 2) and the start, centred."""
        pts = np.concatenate([np.asarray(xy, dtype=float).reshape(-1, 2), [[0.0, 0.0]]])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        cell = float((hi - lo).max()) * 1.02 / cells
        mid = (lo + hi) / 2
        return cls(
            float(mid[0] - cells * cell / 2), float(mid[1] - cells * cell / 2), cell, cells, cells
        )

    def to_dict(self) -> dict:
        return {
            "x0": float(self.x0),
            "y0": float(self.y0),
            "cell": float(self.cell),
            "rows": int(self.rows),
            "cols": int(self.cols),
        }


def default_cell(path_length: float) -> float:
    """1/25 of the path, clamped to [2, 10] cm and rounded to the millimetre."""
    return float(np.round(np.clip(path_length / 25.0, 0.02, 0.10), 3))


def default_stretch_range(path_length: float) -> tuple[float, float]:
    return (-STRETCH_FRACTION * path_length, STRETCH_FRACTION * path_length)


def default_samples(controller, cell: float, stretch_range, turn_range) -> tuple[int, int]:
    """(stretch, turn) sample counts so that neighbouring samples land < 0.7 cell apart: the
    largest end-position rate along each parameter, measured on a 17 x 17 grid."""
    s = np.linspace(*stretch_range, 17)
    phi = np.linspace(*turn_range, 17)
    ends = controller.end_placement(*np.meshgrid(s, phi, indexing="ij"), 0.0)[..., :2]
    counts = []
    for axis, values in ((0, s), (1, phi)):
        step = values[1] - values[0]
        if step <= 0:
            counts.append(1)
            continue
        rate = np.linalg.norm(np.diff(ends, axis=axis), axis=-1).max() / step
        span = values[-1] - values[0]
        counts.append(int(np.clip(np.ceil(span * rate / (HOLE_SPACING * cell)) + 1, 2, 1e9)))
    return tuple(min(c, MAX_SAMPLES_PER_AXIS) for c in counts)


# --- planar maps ----------------------------------------------------------------------------


@dataclass(frozen=True)
class PlanarMap:
    """One planar coverage-quality map; cell arrays are (rows, cols)."""

    grid: MapGrid
    orientation: float  # psi of every sample, rad
    stretch_range: tuple[float, float]  # m
    turn_range: tuple[float, float]  # rad
    samples: tuple[int, int]  # (stretch, turn) sample counts
    settings: QualitySettings
    classes: np.ndarray  # int8, NOT_COVERED where no sample lands
    stretch: np.ndarray  # m, the parameters reaching the cell (nan where not covered)
    turn: np.ndarray  # rad
    reached: np.ndarray  # (rows, cols, 3) end placement (x, y, theta) of the kept sample
    hits: np.ndarray  # samples landing in the cell
    metrics: dict = field(default_factory=dict)  # SampleQuality field -> (rows, cols)

    @property
    def covered(self) -> np.ndarray:
        return self.classes != NOT_COVERED

    @property
    def orientations(self) -> np.ndarray:
        """(rows, cols) the orientation parameter reaching each cell (nan where not covered)."""
        return np.where(self.covered, self.orientation, np.nan)

    def class_counts(self) -> np.ndarray:
        """Cells per class code (8,)."""
        return np.bincount(self.classes[self.covered], minlength=len(CLASS_LABELS))

    def lookup(self, x, y) -> dict:
        """Inverse table: the parameters and class of the cells holding positions (x, y)."""
        row, col, inside = self.grid.locate(np.stack(np.broadcast_arrays(x, y), axis=-1))
        r, c = np.where(inside, row, 0), np.where(inside, col, 0)
        found = inside & self.covered[r, c]
        return {
            "covered": found,
            "class": np.where(found, self.classes[r, c], NOT_COVERED),
            "stretch": np.where(found, self.stretch[r, c], np.nan),
            "turn": np.where(found, self.turn[r, c], np.nan),
            "orientation": np.where(found, self.orientation, np.nan),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        out = {
            "classes": self.classes,
            "stretch": self.stretch,
            "turn": self.turn,
            "orientation": self.orientations,
            "reached": self.reached,
            "hits": self.hits,
        }
        out.update({"metric_" + k: v for k, v in self.metrics.items()})
        return out


def parameter_grid(stretch_range, turn_range, samples) -> tuple[np.ndarray, np.ndarray]:
    """Flat (stretch, turn) of the sample grid, the undeformed sample (0, 0) appended."""
    s = np.linspace(*stretch_range, samples[0])
    phi = np.linspace(*turn_range, samples[1])
    ss, pp = np.meshgrid(s, phi, indexing="ij")
    return np.append(ss.ravel(), 0.0), np.append(pp.ravel(), 0.0)


def _ranges(controller, stretch_range, turn_range):
    stretch_range = tuple(
        float(v) for v in (stretch_range or default_stretch_range(controller.path_length))
    )
    turn_range = tuple(float(v) for v in (turn_range or TURN_RANGE))
    if stretch_range[0] <= -controller.path_length:
        raise ClipError(
            "a stretch of %.3f m would shrink the %.3f m path to nothing; keep it above -%.3f m"
            % (stretch_range[0], controller.path_length, controller.path_length)
        )
    if stretch_range[0] > stretch_range[1] or turn_range[0] > turn_range[1]:
        raise ClipError("parameter ranges must go from low to high")
    return stretch_range, turn_range


def _model(controller, settings, model) -> QualityModel:
    if model is not None:
        return model
    return QualityModel(controller, settings)


def rasterise(grid: MapGrid, ends: np.ndarray, quality: SampleQuality, params) -> dict:
    """Per cell, the best sample landing in it. ends (S, 3); params (stretch, turn) (S,).

    Returns the cell arrays of a PlanarMap: classes, stretch, turn, reached, hits, metrics.
    """
    row, col, inside = grid.locate(ends[:, :2])
    flat = np.where(inside, row * grid.cols + col, -1)
    centres = grid.centres().reshape(-1, 2)
    miss = np.linalg.norm(ends[:, :2] - centres[np.maximum(flat, 0)], axis=-1)
    bad = quality.error_frames + quality.collision_frames
    order = np.lexsort((miss, bad, quality.classes, flat))
    order = order[flat[order] >= 0]
    cells, first = np.unique(flat[order], return_index=True)
    best = order[first]
    size = grid.rows * grid.cols

    def cell_array(values, fill, dtype=None):
        out = np.full((size,) + values.shape[1:], fill, dtype=dtype or values.dtype)
        out[cells] = values[best]
        return out.reshape(grid.shape + values.shape[1:])

    hits = np.bincount(flat[flat >= 0], minlength=size).reshape(grid.shape)
    metrics = {}
    for name in FIELDS:
        if name == "classes":
            continue
        values = getattr(quality, name)
        metrics[name] = cell_array(values.astype(float), np.nan)
    return {
        "classes": cell_array(quality.classes, NOT_COVERED, np.int8),
        "stretch": cell_array(np.asarray(params[0], dtype=float), np.nan),
        "turn": cell_array(np.asarray(params[1], dtype=float), np.nan),
        "reached": cell_array(ends, np.nan),
        "hits": hits,
        "metrics": metrics,
    }


def _sampling(controller, cell, grid, stretch_range, turn_range, samples, orientation=0.0):
    """The (stretch, turn) samples of a map, their end placements and the grid they land on;
    end positions do not depend on the orientation, so volumes share one grid."""
    stretch_range, turn_range = _ranges(controller, stretch_range, turn_range)
    cell = grid.cell if grid is not None else (cell or default_cell(controller.path_length))
    samples = tuple(samples or default_samples(controller, cell, stretch_range, turn_range))
    stretch, turn = parameter_grid(stretch_range, turn_range, samples)
    ends = controller.end_placement(stretch, turn, orientation)
    grid = grid or MapGrid.around(ends[:, :2], cell)
    return stretch_range, turn_range, samples, stretch, turn, ends, grid


def planar_map(
    controller,
    cell: float | None = None,
    grid: MapGrid | None = None,
    stretch_range=None,
    turn_range=None,
    samples: tuple[int, int] | None = None,
    orientation: float = 0.0,
    settings: QualitySettings = QualitySettings(),
    model: QualityModel | None = None,
    progress: Progress | None = None,
) -> PlanarMap:
    """The planar coverage-quality map of a controller (paper, Figures 3 and 5)."""
    stretch_range, turn_range, samples, stretch, turn, ends, grid = _sampling(
        controller, cell, grid, stretch_range, turn_range, samples, orientation
    )
    model = _model(controller, settings, model)
    quality = model.evaluate(stretch, turn, orientation, progress=progress)
    return PlanarMap(
        grid=grid,
        orientation=float(orientation),
        stretch_range=stretch_range,
        turn_range=turn_range,
        samples=samples,
        settings=model.settings,
        **rasterise(grid, ends, quality, (stretch, turn)),
    )


# --- orientation maps -----------------------------------------------------------------------


@dataclass(frozen=True)
class OrientationMap:
    """Per cell, the quality of the final orientations (paper, Figure 4)."""

    grid: MapGrid
    orientations: np.ndarray  # (K,) the swept psi, rad
    stretch_range: tuple[float, float]
    turn_range: tuple[float, float]
    samples: tuple[int, int]  # of the planar map the cells' (s, phi) come from
    settings: QualitySettings
    stretch: np.ndarray  # (rows, cols) m, nan where not covered
    turn: np.ndarray  # (rows, cols) rad
    sweep: np.ndarray  # (rows, cols, K) int8 class of every orientation, NOT_COVERED outside
    valid_share: np.ndarray  # (rows, cols) share of orientations of class VALID (nan outside)
    bins: np.ndarray  # (rows, cols) int8 index into ORIENTATION_BOUNDS, NOT_COVERED outside

    @property
    def covered(self) -> np.ndarray:
        return self.bins != NOT_COVERED

    def bin_counts(self) -> np.ndarray:
        return np.bincount(self.bins[self.covered], minlength=len(ORIENTATION_BOUNDS))

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "orientations": self.orientations,
            "stretch": self.stretch,
            "turn": self.turn,
            "sweep": self.sweep,
            "valid_share": self.valid_share,
            "bins": self.bins,
        }


def orientation_bins(share) -> np.ndarray:
    """Bin index (int8) of valid shares in [0, 1]: 0 = all valid ... 5 = under a quarter."""
    share = np.asarray(share, dtype=float)
    bounds = np.array(ORIENTATION_BOUNDS)
    index = np.argmax(share[..., None] >= bounds - 1e-12, axis=-1)
    return np.where(np.isfinite(share), index, NOT_COVERED).astype(np.int8)


def orientation_map(
    controller,
    cells: int = ORIENTATION_CELLS,
    grid: MapGrid | None = None,
    orientations=ORIENTATION_SWEEP,
    stretch_range=None,
    turn_range=None,
    samples: tuple[int, int] | None = None,
    settings: QualitySettings = QualitySettings(),
    model: QualityModel | None = None,
    progress: Progress | None = None,
) -> OrientationMap:
    """Sweep the final orientation at every covered cell of a `cells` x `cells` grid over the
    reachable region, with the (s, phi) of the cell's best psi = 0 sample."""
    stretch_range, turn_range = _ranges(controller, stretch_range, turn_range)
    model = _model(controller, settings, model)
    if grid is None:
        corners = parameter_grid(stretch_range, turn_range, (33, 33))
        grid = MapGrid.square(controller.end_placement(*corners, 0.0)[:, :2], cells)
    base = planar_map(
        controller,
        grid=grid,
        stretch_range=stretch_range,
        turn_range=turn_range,
        samples=samples,
        model=model,
    )
    orientations = np.asarray(orientations, dtype=float)
    where = np.flatnonzero(base.covered)
    s = np.repeat(base.stretch.ravel()[where], len(orientations))
    phi = np.repeat(base.turn.ravel()[where], len(orientations))
    psi = np.tile(orientations, len(where))
    classes = model.evaluate(s, phi, psi, progress=progress).classes
    sweep = np.full((grid.rows * grid.cols, len(orientations)), NOT_COVERED, dtype=np.int8)
    sweep[where] = classes.reshape(len(where), len(orientations))
    sweep = sweep.reshape(grid.shape + (len(orientations),))
    share = np.full(grid.rows * grid.cols, np.nan)
    share[where] = (classes.reshape(len(where), -1) == VALID).mean(axis=-1)
    share = share.reshape(grid.shape)
    return OrientationMap(
        grid=grid,
        orientations=orientations,
        stretch_range=stretch_range,
        turn_range=turn_range,
        samples=base.samples,
        settings=model.settings,
        stretch=base.stretch,
        turn=base.turn,
        sweep=sweep,
        valid_share=share,
        bins=orientation_bins(share),
    )


# --- volumes --------------------------------------------------------------------------------


@dataclass(frozen=True)
class VolumeMap:
    """Planar layers (x, y) stacked along psi (paper, Figure 6)."""

    orientations: np.ndarray  # (L,) rad
    layers: tuple[PlanarMap, ...]

    @property
    def grid(self) -> MapGrid:
        return self.layers[0].grid

    @property
    def classes(self) -> np.ndarray:
        """(L, rows, cols) int8."""
        return np.stack([layer.classes for layer in self.layers])

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"orientations": self.orientations}
        keys = self.layers[0].arrays().keys()
        for key in keys:
            if key != "orientation":
                out[key] = np.stack([layer.arrays()[key] for layer in self.layers])
        return out


def volume_map(
    controller,
    orientations=VOLUME_ORIENTATIONS,
    cell: float | None = None,
    grid: MapGrid | None = None,
    stretch_range=None,
    turn_range=None,
    samples: tuple[int, int] | None = None,
    settings: QualitySettings = QualitySettings(),
    model: QualityModel | None = None,
    progress: Progress | None = None,
) -> VolumeMap:
    """Planar maps for each orientation in `orientations`, on one shared grid."""
    stretch_range, turn_range, samples, stretch, turn, ends, grid = _sampling(
        controller, cell, grid, stretch_range, turn_range, samples
    )
    orientations = np.asarray(orientations, dtype=float).reshape(-1)
    model = _model(controller, settings, model)
    quality = model.evaluate(stretch, turn, orientations[:, None], progress=progress)
    layers = []
    for k, psi in enumerate(orientations):
        layer_ends = ends.copy()
        layer_ends[:, 2] += psi
        layers.append(
            PlanarMap(
                grid=grid,
                orientation=float(psi),
                stretch_range=stretch_range,
                turn_range=turn_range,
                samples=samples,
                settings=model.settings,
                **rasterise(grid, layer_ends, quality[k], (stretch, turn)),
            )
        )
    return VolumeMap(orientations=orientations, layers=tuple(layers))


# --- files ----------------------------------------------------------------------------------


def map_metadata(cmap, clip: str, version: str, controller=None) -> dict:
    """JSON-ready description of a map: clip, ranges, thresholds, class table, counts."""
    kind = {PlanarMap: "planar", OrientationMap: "orientation", VolumeMap: "volume"}[type(cmap)]
    first = cmap.layers[0] if kind == "volume" else cmap
    meta = {
        "format": MAP_FORMAT,
        "kind": kind,
        "clip": clip,
        "addon_version": version,
        "frame": "start frame of the cycle: x right, y forward, metres; angles in radians",
        "grid": first.grid.to_dict(),
        "stretch_range_m": list(first.stretch_range),
        "turn_range_rad": list(first.turn_range),
        "samples": list(first.samples),
        "settings": first.settings.to_dict(),
    }
    if kind == "orientation":
        meta["orientations_rad"] = [float(v) for v in cmap.orientations]
        meta["bins"] = {
            "lower_bounds": list(ORIENTATION_BOUNDS),
            "labels": list(ORIENTATION_LABELS),
            "rgba": ORIENTATION_COLOURS.tolist(),
            "counts": cmap.bin_counts().tolist(),
        }
    else:
        meta["classes"] = {
            "codes": list(range(len(CLASS_LABELS))),
            "not_covered": NOT_COVERED,
            "labels": list(CLASS_LABELS),
            "rgba": CLASS_COLOURS.tolist(),
        }
        if kind == "planar":
            meta["orientation_rad"] = cmap.orientation
            meta["classes"]["counts"] = cmap.class_counts().tolist()
        else:
            meta["orientations_rad"] = [float(v) for v in cmap.orientations]
            meta["classes"]["counts"] = [layer.class_counts().tolist() for layer in cmap.layers]
    if controller is not None:
        meta["path_length_m"] = float(controller.path_length)
        meta["frame_count"] = int(controller.frame_count)
        meta["fps"] = float(controller.clip.fps)
        meta["undeformed_end"] = [float(v) for v in controller.end_placement(0.0, 0.0, 0.0)]
    return meta


def save_map(path, cmap, clip: str, version: str, controller=None) -> dict[str, Path]:
    """Write ``PATH.npz`` (arrays), ``PATH.json`` (metadata) and ``PATH.png`` (the picture).

    `path` may carry any of these suffixes or none; returns the three paths by suffix.
    """
    stem = Path(path)
    if stem.suffix in (".npz", ".json", ".png"):
        stem = stem.with_suffix("")
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = {ext: stem.with_name(stem.name + "." + ext) for ext in ("npz", "json", "png")}
    meta = map_metadata(cmap, clip, version, controller)
    np.savez_compressed(out["npz"], **cmap.arrays())
    out["json"].write_text(json.dumps(meta, indent=2, allow_nan=False), encoding="utf-8")
    end = meta.get("undeformed_end")
    write_png(out["png"], map_image(cmap, end=end[:2] if end else None))
    return out


def load_map(path):
    """(map, metadata) from files written by ``save_map``."""
    stem = Path(path)
    if stem.suffix in (".npz", ".json", ".png"):
        stem = stem.with_suffix("")
    meta = json.loads(stem.with_name(stem.name + ".json").read_text(encoding="utf-8"))
    if meta.get("format") != MAP_FORMAT:
        raise ClipError("%s is not a map file this version can read" % stem)
    with np.load(stem.with_name(stem.name + ".npz")) as data:
        arrays = {k: data[k] for k in data.files}
    grid = MapGrid(**meta["grid"])
    common = {
        "grid": grid,
        "stretch_range": tuple(meta["stretch_range_m"]),
        "turn_range": tuple(meta["turn_range_rad"]),
        "samples": tuple(meta["samples"]),
        "settings": QualitySettings.from_dict(meta["settings"]),
    }

    def planar(a, psi):
        return PlanarMap(
            orientation=float(psi),
            classes=a["classes"].astype(np.int8),
            stretch=a["stretch"],
            turn=a["turn"],
            reached=a["reached"],
            hits=a["hits"],
            metrics={k[7:]: v for k, v in a.items() if k.startswith("metric_")},
            **common,
        )

    kind = meta["kind"]
    if kind == "planar":
        return planar(arrays, meta["orientation_rad"]), meta
    if kind == "volume":
        psis = arrays.pop("orientations")
        layers = tuple(planar({k: v[i] for k, v in arrays.items()}, p) for i, p in enumerate(psis))
        return VolumeMap(orientations=psis, layers=layers), meta
    if kind == "orientation":
        return (
            OrientationMap(
                orientations=arrays["orientations"],
                stretch=arrays["stretch"],
                turn=arrays["turn"],
                sweep=arrays["sweep"].astype(np.int8),
                valid_share=arrays["valid_share"],
                bins=arrays["bins"].astype(np.int8),
                **common,
            ),
            meta,
        )
    raise ClipError("unknown map kind %r in %s" % (kind, stem))


# --- pictures -------------------------------------------------------------------------------

BACKGROUND = (255, 255, 255, 255)
MARK = (0, 0, 0, 255)


def cell_colours(cmap) -> np.ndarray:
    """(rows, cols, 4) RGBA floats of a map's cells; uncovered cells transparent."""
    if isinstance(cmap, VolumeMap):
        cmap = cmap.layers[int(np.argmin(np.abs(cmap.orientations)))]
    if isinstance(cmap, OrientationMap):
        codes, table = cmap.bins, ORIENTATION_COLOURS
    else:
        codes, table = cmap.classes, CLASS_COLOURS
    table = np.vstack([table, [0.0, 0.0, 0.0, 0.0]])
    return table[np.where(codes < 0, -1, codes)]


def map_image(cmap, scale: int | None = None, end=None) -> np.ndarray:
    """RGBA uint8 picture (H, W, 4): cells (forward up), the start pose as a black arrow at the
    origin facing +y, the undeformed end `end` (x, y) as a black dot, and a legend of colour
    swatches on the right (one per class, top = best). A volume shows its psi = 0 layer (or
    the nearest)."""
    colours = cell_colours(cmap)
    grid = cmap.grid
    table = ORIENTATION_COLOURS if isinstance(cmap, OrientationMap) else CLASS_COLOURS
    scale = scale or int(max(2, min(16, 480 // max(grid.rows, grid.cols))))
    h, w = grid.rows * scale, grid.cols * scale
    swatch = max(12, scale * 2)
    legend_w = swatch * 3
    height = max(h, len(table) * swatch * 3 // 2 + swatch)
    img = np.empty((height, w + legend_w, 4), dtype=np.uint8)
    img[:] = BACKGROUND
    cells = np.repeat(np.repeat(colours[::-1], scale, axis=0), scale, axis=1)  # forward up
    alpha = cells[..., 3:4]
    img[:h, :w] = np.round(255 * (alpha * cells + (1 - alpha) * np.array(BACKGROUND) / 255))
    img[:h, :w, 3] = 255

    def to_pixel(x, y):
        return (x - grid.x0) / grid.cell * scale, (grid.y0 + grid.rows * grid.cell - y) / (
            grid.cell
        ) * scale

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
    for k, rgba in enumerate(table):
        top = swatch // 2 + k * (swatch * 3 // 2)
        left = w + swatch
        img[top : top + swatch, left : left + swatch] = MARK
        img[top + 1 : top + swatch - 1, left + 1 : left + swatch - 1] = np.round(255 * rgba)
    return img


def png_bytes(image: np.ndarray) -> bytes:
    """A PNG (8-bit RGBA, no filtering) of an (H, W, 4) uint8 image."""
    image = np.ascontiguousarray(image, dtype=np.uint8)
    if image.ndim != 3 or image.shape[2] != 4:
        raise ClipError("a PNG image must be (height, width, 4) RGBA")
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


def read_png(data: bytes) -> np.ndarray:
    """Decode PNGs written by ``png_bytes`` (8-bit RGBA, filter 0): for tests and round trips."""
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ClipError("not a PNG file")
    pos, idat, size = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        tag = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        if (
            zlib.crc32(tag + body)
            != struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])[0]
        ):
            raise ClipError("PNG chunk %r is corrupt" % tag)
        if tag == b"IHDR":
            size = struct.unpack(">IIBBBBB", body)
        elif tag == b"IDAT":
            idat += body
        pos += 12 + length
    w, h, depth, colour = size[:4]
    if depth != 8 or colour != 6:
        raise ClipError("only 8-bit RGBA PNGs are read here")
    raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(h, 1 + 4 * w)
    if raw[:, 0].any():
        raise ClipError("only unfiltered PNGs are read here")
    return raw[:, 1:].reshape(h, w, 4).copy()
