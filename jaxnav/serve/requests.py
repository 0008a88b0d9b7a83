"""Checks of what a client sends, each failure a RequestError naming the message kind and the field.

The server answers a RequestError with an error reply and goes on; nothing here touches a session, so a
refused message never changes one.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

STATE_IMAGE = (224, 224, 3)  # what the run's encoder saw in training: camera frame above the LIDAR panel
MAX_PROMPT_CHARS = 2000
MAX_NAME_CHARS = 200
MAX_SCAN_BEAMS = 100_000
EOS = "EOS"


class RequestError(ValueError):
    """A message the server refuses; str(e) is the one-line reply."""


def text(message: dict[str, Any], field: str, kind: str, limit: int, allow_empty: bool = False) -> str:
    value = message.get(field)
    if not isinstance(value, str):
        raise RequestError(f"{kind}: {field} must be a string, got {type(value).__name__}")
    if not value.strip() and not allow_empty:
        raise RequestError(f"{kind}: {field} is empty")
    if len(value) > limit:
        raise RequestError(f"{kind}: {field} has {len(value)} characters, more than {limit}")
    return value


def image(value: Any, kind: str, field: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A uint8 [H, W, 3] array: of exactly `shape`, or of 8..4096 pixels a side."""
    if not isinstance(value, np.ndarray):
        raise RequestError(f"{kind}: {field} must be an array, got {type(value).__name__}")
    if value.dtype != np.uint8:
        raise RequestError(f"{kind}: {field} must be uint8, got {value.dtype}")
    if shape is not None and value.shape != shape:
        raise RequestError(f"{kind}: {field} must have shape {list(shape)}, got {list(value.shape)}")
    if value.ndim != 3 or value.shape[2] != 3 or not all(8 <= n <= 4096 for n in value.shape[:2]):
        raise RequestError(f"{kind}: {field} must be [H, W, 3] with 8..4096 pixels a side, got {list(value.shape)}")
    return value


def pose(message: dict[str, Any], kind: str) -> tuple[float, float, float]:
    value = message.get("pose")
    if isinstance(value, np.ndarray):
        value = value.tolist()
    ok = isinstance(value, list) and len(value) == 3
    ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    if not ok:
        raise RequestError(f"{kind}: pose must be [x, y, yaw] (metres, radians), got {str(value)[:80]}")
    if not all(math.isfinite(v) for v in value):
        raise RequestError(f"{kind}: pose must be finite, got {value}")
    return float(value[0]), float(value[1]), float(value[2])


def scan(message: dict[str, Any], kind: str) -> tuple[np.ndarray, np.ndarray]:
    """(ranges [N], robot-frame angles [N]); the angles default to the simulator's beams."""
    ranges = message.get("scan")
    if not isinstance(ranges, np.ndarray) or ranges.ndim != 1 or ranges.dtype.kind != "f":
        raise RequestError(f"{kind}: scan must be a float array [N] of ranges in metres")
    if not 1 <= len(ranges) <= MAX_SCAN_BEAMS:
        raise RequestError(f"{kind}: scan has {len(ranges)} beams, not 1..{MAX_SCAN_BEAMS}")
    if np.any(ranges < 0):
        raise RequestError(f"{kind}: scan has negative ranges (no return is inf or nan)")
    angles = message.get("angles")
    if angles is None:
        angles = -math.pi + 2 * math.pi * np.arange(len(ranges)) / len(ranges)
    elif not isinstance(angles, np.ndarray) or angles.shape != ranges.shape or angles.dtype.kind != "f":
        raise RequestError(f"{kind}: angles must be a float array as long as scan ({len(ranges)})")
    elif not np.all(np.isfinite(angles)):
        raise RequestError(f"{kind}: angles must be finite")
    return ranges.astype(np.float64), np.asarray(angles, np.float64)


def session_seq(message: dict[str, Any], kind: str) -> tuple[str, int]:
    sid, seq = message.get("session"), message.get("seq")
    if not isinstance(sid, str) or not sid:
        raise RequestError(f"{kind}: session must be the id start returned")
    if isinstance(seq, bool) or not isinstance(seq, int) or seq < 1:
        raise RequestError(f"{kind}: seq must be the session's request number (1, 2, ...), got {seq!r}")
    return sid, seq


def option_name(value: Any, kind: str, field: str = "name") -> str:
    if not isinstance(value, str) or not value.strip():
        raise RequestError(f"{kind}: an option's {field} must be a non-empty string, got {str(value)[:80]!r}")
    if len(value) > MAX_NAME_CHARS:
        raise RequestError(f"{kind}: an option's {field} has {len(value)} characters, more than {MAX_NAME_CHARS}")
    if value == EOS:
        raise RequestError(f"{kind}: {EOS!r} is the end of the episode, not an option's name")
    return value


def option_specs(message: dict[str, Any], kind: str, waypoints: dict[str, Any], limit: int) -> list[dict[str, Any]]:
    """[{"name", "sentence", "image"} | {"name", "waypoint"}]: new places, or the scene's by name."""
    specs = message.get("options")
    if not isinstance(specs, list) or not specs:
        raise RequestError(f"{kind}: options must be a non-empty list")
    if len(specs) > limit:
        raise RequestError(f"{kind}: {len(specs)} options, more than the server's --max-options {limit}")
    out = []
    for i, spec in enumerate(specs):
        if not isinstance(spec, dict):
            raise RequestError(f"{kind}: options[{i}] must be a map, got {type(spec).__name__}")
        if "waypoint" in spec:
            name = option_name(spec["waypoint"], kind, "waypoint")
            if name not in waypoints:
                known = sorted(waypoints)
                raise RequestError(f"{kind}: options[{i}]: the scene has no waypoint {name!r} (it has {known})")
            out.append({"name": name, "waypoint": name})
            continue
        unknown = sorted(set(spec) - {"name", "sentence", "image", "pose"})
        if unknown:
            raise RequestError(f"{kind}: options[{i}] has unknown fields {unknown}")
        name = option_name(spec.get("name"), kind)
        sentence = text(spec, "sentence", f"{kind}: options[{i}]", MAX_PROMPT_CHARS)
        picture = image(spec.get("image"), kind, f"options[{i}].image", STATE_IMAGE)
        entry = {"name": name, "sentence": sentence, "image": picture}
        if "pose" in spec:
            entry["pose"] = pose(spec, f"{kind}: options[{i}]")
        out.append(entry)
    names = [o["name"] for o in out]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise RequestError(f"{kind}: option names must be unique, {repeated} repeat")
    return out
