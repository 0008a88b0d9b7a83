import numpy as np
from scipy import ndimage

from jaxnav.nav import OccupancyGrid
from jaxnav.sim import load_scene
from jaxnav.sim.mapping import map_from_route


def test_mapping_a_driven_route_reproduces_the_map(tmp_path):
    scene = load_scene("office-real")
    route = [w.pose for w in scene.waypoints]
    route += [(x, y, 0.0) for x, y in [(1, 1), (3, 2), (5, 1), (5, 6), (3, 7), (1, 4), (6.5, 4), (7, 2), (7, 6)]]
    mapped = map_from_route(scene.grid, route)
    truth = scene.grid.occupied
    # What a LIDAR can see of an obstacle is its surface: occupied cells next to free space.
    surface = truth & ndimage.binary_dilation(scene.grid.data == 0, structure=np.ones((3, 3)))
    occ = mapped.data == 100
    assert (occ & surface).sum() / (occ | surface).sum() >= 0.9
    assert (mapped.data == 0)[truth].sum() == 0  # nothing solid mapped as free
    mapped.to_yaml(str(tmp_path / "map.yaml"))
    np.testing.assert_array_equal(OccupancyGrid.from_yaml(str(tmp_path / "map.yaml")).data, mapped.data)
