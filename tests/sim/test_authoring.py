import os

import numpy as np
import pytest
import yaml

from jaxnav.cli import main
from jaxnav.data.episodes import collect
from jaxnav.nav import OccupancyGrid, inflate
from jaxnav.nav.costmap import INSCRIBED
from jaxnav.sim.authoring import check_scene, init_scene
from jaxnav.viz.pictures import plot_scene_check


@pytest.fixture
def house_map(shared_map):
    return shared_map("aws_small_house")


@pytest.fixture
def house(tmp_path, house_map):
    folder = str(tmp_path / "house")
    init_scene(house_map, folder)
    return folder


def free_points(folder, n, seed=0):
    """n cells a robot centre may occupy, in the map's largest free area (by brute force over the costmap)."""
    grid = OccupancyGrid.from_yaml(os.path.join(folder, "map.yaml"))
    costs = inflate(grid).costs
    from scipy import ndimage

    labels, _ = ndimage.label(costs < INSCRIBED)
    largest = np.argwhere(labels == 1 + int(np.argmax(np.bincount(labels.ravel())[1:])))
    picks = largest[np.random.default_rng(seed).choice(len(largest), n, replace=False)]
    return [grid.cell_to_world(p).tolist() for p in picks], grid


def edit(folder, **fields):
    path = os.path.join(folder, "scene.yaml")
    doc = yaml.safe_load(open(path))
    doc.update(fields)
    yaml.safe_dump(doc, open(path, "w"), sort_keys=False)


def test_init_writes_a_scene_that_check_asks_to_fill(house, house_map):
    assert sorted(os.listdir(house)) == ["map.pgm", "map.yaml", "scene.yaml"]
    assert open(os.path.join(house, "map.pgm"), "rb").read() == open(house_map[:-4] + "pgm", "rb").read()
    report = check_scene(house)
    assert not report.ok and "no waypoints yet" in report.problems[0]
    with pytest.raises(FileExistsError):
        init_scene(house_map, house)


def test_check_names_every_bad_waypoint_and_task(house):
    (a, b), grid = free_points(house, 2)
    wall = grid.cell_to_world(np.argwhere(grid.data == 100)[0]).tolist()
    waypoints = [
        {"name": "a", "description": "place a", "pose": [*a, 0.0]},
        {"name": "b", "description": "place b", "pose": [*b, 1.0]},
        {"name": "wall", "description": "inside a wall", "pose": [*wall, 0.0]},
        {"name": "far", "description": "off the map", "pose": [500.0, 500.0, 0.0]},
        {"name": "a", "description": "again", "pose": [*b, 0.0]},
    ]
    edit(house, waypoints=waypoints, tasks=[{"template": "x", "prompt": "Go to the moon.", "targets": ["moon"]}])
    report = check_scene(house)
    text = "\n".join(report.problems)
    assert "waypoint name 'a' is used 2 times" in text
    assert "waypoint 'wall'" in text and "inside an obstacle" in text
    assert "waypoint 'far' at [500.0, 500.0] is outside the map" in text
    assert "no waypoint 'moon'" in text
    assert "waypoint 'b'" not in text  # reachable and free
    picture = plot_scene_check(report)
    assert picture == os.path.join(house, "check.png") and os.path.getsize(picture) > 0
    assert main(["scene", "check", house]) == 1


@pytest.mark.slow
def test_a_checked_scene_collects_a_dataset(house, tmp_path):
    points, _ = free_points(house, 3, seed=1)
    waypoints = [
        {"name": f"p{i}", "description": f"position {i}", "pose": [*p, 0.0], "label": f"point {i}"}
        for i, p in enumerate(points)
    ]
    edit(house, waypoints=waypoints)
    assert check_scene(house).ok
    assert main(["scene", "check", house]) == 0
    dataset = collect(house, 2, str(tmp_path / "data"), progress=False)
    assert len(dataset.options) == 3 and all(e.success for e in dataset.episodes)
    assert dataset.episodes[0].prompt.startswith("Go to point")


def test_collect_refuses_a_scene_its_check_refuses_before_making_the_folder(house, tmp_path):
    from jaxnav.data.episodes import DatasetError

    (a,), grid = free_points(house, 1)
    wall = grid.cell_to_world(np.argwhere(grid.data == 100)[0]).tolist()
    waypoints = [
        {"name": "a", "description": "place a", "pose": [*a, 0.0]},
        {"name": "wall", "description": "inside a wall", "pose": [*wall, 0.0]},
    ]
    edit(house, waypoints=waypoints)
    refused = r"not ready to collect in \(1 problems.*waypoint 'wall' .* inside an obstacle"
    with pytest.raises(DatasetError, match=refused):
        collect(house, 2, str(tmp_path / "data"), progress=False)
    assert not os.path.exists(tmp_path / "data")


@pytest.mark.parametrize("name", ["office-real", "office-virtual"])
def test_every_built_in_scene_passes_its_own_check(name):
    from jaxnav.sim.authoring import scene_problems
    from jaxnav.sim.scene import load_scene

    assert scene_problems(load_scene(name)) == []


def test_a_goal_is_checked_in_every_branch_a_task_drives_to_it(tmp_path):
    """office-virtual's "outside" lies beyond its door: reachable in every episode that goes there,
    unless a task sends the robot there when the door is closed."""
    import shutil

    from jaxnav.sim.authoring import scene_problems
    from jaxnav.sim.scene import BUILTIN, Scene

    folder = tmp_path / "closed"
    shutil.copytree(os.path.join(BUILTIN, "office-virtual"), folder)
    door_task = {
        "template": "door",
        "prompt": "Go to the fridge; if the door is closed, go outside.",
        "targets": ["fridge"],
        "condition": {"object": "door", "present": ["outside"], "absent": []},
    }
    edit(str(folder), tasks=[door_task])
    problems = scene_problems(Scene.from_yaml(str(folder / "scene.yaml")))
    assert len(problems) == 1 and "waypoint 'outside' cannot be reached" in problems[0]
    assert "with the door closed" in problems[0] and "Go to the fridge; if the door is closed" in problems[0]
    door_task["condition"] = {"object": "door", "present": [], "absent": ["outside"]}  # goes out when open
    edit(str(folder), tasks=[door_task])
    assert scene_problems(Scene.from_yaml(str(folder / "scene.yaml"))) == []
