"""Occupancy grids read and written exactly as ROS map_server / map_saver do.

`data[r, c]` is int8: 0 free, 100 occupied, -1 unknown (scale mode keeps 1..99). Row 0 is the
*bottom* row of the image, so cell (0, 0) sits at `origin`.

The origin's yaw, one rule: it rotates the grid about cell (0, 0)'s corner, as map_server's map.yaml
documentation defines it. ROS's costmap_2d and AMCL ignore it (they use the map unrotated), so
`from_yaml` warns when a map has a yaw: a ROS robot and jaxnav see that map differently.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from typing import Any

import numba
import numpy as np
import yaml
from PIL import Image

from jaxnav.atomic import atomic_write, read_yaml
from jaxnav.errors import FileError

FREE, OCCUPIED, UNKNOWN = 0, 100, -1
MODES = ("trinary", "scale", "raw")
# map_saver's pixel values and the thresholds it writes into the yaml.
SAVER_FREE, SAVER_OCCUPIED, SAVER_UNKNOWN = 254, 0, 205
SAVER_OCCUPIED_THRESH, SAVER_FREE_THRESH = 0.65, 0.196


class MapFileError(FileError):
    """A map yaml or image that cannot be read; the message names the file and the field."""


def occupancy_from_pixels(
    pixels: np.ndarray,  # [H, W] or [H, W, C] uint8, image row 0 at the top
    negate: bool = False,
    occupied_thresh: float = SAVER_OCCUPIED_THRESH,
    free_thresh: float = SAVER_FREE_THRESH,
    mode: str = "trinary",
    has_alpha: bool = False,
) -> np.ndarray:  # [H, W] int8, row 0 at the bottom
    """map_server's pixel rule (ROS 1 image_loader).

    The average runs over the colour channels; in trinary mode ROS 1 averages the alpha channel too, and
    we do the same. In scale mode a fully transparent pixel is unknown. Raw mode keeps 0..100 and makes
    anything else unknown (Nav2's rule; ROS 1 wraps values above 127 into negative int8).
    """
    if mode not in MODES:
        raise MapFileError(f"mode must be one of {MODES}, got {mode!r}")
    p = np.asarray(pixels, np.float64)
    if p.ndim == 2:
        p = p[..., None]
    channels = p.shape[-1]
    averaged = channels if (mode == "trinary" or not has_alpha) else channels - 1
    avg = p[..., :averaged].sum(-1) / averaged
    if negate:
        avg = 255.0 - avg
    if mode == "raw":
        value = np.rint(avg)
        out = np.where(value <= 100, value, UNKNOWN)
        return np.flipud(out.astype(np.int8))
    occ = (255.0 - avg) / 255.0
    out = np.full(avg.shape, UNKNOWN, np.int16)
    if mode == "scale":
        ratio = (occ - free_thresh) / (occupied_thresh - free_thresh)
        scaled = 1 + np.floor(98 * ratio)  # ROS 1 truncates the ratio into 1..99
        transparent = has_alpha & (p[..., -1] < 1.0)
        out = np.where(transparent, UNKNOWN, scaled)
    out = np.where(occ < free_thresh, FREE, out)
    out = np.where(occ > occupied_thresh, OCCUPIED, out)
    return np.flipud(out.astype(np.int8))


@dataclasses.dataclass
class OccupancyGrid:
    """A 2D occupancy map: data [H, W] int8, metres per cell, origin (x, y, yaw) of cell (0, 0)'s corner."""

    data: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        data = np.asarray(self.data)
        if data.dtype != np.int8:
            if not (np.issubdtype(data.dtype, np.integer) or np.issubdtype(data.dtype, np.floating)):
                raise ValueError(f"OccupancyGrid.data must be numbers (occupancy -1..100), got dtype {data.dtype}")
            bad = ~np.isin(data, np.arange(-1, 101))
            if bad.any():
                raise ValueError(
                    f"OccupancyGrid.data must hold occupancy values -1 (unknown) or 0..100, "
                    f"got {np.unique(data[bad])[:8].tolist()} in {int(bad.sum())} cells"
                )
        self.data = data.astype(np.int8)
        if self.data.ndim != 2 or 0 in self.data.shape:
            raise ValueError(f"OccupancyGrid.data must be a non-empty [H, W] array, got shape {self.data.shape}")
        if not (isinstance(self.resolution, int | float) and math.isfinite(self.resolution)) or self.resolution <= 0:
            raise ValueError(f"OccupancyGrid.resolution must be a positive number of metres, got {self.resolution!r}")
        if len(self.origin) != 3 or not all(math.isfinite(float(v)) for v in self.origin):
            raise ValueError(f"OccupancyGrid.origin must be finite (x, y, yaw), got {self.origin!r}")
        self.origin = tuple(float(v) for v in self.origin)

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape

    @property
    def occupied(self) -> np.ndarray:
        """[H, W] bool: cells that stop the robot (occupied, or scale values at or above 50)."""
        return self.data >= 50

    @property
    def unknown(self) -> np.ndarray:
        return self.data < 0

    # -- transforms ---------------------------------------------------------------------------------------
    def world_to_cell(self, xy: Any) -> np.ndarray:
        """World (x, y) [..., 2] -> integer (row, col) [..., 2] of the cell containing it."""
        return np.floor(self.world_to_cell_float(xy)).astype(np.int64)

    def world_to_cell_float(self, xy: Any) -> np.ndarray:
        """World (x, y) [..., 2] -> fractional (row, col) [..., 2]; cell centres sit at +0.5."""
        xy = np.asarray(xy, np.float64)
        if xy.ndim == 0 or xy.shape[-1] != 2:
            raise ValueError(f"world points must be (x, y) pairs [..., 2], got shape {xy.shape}")
        x0, y0, yaw = self.origin
        return _cells_float(xy.reshape(-1, 2), x0, y0, yaw, self.resolution).reshape(xy.shape)

    def cell_to_world(self, rc: Any) -> np.ndarray:
        """(row, col) [..., 2] -> world (x, y) [..., 2] of the cell centre."""
        rc = np.asarray(rc, np.float64)
        local = (rc[..., ::-1] + 0.5) * self.resolution
        x0, y0, yaw = self.origin
        c, s = math.cos(yaw), math.sin(yaw)
        return np.stack([x0 + c * local[..., 0] - s * local[..., 1], y0 + s * local[..., 0] + c * local[..., 1]], -1)

    def contains(self, rc: Any) -> np.ndarray:
        rc = np.asarray(rc)
        h, w = self.shape
        return (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)

    # -- files ----------------------------------------------------------------------------------------------
    @classmethod
    def from_yaml(cls, path: str) -> OccupancyGrid:
        """Read a map_server map.yaml and the image it names (PGM or PNG, grey or RGB(A))."""
        meta = _read_map_yaml(path)
        image_path = meta["image"]
        if not os.path.isabs(image_path):
            image_path = os.path.join(os.path.dirname(os.path.abspath(path)), image_path)
        if not os.path.isfile(image_path):
            raise MapFileError(f"{path}: image {meta['image']!r} not found (looked for {image_path})")
        try:
            with Image.open(image_path) as img:
                has_alpha = img.mode in ("LA", "RGBA", "PA")
                if img.mode.startswith("I") or img.mode == "F":
                    pixels = _wide_grey(img, image_path)
                else:
                    if img.mode not in ("L", "LA", "RGB", "RGBA"):
                        img = img.convert("RGBA" if has_alpha else ("L" if img.mode == "1" else "RGB"))
                    pixels = np.asarray(img)
        except (OSError, ValueError) as e:  # ValueError: a PGM shorter than its header says
            raise MapFileError(f"{path}: cannot read image {image_path}: {e}") from e
        data = occupancy_from_pixels(
            pixels, meta["negate"], meta["occupied_thresh"], meta["free_thresh"], meta["mode"], has_alpha
        )
        if meta["origin"][2] != 0:
            warnings.warn(
                f"{path}: origin yaw {meta['origin'][2]} rotates this map here (map_server's definition); "
                "ROS's costmap_2d and AMCL ignore the yaw, so on a ROS robot this map lies unrotated",
                stacklevel=2,
            )
        return cls(data, meta["resolution"], tuple(meta["origin"]))

    def to_yaml(self, path: str, image_name: str | None = None) -> None:
        """Write map.yaml + a PGM as map_saver does (254 free, 0 occupied, 205 unknown).

        Scale values 1..99 are thresholded the way the written yaml reads them back. Both files are
        written to temporary names and renamed, the yaml last, so a reader never sees half a map.
        """
        directory = os.path.dirname(os.path.abspath(path))
        os.makedirs(directory, exist_ok=True)
        image_name = image_name or os.path.splitext(os.path.basename(path))[0] + ".pgm"
        occ = self.data.astype(np.float64) / 100.0
        pixels = np.full(self.shape, SAVER_UNKNOWN, np.uint8)
        pixels[(self.data >= 0) & (occ < SAVER_FREE_THRESH)] = SAVER_FREE
        pixels[occ > SAVER_OCCUPIED_THRESH] = SAVER_OCCUPIED
        image_path = os.path.join(directory, image_name)
        atomic_write(image_path, lambda f: Image.fromarray(np.flipud(pixels)).save(f, format=_format(image_name)))
        meta = {
            "image": image_name,
            "resolution": float(self.resolution),
            "origin": [float(v) for v in self.origin],
            "negate": 0,
            "occupied_thresh": SAVER_OCCUPIED_THRESH,
            "free_thresh": SAVER_FREE_THRESH,
            "mode": "trinary",
        }
        atomic_write(path, lambda f: f.write(yaml.safe_dump(meta, sort_keys=False).encode()))


def _wide_grey(img: Image.Image, path: str) -> np.ndarray:
    """float [H, W] on 0..255 from a 16-bit (or 32-bit) grey image, scaled by its full range (a PGM's
    maxval) as Nav2's map_io does (GraphicsMagick's quantum / max). PIL's convert("L") would clip every
    value above 255 to white, so unknown and occupied cells of a 16-bit map would read as free."""
    pgm = _read_wide_pgm(path)
    if pgm is not None:  # read here: whether PIL rescales a PGM's maxval differs between versions
        values, maxval = pgm
    else:
        values, maxval = np.asarray(img, np.float64), (65535.0 if img.mode.startswith("I") else 1.0)
    return np.clip(values, 0.0, maxval) * (255.0 / maxval)


def _read_wide_pgm(path: str) -> tuple[np.ndarray, float] | None:
    """(values [H, W], maxval) of a binary PGM (P5) with maxval > 255, or None for any other file."""
    with open(path, "rb") as f:
        raw = f.read()
    if not raw.startswith(b"P5"):
        return None
    fields, i = [], 2
    while len(fields) < 3:  # width, height, maxval, separated by whitespace and # comments
        while raw[i : i + 1].isspace() or raw[i : i + 1] == b"#":
            if raw[i : i + 1] == b"#":
                i = raw.index(b"\n", i)
            i += 1
        j = i
        while not raw[j : j + 1].isspace():
            j += 1
        fields.append(int(raw[i:j]))
        i = j
    w, h, maxval = fields
    if maxval <= 255:
        return None
    data = np.frombuffer(raw, ">u2", count=w * h, offset=i + 1)
    return data.reshape(h, w).astype(np.float64), float(maxval)


def _format(name: str) -> str:
    ext = os.path.splitext(name)[1].lower()
    if ext not in (".pgm", ".png"):
        raise MapFileError(f"map images are written as .pgm or .png, got {name!r}")
    return "PPM" if ext == ".pgm" else "PNG"


def _read_map_yaml(path: str) -> dict[str, Any]:
    """Parse and check a map.yaml; every problem is a MapFileError naming the file and key."""
    raw, path = read_yaml(path, MapFileError, "map yaml")
    if not isinstance(raw, dict):
        raise MapFileError(f"{path}: expected a mapping of keys, got {type(raw).__name__}")
    known = {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"}
    unknown = set(raw) - known
    if unknown:
        raise MapFileError(f"{path}: unknown key(s) {sorted(unknown)}; map_server reads {sorted(known)}")
    for key in ("image", "resolution", "origin", "occupied_thresh", "free_thresh"):
        if key not in raw:
            raise MapFileError(f"{path}: missing required key {key!r}")
    if not isinstance(raw["image"], str) or not raw["image"]:
        raise MapFileError(f"{path}: 'image' must be a file name, got {raw['image']!r}")
    res = raw["resolution"]
    if isinstance(res, bool) or not isinstance(res, int | float) or not math.isfinite(res) or res <= 0:
        raise MapFileError(f"{path}: 'resolution' must be a positive number of metres per cell, got {res!r}")
    origin = raw["origin"]
    if (
        not isinstance(origin, list | tuple)
        or len(origin) != 3
        or not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in origin)
    ):
        raise MapFileError(f"{path}: 'origin' must be [x, y, yaw], got {origin!r}")
    negate = raw.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise MapFileError(f"{path}: 'negate' must be 0/1 or true/false, got {negate!r}")
    occ, free = raw["occupied_thresh"], raw["free_thresh"]
    for key, v in (("occupied_thresh", occ), ("free_thresh", free)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= v <= 1.0:
            raise MapFileError(f"{path}: {key!r} must be a number in [0, 1], got {v!r}")
    if free > occ:
        raise MapFileError(f"{path}: 'free_thresh' ({free}) is above 'occupied_thresh' ({occ})")
    mode = raw.get("mode", "trinary")
    if mode not in MODES:
        raise MapFileError(f"{path}: 'mode' must be one of {MODES}, got {mode!r}")
    return {
        "image": raw["image"],
        "resolution": float(res),
        "origin": [float(v) for v in origin],
        "negate": bool(negate),
        "occupied_thresh": float(occ),
        "free_thresh": float(free),
        "mode": mode,
    }


@numba.njit(cache=True)
def _cells_float(xy, x0, y0, yaw, resolution):
    """world_to_cell_float's kernel, the grid's one world -> cell transform (DWA checks its arcs through
    it too, a hot path): points [M, 2] -> fractional (row, col) [M, 2]. The yaw turns the world offset
    into the grid's frame about the origin (map_server's rule)."""
    out = np.empty((xy.shape[0], 2))
    c, s = math.cos(yaw), math.sin(yaw)
    for i in range(xy.shape[0]):
        dx, dy = xy[i, 0] - x0, xy[i, 1] - y0
        if yaw != 0.0:
            dx, dy = c * dx + s * dy, -s * dx + c * dy
        out[i, 0], out[i, 1] = dy / resolution, dx / resolution
    return out
