"""The wire format: arrays and plain values round-trip; anything else is refused in one line."""

import msgpack
import numpy as np
import pytest

from jaxnav.client.protocol import ProtocolError, pack, unpack


@pytest.mark.parametrize("dtype", ["bool", "uint8", "int16", "int32", "int64", "float16", "float32", "float64"])
@pytest.mark.parametrize("shape", [(), (0,), (7,), (224, 224, 3), (2, 3, 4, 5)])
def test_arrays_round_trip_bit_for_bit(dtype, shape):
    a = np.asarray(np.random.default_rng(0).normal(size=shape) * 100).astype(dtype)
    message = {"type": "x", "a": a, "nested": [{"b": a}], "n": np.float32(2.5), "s": "é"}
    back = unpack(pack(message))
    for got in (back["a"], back["nested"][0]["b"]):
        assert got.dtype == a.dtype and got.shape == a.shape and got.tobytes() == a.tobytes()
        assert got.flags.writeable
    assert back["n"] == 2.5 and back["s"] == "é"


def test_non_contiguous_and_big_endian_arrays_arrive_as_their_values():
    a = np.arange(24, dtype=">i4").reshape(4, 6)[:, ::2]
    np.testing.assert_array_equal(unpack(pack({"a": a}))["a"], a)


@pytest.mark.parametrize(
    "frame, words",
    [
        (b"\xc1", "not a msgpack message"),
        (msgpack.packb({"a": 1}) + b"\x00", "not a msgpack message"),
        (msgpack.packb({1: 2}), "not a msgpack message"),
        (msgpack.packb({"__ndarray__": True, "dtype": "|O", "shape": [1], "data": b"\x00" * 8}), "array dtype"),
        (msgpack.packb({"__ndarray__": True, "dtype": "<f4", "shape": [2], "data": b"\x00" * 4}), "needs 8 bytes"),
        (msgpack.packb({"__ndarray__": True, "dtype": "<f4", "shape": "2", "data": b""}), "array shape"),
        (msgpack.packb({"__ndarray__": True, "dtype": "<f4", "shape": [1] * 9, "data": b"\x00" * 4}), "array shape"),
        (msgpack.packb({"__ndarray__": True, "dtype": "<f4", "shape": [True], "data": b"\x00" * 4}), "array shape"),
        (msgpack.packb({"__ndarray__": True, "dtype": "<f4", "shape": [1], "data": "abcd"}), "must be bytes"),
        ("text", "text frame"),
    ],
)
def test_malformed_frames_are_a_protocol_error(frame, words):
    with pytest.raises(ProtocolError, match=words):
        unpack(frame)


def test_objects_and_strange_dtypes_are_not_sent():
    with pytest.raises(ProtocolError, match="cannot be sent"):
        pack({"a": np.array(["x"], object)})
    with pytest.raises(TypeError, match="cannot pack a set"):
        pack({"a": {1, 2}})
