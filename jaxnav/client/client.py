"""The robot side of `jaxnav serve`: a blocking client with numpy, websockets and msgpack only.

    client = PolicyClient("ws://127.0.0.1:8765", token=None)
    client.start("Go to the kitchen.", ["kitchen", "hall"])             # scene waypoints by name
    d = client.decide(image=camera, scan=ranges, pose=(x, y, yaw))     # or decide(state_image=...)
    d.choice, d.probabilities["EOS"], d.latency_ms
    client.add_option("fridge", "The fridge by the window.", image)    # taken over from the next decision
    client.end()

A dropped connection is redialled once per request; the session resumes (same history) when the server
still holds it, and a decision whose reply was lost is answered again rather than taken twice: every
session request carries a sequence number the server remembers.
"""

from __future__ import annotations

import dataclasses
import inspect
import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from jaxnav.client.protocol import PROTOCOL_VERSION, ProtocolError, pack, unpack
from jaxnav.errors import FileError

EOS = "EOS"
# websockets 17 warns unless a connection kept open outside a `with` says so; 13 to 16 know no flag.
LEGACY = {"legacy": True} if "legacy" in inspect.signature(connect).parameters else {}


class ServerError(RuntimeError):
    """The server refused a request; the message is its one-line reason."""


@dataclasses.dataclass(frozen=True)
class Decision:
    """One decision: the option's name (or "EOS"), its index in the session's options (len = EOS), the
    probabilities over the options and EOS by name, the server's time on it, the decision's step and the
    chosen option's map pose (None for EOS or a place added without one)."""

    choice: str
    index: int
    probabilities: dict[str, float]
    latency_ms: float
    step: int
    pose: tuple[float, float, float] | None = None

    @property
    def done(self) -> bool:
        return self.choice == EOS


def read_token(path: str) -> str:
    """The shared secret in a token file (surrounding whitespace dropped), refused when empty or short."""

    try:
        with open(path) as f:
            token = f.read().strip()
    except OSError as e:
        raise FileError(f"--token-file {path}: {e.strerror}") from e
    if len(token) < 16:
        raise FileError(f"--token-file {path}: the token must be at least 16 characters, got {len(token)}")
    return token


def open_connection(url: str, token: str | None = None, timeout_s: float = 60.0, max_size: int = 2**26) -> Any:
    """A websocket to a policy server, held open until closed; the token goes as "Authorization: Bearer"."""
    headers = {"Authorization": f"Bearer {token}"} if token else None
    return connect(
        url,
        additional_headers=headers,
        open_timeout=timeout_s,
        max_size=max_size,
        compression=None,  # images do not compress, and deflate costs milliseconds a frame
        **LEGACY,
    )


def as_float(values: Any) -> np.ndarray:
    a = np.asarray(values)
    return a if a.dtype.kind == "f" else a.astype(np.float32)


def option(name: str, sentence: str, image: np.ndarray, pose: Sequence[float] | None = None) -> dict[str, Any]:
    """An option the scene file does not annotate: a name, a sentence, the state image [224, 224, 3] uint8
    taken there and, for a robot to drive to it, its map pose (x, y, yaw)."""
    entry = {"name": name, "sentence": sentence, "image": np.asarray(image, np.uint8)}
    if pose is not None:
        entry["pose"] = [float(v) for v in pose]
    return entry


