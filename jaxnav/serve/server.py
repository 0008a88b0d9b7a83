"""`jaxnav serve`: a trained run's policy over websockets, for robots, the simulator and many at once.

Each connection gets a `hello` (protocol version, encoder, image shapes, the scene's waypoints), then
answers one reply per message, in order, each echoing the message's "id". Sessions are the server's, not
the connection's: a client that reconnects within the grace period resumes its session. All JAX work
(encoding, Decoder steps) runs on one device thread, so the event loop never waits on the accelerator
and a slow or stuck client holds up nobody but itself. docs/guides/serving.md writes the protocol down.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import hmac
import http
import logging
import secrets
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from jaxnav import __version__
from jaxnav.client.client import read_token
from jaxnav.client.protocol import PROTOCOL_VERSION, ProtocolError, pack, unpack
from jaxnav.nav.grid import OccupancyGrid
from jaxnav.serve import requests as rq
from jaxnav.serve.batching import EncodeBatcher, bucket
from jaxnav.serve.config import ServeConfig
from jaxnav.serve.session import Option, Session
from jaxnav.sim import make_env
from jaxnav.sim.tasks import scene_tasks
from jaxnav.sim.world import lidar_panel, stack_state_image
from jaxnav.train.checkpoint import run_scene
from jaxnav.train.trained import TrainedPolicy

log = logging.getLogger("jaxnav.serve")

SESSION_KINDS = ("decide", "options.add", "options.remove", "options.rename", "end")


class PolicyServer:
    """server = PolicyServer(ServeConfig(run="checkpoints/real")); asyncio.run(server.serve())"""

    def __init__(self, config: ServeConfig, policy: Any = None):

        self.config = config
        self.token = read_token(config.token_file) if config.token_file else None
        self.policy = policy or TrainedPolicy(config.run, config.which, config.encoder)
        env = make_env(run_scene(config.run, config.scene))
        self.scene = env.scene
        self.scene_name = env.scene.name
        self.grid = self._map_grid(env.scene.grid)
        # Scene waypoints are encoded once; sessions that name them share the tokens.
        tokens = self.policy.embed_options(env.options)
        self.waypoints = {
            o.name: Option(o.name, o.description, t, tuple(float(v) for v in o.pose))
            for o, t in zip(env.options, tokens, strict=True)
        }
        self.device = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="jaxnav-device")
        self.batcher = EncodeBatcher(self.policy.embed, self.device, config.max_batch)
        self.sessions: dict[str, Session] = {}
        self.decisions = 0
        self.handlers: dict[str, Callable] = {
            "start": self._start, "resume": self._resume, "stats": self._stats, "decide": self._decide,
            "options.add": self._add, "options.remove": self._remove, "options.rename": self._rename,
            "end": self._end,
        }  # fmt: skip
        self.hello = self._hello()

    def _map_grid(self, scene_grid: Any) -> Any:
        if self.config.map is None:
            return scene_grid

        return OccupancyGrid.from_yaml(self.config.map)

    def _hello(self) -> dict[str, Any]:

        g = self.grid
        return {
            "type": "hello",
            "protocol": PROTOCOL_VERSION,
            "jaxnav": __version__,
            "run": self.config.run,
            "which": self.config.which,
            "encoder": self.policy.encoder_name,
            "scene": self.scene_name,
            "waypoints": {n: o.sentence for n, o in self.waypoints.items()},
            "waypoint_poses": {n: list(o.pose) for n, o in self.waypoints.items()},
            "state_image": list(rq.STATE_IMAGE),
            "option_image": list(rq.STATE_IMAGE),
            "max_steps": self.policy.config.max_steps,
            "map": {"resolution": g.resolution, "origin": list(g.origin), "shape": list(g.shape)},
            "max_message_bytes": self.config.max_message_bytes,
            "session_timeout_s": self.config.session_timeout_s,
            "reconnect_grace_s": self.config.reconnect_grace_s,
            "batching": self.config.max_batch > 1,
        }

    # -- serving -------------------------------------------------------------------------------------------
    async def serve(self, ready: Callable[[int], None] | None = None, stop: asyncio.Future | None = None) -> None:
        """Serve until `stop` is done (forever without one); ready(port) once the socket listens."""
        from websockets.asyncio.server import serve

        await asyncio.get_running_loop().run_in_executor(self.device, self._warm_up)
        tasks = [asyncio.create_task(self.batcher.run()), asyncio.create_task(self._expire_sessions())]
        async with serve(
            self._connection,
            self.config.host,
            self.config.port,
            process_request=self._check_token if self.token else None,
            max_size=4 * self.config.max_message_bytes,  # beyond the reply-with-an-error limit, close
            compression=None,
        ) as server:
            if ready is not None:
                ready(server.sockets[0].getsockname()[1])
            await (stop if stop is not None else asyncio.get_running_loop().create_future())
        for t in tasks:
            t.cancel()
        self.device.shutdown(wait=True)

    def _warm_up(self) -> None:
        """Compile, before the first client, what a decision runs: the encoder at every batch size the
        batcher pads to, for each text length the scene's tasks are padded to, and a Decoder over the
        scene's waypoints. A robot's first decisions then take as long as its later ones (a prompt
        longer than the scene's compiles on first use)."""

        blank = np.zeros(rq.STATE_IMAGE, np.uint8)
        sizes = sorted({bucket(n, self.config.max_batch) for n in range(1, self.config.max_batch + 1)})
        for text in self._prompt_per_text_bucket(blank):
            for n in sizes:
                tokens = self.policy.embed([blank] * n, [text] * n)
        decoder = self.policy.decoder(np.stack([o.token for o in self.waypoints.values()]))
        decoder.observe(tokens[0])

    def _prompt_per_text_bucket(self, image: np.ndarray) -> list[str]:
        """One of the scene's prompts for each text length the encoder pads them to."""
        from PIL import Image


        picture, found = Image.fromarray(image), {}
        for prompt in ["Go.", *(t.prompt for t in scene_tasks(self.scene))]:
            found.setdefault(self.policy.encoder.preprocess([picture], [prompt])["input_ids"].shape[1], prompt)
        return list(found.values())

    def _check_token(self, connection: Any, request: Any) -> Any:
        sent = request.headers.get("Authorization", "")
        if not hmac.compare_digest(sent.encode(), f"Bearer {self.token}".encode()):  # constant time
            why = "a valid 'Authorization: Bearer' token is required\n"
            return connection.respond(http.HTTPStatus.UNAUTHORIZED, why)
        return None

    async def _connection(self, ws: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        me = id(ws)
        try:
            await ws.send(pack(self.hello))
            async for frame in ws:
                await ws.send(pack(await self.answer(frame, me)))
        except ConnectionClosed:
            pass
        finally:
            grace = time.monotonic() + self.config.reconnect_grace_s
            for s in self.sessions.values():
                if s.connection == me:
                    s.connection, s.deadline = None, min(s.deadline, grace)

    async def answer(self, frame: Any, connection: int) -> dict[str, Any]:
        """The reply to one frame: the handler's, or {"type": "error", "error": why} (the server goes on)."""
        start = time.perf_counter()
        message: Any = None
        try:
            if len(frame) > self.config.max_message_bytes:
                raise rq.RequestError(
                    f"a message of {len(frame)} bytes is over the server's limit of {self.config.max_message_bytes}"
                )
            message = unpack(frame)
            if not isinstance(message, dict):
                raise rq.RequestError(f"a message must be a map, got {type(message).__name__}")
            kind = message.get("type")
            if kind is None:
                raise rq.RequestError(f"a message needs a 'type', one of {sorted(self.handlers)}")
            if kind not in self.handlers:
                raise rq.RequestError(f"unknown message type {str(kind)[:40]!r}; the types are {sorted(self.handlers)}")
            if kind in SESSION_KINDS:
                reply = await self._in_session(kind, message, connection)
            else:
                reply = await self.handlers[kind](message, connection)
        except (rq.RequestError, ProtocolError) as e:
            reply = {"type": "error", "error": str(e)}
        except Exception as e:  # a bug must not take the other sessions down with it
            log.exception("internal error")
            reply = {"type": "error", "error": f"internal error: {type(e).__name__}: {e}"}
        if isinstance(message, dict) and isinstance(message.get("id"), int):
            reply = {**reply, "id": message["id"]}
        return {**reply, "latency_ms": 1e3 * (time.perf_counter() - start)}

    async def _in_session(self, kind: str, message: dict[str, Any], connection: int) -> dict[str, Any]:
        """A session's request, answered once per seq: a retry of the last one gets the same reply."""
        sid, seq = rq.session_seq(message, kind)
        session = self._session(sid, kind)
        async with session.lock:
            if seq == session.seq and session.last_reply is not None:
                return session.last_reply
            if seq != session.seq + 1:
                raise rq.RequestError(f"{kind}: seq {seq} is out of order (the session expects {session.seq + 1})")
            session.connection = connection
            try:
                reply = await self.handlers[kind](message, session)
            except rq.RequestError as e:
                reply = {"type": "error", "error": str(e)}
            session.seq, session.last_reply = seq, reply
            session.deadline = time.monotonic() + self.config.session_timeout_s
            return reply

    def _session(self, sid: str, kind: str) -> Session:
        session = self.sessions.get(sid)
        if session is None:
            raise rq.RequestError(f"{kind}: no session {sid[:40]!r} (it ended, expired or never began)")
        return session

    async def _expire_sessions(self) -> None:
        while True:
            await asyncio.sleep(min(1.0, self.config.session_timeout_s / 4, max(self.config.reconnect_grace_s, 0.05)))
            now = time.monotonic()
            for sid in [sid for sid, s in self.sessions.items() if s.deadline < now]:
                del self.sessions[sid]

    async def _device(self, fn: Callable, *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self.device, fn, *args)

    # -- messages ------------------------------------------------------------------------------------------
    async def _options(self, message: dict[str, Any], kind: str, room: int) -> list[Option]:
        specs = rq.option_specs(message, kind, self.waypoints, room)
        new = [s for s in specs if "waypoint" not in s]
        tokens = []
        if new:
            tokens = await self._device(self.policy.embed, [s["image"] for s in new], [s["sentence"] for s in new])
        fresh = iter(tokens)
        return [self.waypoints[s["waypoint"]] if "waypoint" in s
                else Option(s["name"], s["sentence"], next(fresh), s.get("pose")) for s in specs]  # fmt: skip

    async def _start(self, message: dict[str, Any], connection: int) -> dict[str, Any]:
        prompt = rq.text(message, "prompt", "start", rq.MAX_PROMPT_CHARS)
        if len(self.sessions) >= self.config.max_sessions:
            limit = self.config.max_sessions
            raise rq.RequestError(f"start: the server holds its --max-sessions {limit}; end one first")
        options = await self._options(message, "start", self.config.max_options)
        decoder = await self._device(self.policy.decoder, np.stack([o.token for o in options]))
        sid = secrets.token_urlsafe(16)
        deadline = time.monotonic() + self.config.session_timeout_s
        self.sessions[sid] = Session(sid, prompt, options, decoder, deadline, connection)
        return {"type": "started", "session": sid, "options": [o.name for o in options], "step": 0}

    async def _resume(self, message: dict[str, Any], connection: int) -> dict[str, Any]:
        sid = message.get("session")
        session = self._session(sid if isinstance(sid, str) else "", "resume")
        session.connection = connection
        session.deadline = time.monotonic() + self.config.session_timeout_s
        return {"type": "resumed", "session": sid, "options": session.names, "step": session.decoder.step,
                "seq": session.seq}  # fmt: skip

    async def _stats(self, message: dict[str, Any], connection: int) -> dict[str, Any]:
        b = self.batcher.batches
        return {"type": "stats", "sessions": len(self.sessions), "decisions": self.decisions, "batches": len(b),
                "mean_batch": float(np.mean(b)) if b else 0.0, "largest_batch": max(b, default=0)}  # fmt: skip

    def state_image(self, message: dict[str, Any]) -> np.ndarray:
        """The state image a decide names: sent whole, or composed from camera, scan and pose on the map."""

        if "state_image" in message:
            extra = sorted({"camera", "scan", "angles"} & set(message))
            if extra:
                raise rq.RequestError(f"decide: send state_image or camera + scan + pose, not both (got {extra} too)")
            if "pose" in message:
                rq.pose(message, "decide")  # not needed for a whole state image, but a NaN pose is refused
            return rq.image(message["state_image"], "decide", "state_image", rq.STATE_IMAGE)
        if "camera" not in message or "scan" not in message:
            raise rq.RequestError("decide: needs state_image, or camera + scan + pose")
        camera = rq.image(message["camera"], "decide", "camera")
        ranges, angles = rq.scan(message, "decide")
        pose = rq.pose(message, "decide")
        return stack_state_image(camera, lidar_panel(self.grid, pose, ranges, angles + pose[2]))

    async def _decide(self, message: dict[str, Any], session: Session) -> dict[str, Any]:
        session.check_can_decide(self.policy.config.max_steps)
        reply = await self.batcher.run_on_token(self.state_image(message), session.prompt, session.decide)
        self.decisions += 1
        return reply

    async def _set_options(self, session: Session, options: list[Option]) -> dict[str, Any]:
        tokens = np.stack([o.token for o in options])
        await self._device(session.decoder.set_options, tokens)
        session.options = options  # taken only once the Decoder scores against them
        return {"type": "options", "options": session.names, "step": session.decoder.step}

    async def _add(self, message: dict[str, Any], session: Session) -> dict[str, Any]:
        room = self.config.max_options - len(session.options)
        if room < 1:
            limit = self.config.max_options
            raise rq.RequestError(f"options.add: the session holds the server's --max-options {limit}")
        new = await self._options(message, "options.add", room)
        return await self._set_options(session, session.with_added(new))

    async def _remove(self, message: dict[str, Any], session: Session) -> dict[str, Any]:
        names = message.get("names")
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            raise rq.RequestError("options.remove: names must be a non-empty list of option names")
        return await self._set_options(session, session.without(names))

    async def _rename(self, message: dict[str, Any], session: Session) -> dict[str, Any]:
        old = rq.option_name(message.get("from"), "options.rename", "from")
        new = rq.option_name(message.get("to"), "options.rename", "to")
        session.options = session.renamed(old, new)  # the tokens do not change: the Decoder's keys stand
        return {"type": "options", "options": session.names, "step": session.decoder.step}

    async def _end(self, message: dict[str, Any], session: Session) -> dict[str, Any]:
        del self.sessions[session.id]
        return {"type": "ended", "session": session.id, "steps": session.decoder.step}
