"""The decisions of many sessions, their states encoded together.

Requests wait in a queue; whenever the device thread is free, every request waiting (up to max_batch)
goes through the encoder as one batch, and each request's own step (its session's Decoder) runs on the
same trip to the device thread, so no small batch slips in between them. One robot alone is encoded at
once; sixteen arriving together cost one encoder call, not sixteen. Batches are padded to a power of two
(repeating the first request), so the encoder compiles a handful of batch sizes, not every count.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

Embed = Callable[[Sequence[np.ndarray], Sequence[str]], np.ndarray]  # images, texts -> tokens [B, D]


def bucket(n: int, max_batch: int) -> int:
    """The padded size of a batch of n: the next power of two, at most max_batch."""
    size = 1
    while size < n:
        size *= 2
    return min(size, max_batch)


class EncodeBatcher:
    def __init__(self, embed: Embed, device: concurrent.futures.Executor, max_batch: int):
        self.embed_fn, self.device, self.max_batch = embed, device, max_batch
        self.queue: asyncio.Queue = asyncio.Queue()
        self.batches: list[int] = []  # the size of each batch encoded (requests, not padding)

    async def run_on_token(self, image: np.ndarray, text: str, then: Callable[[np.ndarray], Any]) -> Any:
        """then(token [D]) on the device thread, the (state image, prompt) pair encoded with whatever else
        is waiting; its result, or its exception."""
        future = asyncio.get_running_loop().create_future()
        await self.queue.put((image, text, then, future))
        return await future

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            items = [await self.queue.get()]
            while len(items) < self.max_batch and not self.queue.empty():
                items.append(self.queue.get_nowait())
            items = [i for i in items if not i[3].cancelled()]  # their clients went away
            if not items:
                continue
            try:
                outcomes = await loop.run_in_executor(self.device, self._run, items)
            except Exception as e:  # the encoder failed: every waiting request hears of it; the server goes on
                outcomes = [(False, e)] * len(items)
            else:
                self.batches.append(len(items))
            for (*_, future), (ok, value) in zip(items, outcomes, strict=True):
                if future.done():
                    continue
                if ok:
                    future.set_result(value)
                else:
                    future.set_exception(value)

    def _run(self, items: list) -> list[tuple[bool, Any]]:
        """On the device thread: one encoder call, then each request's step (a failing one fails alone)."""
        padded = items + [items[0]] * (bucket(len(items), self.max_batch) - len(items))
        tokens = self.embed_fn([i[0] for i in padded], [i[1] for i in padded])
        outcomes = []
        for (_, _, then, _), token in zip(items, tokens, strict=False):
            try:
                outcomes.append((True, then(token)))
            except Exception as e:
                outcomes.append((False, e))
        return outcomes
