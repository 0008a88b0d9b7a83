"""The robot-side client of `jaxnav serve`: numpy, websockets and msgpack only (no JAX, Flax or torch),
so it installs on a robot's small computer beside rospy.

PolicyClient opens a session per task and asks for one waypoint per decision; `protocol` is the wire
format both ends share (docs/guides/serving.md writes it down)."""

from jaxnav.client.client import EOS, Decision, PolicyClient, ServerError, option, read_token
from jaxnav.client.protocol import PROTOCOL_VERSION, ProtocolError, pack, unpack

__all__ = [
    "EOS",
    "PROTOCOL_VERSION",
    "Decision",
    "PolicyClient",
    "ProtocolError",
    "ServerError",
    "option",
    "pack",
    "read_token",
    "unpack",
]
