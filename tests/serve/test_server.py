"""`jaxnav serve` in a subprocess on localhost, against the same run decided in this process."""

import threading

import numpy as np
import pytest

from jaxnav.client import EOS, PROTOCOL_VERSION, PolicyClient, option, pack, unpack
from jaxnav.client.client import open_connection
from jaxnav.data.episodes import read_dataset

# Every test here talks to the session's server, whose run and start take about a minute: the slow lane.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def policy(served_run):
    from jaxnav.train.trained import TrainedPolicy

    return TrainedPolicy(served_run, "last")


@pytest.fixture(scope="module")
def episodes(virtual_dataset_folder):
    """(prompt, state images [T] uint8 [224, 224, 3]) of the six recorded episodes, and the options."""
    data = read_dataset(virtual_dataset_folder)
    scripts = [(e.prompt, [np.asarray(e.image(t)) for t in range(len(e.actions))]) for e in data.episodes]
    options = [(o.name, o.description, np.asarray(o.image())) for o in data.options]
    return scripts, options


def reference(policy, prompt, states, options, edits=None):
    """The in-process decisions on a state sequence: [(choice, {name: p})], until EOS or the states end.
    options: [(name, sentence, image)]; edits: {t: options} to take before decision t."""
    names = [o[0] for o in options]
    decoder = policy.decoder(policy.embed([o[2] for o in options], [o[1] for o in options]))
    out = []
    for t, state in enumerate(states):
        if edits and t in edits:
            options = edits[t]
            names = [o[0] for o in options]
            decoder.set_options(policy.embed([o[2] for o in options], [o[1] for o in options]))
        logits = np.asarray(decoder.observe(policy.embed([state], [prompt])[0]), np.float64)
        k = int(np.argmax(logits))
        decoder.act(k)
        p = np.exp(logits - logits.max())
        out.append(([*names, EOS][k], dict(zip([*names, EOS], p / p.sum(), strict=True))))
        if k == len(names):
            break
    return out


def drive(client, states, edits=None):
    out = []
    for t, state in enumerate(states):
        for edit in (edits or {}).get(t, []):
            edit(client)
        d = client.decide(state_image=state)
        assert d.step == t
        out.append((d.choice, d.probabilities))
        if d.done:
            break
    return out


def assert_same(got, want):
    assert [c for c, _ in got] == [c for c, _ in want]
    for (_, p), (_, q) in zip(got, want, strict=True):
        assert p.keys() == q.keys()
        np.testing.assert_allclose([p[k] for k in q], [q[k] for k in q], atol=1e-5)


def test_hello_states_the_protocol_the_run_and_the_shapes(server, served_run):
    with PolicyClient(server.url) as client:
        hello = client.metadata
    assert hello["protocol"] == PROTOCOL_VERSION and hello["run"] == served_run and hello["scene"] == "office-virtual"
    assert hello["state_image"] == [224, 224, 3] and hello["batching"] is True
    assert set(hello["waypoints"]) >= {"fridge"} and hello["max_steps"] > 0


def test_decisions_by_waypoint_name_or_sent_whole_equal_the_in_process_decoder(server, policy, episodes):
    scripts, options = episodes
    with PolicyClient(server.url) as client:
        for prompt, states in scripts[:3]:
            want = reference(policy, prompt, states, options)
            assert len(want) > 1 or want[0][0] != EOS  # the run takes waypoints, not only EOS
            client.start(prompt, [o[0] for o in options])  # the scene's waypoints, by name
            assert_same(drive(client, states), want)
            client.start(prompt, [option(*o) for o in options])  # the same places sent whole
            assert_same(drive(client, states), want)


def test_camera_scan_and_pose_compose_the_state_image_the_simulator_draws(server):
    from jaxnav.sim import make_env

    env = make_env("office-virtual")
    obs, info = env.reset(seed=3)
    world, pose = env.world, info["pose"]
    camera = world.camera_image(pose, np.random.default_rng(0))
    scan = world.scan(pose)
    from jaxnav.sim.world import stack_state_image

    state = stack_state_image(camera, world.lidar_panel(pose, scan))
    with PolicyClient(server.url) as a, PolicyClient(server.url) as b:
        names = list(a.metadata["waypoints"])
        a.start(env.task.prompt, names)
        b.start(env.task.prompt, names)
        whole = a.decide(state_image=state)
        parts = b.decide(image=camera, scan=scan, pose=pose)
    assert whole.choice == parts.choice
    np.testing.assert_allclose(list(whole.probabilities.values()), list(parts.probabilities.values()), atol=1e-5)


