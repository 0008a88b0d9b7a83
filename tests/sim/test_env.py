import numpy as np
import pytest

from jaxnav.sim import make_env, scene_tasks


def run(env, seed, policy, **reset_options):
    obs, info = env.reset(seed=seed, options=reset_options or None)
    first = obs
    rng = np.random.default_rng(seed)
    for _ in range(env.max_steps + 1):
        obs, reward, terminated, truncated, info = env.step(policy(info, rng))
        if terminated or truncated:
            return info, reward, first
    raise AssertionError("episode did not end")


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["office-virtual", "office-real"])
def test_expert_succeeds_in_closed_loop_and_a_random_policy_does_not(scene):
    env = make_env(scene)
    assert env.observation_space["image"].shape == (224, 224, 3)
    assert len(env.unwrapped.options) == (2 if scene == "office-virtual" else 5)
    for o in env.unwrapped.options:
        assert o.image.shape == (224, 224, 3) and o.description
    expert = 0
    for seed in range(4):
        info, reward, first = run(env, seed, lambda info, rng: info["expert_action"])
        assert info["success"] and reward == 1.0
        assert all(r.reached and r.collisions == 0 for r in env.unwrapped.nav_results)
        assert first["image"].dtype == np.uint8 and isinstance(first["prompt"], str)
        expert += 1
    random_successes = sum(
        run(env, seed, lambda info, rng: int(rng.integers(env.action_space.n)))[0]["success"] for seed in range(6)
    )
    assert random_successes < 6


@pytest.mark.slow
def test_conditional_tasks_take_both_branches_and_need_the_image():
    env = make_env("office-real")
    tasks = {t.template: t for t in scene_tasks(env.scene)}
    for template, key in (("cone", "cone_present"), ("door", "door_open")):
        plans, images, prompts = {}, {}, set()
        for value in (True, False):
            obs, info = env.reset(seed=3, options={"task": tasks[template], key: value})
            plans[value], images[value] = info["plan"], obs["image"]
            prompts.add(obs["prompt"])
            run_info, _, _ = run(env, 3, lambda info, rng: info["expert_action"], task=tasks[template], **{key: value})
            assert run_info["success"]
        assert len(prompts) == 1 and plans[True] != plans[False]
        # A policy that sees only the prompt acts the same in both branches, so it fails one of them.
        assert plans[True][-1] != plans[False][-1]
    # The door is visible in the first image of a door task: the branches look different.
    obs_open, _ = env.reset(seed=5, options={"task": tasks["door"], "door_open": True})
    obs_closed, _ = env.reset(seed=5, options={"task": tasks["door"], "door_open": False})
    assert np.abs(obs_open["image"][:112].astype(int) - obs_closed["image"][:112]).mean() > 5


def test_bad_actions_and_order_of_calls():
    env = make_env("office-virtual")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="outside"):
        env.step(5)
    obs, reward, terminated, truncated, info = env.step(env.unwrapped.eos)
    assert terminated and reward == 0.0 and info["success"] is False


def test_expert_success_is_exactly_the_plan_then_eos():
    from jaxnav.sim import Expert, load_scene, scene_tasks
    from jaxnav.sim.world import HiddenState

    scene = load_scene("office-real")
    task = next(t for t in scene_tasks(scene) if t.template == "sequence")
    expert = Expert(scene, task, HiddenState(frozenset()))
    plan, eos = expert.plan, expert.eos
    assert len(plan) == 2 and expert.success([*plan, eos])
    other = next(i for i in range(eos) if i not in plan)
    assert not expert.success([*plan, other, eos])  # an extra waypoint after the plan
    assert not expert.success([*plan, plan[-1], eos])  # the last one again
    assert not expert.success([plan[0], eos])  # stopped early
    assert not expert.success(plan[::-1] + [eos])  # the wrong order
    assert not expert.success(plan)  # no EOS
    assert expert.action([*plan]) == eos and expert.action([*plan, other]) == eos


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["office-virtual", "office-real"])
def test_gymnasium_env_checker_passes(scene):
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    ids = {"office-virtual": "jaxnav/OfficeVirtual-v0", "office-real": "jaxnav/OfficeReal-v0"}
    check_env(gymnasium.make(ids[scene], render_mode="rgb_array").unwrapped, skip_render_check=False)


