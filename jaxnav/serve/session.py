"""One robot's task on the server: its prompt, its vocabulary (which may change between decisions) and
its Decoder, whose key/value cache holds the history, so a decision costs one encoder call and one
Decoder step however long the episode has run."""

from __future__ import annotations

import asyncio
import dataclasses
from typing import Any

import numpy as np

from jaxnav.serve.requests import EOS, RequestError


@dataclasses.dataclass
class Option:
    name: str
    sentence: str
    token: np.ndarray  # [D], normalized as in training
    pose: tuple[float, float, float] | None = None  # where it is on the map, when known (a robot drives there)


@dataclasses.dataclass
class Session:
    id: str
    prompt: str
    options: list[Option]
    decoder: Any  # jaxnav.policy.Decoder; touched on the server's device thread only
    deadline: float  # monotonic time after which the session is dropped
    connection: int | None = None  # id() of the connection that holds it; None while the client is away
    seq: int = 0  # the last request number answered
    last_reply: dict[str, Any] | None = None  # answered again when that request is retried
    # One request at a time, even from two connections (a client that redialled while its old
    # connection still had a request in flight).
    lock: asyncio.Lock = dataclasses.field(default_factory=asyncio.Lock)

    @property
    def names(self) -> list[str]:
        return [o.name for o in self.options]

    @property
    def tokens(self) -> np.ndarray:  # [K, D]
        return np.stack([o.token for o in self.options])

    def check_can_decide(self, max_steps: int) -> None:
        if self.decoder.done:
            raise RequestError(f"decide: the session ended with {EOS} at step {self.decoder.step}; start a new one")
        if self.decoder.step >= max_steps:
            raise RequestError(f"decide: the run's policy takes at most {max_steps} decisions an episode")

    def decide(self, state_token: np.ndarray) -> dict[str, Any]:
        """One decision on the device thread: observe the state, take the argmax, feed it back."""
        step = self.decoder.step
        logits = np.asarray(self.decoder.observe(state_token), np.float64)  # [K + 1], EOS last
        k = int(np.argmax(logits))
        self.decoder.act(k)
        p = np.exp(logits - logits.max())
        p /= p.sum()
        names = [*self.names, EOS]
        pose = self.options[k].pose if k < len(self.options) else None
        return {
            "type": "decision",
            "choice": names[k],
            "index": k,
            "pose": None if pose is None else list(pose),
            "probabilities": {n: float(v) for n, v in zip(names, p, strict=True)},
            "step": step,
        }

    # The vocabulary edits return the new list; the server takes it once the Decoder has its keys.
    def with_added(self, new: list[Option]) -> list[Option]:
        clash = sorted(set(self.names) & {o.name for o in new})
        if clash:
            raise RequestError(f"options.add: the session already has {clash}; rename or remove them first")
        return self.options + new

    def without(self, names: list[str]) -> list[Option]:
        missing = sorted(set(names) - set(self.names))
        if missing:
            raise RequestError(f"options.remove: the session has no option {missing} (it has {self.names})")
        kept = [o for o in self.options if o.name not in set(names)]
        if not kept:
            raise RequestError("options.remove: a session keeps at least one option besides EOS")
        return kept

    def renamed(self, old: str, new: str) -> list[Option]:
        if old not in self.names:
            raise RequestError(f"options.rename: the session has no option {old!r} (it has {self.names})")
        if new in self.names:
            raise RequestError(f"options.rename: the session already has an option {new!r}")
        return [dataclasses.replace(o, name=new) if o.name == old else o for o in self.options]
