"""State tokens for the decisions of many sessions, encoded together.

Requests wait in a queue; whenever the device thread is free, every request waiting (up to max_batch)
goes through the encoder as one batch. One robot alone is encoded at once; sixteen arriving together
cost one call, not sixteen. Batches are padded to a power of two (repeating the first request), so the
encoder compiles a handful of batch sizes, not every count.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
from collections.abc import Callable, Sequence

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

    async def embed(self, image: np.ndarray, text: str) -> np.ndarray:
        """The token [D] of one (state image, prompt) pair, encoded with whatever else is waiting."""
        future = asyncio.get_running_loop().create_future()
        await self.queue.put((image, text, future))
        return await future

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            items = [await self.queue.get()]
            while len(items) < self.max_batch and not self.queue.empty():
                items.append(self.queue.get_nowait())
            items = [i for i in items if not i[2].cancelled()]  # their clients went away
            if not items:
                continue
            try:
                tokens = await loop.run_in_executor(self.device, self._encode, items)
            except Exception as e:  # every waiting request hears of it; the server goes on
                for *_, future in items:
                    if not future.done():
                        future.set_exception(e)
                continue
            self.batches.append(len(items))
            for (*_, future), token in zip(items, tokens, strict=True):
                if not future.done():
                    future.set_result(token)

    def _encode(self, items: list) -> np.ndarray:
        padded = items + [items[0]] * (bucket(len(items), self.max_batch) - len(items))
        return self.embed_fn([i[0] for i in padded], [i[1] for i in padded])[: len(items)]
