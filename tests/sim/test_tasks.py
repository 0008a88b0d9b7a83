import numpy as np
import pytest

from jaxnav.sim import load_scene, scene_tasks
from jaxnav.sim.tasks import check_tasks, expand_templates
from jaxnav.sim.world import sample_hidden


def test_builtin_tasks_come_from_the_scene_files():
    real = load_scene("office-real")
    assert [t["template"] for t in real.tasks] == ["goto", "sequence", "cone", "door"]
    tasks = scene_tasks(real)
    goto = [t for t in tasks if t.template == "goto"]
    assert [t.targets for t in goto] == [("fridge",), ("outside",), ("hall_left",), ("hall_right",)]  # start excluded
    assert len([t for t in tasks if t.template == "sequence"]) == 4 * 3
    assert goto[0].prompt == "Go to the fridge."
    cone = next(t for t in tasks if t.template == "cone")
    rng = np.random.default_rng(0)
    for present in (True, False):
        hidden = sample_hidden(real, rng, {"pink_cone": present})
        assert cone.plan(hidden) == ["fridge", "outside", "hall_left" if present else "hall_right"]
    door = next(t for t in tasks if t.template == "door")
    assert door.plan(sample_hidden(real, rng, {"door": True})) == ["start"]
    assert door.plan(sample_hidden(real, rng, {"door": False})) == ["outside"]
    assert not check_tasks(real, tasks)


def test_a_scene_of_its_own_declares_its_conditional_tasks(tmp_path):
    scene = load_scene("office-real")
    scene.tasks = [
        {"template": "tour", "prompt": "Visit {0}.", "exclude": ["start", "hall_left", "hall_right"]},
        {
            "template": "cone-first",
            "prompt": "If the pink cone is there, go to the left hall first; then go to the fridge.",
            "targets": [],
            "condition": {"object": "pink_cone", "present": ["hall_left", "fridge"], "absent": ["fridge"]},
        },
    ]
    scene.to_yaml(str(tmp_path / "scene.yaml"))
    again = load_scene(str(tmp_path))
    tasks = scene_tasks(again)
    assert [t.prompt for t in tasks[:2]] == ["Visit the fridge.", "Visit the hall outside the lab."]
    rng = np.random.default_rng(1)
    assert tasks[2].plan(sample_hidden(again, rng, {"pink_cone": True})) == ["hall_left", "fridge"]
    assert tasks[2].plan(sample_hidden(again, rng, {"pink_cone": False})) == ["fridge"]


def test_default_templates_and_what_check_tasks_finds():
    scene = load_scene("office-virtual")
    scene.tasks = []
    tasks = scene_tasks(scene)  # every waypoint and every ordered pair
    assert len(tasks) == 2 + 2
    bad = expand_templates(
        scene,
        [
            {"template": "x", "prompt": "Go to the moon.", "targets": ["moon"]},
            {
                "template": "y",
                "prompt": "?",
                "targets": [],
                "condition": {"object": "dog", "present": [], "absent": []},
            },
        ],
    )
    problems = check_tasks(scene, bad)
    assert any("no waypoint 'moon'" in p for p in problems) and any("no object with role 'dog'" in p for p in problems)


def test_malformed_task_blocks_are_scene_errors(tmp_path):
    scene = load_scene("office-virtual")
    scene.tasks = [{"template": "x"}]
    scene.to_yaml(str(tmp_path / "scene.yaml"))
    with pytest.raises(Exception, match=r"tasks\[0\] needs a 'template' name and a 'prompt'"):
        load_scene(str(tmp_path))
