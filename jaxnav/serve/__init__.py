"""The policy server (`jaxnav serve`) and the robot's ROS bridge (`jaxnav ros-bridge`).

    from jaxnav.serve import PolicyServer, ServeConfig
    asyncio.run(PolicyServer(ServeConfig(run="checkpoints/real")).serve())

Sessions each keep their own Decoder cache, their vocabulary can change between decisions, and the
decisions of sessions waiting together are encoded in one batch. Importing this package pulls in
neither JAX nor the wire format's libraries: the ROS bridge runs under the robot's Python with the
client's dependencies only, and `jaxnav --help` needs no extra.
"""

from jaxnav.serve.config import ServeConfig

__all__ = ["PolicyServer", "ServeConfig"]


def __getattr__(name: str):
    if name == "PolicyServer":
        from jaxnav.serve.server import PolicyServer

        return PolicyServer
    raise AttributeError(name)
