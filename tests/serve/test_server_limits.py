"""The server's refusals: the token, idle and dropped sessions, message size, session and option limits."""

import subprocess
import sys
import time

import numpy as np
import pytest
from websockets.exceptions import InvalidStatus

from jaxnav.client import PolicyClient, ServerError, option, pack, unpack
from jaxnav.client.client import open_connection

# Every test here talks to the session's server, whose run and start take about a minute: the slow lane.
pytestmark = pytest.mark.slow

STATE = np.zeros((224, 224, 3), np.uint8)


def waypoints(client):
    return list(client.metadata["waypoints"])


def test_a_connection_without_the_right_token_is_refused(strict_server):
    for token in (None, "wrong-token-of-the-same-size", "s3cret", strict_server.token + "x"):
        with pytest.raises(InvalidStatus, match="401"):
            open_connection(strict_server.url, token)
    with PolicyClient(strict_server.url, token=strict_server.token) as client:
        assert client.metadata["type"] == "hello"


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.7", "robot-server.local"])
def test_a_bind_other_machines_can_reach_needs_a_token(served_run, host):
    out = subprocess.run(
        [sys.executable, "-m", "jaxnav.cli", "serve", "--run", served_run, "--host", host],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        f"jaxnav serve: error: --host {host} is reachable from other machines: give --token-file (a shared secret) "
        "or bind to 127.0.0.1"
    ]


GRACE_S = 1.5  # the strict server's --reconnect-grace-s


def test_a_dropped_client_resumes_its_session_within_the_grace_period_and_not_after(strict_server):
    with PolicyClient(strict_server.url, token=strict_server.token) as client:
        client.start("Go to the fridge.", waypoints(client))
        first = client.decide(state_image=STATE)
        if first.done:
            pytest.fail("the run ended its episode at once; the test needs a second decision")
        client._ws.close()  # the Wi-Fi drops
        second = client.decide(state_image=STATE)  # redials, resumes, asks again
        assert second.step == first.step + 1  # the same history
        sid = client.session
        client._ws.close()
        time.sleep(GRACE_S + 1.5)  # the grace period passes (sessions are swept about every second)
        with pytest.raises(ServerError, match="no session"):
            client.decide(state_image=STATE)
        assert sid == client.session


def test_an_idle_session_expires(strict_server):
    with PolicyClient(strict_server.url, token=strict_server.token) as client:
        client.start("Go to the fridge.", waypoints(client))
        sid = client.session
        time.sleep(3 + 1.5)  # --session-timeout-s 3, checked every second or so
        with pytest.raises(ServerError, match=f"no session '{sid}'"):
            client.decide(state_image=STATE)


def test_a_message_over_the_size_limit_gets_an_error_reply_and_the_connection_goes_on(strict_server):
    ws = open_connection(strict_server.url, strict_server.token)
    hello = unpack(ws.recv(timeout=60))
    assert hello["max_message_bytes"] == 2 * 2**20
    big = np.zeros((1000, 1000, 3), np.uint8)  # 3 MB
    ws.send(pack({"type": "start", "prompt": "Go.", "options": [option("a", "s", big)], "id": 5}))
    reply = unpack(ws.recv(timeout=60))
    assert reply["type"] == "error" and "id" not in reply  # never unpacked, so its id is unknown
    assert "over the server's limit of 2097152" in reply["error"]
    ws.send(pack({"type": "stats", "id": 6}))
    assert unpack(ws.recv(timeout=60))["type"] == "stats"
    ws.close()


def test_sessions_and_options_beyond_the_limits_are_refused(strict_server):
    clients = [PolicyClient(strict_server.url, token=strict_server.token) for _ in range(4)]
    try:
        names = waypoints(clients[0])
        for c in clients[:3]:
            c.start("Go to the fridge.", names[:1])
        with pytest.raises(ServerError, match="--max-sessions 3"):
            clients[3].start("Go to the fridge.", names[:1])
        clients[0].end()
        clients[3].start("Go to the fridge.", names[:1])  # room again
        extra = [option(f"place {i}", f"Place number {i}.", STATE) for i in range(9)]
        with pytest.raises(ServerError, match="9 options, more than the server's --max-options 8"):
            clients[1].session_request({"type": "options.add", "options": extra})
        assert clients[1].add_option("place", "A place.", STATE) == [names[0], "place"]
    finally:
        for c in clients:
            if c.session:
                c.end()
            c.close()
