"""The scene variants of experiments/dynamic_vocabulary.py: each shift is what it says, and drivable."""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "experiments"))

from dynamic_vocabulary import renamed_copies, reworded_copies, variants, write_variant  # noqa: E402

from jaxnav.sim.authoring import check_scene  # noqa: E402
from jaxnav.sim.scene import load_scene  # noqa: E402
from jaxnav.sim.tasks import scene_tasks  # noqa: E402


def _named(task) -> set[str]:
    names = set(task.targets)
    if task.condition:
        names |= set(task.condition.present + task.condition.absent)
    return names


def test_each_variant_changes_only_the_vocabulary_it_names(tmp_path):
    scene = load_scene("office-real")
    base = [w.name for w in scene.waypoints]
    out = {}
    for name, (waypoints, tasks) in variants(scene).items():
        out[name] = load_scene(write_variant(scene, name, waypoints, tasks, str(tmp_path / name.replace(" ", "_"))))
    names = {k: [w.name for w in v.waypoints] for k, v in out.items()}
    assert names["new waypoint"] == [*base, "desk"]
    assert all("desk" in _named(t) for t in scene_tasks(out["new waypoint"]))  # every task names the new place
    assert "hall_left" not in names["removed waypoint"]
    assert all("hall_left" not in _named(t) for t in scene_tasks(out["removed waypoint"]))
    assert sorted(names["shuffled"]) == sorted(base) and names["shuffled"] != base
    paraphrased = {w.name: w.description for w in out["paraphrased"].waypoints}
    assert all(paraphrased[w.name] != w.description for w in scene.waypoints)
    for k, extra in (("distractors +1", 1), ("distractors +2", 2), ("distractors +3", 3)):
        assert len(names[k]) == len(base) + extra
        distractors = set(names[k]) - set(base)
        assert not any(distractors & _named(t) for t in scene_tasks(out[k]))  # no task names a distractor
        assert {t.prompt for t in scene_tasks(out[k])} == {t.prompt for t in scene_tasks(scene)}


def test_the_new_places_are_free_and_reachable(tmp_path):
    """scene check plans to every goal in every branch a task drives to it (tests/sim/test_authoring.py
    shows it finds one the door blocks): nothing may be wrong with the twin, the desk or the shelf."""
    scene = load_scene("office-real")
    waypoints, tasks = variants(scene)["distractors +3"]  # the twin, the desk and the shelf
    folder = write_variant(scene, "all", waypoints, tasks, str(tmp_path / "all"))
    assert check_scene(folder).problems == []


def test_renamed_copies_rename_every_place_but_the_start_and_never_to_a_held_out_one(tmp_path):
    scene = load_scene("office-real")
    copies = renamed_copies(scene, 6, seed=0)
    # Every word of the places a copy must not teach: the held-out desk and shelf, and the scene's own.
    held_out = {word for wp in [*variants(scene)["distractors +3"][0], *scene.waypoints]
                for word in (wp.label + " " + wp.description).split()}  # fmt: skip
    labels = []
    for i, (waypoints, tasks) in enumerate(copies):
        renamed = load_scene(write_variant(scene, f"renamed {i}", waypoints, tasks, str(tmp_path / str(i))))
        assert [w.name for w in renamed.waypoints] == [w.name for w in scene.waypoints]  # same places, same poses
        assert [w.pose for w in renamed.waypoints] == [w.pose for w in scene.waypoints]
        by_name = {w.name: w for w in renamed.waypoints}
        assert by_name["start"] == next(w for w in scene.waypoints if w.name == "start")
        others = [w for w in renamed.waypoints if w.name != "start"]
        assert len({w.label for w in others}) == len(others)  # distinct within a copy
        for w in others:
            assert w.label.removeprefix("the ") in w.description  # the sentence names the place the prompt names
            assert not held_out & set(w.label.removeprefix("the ").split()), w
        prompts = {t.prompt for t in scene_tasks(renamed)}
        assert all(any(w.label in p for w in others) for p in prompts)  # only tasks that name renamed places
        assert {t.template for t in scene_tasks(renamed)} == {"goto", "sequence"}
        labels.append(tuple(w.label for w in others))
    assert len(set(labels)) == len(labels)  # a new set of names per copy
    assert renamed_copies(scene, 6, seed=0) == copies  # seeded


def test_reworded_copies_keep_every_name_and_task_under_new_sentences(tmp_path):
    scene = load_scene("office-real")
    copies = reworded_copies(scene, 4, seed=0)
    sentences = []
    for i, (waypoints, tasks) in enumerate(copies):
        reworded = load_scene(write_variant(scene, f"reworded {i}", waypoints, tasks, str(tmp_path / str(i))))
        assert [(w.name, w.label, w.pose) for w in reworded.waypoints] == [
            (w.name, w.label, w.pose) for w in scene.waypoints
        ]
        assert {t.prompt for t in scene_tasks(reworded)} == {t.prompt for t in scene_tasks(scene)}
        for w, base in zip(reworded.waypoints, scene.waypoints, strict=True):
            assert w.description != base.description and w.label.removeprefix("the ") in w.description
        sentences.append(tuple(w.description for w in reworded.waypoints))
    assert len(set(sentences)) > 1 and reworded_copies(scene, 4, seed=0) == copies
