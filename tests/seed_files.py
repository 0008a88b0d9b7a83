"""The paper's own HDF5 layout (its seed code's recorder), written from one of our datasets: what the
HDF5 import tests and the robot-recordings guide's `jaxnav import-hdf5` read."""

import json
import os

import h5py
import numpy as np


def write_seed_file(folder, dataset, channels_first=True, goal_rows="T-1"):
    """The paper's layout from one of our datasets: camera frames, 2-channel float panels, quaternion
    poses, goal poses per decision, tasks.txt and mapinfo.json."""
    path = os.path.join(folder, "data.h5")
    with h5py.File(path, "w") as f:
        for i, ep in enumerate(dataset.episodes):
            images = np.stack([np.asarray(im) for im in ep.images()])
            panel = images[:, 112:, :, :2].astype(np.float32) / 255.0
            f.create_dataset(f"states/data_{i}", data=images[:, :112])
            f.create_dataset(f"maps/data_{i}", data=np.moveaxis(panel, -1, 1) if channels_first else panel)
            yaw = ep.poses[:, 2]
            f.create_dataset(
                f"pose/data_{i}", data=np.stack([*ep.poses[:, :2].T, np.sin(yaw / 2), np.cos(yaw / 2)], -1)
            )
            goals = [dataset.options[a].pose for a in ep.actions[:-1]]
            if goal_rows == "T":
                goals.append(tuple(ep.poses[-1]))
            g = np.array(goals, np.float64).reshape(-1, 3)
            f.create_dataset(
                f"actions/data_{i}", data=np.stack([*g[:, :2].T, np.sin(g[:, 2] / 2), np.cos(g[:, 2] / 2)], -1)
            )
            f.create_dataset(f"costmaps/data_{i}", data=np.zeros((len(images), 8, 8), np.uint8))
    with open(os.path.join(folder, "tasks.txt"), "w") as fh:
        fh.write("".join(ep.prompt + "\n" for ep in dataset.episodes))
    json.dump({"resolution": 0.05, "origin": [0.0, 0.0, 0.0]}, open(os.path.join(folder, "mapinfo.json"), "w"))
    return path