def test_options_added_removed_and_renamed_between_decisions_match_the_in_process_decoder(server, policy, episodes):
    """A place the run never saw (a new name and sentence on a photographed state), added mid-episode;
    then one removed and one renamed: each decision is the in-process Decoder's over that moment's set."""
    scripts, options = episodes
    prompt, states = max(scripts, key=lambda s: len(s[1]))
    states = (states * 3)[:6]  # the history grows however the policy ends
    pantry = ("pantry", "The pantry beside the kitchen, shelves of tins.", states[-1])
    first = options[0][0]
    added = [*options, pantry]
    removed = [o for o in added if o[0] != first]
    renamed = [(("store" if o[0] == "pantry" else o[0]), *o[1:]) for o in removed]
    want = reference(policy, prompt, states, options, {1: added, 2: removed, 3: renamed})
    with PolicyClient(server.url) as client:
        client.start(prompt, [o[0] for o in options])
        edits = {
            1: [lambda c: c.add_option(*pantry)],
            2: [lambda c: c.remove_option(first)],
            3: [lambda c: c.rename_option("pantry", "store")],
        }
        got = drive(client, states, edits)
    assert_same(got, want[: len(got)])
    assert len(got) == len(want)


def test_sixteen_concurrent_sessions_each_equal_their_own_in_process_run(server, policy, episodes):
    scripts, options = episodes
    jobs = [scripts[i % len(scripts)] for i in range(16)]
    wants = [reference(policy, p, s, options) for p, s in jobs]
    results: dict[int, object] = {}
    barrier = threading.Barrier(16)

    def robot(i):
        try:
            with PolicyClient(server.url) as client:
                client.start(jobs[i][0], [o[0] for o in options])
                barrier.wait()  # all sixteen decide at once
                results[i] = drive(client, jobs[i][1])
        except Exception as e:  # reported below, in the test's thread
            results[i] = e

    threads = [threading.Thread(target=robot, args=(i,)) for i in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(16):
        assert not isinstance(results[i], Exception), results[i]
        assert_same(results[i], wants[i])
    with PolicyClient(server.url) as client:
        stats = client.request({"type": "stats"})
    assert stats["largest_batch"] > 1  # sessions waiting together were encoded together


def raw(url):
    ws = open_connection(url)
    assert unpack(ws.recv(timeout=60))["type"] == "hello"
    return ws


def ask(ws, message):
    ws.send(message if isinstance(message, bytes | str) else pack(message))
    return unpack(ws.recv(timeout=120))


BLANK = np.zeros((224, 224, 3), np.uint8)
ARRAY = {"__ndarray__": True, "dtype": "|u1", "shape": [224, 224, 3], "data": BLANK.tobytes()}


def hostile(session):
    """(message, words the error reply must contain): at least twenty kinds."""
    s = {"session": session, "seq": 99}  # a session request past the checks of its own fields
    return [
        (b"\xc1\xff not msgpack", "not a msgpack message"),
        ("a text frame", "binary msgpack"),
        (pack([1, 2, 3]), "must be a map"),
        (pack({"prompt": "x"}), "needs a 'type'"),
        (pack({"type": "launch"}), "unknown message type 'launch'"),
        (pack({"type": "start", "options": ["fridge"]}), "prompt must be a string"),
        (pack({"type": "start", "prompt": "  ", "options": [{"waypoint": "fridge"}]}), "prompt is empty"),
        (pack({"type": "start", "prompt": "x" * 3000, "options": [{"waypoint": "fridge"}]}), "more than 2000"),
        (pack({"type": "start", "prompt": "Go.", "options": []}), "options must be a non-empty list"),
        (pack({"type": "start", "prompt": "Go.", "options": [{"waypoint": "moon"}]}), "no waypoint 'moon'"),
        (pack({"type": "start", "prompt": "Go.", "options": [{"waypoint": "fridge"}] * 2}), "must be unique"),
        (
            pack({"type": "start", "prompt": "Go.", "options": [{"name": "EOS", "sentence": "s", "image": BLANK}]}),
            "end of the episode",
        ),
        (
            pack({"type": "start", "prompt": "Go.", "options": [{"name": "a", "sentence": "s", "image": BLANK[:100]}]}),
            "must have shape [224, 224, 3]",
        ),
        (
            pack(
                {
                    "type": "start",
                    "prompt": "Go.",
                    "options": [{"name": "a", "sentence": "s", "image": BLANK.astype(np.float32)}],
                }
            ),
            "must be uint8",
        ),
        (pack({"type": "start", "prompt": "Go.", "options": [{"name": "a", "image": BLANK}]}), "sentence must be"),
        (
            pack(
                {
                    "type": "start",
                    "prompt": "Go.",
                    "options": [{"name": "a", "sentence": "s", "image": BLANK, "colour": 1}],
                }
            ),
            "unknown fields ['colour']",
        ),
        (pack({"type": "decide", "session": "nobody", "seq": 1, "state_image": BLANK}), "no session 'nobody'"),
        (pack({"type": "decide", "seq": 1, "state_image": BLANK}), "session must be the id"),
        (pack({"type": "decide", "session": session, "seq": "one", "state_image": BLANK}), "seq must be"),
        (pack({"type": "decide", **s}), "seq 99 is out of order"),
        (
            pack(
                {
                    "type": "start",
                    "prompt": "Go.",
                    "options": [{"name": "a", "sentence": "s", "image": {**ARRAY, "dtype": "|O"}}],
                }
            ),
            "array dtype",
        ),
        (
            pack(
                {
                    "type": "start",
                    "prompt": "Go.",
                    "options": [{"name": "a", "sentence": "s", "image": {**ARRAY, "data": b"123"}}],
                }
            ),
            "needs 150528",
        ),
        (
            pack(
                {
                    "type": "start",
                    "prompt": "Go.",
                    "options": [{"name": "a", "sentence": "s", "image": {**ARRAY, "shape": [-1, 3]}}],
                }
            ),
            "array shape",
        ),
        (pack({"type": "resume", "session": 7}), "no session"),
    ]


def test_hostile_messages_get_an_error_reply_and_change_no_other_session(server, policy, episodes):
    scripts, options = episodes
    prompt, states = max(scripts, key=lambda s: len(s[1]))
    want = reference(policy, prompt, states, options)
    with PolicyClient(server.url) as bystander:
        bystander.start(prompt, [o[0] for o in options])
        got = [(lambda d: (d.choice, d.probabilities))(bystander.decide(state_image=states[0]))]
        ws = raw(server.url)
        victim = ask(ws, {"type": "start", "prompt": prompt, "options": [{"waypoint": o[0]} for o in options], "id": 1})
        sid = victim["session"]
        cases = hostile(sid)
        assert len(cases) >= 20
        for message, words in cases:
            reply = ask(ws, message)
            assert reply["type"] == "error" and words in reply["error"], (words, reply)
        # The victim's own session, hit with bad decides, is unchanged: seq 1 is still its next request.
        bad_decides = [
            {"state_image": BLANK[:, :100]},
            {"state_image": BLANK.astype(np.float64)},
            {"state_image": BLANK, "pose": [0.0, float("nan"), 0.0]},
            {"state_image": BLANK, "pose": [0.0, 1.0]},
            {"camera": BLANK},
            {
                "camera": BLANK,
                "scan": np.ones(360, np.float32),
                "pose": [0.0, 0.0, 0.0],
                "angles": np.ones(3, np.float32),
            },
            {"camera": BLANK, "scan": -np.ones(360, np.float32), "pose": [0.0, 0.0, 0.0]},
            {"state_image": BLANK, "camera": BLANK},
        ]
        for seq, fields in enumerate(bad_decides, start=1):
            reply = ask(ws, {"type": "decide", "session": sid, "seq": seq, **fields})
            assert reply["type"] == "error", (fields.keys(), reply)
        reply = ask(ws, {"type": "decide", "session": sid, "seq": len(bad_decides) + 1, "state_image": states[0]})
        assert reply["type"] == "decision" and reply["step"] == 0 and reply["choice"] == want[0][0]
        ws.close()
        for state in states[1:]:
            if got[-1][0] == EOS:
                break
            d = bystander.decide(state_image=state)
            got.append((d.choice, d.probabilities))
    assert_same(got, want)


def test_a_retried_request_is_answered_again_not_taken_twice(server, episodes):
    scripts, options = episodes
    prompt, states = max(scripts, key=lambda s: len(s[1]))
    ws = raw(server.url)
    sid = ask(ws, {"type": "start", "prompt": prompt, "options": [{"waypoint": o[0]} for o in options]})["session"]
    first = ask(ws, {"type": "decide", "session": sid, "seq": 1, "state_image": states[0]})
    again = ask(ws, {"type": "decide", "session": sid, "seq": 1, "state_image": states[0]})
    assert first["step"] == again["step"] == 0 and first["probabilities"] == again["probabilities"]
    if first["choice"] != EOS:
        assert ask(ws, {"type": "decide", "session": sid, "seq": 2, "state_image": states[1]})["step"] == 1
    assert ask(ws, {"type": "end", "session": sid, "seq": 3})["type"] in ("ended", "error")
    ws.close()


def test_a_stalled_client_holds_up_no_other(server, episodes):
    """One client sends half a frame and stops; another opens a session and never reads its replies.
    A third decides as if they were not there."""
    import socket
    from urllib.parse import urlparse

    scripts, options = episodes
    prompt, states = scripts[0]
    host, port = urlparse(server.url).hostname, urlparse(server.url).port
    stalled = socket.create_connection((host, port))
    stalled.sendall(
        f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
    )
    stalled.sendall(b"\x82\xfe\xff\xff\x00\x00\x00\x00abc")  # a masked binary frame of 65535 bytes, 3 sent
    deaf = raw(server.url)
    sid = ask(deaf, {"type": "start", "prompt": prompt, "options": [{"waypoint": o[0]} for o in options]})["session"]
    for seq in range(1, 4):
        deaf.send(pack({"type": "decide", "session": sid, "seq": seq, "state_image": states[0]}))
    with PolicyClient(server.url, timeout_s=120) as client:
        client.start(prompt, [o[0] for o in options])
        assert client.decide(state_image=states[0]).step == 0
    stalled.close()
    deaf.close()
