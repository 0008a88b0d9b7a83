"""The wire format between `jaxnav serve` and its clients: msgpack maps, numpy arrays as typed bytes.

An array travels as {"__ndarray__": True, "dtype": "<u1", "shape": [h, w, 3], "data": bytes} (the layout
openpi's policy server uses), so a client needs numpy and msgpack only. Unpacking checks what it builds:
a dtype outside ARRAY_DTYPES, a negative shape or bytes that do not fill the shape are a ProtocolError,
never an object array or a reshape failure deep in the server.
"""

from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np

PROTOCOL_VERSION = 1
# Plain numbers only: an object or a structured dtype could make unpacking run arbitrary code or
# allocate without bound.
NUMBERS = ("bool", "uint8", "int8", "uint16", "int16", "int32", "int64", "float16", "float32", "float64")
ARRAY_DTYPES = frozenset(np.dtype(t).str for t in NUMBERS)
MAX_ARRAY_DIMS = 8


class ProtocolError(ValueError):
    """A message that is not well-formed msgpack, or an array that does not decode."""


def _encode(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        native = obj.dtype.newbyteorder("=")
        if native.str not in ARRAY_DTYPES:
            raise ProtocolError(f"arrays of dtype {obj.dtype} cannot be sent (plain numbers and bool only)")
        obj = obj.astype(native, order="C", copy=False)  # a view or another byte order travels as its values
        return {"__ndarray__": True, "dtype": obj.dtype.str, "shape": list(obj.shape), "data": obj.tobytes()}
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot pack a {type(obj).__name__}")


def _decode(obj: dict) -> Any:
    if obj.get("__ndarray__") is not True:
        return obj
    dtype, shape, data = obj.get("dtype"), obj.get("shape"), obj.get("data")
    if not isinstance(dtype, str) or dtype not in ARRAY_DTYPES:
        raise ProtocolError(f"array dtype {dtype!r} is not one of {sorted(ARRAY_DTYPES)}")
    if (
        not isinstance(shape, list)
        or len(shape) > MAX_ARRAY_DIMS
        or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)
    ):
        raise ProtocolError(f"array shape {shape!r} is not a list of at most {MAX_ARRAY_DIMS} sizes >= 0")
    if not isinstance(data, bytes):
        raise ProtocolError("array data must be bytes")
    expected = math.prod(shape) * np.dtype(dtype).itemsize
    if len(data) != expected:
        raise ProtocolError(f"array of shape {shape} and dtype {dtype} needs {expected} bytes, got {len(data)}")
    return np.frombuffer(data, dtype=dtype).reshape(shape).copy()


def pack(message: dict[str, Any]) -> bytes:
    """A message (a dict of plain values, lists and numpy arrays) as one binary frame."""
    return msgpack.packb(message, default=_encode, use_bin_type=True)


def unpack(frame: bytes) -> Any:
    """One binary frame back into plain values and numpy arrays; a ProtocolError when it does not decode."""
    if not isinstance(frame, bytes | bytearray | memoryview):
        raise ProtocolError("messages are binary msgpack frames, got a text frame")
    try:
        return msgpack.unpackb(frame, object_hook=_decode, raw=False, strict_map_key=True)
    except ProtocolError:
        raise
    except Exception as e:  # msgpack raises ExtraData, FormatError, StackError, ValueError, TypeError...
        raise ProtocolError(f"not a msgpack message ({type(e).__name__}: {e})") from e
