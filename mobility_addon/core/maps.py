"""Coverage-quality maps (paper, Figures 3 to 6): planar maps, orientation maps and volumes.

- Planar map: ``(s, phi)`` sampled with ``psi`` fixed (0 by default); each sample is carried to
  its end position and rasterised; a cell keeps the best sample that lands in it (lowest class,
  then fewest bad frames, then nearest the cell centre): its class, its numbers and its
  parameters, so the map is also the inverse lookup table placement -> parameters. The
  undeformed sample ``(0, 0, psi)`` is always among the samples.
- Orientation map: per covered cell of a coarse grid (32 x 32 square cells over the reachable
  region), ``psi`` swept over the orientation limits at 1 degree with the cell's reaching
  ``(s, phi)``; the share of fully valid orientations is binned at 100 %, 90 %, 75 %, 50 %,
  25 % (``ORIENTATION_BOUNDS``), dark blue = all valid ... red = mostly invalid.
- Volume: planar layers for a list of ``psi`` (end positions do not depend on ``psi``, so the
  layers share one grid); psi from -60 to +60 degrees every 15 by default.

Every map type carries its ``kind``, its legend (``labels`` and ``colours``, rows of the one
colour table ``png.CLASS_COLOURS``) and the per-kind parts of its files and summary.
Where and how the maps sample: ``grid``; files: ``mapfiles``; pictures: ``png``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from .grid import MapGrid, MapRequest, Sampling, parameter_grid
from .png import CLASS_COLOURS, NOT_COVERED_COLOUR
from .quality import CLASS_LABELS, FIELDS, NOT_COVERED, VALID, QualitySettings, SampleQuality
from .sampling import QualityModel

Progress = Callable[[int, int], None]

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
# dark blue, blue, light blue, green, orange, red: rows of the class colours
ORIENTATION_COLOURS = CLASS_COLOURS[[0, 1, 2, 4, 6, 7]]


def _colours_of(codes, table) -> np.ndarray:
    """RGBA (..., 4) of codes into `table`; NOT_COVERED is transparent."""
    table = np.vstack([table, NOT_COVERED_COLOUR])  # index -1 = not covered
    return table[np.where(codes < 0, -1, codes)]


# --- planar maps ----------------------------------------------------------------------------


@dataclass(frozen=True)
class PlanarMap:
    """One planar coverage-quality map; cell arrays are (rows, cols)."""

    kind: ClassVar[str] = "planar"
    labels: ClassVar[tuple[str, ...]] = CLASS_LABELS
    colours: ClassVar[np.ndarray] = CLASS_COLOURS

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

    @property
    def layers(self) -> tuple[PlanarMap, ...]:
        return (self,)

    @property
    def picture(self) -> PlanarMap:
        """The 2D map a picture shows."""
        return self

    def legend(self) -> list[tuple[str, np.ndarray]]:
        return list(zip(self.labels, self.colours))

    def cell_colours(self) -> np.ndarray:
        """(rows, cols, 4) RGBA of the cells; uncovered cells transparent."""
        return _colours_of(self.classes, self.colours)

    def class_counts(self) -> np.ndarray:
        """Cells per class code (8,)."""
        return np.bincount(self.classes[self.covered], minlength=len(CLASS_LABELS))

    def summary(self) -> str:
        return "%d of %d covered cells fully valid (dark blue)" % (
            self.class_counts()[VALID],
            self.covered.sum(),
        )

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

    def cell_attributes(self) -> dict[str, np.ndarray]:
        """Flat per-cell values (layer, row, column order) for the scene's face attributes."""
        return _layer_attributes(self.layers)

    def metadata(self) -> dict:
        """The kind's own part of the JSON metadata."""
        return {
            "orientation_rad": self.orientation,
            "classes": _class_table(self.class_counts().tolist()),
            "cells_with": {  # covered cells where each continuity check breaks on a frame
                name: int((np.nan_to_num(self.metrics[name])[self.covered] > 0).sum())
                for name in ("continuity_frames", *MOTION_COUNTS)
                if name in self.metrics
            },
        }

    @classmethod
    def from_files(cls, arrays: dict, meta: dict, common: dict) -> PlanarMap:
        return cls(
            orientation=float(meta["orientation_rad"]),
            classes=arrays["classes"].astype(np.int8),
            stretch=arrays["stretch"],
            turn=arrays["turn"],
            reached=arrays["reached"],
            hits=arrays["hits"],
            metrics={k[7:]: v for k, v in arrays.items() if k.startswith("metric_")},
            **common,
        )


