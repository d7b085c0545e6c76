"""Where the maps sample and where the samples land: the request, the parameter samples and the
grid of square cells in the clip's start frame (origin = root ground point at the first frame of
the cycle, +y = initial facing, +x = the character's right).

The maps sample exactly the parameters the controller accepts (``ParameterLimits``), so a map
stays the inverse table of the controller: stretch in [-90 %, +100 %] of the path length, turn
in [-90, +90] degrees, orientations in [-75, +75] degrees. A cell is 1/25 of the path length
(5.3 cm on the ACCAD walk) clamped to [2, 10] cm; the grid covers every reachable end and the
start (the start on a cell centre); enough samples that neighbouring samples land less than
0.7 cell apart, so there are no holes inside the region.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .deform import ParameterLimits
from .errors import MobilityError
from .quality import QualitySettings

ORIENTATION_CELLS = 32  # orientation maps: cells per side
SWEEP_STEP = np.radians(1.0)  # orientation maps sweep psi at 1 degree
VOLUME_ORIENTATIONS = np.radians(np.arange(-60, 61, 15.0))  # volume layers (Figure 6)
MAX_SAMPLES_PER_AXIS = 256
HOLE_SPACING = 0.7  # neighbouring samples land at most this many cells apart (default counts)


def orientation_sweep(limits: ParameterLimits = ParameterLimits()) -> np.ndarray:
    """psi from -limit to +limit at 1 degree (151 values for the default 75 degrees)."""
    count = round(2 * limits.orientation / SWEEP_STEP) + 1
    return np.linspace(-limits.orientation, limits.orientation, count)


ORIENTATION_SWEEP = orientation_sweep()


def _floats(values):
    return None if values is None else tuple(float(v) for v in np.asarray(values).reshape(-1))


@dataclass(frozen=True)
class MapRequest:
    """What to compute. ``None`` fields take their defaults from the controller."""

    cell: float | None = None  # m; None or 0 = default_cell(path length)
    grid: MapGrid | None = None  # a fixed grid (overrides `cell`)
    stretch_range: tuple[float, float] | None = None  # m; None = the limits'
    turn_range: tuple[float, float] | None = None  # rad; None = the limits'
    samples: tuple[int, int] | None = None  # (stretch, turn) counts; None = no holes
    orientation: float = 0.0  # psi of a planar map, rad
    orientations: tuple[float, ...] | None = None  # swept psi / volume layers; None = default
    cells: int = ORIENTATION_CELLS  # orientation maps: cells per side
    settings: QualitySettings = field(default_factory=QualitySettings)
    limits: ParameterLimits = field(default_factory=ParameterLimits)

    def __post_init__(self):
        for name in ("stretch_range", "turn_range", "orientations"):
            object.__setattr__(self, name, _floats(getattr(self, name)))
        if self.samples is not None:
            object.__setattr__(self, "samples", tuple(int(v) for v in self.samples))
        if not 1 <= self.cells <= MAX_ORIENTATION_CELLS:
            raise MobilityError(
                "an orientation map has 1 to %d cells per side (got %d)"
                % (MAX_ORIENTATION_CELLS, self.cells)
            )

    def ranges(self, path_length: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """(stretch range in m, turn range in rad), checked."""
        limits = self.limits
        low, high = limits.stretch_range(path_length)
        stretch = self.stretch_range or (float(low), float(high))
        turn = self.turn_range or (-float(limits.turn), float(limits.turn))
        if stretch[0] <= -path_length:
            raise MobilityError(
                "a stretch of %.3f m would shrink the %.3f m path to nothing; keep it above -%.3f m"
                % (stretch[0], path_length, path_length)
            )
        if stretch[0] > stretch[1] or turn[0] > turn[1]:
            raise MobilityError("parameter ranges must go from low to high")
        return stretch, turn

    def swept(self) -> np.ndarray:
        """The orientations an orientation map sweeps."""
        if self.orientations is not None:
            return np.array(self.orientations)
        return orientation_sweep(self.limits)

    def layers(self) -> np.ndarray:
        """The orientations of a volume's layers."""
        if self.orientations is not None:
            return np.array(self.orientations)
        return VOLUME_ORIENTATIONS.copy()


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
            raise MobilityError("a map grid needs a positive cell size and at least one cell")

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


def default_cell(path_length: float, size: float = 1.0) -> float:
    """1/25 of the path, clamped to [2, 10] cm for a 0.9 m leg (times `size`, the character's
    size against that leg); not rounded, so that a scaled character gets the scaled grid."""
    return float(np.clip(path_length / 25.0, 0.02 * size, 0.10 * size))


