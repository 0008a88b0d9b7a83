"""Contracts no other test states, each against an outside reference: the kind of bug a person writes
(an off-by-one in a cache, a resume at an epoch's edge, a statistic on the wrong split, a tie at a
threshold, a frame's yaw, a sensor's handedness, a metric out of its bounds). tests/README.md lists
which contract each test holds."""

import dataclasses
import json
import math

import jax
import numpy as np
import pytest
from tiny_fit import POLICY, TRAIN, episodes

from jaxnav.nav import GlobalPlanner, OccupancyGrid, inflate
from jaxnav.nav.costmap import INSCRIBED, LETHAL, CostmapConfig, inflation_cost
from jaxnav.policy import Decoder, Policy, PolicyConfig
from jaxnav.sim.lidar import lidar_scan, raycaster_for
from jaxnav.train import fit

# -- the decoder's cache, at every length ------------------------------------------------------------


@pytest.mark.slow
def test_the_decoders_cache_equals_the_full_forward_at_every_length_up_to_max_steps():
    """Reference: Policy.apply on the whole prefix. At each t of an episode as long as the policy can
    hold, the cached step gives the full forward's logits; a step beyond max_steps is refused."""
    config = PolicyConfig(d_model=32, n_layers=2, n_heads=4, max_steps=12)
    r = np.random.default_rng(0)
    t, k, d = config.max_steps, 5, config.d_model
    states = r.normal(size=(1, t, d)).astype(np.float32)
    options = r.normal(size=(1, k, d)).astype(np.float32)
    labels = r.integers(0, k, t)
    actions = options[:, labels]
    masks = np.ones((1, k), bool), np.ones((1, t), bool)
    policy = Policy(config)
    variables = policy.init(jax.random.key(1), states, actions, options, *masks)
    decoder = Decoder(config, variables, options[0])
    for step in range(t):
        prefix = (states[:, : step + 1], actions[:, : step + 1], options, masks[0], masks[1][:, : step + 1])
        full = np.asarray(policy.apply(variables, *prefix))[0, step]
        np.testing.assert_allclose(np.asarray(decoder.observe(states[0, step])), full, atol=1e-5, err_msg=f"t={step}")
        decoder.act(int(labels[step]))
    with pytest.raises(RuntimeError, match="exceeds PolicyConfig.max_steps=12"):
        decoder.observe(states[0, 0])


# -- a resume at every batch of the last epoch -----------------------------------------------------------


@pytest.mark.slow
def test_a_run_interrupted_at_every_batch_of_its_last_epoch_resumes_to_the_uninterrupted_run(tmp_path):
    """Reference: the run that never stopped. 32 episodes at batch 8 make 4 steps an epoch; stopped after
    each of steps 8..11 (the last epoch's start, its middle, one step before its end) and resumed, the
    parameters, the optimizer state and every logged number are the same, bit for bit."""
    train, val = episodes(32, 0), episodes(8, 1)
    straight = fit(POLICY, TRAIN, train, val, str(tmp_path / "straight"))

    def flat(tree):
        return [np.asarray(x) for x in jax.tree.leaves(tree)]

    for stop in range(8, 12):
        run = str(tmp_path / f"stop-{stop}")
        fit(POLICY, dataclasses.replace(TRAIN, max_train_steps=stop), train, val, run)
        resumed = fit(POLICY, TRAIN, train, val, run)
        for a, b in zip(flat((straight.state.params, straight.state.opt_state)),
                        flat((resumed.state.params, resumed.state.opt_state)), strict=True):  # fmt: skip
            np.testing.assert_array_equal(a, b, err_msg=f"stopped at {stop}")
        numbers = [{k: v for k, v in row.items() if k != "system"} for row in resumed.history]
        assert numbers == [{k: v for k, v in row.items() if k != "system"} for row in straight.history], stop


# -- which split a statistic comes from ------------------------------------------------------------------


