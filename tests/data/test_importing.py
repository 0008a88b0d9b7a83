import math

import pytest

from jaxnav.data.episodes import DatasetError
from jaxnav.data.importing import MatchConfig, VocabularyEntry, match_waypoint, read_vocabulary


def entry(name, x, y, yaw):
    return VocabularyEntry(name, f"the {name}", (x, y, yaw), "", "")


def test_a_goal_matches_the_nearest_waypoint_within_both_tolerances():
    """Distances in x and y both count; both tolerances include their bound; the nearest wins."""
    entries = [entry("a", 0.0, 0.0, 0.0), entry("b", 1.0, 0.0, 0.0), entry("c", 0.0, 1.0, math.pi)]
    config = MatchConfig(position_tolerance=0.3, yaw_tolerance=0.5)
    assert match_waypoint((0.9, 0.0, 0.0), entries, config) == 1  # x alone separates a and b
    assert match_waypoint((0.0, 0.9, -math.pi + 0.1), entries, config) == 2  # yaw across +-pi
    assert match_waypoint((0.55, 0.0, 0.0), entries, config) is None  # 0.55 from a, 0.45 from b
    assert match_waypoint((0.25, 0.0, 0.0), entries, MatchConfig(0.25, 0.5)) == 0  # exactly at the bound
    assert match_waypoint((0.0, 0.0, 0.5), entries, MatchConfig(0.3, 0.5)) == 0
    assert match_waypoint((0.0, 0.0, 0.51), entries, config) is None
    near = [entry("far", 0.2, 0.0, 0.0), entry("near", -0.1, 0.0, 0.0)]
    assert match_waypoint((0.0, 0.0, 0.0), near, config) == 1


def write(tmp_path, text):
    path = tmp_path / "waypoints.yaml"
    path.write_text(text)
    return str(path)


def test_a_waypoints_file_reads_its_entries_and_names_each_bad_field(tmp_path):
    good = "name: lab\nwaypoints:\n- {name: door, description: the door, pose: [1, 2.5, 0.1]}\n"
    scene, entries = read_vocabulary(write(tmp_path, good))
    assert scene == "lab" and entries == [VocabularyEntry("door", "the door", (1.0, 2.5, 0.1), "", "")]
    bad = {
        "{name: '', description: d, pose: [0, 0, 0]}": "field 'name' must be a non-empty string, got ''",
        "{name: a, description: 3, pose: [0, 0, 0]}": "field 'description' must be a non-empty string, got 3",
        "{description: d, pose: [0, 0, 0]}": "field 'name' must be a non-empty string, got None",
        "{name: a, description: d, pose: [0, .nan, 0]}": "field 'pose' must be finite",
        "{name: a, description: d, pose: [0, 0]}": "field 'pose' must be finite",
        "{name: a, description: d, pose: [0, 0, 0], image: gone.png}": "field 'image' names a missing file",
    }
    for waypoint, message in bad.items():
        with pytest.raises(DatasetError, match=r"waypoints\[0\]: " + message.replace("[", r"\[")):
            read_vocabulary(write(tmp_path, f"waypoints:\n- {waypoint}\n"))
    twice = "waypoints:\n- {name: a, description: d, pose: [0, 0, 0]}\n- {name: a, description: e, pose: [1, 0, 0]}\n"
    with pytest.raises(DatasetError, match=r"unique, repeated: \['a'\]"):
        read_vocabulary(write(tmp_path, twice))
