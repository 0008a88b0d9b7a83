import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from jaxnav.nav import MapFileError, OccupancyGrid


def write_map(tmp_path, pixels, name="map.pgm", mode_pil=None, **meta):
    img = (
        Image.fromarray(np.asarray(pixels, np.uint8), mode=mode_pil)
        if mode_pil
        else Image.fromarray(np.asarray(pixels, np.uint8))
    )
    img.save(tmp_path / name)
    doc = {
        "image": name,
        "resolution": 0.05,
        "origin": [1.0, -2.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        **meta,
    }
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(doc))
    return str(tmp_path / "map.yaml")


def ros_value(avg, negate, occ_t, free_t, mode, alpha=255):
    """map_server's rule for one pixel, written out as in ROS 1's image_loader."""
    if negate:
        avg = 255 - avg
    if mode == "raw":
        v = round(avg)
        return v if v <= 100 else -1
    occ = (255 - avg) / 255.0
    if occ > occ_t:
        return 100
    if occ < free_t:
        return 0
    if mode == "trinary" or alpha < 1.0:
        return -1
    return int(1 + 98 * (occ - free_t) / (occ_t - free_t))


@pytest.mark.parametrize("mode", ["trinary", "scale", "raw"])
@pytest.mark.parametrize("negate", [0, 1])
def test_every_grey_level_follows_map_server(tmp_path, mode, negate):
    pixels = np.arange(256, dtype=np.uint8).reshape(16, 16)
    grid = OccupancyGrid.from_yaml(write_map(tmp_path, pixels, mode=mode, negate=negate))
    expected = np.array([[ros_value(float(p), negate, 0.65, 0.196, mode) for p in row] for row in pixels])
    np.testing.assert_array_equal(grid.data, np.flipud(expected))  # row 0 is the image's bottom row


def test_map_saver_unknown_values_204_and_205_and_free_254(tmp_path):
    grid = OccupancyGrid.from_yaml(write_map(tmp_path, [[204, 205, 206, 254, 0]]))
    assert grid.data.tolist() == [[-1, -1, 0, 0, 100]]


def test_rgb_png_averages_channels(tmp_path):
    rgb = np.zeros((2, 3, 3), np.uint8)
    rgb[0, 0] = [255, 255, 255]
    rgb[0, 1] = [255, 0, 0]  # average 85 -> occ 0.667 -> occupied
    rgb[0, 2] = [230, 230, 190]  # average 216.7 -> occ 0.150 -> free
    rgb[1, :] = [205, 205, 205]
    grid = OccupancyGrid.from_yaml(write_map(tmp_path, rgb, name="map.png"))
    assert grid.data.tolist() == [[-1, -1, -1], [0, 100, 0]]


def test_scale_mode_with_alpha_makes_transparent_pixels_unknown(tmp_path):
    la = np.zeros((1, 3, 2), np.uint8)
    la[0, :, 0] = [128, 128, 255]
    la[0, :, 1] = [255, 0, 0]
    grid = OccupancyGrid.from_yaml(write_map(tmp_path, la, name="map.png", mode_pil="LA", mode="scale"))
    assert grid.data.tolist() == [[ros_value(128.0, 0, 0.65, 0.196, "scale"), -1, 0]]


def test_yaw_transforms_and_rows(tmp_path):
    grid = OccupancyGrid(np.zeros((4, 6)), 0.5, (1.0, 2.0, math.pi / 2))
    # Cell (0, 0)'s centre: half a cell along the rotated x and y axes from the origin.
    np.testing.assert_allclose(grid.cell_to_world([0, 0]), [1.0 - 0.25, 2.0 + 0.25])
    cells = np.array([[r, c] for r in range(4) for c in range(6)])
    np.testing.assert_array_equal(grid.world_to_cell(grid.cell_to_world(cells)), cells)
    # One column to the right is +x in the grid frame, +y in the world for a yaw of 90 degrees.
    np.testing.assert_allclose(grid.cell_to_world([0, 1]) - grid.cell_to_world([0, 0]), [0.0, 0.5], atol=1e-12)


def test_round_trip_through_map_saver_files(tmp_path):
    rng = np.random.default_rng(0)
    data = rng.choice(np.array([0, 100, -1], np.int8), size=(37, 53))
    grid = OccupancyGrid(data, 0.03, (-1.5, 2.25, 0.3))
    grid.to_yaml(str(tmp_path / "out" / "map.yaml"))
    pixels = np.asarray(Image.open(tmp_path / "out" / "map.pgm"))
    assert set(np.unique(pixels)) <= {0, 205, 254}
    with pytest.warns(UserWarning, match="costmap_2d and AMCL ignore the yaw"):
        back = OccupancyGrid.from_yaml(str(tmp_path / "out" / "map.yaml"))
    np.testing.assert_array_equal(back.data, data)
    assert back.resolution == 0.03 and back.origin == pytest.approx((-1.5, 2.25, 0.3))
    assert not list((tmp_path / "out").glob("*.tmp*"))