# the motion checks a continuity error counts (quality.QualitySettings), one face attribute each
MOTION_COUNTS = ("speed_frames", "knee_frames", "heel_frames", "yaw_frames", "crouch_frames")
MOTION_COUNTS += ("heading_frames", "balance_frames")


def _class_table(counts) -> dict:
    return {
        "codes": list(range(len(CLASS_LABELS))),
        "not_covered": NOT_COVERED,
        "labels": list(CLASS_LABELS),
        "rgba": CLASS_COLOURS.tolist(),
        "counts": counts,
    }


def _layer_attributes(layers) -> dict[str, np.ndarray]:
    def stack(fn):
        return np.concatenate([np.asarray(fn(layer)).ravel() for layer in layers])

    def metric(name):
        return stack(lambda m: np.where(m.covered, m.metrics.get(name, 0), 0)).astype(np.int32)

    return {
        "covered": stack(lambda m: m.covered),
        "class": stack(lambda m: m.classes).astype(np.int32),
        "ik_frames": metric("ik_frames"),
        "continuity_frames": metric("continuity_frames"),
        **{name: metric(name) for name in MOTION_COUNTS},
        "collision_frames": metric("collision_frames"),
        "stretch": np.nan_to_num(stack(lambda m: m.stretch), nan=0.0),
        "turn": np.nan_to_num(stack(lambda m: m.turn), nan=0.0),
        "orientation": np.nan_to_num(stack(lambda m: m.orientations), nan=0.0),
    }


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


def _model(controller, request: MapRequest, model) -> QualityModel:
    return model if model is not None else QualityModel.of(controller, request.settings)


def _planar(sampling: Sampling, psi: float, ends, quality, settings) -> PlanarMap:
    return PlanarMap(
        grid=sampling.grid,
        orientation=float(psi),
        stretch_range=sampling.stretch_range,
        turn_range=sampling.turn_range,
        samples=sampling.samples,
        settings=settings,
        **rasterise(sampling.grid, ends, quality, (sampling.stretch, sampling.turn)),
    )


def planar_map(
    controller,
    request: MapRequest = MapRequest(),
    model: QualityModel | None = None,
    progress: Progress | None = None,
) -> PlanarMap:
    """The planar coverage-quality map of a controller (paper, Figures 3 and 5)."""
    sampling = Sampling.of(controller, request, request.orientation)
    model = _model(controller, request, model)
    quality = model.evaluate(
        sampling.stretch, sampling.turn, request.orientation, progress=progress
    )
    return _planar(sampling, request.orientation, sampling.ends, quality, model.settings)


# --- orientation maps -----------------------------------------------------------------------