class PolicyClient:
    """One connection to a policy server and at most one session on it at a time."""

    def __init__(self, url: str, token: str | None = None, timeout_s: float = 60.0, max_message_mb: float = 64.0):
        self.url, self.token, self.timeout_s = url, token, timeout_s
        self.max_size = int(max_message_mb * 2**20)
        self.session: str | None = None
        self.options: list[str] = []
        self._seq = 0
        self._ids = itertools.count(1)
        self._ws = None
        self.metadata = self._connect()

    # -- connection ----------------------------------------------------------------------------------------
    def _connect(self) -> dict[str, Any]:
        self._ws = open_connection(self.url, self.token, self.timeout_s, self.max_size)
        hello = unpack(self._ws.recv(timeout=self.timeout_s))
        if not isinstance(hello, dict) or hello.get("type") != "hello":
            raise ProtocolError(f"{self.url} did not greet with a hello: {str(hello)[:200]}")
        if hello.get("protocol") != PROTOCOL_VERSION:
            raise ProtocolError(f"{self.url} speaks protocol {hello.get('protocol')}, this client {PROTOCOL_VERSION}")
        return hello

    def _exchange(self, message: dict[str, Any]) -> dict[str, Any]:
        message = {**message, "id": next(self._ids)}
        self._ws.send(pack(message))
        while True:
            reply = unpack(self._ws.recv(timeout=self.timeout_s))
            # One request is out at a time; a reply without an id answers a frame the server could not
            # read (over its size limit, not msgpack).
            if reply.get("id") in (message["id"], None):
                break
        if reply.get("type") == "error":
            raise ServerError(reply.get("error", "the server refused the request"))
        return reply

    def request(self, message: dict[str, Any]) -> dict[str, Any]:
        """Send one message and return its reply; a ServerError when the server refused it. A connection
        dropped on the way is redialled once (resuming the session) and the message sent again."""
        try:
            return self._exchange(message)
        except (ConnectionClosed, OSError, TimeoutError):
            self.metadata = self._connect()
            if self.session is not None:
                self._exchange({"type": "resume", "session": self.session})
            return self._exchange(message)

    def session_request(self, message: dict[str, Any]) -> dict[str, Any]:
        """A message about the open session, numbered so that a retry is answered, not taken, again."""
        if self.session is None:
            raise RuntimeError("no session: call start() first")
        self._seq += 1
        reply = self.request({**message, "session": self.session, "seq": self._seq})
        if "options" in reply:
            self.options = list(reply["options"])
        return reply

    # -- the session ---------------------------------------------------------------------------------------
    def start(self, prompt: str, options: Sequence[str | dict[str, Any]]) -> str:
        """Open a session for one task (ending the one open); options are scene waypoint names or
        `option(...)` dicts."""
        if self.session is not None:
            self.end()
        wire = [{"waypoint": o} if isinstance(o, str) else o for o in options]
        reply = self.request({"type": "start", "prompt": prompt, "options": wire})
        self.session, self.options, self._seq = reply["session"], list(reply["options"]), 0
        return self.session

    def decide(
        self,
        image: np.ndarray | None = None,
        scan: np.ndarray | None = None,
        pose: Sequence[float] | None = None,
        angles: np.ndarray | None = None,
        state_image: np.ndarray | None = None,
    ) -> Decision:
        """The next waypoint from a camera frame [H, W, 3] uint8, a scan [N] of ranges in metres (beam
        angles [N] in the robot frame, by default -pi + 2 pi i / N) and the map pose (x, y, yaw); or from a
        state image the robot composed itself."""
        message: dict[str, Any] = {"type": "decide"}
        if state_image is not None:
            message["state_image"] = np.asarray(state_image)
        if image is not None:
            message["camera"] = np.asarray(image)
        # Ranges and angles travel at the precision they come in (a LaserScan's float32, the simulator's
        # float64): a hit on a cell's edge lands in another cell when rounded.
        if scan is not None:
            message["scan"] = as_float(scan)
        if angles is not None:
            message["angles"] = as_float(angles)
        if pose is not None:
            message["pose"] = [float(v) for v in pose]
        r = self.session_request(message)
        pose = None if r.get("pose") is None else tuple(r["pose"])
        return Decision(
            r["choice"], int(r["index"]), dict(r["probabilities"]), float(r["latency_ms"]), int(r["step"]), pose
        )

    def add_option(
        self,
        name: str,
        sentence: str | None = None,
        image: np.ndarray | None = None,
        pose: Sequence[float] | None = None,
    ) -> list[str]:
        """Add a scene waypoint (name only) or a new place (name, sentence, image, pose) from the next decision."""
        entry = {"waypoint": name} if sentence is None else option(name, sentence, image, pose)
        return self.session_request({"type": "options.add", "options": [entry]})["options"]

    def remove_option(self, name: str) -> list[str]:
        return self.session_request({"type": "options.remove", "names": [name]})["options"]

    def rename_option(self, old: str, new: str) -> list[str]:
        return self.session_request({"type": "options.rename", "from": old, "to": new})["options"]

    def end(self) -> None:
        """Close the session (the connection stays open for the next start)."""
        if self.session is not None:
            self.session_request({"type": "end"})
            self.session, self.options = None, []

    def close(self) -> None:
        if self._ws is not None:
            self._ws.close()

    def __enter__(self) -> PolicyClient:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