def default_samples(controller, cell: float, stretch_range, turn_range) -> tuple[int, int]:
    """(stretch, turn) sample counts so that neighbouring samples land < 0.7 cell apart: the
    largest end-position rate along each parameter, measured on a 17 x 17 grid."""
    s = np.linspace(stretch_range[0], stretch_range[1], 17)
    phi = np.linspace(turn_range[0], turn_range[1], 17)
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
    return min(counts[0], MAX_SAMPLES_PER_AXIS), min(counts[1], MAX_SAMPLES_PER_AXIS)


def parameter_grid(stretch_range, turn_range, samples) -> tuple[np.ndarray, np.ndarray]:
    """Flat (stretch, turn) of the sample grid, the undeformed sample (0, 0) appended."""
    s = np.linspace(stretch_range[0], stretch_range[1], samples[0])
    phi = np.linspace(turn_range[0], turn_range[1], samples[1])
    ss, pp = np.meshgrid(s, phi, indexing="ij")
    return np.append(ss.ravel(), 0.0), np.append(pp.ravel(), 0.0)


MAX_CELLS = 250_000  # cells of one map (all layers): arrays, mesh and attributes within ~1 GB
MAX_ORIENTATION_CELLS = 100  # per side of an orientation map (each cell sweeps 151 samples)


def check_cell(controller, request: MapRequest, stretch_range, turn_range, layers: int = 1):
    """MobilityError when the request's cell is not a usable size for this clip: not finite, larger
    than a quarter of the path (a map of a handful of cells says nothing), or so small that
    the map would pass MAX_CELLS (the message names the smallest cell that fits)."""
    cell = request.cell
    if cell is None or cell == 0:
        return
    path = controller.path_length
    if not np.isfinite(cell) or cell < 0 or cell > path / 4:
        raise MobilityError(
            "a map cell of %s m does not fit this clip; use a cell above 0 and at most %.3g m "
            "(a quarter of its %.3g m path), or 0 for the default" % (cell, path / 4, path)
        )
    coarse = parameter_grid(stretch_range, turn_range, (33, 33))
    ends = controller.end_placement(*coarse, 0.0)[:, :2]
    w, h = 1.02 * (ends.max(axis=0) - ends.min(axis=0))  # a little more than the coarse reach
    cells = layers * (w / cell + 3) * (h / cell + 3)  # the grid's margin and centring
    if cells > MAX_CELLS:
        # The smallest cell that fits: (w/c + 3)(h/c + 3) = MAX_CELLS / layers, solved for 1/c.
        room = MAX_CELLS / layers
        u = (-3 * (w + h) + np.sqrt(9 * (w + h) ** 2 - 4 * w * h * (9 - room))) / (2 * w * h)
        raise MobilityError(
            "a %.3g m cell makes about %d cells%s, more than the %d a map may have (about 1 GB); "
            "use a cell of at least %.3g m"
            % (
                cell,
                cells,
                " over %d layers" % layers if layers > 1 else "",
                MAX_CELLS,
                _round_up(1.0 / u),
            )
        )


def _round_up(value: float, digits: int = 3) -> float:
    """`value` rounded up to `digits` significant digits, so that the cell it names fits."""
    step = 10.0 ** (np.floor(np.log10(value)) - digits + 1)
    return float(np.ceil(value / step) * step)


@dataclass(frozen=True)
class Sampling:
    """The (stretch, turn) samples of a map, their end placements and the grid they land on."""

    stretch_range: tuple[float, float]
    turn_range: tuple[float, float]
    samples: tuple[int, int]
    stretch: np.ndarray  # (S,) m
    turn: np.ndarray  # (S,) rad
    ends: np.ndarray  # (S, 3) end placement (x, y, theta) at the request's orientation
    grid: MapGrid

    @classmethod
    def of(
        cls, controller, request: MapRequest, orientation: float = 0.0, layers: int = 1
    ) -> Sampling:
        """End positions do not depend on the orientation, so volumes share one grid."""
        stretch_range, turn_range = request.ranges(controller.path_length)
        check_cell(controller, request, stretch_range, turn_range, layers)
        grid = request.grid
        cell = (
            grid.cell
            if grid is not None
            else (
                request.cell
                or default_cell(controller.path_length, controller.analysis.size_factor)
            )
        )
        samples = request.samples or default_samples(controller, cell, stretch_range, turn_range)
        stretch, turn = parameter_grid(stretch_range, turn_range, samples)
        ends = controller.end_placement(stretch, turn, orientation)
        grid = grid or MapGrid.around(ends[:, :2], cell)
        return cls(stretch_range, turn_range, samples, stretch, turn, ends, grid)