@dataclass(frozen=True)
class OrientationMap:
    """Per cell, the quality of the final orientations (paper, Figure 4)."""

    kind: ClassVar[str] = "orientation"
    labels: ClassVar[tuple[str, ...]] = ORIENTATION_LABELS
    colours: ClassVar[np.ndarray] = ORIENTATION_COLOURS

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

    @property
    def layers(self) -> tuple[OrientationMap, ...]:
        return (self,)

    @property
    def picture(self) -> OrientationMap:
        return self

    def legend(self) -> list[tuple[str, np.ndarray]]:
        return list(zip(self.labels, self.colours))

    def cell_colours(self) -> np.ndarray:
        return _colours_of(self.bins, self.colours)

    def bin_counts(self) -> np.ndarray:
        return np.bincount(self.bins[self.covered], minlength=len(ORIENTATION_BOUNDS))

    def valid_range(self) -> tuple[np.ndarray, np.ndarray]:
        """(lowest, highest) final orientation (rad, (rows, cols)) of each cell that is fully
        valid (dark blue); NaN where none is (or the cell is not covered): what the cell can
        do, however small its share."""
        valid = self.sweep == VALID
        psi = np.broadcast_to(self.orientations, valid.shape)
        lowest = np.where(valid, psi, np.inf).min(axis=-1)
        highest = np.where(valid, psi, -np.inf).max(axis=-1)
        some = valid.any(axis=-1)
        return np.where(some, lowest, np.nan), np.where(some, highest, np.nan)

    def summary(self) -> str:
        counts = self.bin_counts()
        some = int(np.isfinite(self.valid_range()[0]).sum())
        return (
            "%d cells swept over %d orientations: %d all valid, %d mostly invalid, "
            "%d with some valid orientation"
            % (self.covered.sum(), len(self.orientations), counts[0], counts[-1], some)
        )

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "orientations": self.orientations,
            "stretch": self.stretch,
            "turn": self.turn,
            "sweep": self.sweep,
            "valid_share": self.valid_share,
            "bins": self.bins,
        }

    def cell_attributes(self) -> dict[str, np.ndarray]:
        covered = self.covered
        values = {
            "covered": covered,
            "class": np.where(covered, self.bins, -1).astype(np.int32),
            "valid_share": np.nan_to_num(self.valid_share, nan=0.0),
            "stretch": np.nan_to_num(self.stretch, nan=0.0),
            "turn": np.nan_to_num(self.turn, nan=0.0),
            "orientation_min": np.full(covered.shape, self.orientations.min()),
            "orientation_max": np.full(covered.shape, self.orientations.max()),
            # the lowest and highest fully valid orientation; both 0 with valid_share 0 if none
            "valid_min": np.nan_to_num(self.valid_range()[0], nan=0.0),
            "valid_max": np.nan_to_num(self.valid_range()[1], nan=0.0),
        }
        return {k: np.asarray(v).ravel() for k, v in values.items()}

    def metadata(self) -> dict:
        return {
            "orientations_rad": [float(v) for v in self.orientations],
            "bins": {
                "lower_bounds": list(ORIENTATION_BOUNDS),
                "labels": list(ORIENTATION_LABELS),
                "rgba": ORIENTATION_COLOURS.tolist(),
                "counts": self.bin_counts().tolist(),
            },
            # per covered cell with a valid orientation: [row, col, lowest, highest] in degrees
            "valid_orientations_deg": [
                [int(r), int(c), round(float(np.degrees(lo[r, c])), 1)]
                + [round(float(np.degrees(hi[r, c])), 1)]
                for lo, hi in [self.valid_range()]
                for r, c in zip(*np.nonzero(np.isfinite(lo)))
            ],
        }

    @classmethod
    def from_files(cls, arrays: dict, meta: dict, common: dict) -> OrientationMap:
        return cls(
            orientations=arrays["orientations"],
            stretch=arrays["stretch"],
            turn=arrays["turn"],
            sweep=arrays["sweep"].astype(np.int8),
            valid_share=arrays["valid_share"],
            bins=arrays["bins"].astype(np.int8),
            **common,
        )


def orientation_bins(share) -> np.ndarray:
    """Bin index (int8) of valid shares in [0, 1]: 0 = all valid ... 5 = under a quarter."""
    share = np.asarray(share, dtype=float)
    bounds = np.array(ORIENTATION_BOUNDS)
    index = np.argmax(share[..., None] >= bounds - 1e-12, axis=-1)
    return np.where(np.isfinite(share), index, NOT_COVERED).astype(np.int8)


