"""Bad input that used to pass silently: each is now an error naming the field, or read as map_server does."""

import math
import os
import shutil

import numpy as np
import pytest
from PIL import Image

from jaxnav.nav import (
    CostmapConfig,
    DWAConfig,
    GlobalPlanner,
    KinematicRobot,
    MapFileError,
    Navigator,
    OccupancyGrid,
    inflate,
)
from jaxnav.sim.lidar import lidar_scan

NAN = float("nan")


def write_pgm16(path, values, maxval=65535):
    h, w = values.shape
    with open(path, "wb") as f:
        f.write(f"P5\n# 16-bit\n{w} {h}\n{maxval}\n".encode())
        f.write(values.astype(">u2").tobytes())


def map_yaml(folder, image):
    path = os.path.join(folder, "map.yaml")
    with open(path, "w") as f:
        f.write(f"image: {image}\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n")
        f.write("occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return path


@pytest.mark.parametrize("maxval", [65535, 1023])
def test_16_bit_pgm_maps_read_as_map_server(tmp_path, maxval):
    grey8 = np.array([[0, 254, 205], [100, 200, 255]], np.float64)  # occupied, free, unknown, ...
    write_pgm16(tmp_path / "map.pgm", np.round(grey8 * maxval / 255), maxval)
    grid = OccupancyGrid.from_yaml(map_yaml(tmp_path, "map.pgm"))
    # map_server on the 8-bit grey levels: occ = (255 - p) / 255 against 0.65 and 0.196.
    expected = np.where((255 - grey8) / 255 > 0.65, 100, np.where((255 - grey8) / 255 < 0.196, 0, -1))
    np.testing.assert_array_equal(grid.data, np.flipud(expected))


def test_16_bit_pgm_header_is_parsed_as_the_netpbm_format_says(tmp_path):
    """Comments and runs of whitespace between the fields, the smallest wide maxval (256) and bytes after
    the raster, against values written by hand; PIL's own reading of such files differs between versions."""
    from jaxnav.nav.grid import _read_wide_pgm

    values = np.array([[0, 1, 255], [256, 100, 7]])
    path = tmp_path / "map.pgm"
    path.write_bytes(
        b"P5\n# made by hand\n3 \t # width\n\n2\n# maxval next\n256\n" + values.astype(">u2").tobytes() + b"trailing"
    )
    read, maxval = _read_wide_pgm(str(path))
    np.testing.assert_array_equal(read, values)
    assert maxval == 256.0 and read.dtype == np.float64
    write_pgm16(tmp_path / "narrow.pgm", values.clip(0, 255), maxval=255)
    assert _read_wide_pgm(str(tmp_path / "narrow.pgm")) is None  # 8-bit PGMs are PIL's to read
    (tmp_path / "map.png").write_bytes(b"\x89PNG")
    assert _read_wide_pgm(str(tmp_path / "map.png")) is None


def test_32_bit_float_tiff_maps_read_on_0_to_1(tmp_path):
    """A float image (PIL mode "F") holds grey levels on 0..1: the same map as its 8-bit levels / 255."""
    grey8 = np.array([[0, 254, 205], [100, 200, 255]], np.float64)
    Image.fromarray((grey8 / 255).astype(np.float32), mode="F").save(tmp_path / "map.tif")
    assert Image.open(tmp_path / "map.tif").mode == "F"
    grid = OccupancyGrid.from_yaml(map_yaml(tmp_path, "map.tif"))
    expected = np.where((255 - grey8) / 255 > 0.65, 100, np.where((255 - grey8) / 255 < 0.196, 0, -1))
    np.testing.assert_array_equal(grid.data, np.flipud(expected))


def test_16_bit_png_of_a_real_map_equals_its_8_bit_original(tmp_path, shared_map):
    folder = os.path.dirname(shared_map("aws_small_house"))
    original = OccupancyGrid.from_yaml(os.path.join(folder, "map.yaml"))
    pixels = np.asarray(Image.open(os.path.join(folder, "map.pgm")), np.uint16) * 257  # 8 -> 16 bit, same levels
    Image.fromarray(pixels.astype(np.uint16)).save(tmp_path / "map16.png")
    assert Image.open(tmp_path / "map16.png").mode.startswith("I")
    shutil.copy(os.path.join(folder, "map.yaml"), tmp_path / "map.yaml")
    text = open(tmp_path / "map.yaml").read().replace("map.pgm", "map16.png")
    open(tmp_path / "map.yaml", "w").write(text)
    again = OccupancyGrid.from_yaml(str(tmp_path / "map.yaml"))
    np.testing.assert_array_equal(again.data, original.data)
    assert (original.data == -1).any() and (original.data == 100).any()  # all three levels are in it


def test_grid_values_and_origins(tmp_path):
    with pytest.raises(ValueError, match=r"-1 \(unknown\) or 0..100, got \[200\]"):
        OccupancyGrid(np.array([[0, 200]]), 0.05)
    with pytest.raises(ValueError, match=r"got \[-5\]"):
        OccupancyGrid(np.array([[-5, 0]], np.int16), 0.05)
    with pytest.raises(ValueError, match="occupancy values"):
        OccupancyGrid(np.array([[0.0, NAN]]), 0.05)
    assert OccupancyGrid(np.array([[-1, 0, 50, 100]]), 0.05).data.dtype == np.int8
    with pytest.raises(ValueError, match="origin must be finite"):
        OccupancyGrid(np.zeros((2, 2)), 0.05, (NAN, 0.0, 0.0))
    Image.fromarray(np.full((4, 4), 254, np.uint8)).save(tmp_path / "map.pgm")
    path = map_yaml(tmp_path, "map.pgm")
    text = open(path).read().replace("[0.0, 0.0, 0.0]", "[.nan, 0.0, 0.0]")
    open(path, "w").write(text)
    with pytest.raises(MapFileError, match="'origin' must be"):
        OccupancyGrid.from_yaml(path)


def test_a_truncated_16_bit_pgm_is_a_map_file_error(tmp_path):
    write_pgm16(tmp_path / "map.pgm", np.zeros((4, 4)))
    data = open(tmp_path / "map.pgm", "rb").read()
    open(tmp_path / "map.pgm", "wb").write(data[:-6])
    with pytest.raises(MapFileError, match="cannot read image"):
        OccupancyGrid.from_yaml(map_yaml(tmp_path, "map.pgm"))


def test_poses_must_be_finite():
    grid = OccupancyGrid(np.zeros((40, 40), np.int8), 0.05)
    costmap = inflate(grid)
    for bad in ((1.0, NAN, 0.0), (1.0, 1.0), "abc"):
        with pytest.raises(ValueError, match="lidar_scan pose"):
            lidar_scan(grid, bad)
        with pytest.raises(ValueError, match="KinematicRobot start pose"):
            KinematicRobot(costmap, bad)
    robot = KinematicRobot(costmap, (1.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="navigation goal"):
        Navigator().navigate(robot, (1.5, 1.5, NAN))
    with pytest.raises(ValueError, match="plan goal"):
        GlobalPlanner(costmap).plan((1.0, 1.0), (math.inf, 1.0))
    for beams in (360.0, True, 0):
        with pytest.raises(ValueError, match="n_beams must be a positive integer"):
            lidar_scan(grid, (1.0, 1.0, 0.0), n_beams=beams)
    with pytest.raises(ValueError, match="max_range"):
        lidar_scan(grid, (1.0, 1.0, 0.0), max_range=NAN)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"max_vel_x": -0.1}, "max_vel_x must be a finite number positive"),
        ({"min_vel_x": 0.5}, r"min_vel_x \(0.5\) is above max_vel_x"),
        ({"sim_time": NAN}, "sim_time must be"),
        ({"acc_lim_theta": math.inf}, "acc_lim_theta must be"),
        ({"vx_samples": 2.5}, "vx_samples must be an integer"),
        ({"vth_samples": 0}, "vth_samples must be an integer"),
        ({"occdist_scale": -1.0}, "occdist_scale must be a finite number >= 0"),
    ],
)
def test_dwa_config_rejects_bad_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DWAConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"inscribed_radius": NAN}, "inscribed_radius must be"),
        ({"inflation_radius": NAN}, "inflation_radius must be"),
        ({"inscribed_radius": 0.3, "inflation_radius": 0.2}, "inscribed_radius <= inflation_radius"),
        ({"cost_scaling_factor": 0.0}, "cost_scaling_factor must be"),
        ({"lethal_threshold": 0}, "lethal_threshold must be an occupancy"),
    ],
)
def test_costmap_config_rejects_bad_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CostmapConfig(**kwargs)