def test_bad_files_name_the_problem(tmp_path):
    path = write_map(tmp_path, [[0]])
    doc = yaml.safe_load(open(path))
    cases = [
        ({**doc, "image": "missing.pgm"}, "not found"),
        ({**doc, "resolution": 0}, "resolution"),
        ({**doc, "resolution": -0.1}, "resolution"),
        ({**doc, "origin": [0, 0]}, "origin"),
        ({**doc, "colour": 1}, "unknown key"),
        ({**doc, "mode": "binary"}, "mode"),
        ({**doc, "free_thresh": 0.9}, "free_thresh"),
        ({k: v for k, v in doc.items() if k != "resolution"}, "missing required key 'resolution'"),
    ]
    for bad, message in cases:
        (tmp_path / "map.yaml").write_text(yaml.safe_dump(bad))
        with pytest.raises(MapFileError, match=message):
            OccupancyGrid.from_yaml(path)
    (tmp_path / "map.yaml").write_text("image: [unclosed")
    with pytest.raises(MapFileError, match="YAML"):
        OccupancyGrid.from_yaml(path)
    with pytest.raises(ValueError, match="resolution"):
        OccupancyGrid(np.zeros((2, 2)), 0.0)


@pytest.mark.parametrize("mode", ["trinary", "scale"])
def test_thresholds_are_strict_at_exact_ties(tmp_path, mode):
    # 51 -> occ = 204/255 = 0.8 exactly, 204 -> occ = 0.2 exactly: ties with the yaml's thresholds.
    pixels = np.arange(256, dtype=np.uint8).reshape(16, 16)
    grid = OccupancyGrid.from_yaml(write_map(tmp_path, pixels, mode=mode, occupied_thresh=0.8, free_thresh=0.2))
    expected = np.array([[ros_value(float(p), 0, 0.8, 0.2, mode) for p in row] for row in pixels])
    np.testing.assert_array_equal(grid.data, np.flipud(expected))
    data = np.flipud(grid.data).ravel()
    assert data[50] == 100 and data[51] != 100  # occ 0.804 is occupied, the tie 0.8 is not
    assert data[205] == 0 and data[204] != 0  # occ 0.196 is free, the tie 0.2 is not


@settings(max_examples=25, deadline=None)
@given(
    h=st.integers(1, 12),
    w=st.integers(1, 12),
    resolution=st.floats(0.01, 1.0),
    origin=st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
    seed=st.integers(0, 2**31),
)
def test_a_trinary_map_round_trips_through_map_saver_files(tmp_path_factory, h, w, resolution, origin, seed):
    data = np.random.default_rng(seed).choice(np.array([-1, 0, 100], np.int8), size=(h, w))
    grid = OccupancyGrid(data, resolution, (*origin, 0.0))
    folder = tmp_path_factory.mktemp("map")
    grid.to_yaml(str(folder / "map.yaml"))
    again = OccupancyGrid.from_yaml(str(folder / "map.yaml"))
    np.testing.assert_array_equal(again.data, grid.data)
    assert again.resolution == resolution and again.origin[:2] == pytest.approx(origin)


@pytest.mark.parametrize("yaw", [0.0, 0.3, -2.0])
@pytest.mark.parametrize("shape", [(2,), (7, 2), (3, 5, 2), (0, 2)])
def test_world_to_cell_is_map_servers_rotation_for_every_shape(yaw, shape):
    """Against the rule written out with a rotation matrix: a world point's offset from the origin, turned
    by -yaw into the grid frame, over the resolution, is (col, row); points of any leading shape."""
    grid = OccupancyGrid(np.zeros((40, 30), np.int8), 0.05, (-1.2, 0.7, yaw))
    xy = np.random.default_rng(len(shape)).uniform(-3, 3, size=shape)
    turn = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])
    local = (xy - np.array([-1.2, 0.7])) @ turn.T  # [..., 2] (x, y) in the grid frame
    expected = local[..., ::-1] / 0.05
    got = grid.world_to_cell_float(xy)
    assert got.shape == shape
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(grid.world_to_cell(xy), np.floor(got).astype(np.int64))
    for bad in (np.zeros(3), np.zeros((4, 3)), np.float64(1.0)):
        with pytest.raises(ValueError, match=r"\(x, y\) pairs \[\.\.\., 2\]"):
            grid.world_to_cell(bad)