def orientation_map(
    controller,
    request: MapRequest = MapRequest(),
    model: QualityModel | None = None,
    progress: Progress | None = None,
) -> OrientationMap:
    """Sweep the final orientation at every covered cell of a `request.cells` square grid over
    the reachable region, with the (s, phi) of the cell's best psi = 0 sample."""
    stretch_range, turn_range = request.ranges(controller.path_length)
    model = _model(controller, request, model)
    grid = request.grid
    if grid is None:
        corners = parameter_grid(stretch_range, turn_range, (33, 33))
        grid = MapGrid.square(controller.end_placement(*corners, 0.0)[:, :2], request.cells)
    base_request = MapRequest(
        grid=grid,
        stretch_range=stretch_range,
        turn_range=turn_range,
        samples=request.samples,
        settings=model.settings,
        limits=request.limits,
    )
    base = planar_map(controller, base_request, model=model)
    orientations = request.swept()
    where = np.flatnonzero(base.covered)
    s = np.repeat(base.stretch.ravel()[where], len(orientations))
    phi = np.repeat(base.turn.ravel()[where], len(orientations))
    psi = np.tile(orientations, len(where))
    classes = model.classes(s, phi, psi, progress=progress)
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

    kind: ClassVar[str] = "volume"
    labels: ClassVar[tuple[str, ...]] = CLASS_LABELS
    colours: ClassVar[np.ndarray] = CLASS_COLOURS

    orientations: np.ndarray  # (L,) rad
    layers: tuple[PlanarMap, ...]

    @property
    def grid(self) -> MapGrid:
        return self.layers[0].grid

    @property
    def classes(self) -> np.ndarray:
        """(L, rows, cols) int8."""
        return np.stack([layer.classes for layer in self.layers])

    @property
    def picture(self) -> PlanarMap:
        """The psi = 0 layer (or the nearest)."""
        return self.layers[int(np.argmin(np.abs(self.orientations)))]

    def legend(self) -> list[tuple[str, np.ndarray]]:
        return list(zip(self.labels, self.colours))

    def cell_colours(self) -> np.ndarray:
        """(L, rows, cols, 4)."""
        return np.stack([layer.cell_colours() for layer in self.layers])

    def summary(self) -> str:
        valid = sum(int(layer.class_counts()[VALID]) for layer in self.layers)
        covered = sum(int(layer.covered.sum()) for layer in self.layers)
        return "%d of %d covered cells fully valid (dark blue) over %d layers" % (
            valid,
            covered,
            len(self.layers),
        )

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"orientations": self.orientations}
        per_layer = [layer.arrays() for layer in self.layers]
        for key in per_layer[0]:
            if key != "orientation":
                out[key] = np.stack([a[key] for a in per_layer])
        return out

    def cell_attributes(self) -> dict[str, np.ndarray]:
        return _layer_attributes(self.layers)

    def metadata(self) -> dict:
        counts = [layer.class_counts().tolist() for layer in self.layers]
        return {
            "orientations_rad": [float(v) for v in self.orientations],
            "classes": _class_table(counts),
        }

    @classmethod
    def from_files(cls, arrays: dict, meta: dict, common: dict) -> VolumeMap:
        arrays = dict(arrays)
        psis = arrays.pop("orientations")
        layers = tuple(
            PlanarMap.from_files(
                {k: v[i] for k, v in arrays.items()}, {"orientation_rad": p}, common
            )
            for i, p in enumerate(psis)
        )
        return cls(orientations=psis, layers=layers)


def volume_map(
    controller,
    request: MapRequest = MapRequest(),
    model: QualityModel | None = None,
    progress: Progress | None = None,
) -> VolumeMap:
    """Planar maps for each orientation of `request.layers()`, on one shared grid."""
    orientations = request.layers()
    sampling = Sampling.of(controller, request, layers=len(orientations))
    model = _model(controller, request, model)
    # a sample's orientations one after the other: the compiled pass deforms its path once
    quality = model.evaluate(
        sampling.stretch[:, None], sampling.turn[:, None], orientations, progress=progress
    )
    layers = []
    for k, psi in enumerate(orientations):
        ends = sampling.ends.copy()
        ends[:, 2] += psi
        layers.append(_planar(sampling, psi, ends, quality[:, k], model.settings))
    return VolumeMap(orientations=orientations, layers=tuple(layers))


MAP_TYPES = {cls.kind: cls for cls in (PlanarMap, OrientationMap, VolumeMap)}