@pytest.mark.slow
def test_token_statistics_come_from_the_training_split_only(virtual_dataset_folder, tmp_path, monkeypatch):
    """Reference: numpy's mean and std over the training episodes' cached state tokens and the
    vocabulary, read back from the token cache; the validation episodes' tokens move them if included."""
    from jaxnav.data.episodes import read_dataset
    from jaxnav.data.tokens import encode_dataset
    from jaxnav.encoders import load_encoder
    from jaxnav.train.config import RunConfig
    from jaxnav.train.demonstrations import train_on_demonstrations

    monkeypatch.setenv("JAXNAV_CACHE", str(tmp_path / "cache"))
    cfg = RunConfig.of(
        data=(virtual_dataset_folder,), encoder="random:vilt-tiny", out=str(tmp_path / "run"), epochs=2, warmup=1,
        layers=1, heads=2, d_model=16, batch_size=2, max_train_steps=1, progress=False, val_fraction=0.34,
        cache=str(tmp_path / "tokens"),
    )  # fmt: skip
    train_on_demonstrations(cfg)
    run = json.load(open(tmp_path / "run" / "config.json"))["run"]
    (data,) = run["data"]
    tokens = encode_dataset(read_dataset(virtual_dataset_folder), load_encoder(cfg.encoder), cfg.cache)
    state_tokens = [np.asarray(s, np.float64) for s in tokens.states]

    def stats(ids):
        both = np.concatenate([state_tokens[i] for i in ids] + [np.asarray(tokens.options, np.float64)])
        return both.mean(0), both.std(0) + 1e-6

    mean, std = stats(data["train"])
    np.testing.assert_allclose(run["token_stats"]["mean"], mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(run["token_stats"]["std"], std, rtol=1e-5, atol=1e-6)
    assert data["val"] and np.abs(stats(data["train"] + data["val"])[0] - mean).max() > 1e-4


# -- ties at a threshold ----------------------------------------------------------------------------------


def test_costs_at_exactly_the_inscribed_and_inflation_radii_are_costmap_2ds():
    """Reference: costmap_2d's InflationLayer::computeCost and its `distance > cell_inflation_radius`
    cut: a cell exactly at the inscribed radius is INSCRIBED, exactly at the inflation radius still
    inflated, one beyond it free."""
    cfg = CostmapConfig(inscribed_radius=0.2, inflation_radius=0.5, cost_scaling_factor=10.0)
    d = np.array([0.0, 0.1, 0.2, 0.2 + 1e-9, 0.5, 0.5 + 1e-9])

    def compute_cost(distance):  # costmap_2d, in metres
        if distance == 0:
            return LETHAL
        if distance <= cfg.inscribed_radius:
            return INSCRIBED
        if distance > cfg.inflation_radius:
            return 0
        return int((INSCRIBED - 1) * math.exp(-cfg.cost_scaling_factor * (distance - cfg.inscribed_radius)))

    assert inflation_cost(d, cfg).tolist() == [compute_cost(x) for x in d]
    assert inflation_cost(d, cfg).tolist()[2:5] == [INSCRIBED, 251, 12]  # 252 x exp(-1e-8) rounds down


# -- a map whose origin has a yaw ---------------------------------------------------------------------


def _room(rows: int = 40, cols: int = 60) -> np.ndarray:
    data = np.zeros((rows, cols), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[10:25, 20:24] = 100  # a block off centre, so that no symmetry hides a wrong transform
    data[28:31, 40:52] = 100
    return data


@pytest.mark.parametrize("yaw", [0.7, -2.3, math.pi / 2])
def test_a_rotated_map_gives_the_same_scan_plan_and_cells_as_its_unrotated_twin(yaw):
    """Reference: the same map at origin (0, 0, 0), with every pose moved by the rigid transform of the
    origin (x0, y0, yaw). The LIDAR ranges beam for beam, the plan's cells, ends and length, and the cell
    of every world point agree."""
    data, res, x0, y0 = _room(), 0.05, 3.0, -1.5
    plain, rotated = OccupancyGrid(data, res), OccupancyGrid(data, res, (x0, y0, yaw))
    c, s = math.cos(yaw), math.sin(yaw)

    def moved(pose):
        x, y, heading = pose
        return np.array([x0 + c * x - s * y, y0 + s * x + c * y, heading + yaw])

    poses = [np.array([0.52, 0.43, 0.3]), np.array([2.61, 1.57, -2.0]), np.array([1.53, 0.33, 3.0])]  # off cell edges
    for pose in poses:
        np.testing.assert_allclose(lidar_scan(rotated, moved(pose)), lidar_scan(plain, pose), atol=1e-6)
        assert tuple(rotated.world_to_cell(moved(pose)[:2])) == tuple(plain.world_to_cell(pose[:2]))
    a = GlobalPlanner(inflate(plain)).plan(poses[0], poses[1])
    b = GlobalPlanner(inflate(rotated)).plan(moved(poses[0]), moved(poses[1]))
    assert a.ok and b.ok
    np.testing.assert_array_equal(b.cells, a.cells)  # A* itself works in cells
    np.testing.assert_allclose(b.poses[[0, -1], :2], [moved(a.poses[i])[:2] for i in (0, -1)], atol=1e-9)
    # String pulling samples segments every quarter cell: a sample on a cell's edge may round either way.
    assert b.length == pytest.approx(a.length, abs=0.2 * res)


# -- a sensor's handedness --------------------------------------------------------------------------------


def test_a_mirrored_world_mirrors_the_lidar_and_the_camera():
    """Reference: the mirror image. Mirroring the map left-right (x -> W - x) and the pose (yaw -> pi -
    yaw) reverses the scan's beam order (beam i <-> beam n - i) and flips the camera image's columns,
    a pink cone included; a sign error in a beam angle or a camera column breaks the symmetry."""
    from jaxnav.sim.camera import CameraConfig, render
    from jaxnav.sim.scene import SceneObject, Visuals

    data, res = _room(), 0.05
    width = data.shape[1] * res
    grid, mirror = OccupancyGrid(data, res), OccupancyGrid(data[:, ::-1].copy(), res)
    pose = np.array([1.1, 1.5, 0.4])
    mirrored_pose = np.array([width - pose[0], pose[1], math.pi - pose[2]])
    n = 360
    ranges, mirrored = lidar_scan(grid, pose, n), lidar_scan(mirror, mirrored_pose, n)
    np.testing.assert_allclose(mirrored[(n - np.arange(n)) % n], ranges, atol=1e-6)

    def cone(x, y):
        return SceneObject("cone", "cylinder", (x, y), 0.5, (255, 105, 180), radius=0.1)

    cfg, visuals = CameraConfig(), Visuals(textured=False)
    image = render(raycaster_for(grid), [cone(2.0, 1.9)], pose, cfg, visuals)
    flipped = render(raycaster_for(mirror), [cone(width - 2.0, 1.9)], mirrored_pose, cfg, visuals)
    pink = (image[..., 0] > 200) & (image[..., 1] < 150)
    assert pink.any()  # the cone is in view, left of centre
    assert np.abs(flipped[:, ::-1].astype(int) - image.astype(int)).max() <= 1


# -- the bounds of a reported metric ------------------------------------------------------------------------


def test_spl_and_success_stay_in_their_bounds_on_hand_made_paths():
    """Reference: SPL's definition (Anderson et al. 2018): S * l / max(p, l), in [0, 1], 1 only for a
    success along the shortest path. Hand-made paths: shorter than the reference (a replan the expert
    did not find), zero-length on both sides, failures, and a long detour."""
    from jaxnav.eval.closed_loop import summarize_agent

    def record(seed, success, length):
        return {"seed": seed, "success": success, "path_length": length, "template": "goto", "collisions": 0,
                "decisions": 1, "choices": []}  # fmt: skip

    expert = [record(0, True, 4.0), record(1, True, 0.0), record(2, True, 3.0), record(3, True, 2.0)]
    policy = [record(0, True, 3.0), record(1, True, 0.0), record(2, False, 9.0), record(3, True, 20.0)]
    summary = summarize_agent(policy, expert)
    per_episode = [1.0, 1.0, 0.0, 2.0 / 20.0]
    assert summary["spl"] == pytest.approx(np.mean(per_episode))
    assert 0.0 <= summary["spl"] <= 1.0 and 0.0 <= summary["success_rate"] <= 1.0
    assert summarize_agent(expert, expert)["spl"] == 1.0