def test_registered_ids_make_the_built_in_scenes():
    import gymnasium

    env = gymnasium.make("jaxnav/OfficeReal-v0")
    assert env.unwrapped.scene.name == "office-real" and env.action_space.n == 6
    env = gymnasium.make("jaxnav.sim:jaxnav/OfficeVirtual-v0", max_steps=3)
    assert env.unwrapped.scene.name == "office-virtual" and env.unwrapped.max_steps == 3


def test_ended_episodes_and_bad_actions_raise():
    env = make_env("office-virtual", max_steps=1)
    with pytest.raises(RuntimeError, match="reset"):
        env.render()
    env.reset(seed=0)
    for bad in (0.7, True, np.bool_(False), "0", None):
        with pytest.raises(TypeError, match="integer option id"):
            env.step(bad)
    _, _, terminated, _, _ = env.step(np.int64(env.eos))
    assert terminated
    with pytest.raises(RuntimeError, match="ended"):
        env.step(0)
    env.reset(seed=1)
    _, _, terminated, truncated, info = env.step(0)
    assert truncated and not terminated and info["success"] is False
    with pytest.raises(RuntimeError, match="ended"):
        env.step(env.eos)
    env.reset(seed=2)  # a reset starts a new episode
    assert env.step(env.eos)[2]


def test_options_are_padded_in_info_at_reset_and_prompts_of_any_printable_text_fit():
    env = make_env("office-real", max_options=8)
    _, info = env.reset(seed=0)
    options = info["options"]
    assert env.option_space.contains(options)
    assert options["image"].shape == (8, 224, 224, 3) and options["mask"].tolist() == [True] * 5 + [False] * 3
    for k, o in enumerate(env.options):
        np.testing.assert_array_equal(options["image"][k], o.image)
        assert options["text"][k] == o.description
    assert not options["image"][5:].any() and options["text"][5:] == ("",) * 3
    with pytest.raises(ValueError, match="more than max_options = 4"):
        make_env("office-real", max_options=4)
    prompt = env.observation_space["prompt"]
    for text in ("Go to the fridge! (then: the hall #2; 50% faster?)", "Geh zur Küche — bitte.\tThen stop.\n", ""):
        assert prompt.contains(text)
    assert not prompt.contains("bell\x07") and not prompt.contains("x" * 2000) and not prompt.contains(3)
    assert prompt.contains(prompt.sample())


def test_unknown_space_settings_come_from_the_scene_file_or_make_env(tmp_path):
    from jaxnav.nav import CostmapConfig
    from jaxnav.sim import load_scene

    scene = load_scene("office-virtual")
    scene.costmap = CostmapConfig(inflate_unknown=True, unknown_speck_area=0.3)
    scene.to_yaml(str(tmp_path / "scene.yaml"))
    text = (tmp_path / "scene.yaml").read_text()
    assert "inflate_unknown: true" in text and "allow_unknown: false" in text
    env = make_env(str(tmp_path))
    assert env.costmap_config == scene.costmap and env.navigator.config.planner.allow_unknown is False
    env.reset(seed=0)
    assert env.world.costmap.config.inflate_unknown
    override = make_env(str(tmp_path), costmap=CostmapConfig())
    override.reset(seed=0)
    assert not override.world.costmap.config.inflate_unknown
    (tmp_path / "scene.yaml").write_text(text.replace("allow_unknown: false", "allow_unknown: maybe"))
    with pytest.raises(Exception, match="allow_unknown must be true or false"):
        make_env(str(tmp_path))
    (tmp_path / "scene.yaml").write_text(text.replace("inflate_unknown: true", "inflate_unknwn: true"))
    with pytest.raises(Exception, match="field navigation: .*inflate_unknwn"):
        make_env(str(tmp_path))
