"""What `jaxnav serve` takes: each field is one flag (--max-batch for max_batch, made by
jaxnav.settings.add_flags), checked at start."""

from __future__ import annotations

import dataclasses
import ipaddress
from typing import Literal

from jaxnav.errors import ArgumentError, JaxnavError, finite_number, positive_int


@dataclasses.dataclass(frozen=True)
class ServeConfig:
    run: str  # the training run folder whose policy answers
    # its final weights ("last") or those of the lowest validation loss ("best")
    which: Literal["best", "last"] = "last"
    encoder: str | None = None  # the run's encoder from another place (its fingerprint must match)
    scene: str | None = None  # whose waypoints a session may name and whose map draws the LIDAR panel
    map: str | None = None  # a map_server map.yaml for the LIDAR panel instead of the scene's (a real building)
    host: str = "127.0.0.1"  # anything but loopback needs token_file
    port: int = 8765  # 0: any free port (the "listening on" line says which)
    token_file: str | None = None  # a file holding the shared secret clients send as "Authorization: Bearer"
    max_message_mb: float = 16.0  # a larger message gets an error reply (a 640x480 frame is 0.9 MB)
    max_sessions: int = 64
    max_options: int = 256  # per session
    session_timeout_s: float = 600.0  # a session no message touched for this long is dropped
    reconnect_grace_s: float = 60.0  # how long a dropped client's sessions wait for it to resume them
    max_batch: int = 16  # decisions of different sessions encoded in one call; 1 turns batching off

    def __post_init__(self) -> None:
        if self.which not in ("best", "last"):
            raise ArgumentError(f"--which must be 'best' or 'last', got {self.which!r}")
        positive_int("--port", self.port, low=0)
        if self.port > 65535:
            raise ArgumentError(f"--port must be in 0..65535, got {self.port}")
        finite_number("--max-message-mb", self.max_message_mb, low=0.01)
        positive_int("--max-sessions", self.max_sessions)
        positive_int("--max-options", self.max_options)
        positive_int("--max-batch", self.max_batch)
        finite_number("--session-timeout-s", self.session_timeout_s, low=0.01)
        finite_number("--reconnect-grace-s", self.reconnect_grace_s, low=0.0)
        if self.token_file is None and not is_loopback(self.host):
            raise ArgumentError(
                f"--host {self.host} is reachable from other machines: give --token-file (a shared secret) "
                "or bind to 127.0.0.1"
            )

    @property
    def max_message_bytes(self) -> int:
        return int(self.max_message_mb * 2**20)


def is_loopback(host: str) -> bool:
    """Whether a bind address only reaches this machine ("localhost", 127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def require_serving_extra(command: str = "jaxnav serve") -> None:
    """A JaxnavError naming the extra when websockets or msgpack is missing (before importing the server)."""

    for module in ("websockets", "msgpack"):
        try:
            __import__(module)
        except ImportError as e:
            raise JaxnavError(f"{command} needs {module}: pip install 'jaxnav[serve]'") from e
