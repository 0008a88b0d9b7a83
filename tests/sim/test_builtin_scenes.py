"""The built-in scenes are their files (jaxnav/sim/scenes/); the generator that wrote them must agree,
and every per-episode change is the files' data: roles drawn, blockers only in the tasks that ask."""

from __future__ import annotations

import filecmp
import os

import numpy as np
import pytest

from jaxnav.sim import load_scene, make_env, scene_tasks
from jaxnav.sim.office import build_office
from jaxnav.sim.scene import BUILTIN, Scene, SceneObject
from jaxnav.sim.world import drawn_roles, forced_roles, sample_hidden


@pytest.mark.parametrize("kind", ["virtual", "real"])
def test_the_generator_writes_exactly_the_committed_files(tmp_path, kind):
    build_office(kind).to_yaml(str(tmp_path / "scene.yaml"))
    for name in ("scene.yaml", "map.yaml", "map.pgm"):
        assert filecmp.cmp(tmp_path / name, os.path.join(BUILTIN, f"office-{kind}", name), shallow=False), name


def test_roles_are_drawn_from_the_files_presence():
    scene = load_scene("office-real")
    assert drawn_roles(scene) == ["door", "pink_cone"]
    rng = np.random.default_rng(0)
    draws = [sample_hidden(scene, rng).present for _ in range(2000)]
    for role in drawn_roles(scene):
        rate = np.mean([role in p for p in draws])
        assert abs(rate - scene.object(role).presence) < 0.04, (role, rate)
    # a task that does not ask about the door never closes it; one that asks draws it
    tasks = {t.template: t for t in scene_tasks(scene)}
    assert forced_roles(scene, tasks["goto"].asks()) == {"door": False}
    assert forced_roles(scene, tasks["door"].asks()) == {}
    env = make_env("office-real")
    for seed in range(40):
        env.reset(seed=seed, options={"task": tasks["goto"]})
        assert "door" not in env.hidden.present


def test_a_new_role_needs_no_code(tmp_path):
    """A person who is there half the time, and a task about them: nothing but the scene file."""
    scene = load_scene("office-real")
    person = SceneObject("person", "cylinder", (2.0, 4.5), 1.7, (200, 120, 90), radius=0.2, static=False,
                         presence=0.5, role="person")  # fmt: skip
    scene.objects = [*scene.objects, person]
    scene.tasks = [
        {"template": "greet", "prompt": "If someone is in the lab, go to the fridge; otherwise go outside.",
         "targets": [], "condition": {"object": "person", "present": ["fridge"], "absent": ["outside"]}},
    ]  # fmt: skip
    scene.to_yaml(str(tmp_path / "scene.yaml"))
    again = Scene.from_yaml(str(tmp_path / "scene.yaml"))
    assert drawn_roles(again) == ["door", "pink_cone", "person"]
    env = make_env(str(tmp_path))
    plans = set()
    for seed in range(12):
        _, info = env.reset(seed=seed)
        plans.add((("person" in env.hidden.present), tuple(info["plan"])))
    assert plans == {(True, ("fridge",)), (False, ("outside",))}
