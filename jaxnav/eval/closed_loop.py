"""Closed-loop evaluation: an agent picks waypoints in the gymnasium env and the robot drives there.

    report = evaluate_closed_loop(EvalConfig(run="checkpoints/real", scene="office-real", episodes=20))
    report["policy"]["success_rate"], report["random"]["spl"], report["expert"]["by_template"]

Agents: the trained policy (options encoded once per episode, each state encoded once when it is
observed and fed to the key/value-cache `Decoder`, argmax over options + EOS), a uniformly random
policy, and the expert; all on the same seeds. Success is the env's (the expert's waypoints in order,
each reached, then EOS). SPL is the mean over episodes of success x expert path / max(policy path,
expert path) (Anderson et al., 2018), so failures count as 0. Episodes run in `workers` processes;
each episode depends only on its seed, so the report is the same for any number of workers.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import json
import math
import multiprocessing
import os
import time
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from tqdm.auto import tqdm

from jaxnav.atomic import write_json, write_text
from jaxnav.errors import ArgumentError, positive_int
from jaxnav.sim import make_env
from jaxnav.sim.scene import load_scene
from jaxnav.tracking import Logger, check_logger, open_eval_tracker
from jaxnav.train import memory
from jaxnav.train.checkpoint import checkpoint_steps, load_run_meta, run_scene
from jaxnav.train.trained import TrainedPolicy
from jaxnav.viz.pictures import plot_decisions, plot_trajectory
from jaxnav.workers import die_with_parent

AGENTS = ("policy", "random", "expert")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """Everything `jaxnav eval` takes."""

    run: str | None = None  # a training run folder (needed for the "policy" agent)
    scene: str = "office-real"  # the scene to drive (`jaxnav eval` without it: the run's own, else this)
    episodes: int = 20  # episodes per agent
    seed: int = 10_000  # episode i has seed seed + i; keep clear of the collection seeds
    workers: int = 1  # processes driving episodes (the report is the same for any number)
    agents: tuple[str, ...] = AGENTS  # any of policy, random, expert (the expert always drives)
    # the run's final weights ("last") or those of the lowest validation loss ("best"; once the policy is
    # confident, its validation loss grows on its few mistakes while its accuracy holds, so often early)
    which: Literal["best", "last"] = "last"
    encoder: str | None = None  # load the run's encoder from here instead (its fingerprint must match)
    progress: bool = True  # a progress bar over the episodes
    logger: Logger | None = None  # log the report to the run's tracker: None = the run's own --logger
    server: str | None = None  # ws://HOST:PORT: the policy agent asks a `jaxnav serve` instead of loading --run
    token_file: str | None = None  # the server's shared secret, when it asks for one

    def __post_init__(self) -> None:
        check_agents(self.agents)
        positive_int("--episodes", self.episodes)
        positive_int("--workers", self.workers)
        positive_int("--seed", self.seed, low=0)
        if self.which not in ("best", "last"):
            raise ArgumentError(f"--which must be 'best' or 'last', got {self.which!r}")
        if self.logger is not None:
            check_logger(self.logger)


class PolicyAgent:
    """A trained run: encoder + Decoder, with the run's token statistics."""

    name = "policy"

    def __init__(self, run_dir: str, which: str = "best", encoder: str | None = None):

        self.policy = TrainedPolicy(run_dir, which, encoder)
        self._options: tuple[tuple, np.ndarray] | None = None  # (what was encoded, its tokens [K, D])
        self._warmed: set[tuple] = set()  # (options, prompt's text shape) a decision has compiled for

    def begin(self, env: Any, seed: int) -> None:
        # A scene's options are the same every episode: encoded once, as the first episode encoded them.
        key = tuple((o.name, o.description, hashlib.sha1(np.ascontiguousarray(o.image)).hexdigest())
                    for o in env.options)  # fmt: skip
        if self._options is None or self._options[0] != key:
            self._options = key, self.policy.embed_options(env.options)
        options = self._options[1]
        # One untimed decision for each new prompt length and vocabulary size, so that compiling is
        # not counted as decision latency.
        image = env.render()
        inputs = self.policy.encoder.preprocess([image], [env.task.prompt])
        shape = (len(options), *((k, v.shape) for k, v in sorted(inputs.items())))
        if shape not in self._warmed:
            warm = self.policy.decoder(options)
            warm.observe(self.policy.embed([image], [env.task.prompt])[0])
            warm.act(0)
            self._warmed.add(shape)
        self.decoder = self.policy.decoder(options)

    def act(self, obs: dict[str, Any], info: dict[str, Any]) -> tuple[int, list[float]]:
        logits = np.asarray(self.decoder.observe(self.policy.embed([obs["image"]], [obs["prompt"]])[0]), np.float64)
        p = np.exp(logits - logits.max())
        k = int(np.argmax(logits))
        self.decoder.act(k)
        return k, (p / p.sum()).tolist()


class RemoteAgent:
    """The policy behind a `jaxnav serve`: the simulator stands in for a robot, one session an episode."""

    name = "policy"

    def __init__(self, url: str, token_file: str | None = None):
        from jaxnav.client import PolicyClient, read_token

        self.client = PolicyClient(url, read_token(token_file) if token_file else None)

    def begin(self, env: Any, seed: int) -> None:
        from jaxnav.client import option

        # The server's own scene: its waypoints by name (it encoded them as this process would); any
        # other scene's are sent whole.
        same = self.client.metadata["scene"] == env.scene.name
        options = [o.name if same else option(o.name, o.description, o.image) for o in env.options]
        self.client.start(env.task.prompt, options)

    def act(self, obs: dict[str, Any], info: dict[str, Any]) -> tuple[int, list[float]]:
        d = self.client.decide(state_image=obs["image"], pose=info["pose"])
        return d.index, [d.probabilities[n] for n in [*self.client.options, "EOS"]]


class RandomAgent:
    """Uniform over the options and EOS, from a generator seeded by the episode."""

    name = "random"

    def begin(self, env: Any, seed: int) -> None:
        self.rng, self.n = np.random.default_rng([seed, 1]), env.eos + 1

    def act(self, obs: dict[str, Any], info: dict[str, Any]) -> tuple[int, list[float]]:
        return int(self.rng.integers(self.n)), [1.0 / self.n] * self.n


class ExpertAgent:
    name = "expert"

    def begin(self, env: Any, seed: int) -> None:
        self.n = env.eos + 1

    def act(self, obs: dict[str, Any], info: dict[str, Any]) -> tuple[int, list[float]]:
        k = int(info["expert_action"])
        return k, [float(j == k) for j in range(self.n)]


def check_agents(agents: Sequence[str]) -> tuple[str, ...]:
    """The agents themselves when they are a non-empty subset of AGENTS, else an ArgumentError."""
    unknown = [a for a in agents if a not in AGENTS]
    if unknown or not agents:
        raise ArgumentError(f"--agents must be a non-empty subset of {AGENTS}, got {tuple(agents)}")
    return tuple(agents)


def make_agent(name: str, config: EvalConfig):
    if name == "policy" and config.server is not None:
        return RemoteAgent(config.server, config.token_file)
    if name == "policy":
        if config.run is None:
            raise ArgumentError("--run: the policy agent needs a run folder or --server (or --agents random,expert)")
        return PolicyAgent(config.run, config.which, config.encoder)
    if name == "random":
        return RandomAgent()
    if name == "expert":
        return ExpertAgent()
    raise ArgumentError(f"--agents: unknown agent {name!r}; the agents are {AGENTS}")


def run_episode(env: Any, agent: Any, seed: int, keep_frames: bool = False) -> dict[str, Any]:
    """One episode; its record (JSON) and, with keep_frames, "frames" and "trajectory" (not JSON)."""
    obs, info = env.reset(seed=seed)
    agent.begin(env, seed)
    names = [o.name for o in env.options] + ["EOS"]
    record: dict[str, Any] = {
        "seed": seed,
        "prompt": env.task.prompt,
        "template": env.task.template,
        "expert_plan": info["plan"],
        "choices": [],
    }
    frames, trajectory = [], [np.asarray(info["pose"])]
    while True:
        start = time.perf_counter()
        k, probabilities = agent.act(obs, info)
        ms = 1e3 * (time.perf_counter() - start)
        record["choices"].append(
            {"option": names[k], "index": k, "probabilities": np.round(probabilities, 4).tolist(), "ms": ms}
        )
        if keep_frames:
            frames.append(obs["image"])
        obs, _, terminated, truncated, info = env.step(k)
        if "nav" in info:
            trajectory.extend(info["nav"]["trajectory"])
        if terminated or truncated:
            break
    record.update(
        success=bool(info["success"]),
        truncated=bool(truncated),
        path_length=float(sum(r.path_length for r in env.nav_results)),
        collisions=int(sum(r.collisions for r in env.nav_results)),
        decisions=len(record["choices"]),
        hidden=info["hidden"],
    )
    if keep_frames:
        record.update(frames=frames, trajectory=np.asarray(trajectory), option_names=names[:-1])
    return record


# One environment per worker process, and its agents built on first use.
_WORKER: dict[str, Any] = {}


def _init_worker(config: EvalConfig) -> None:

    die_with_parent()

    _WORKER.clear()
    _WORKER.update(config=config, env=make_env(config.scene), agents={})


def _worker_episode(agent: str, seed: int) -> dict[str, Any]:
    agents = _WORKER["agents"]
    if agent not in agents:
        agents[agent] = make_agent(agent, _WORKER["config"])
    return run_episode(_WORKER["env"], agents[agent], seed)


def run_agents(config: EvalConfig, agents: Sequence[str], seeds: Sequence[int]) -> dict[str, list[dict[str, Any]]]:
    """Each agent's records on the seeds, in order, in config.workers processes (spawned: JAX and
    fork do not mix), no more than there are episodes; a single episode is driven in this process (a
    worker would only add its start: importing JAX and loading the run)."""
    jobs = [(a, s) for a in agents for s in seeds]
    workers = min(config.workers, len(jobs))
    if workers <= 1:
        _init_worker(config)
        for a in agents:  # the run and its encoder are loaded and checked before any episode is driven
            _WORKER["agents"][a] = make_agent(a, config)
    elif "policy" in agents:
        make_agent("policy", config)  # checked here: a worker's error would come after the bar started
    shown = [a if a in config.agents else f"{a} (the SPL reference)" for a in agents]
    bar = tqdm(total=len(jobs), disable=not config.progress, desc=f"eval {config.scene}: {', '.join(shown)}")
    if "policy" in agents:  # its first episode compiles the encoder and the Decoder for the prompt's shapes
        bar.set_postfix_str("the first policy episode compiles it")
    results = []

    def done(record: dict[str, Any]) -> None:  # records come in the jobs' order, serial or not
        if jobs[len(results)][0] == "policy":
            bar.set_postfix_str("")  # compiled
        results.append(record)
        bar.update(1)

    if workers <= 1:
        for a, s in jobs:
            done(_worker_episode(a, s))
        _WORKER.clear()
    else:
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(
            workers, mp_context=context, initializer=_init_worker, initargs=(config,)
        ) as pool:
            for r in pool.map(_worker_episode, *zip(*jobs, strict=True)):
                done(r)
    bar.close()
    return {a: results[i * len(seeds) : (i + 1) * len(seeds)] for i, a in enumerate(agents)}


def summarize_agent(records: Sequence[dict[str, Any]], expert: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Success rate, SPL against the expert's path on the same seed, path length, collisions,
    decisions, decision latency, and success by task template."""
    expert_length = {r["seed"]: r["path_length"] for r in expert}
    spl = []
    for r in records:
        shortest = expert_length.get(r["seed"], r["path_length"])
        spl.append(float(r["success"]) * (shortest / max(r["path_length"], shortest, 1e-9) if shortest > 0 else 1.0))
    by_template: dict[str, dict[str, Any]] = {}
    for r in records:
        t = by_template.setdefault(r["template"], {"episodes": 0, "successes": 0})
        t["episodes"] += 1
        t["successes"] += int(r["success"])
    for t in by_template.values():
        t["success_rate"] = t.pop("successes") / t["episodes"]
    ms = [c["ms"] for r in records for c in r["choices"]]
    successes = int(sum(bool(r["success"]) for r in records))
    return {
        "episodes": len(records),
        "success_rate": float(np.mean([r["success"] for r in records])),
        # Success moves by a few episodes between machines (near-tie decisions flip with float rounding):
        # the 95% Wilson interval says how far a figure is to be trusted.
        "success_interval": wilson_interval(successes, len(records)),
        "spl": float(np.mean(spl)),
        "path_length": float(np.mean([r["path_length"] for r in records])),
        "collisions": int(sum(r["collisions"] for r in records)),
        "decisions": float(np.mean([r["decisions"] for r in records])),
        "decision_ms": float(np.mean(ms)) if ms else 0.0,
        "by_template": dict(sorted(by_template.items())),
    }


# About what one episode's record holds in memory (choices with their probabilities, the expert's plan).
RECORD_BYTES = 4096


def refuse_unfit_evaluation(config: EvalConfig) -> None:
    """An ArgumentError naming --episodes when the report's records (kept until the report is written)
    would not fit in the host's available memory, before any episode is driven."""

    need = config.episodes * len({"expert", *config.agents}) * RECORD_BYTES
    if need > memory.host_available_bytes():
        raise ArgumentError(
            f"--episodes {config.episodes}: the report's records would need about {need / 2**30:.1f} GiB of "
            f"memory, more than is available; evaluate fewer episodes (another --seed covers others)"
        )


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> list[float]:
    """The Wilson score interval [low, high] of a success rate (95% by default; [0, 1] for n = 0)."""
    if n == 0:
        return [0.0, 1.0]
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [max(0.0, centre - half), min(1.0, centre + half)]


def evaluate_closed_loop(config: EvalConfig) -> dict[str, Any]:
    """The report: `{"scene", "episodes", "seed", <agent>: summary, ...}` with each agent's per-episode
    records under `report["records"][agent]`."""
    refuse_unfit_evaluation(config)  # make_agent then checks --run before any episode is driven
    seeds = [config.seed + i for i in range(config.episodes)]
    records = run_agents(config, list(dict.fromkeys(("expert", *config.agents))), seeds)
    report: dict[str, Any] = {"scene": config.scene, "episodes": config.episodes, "seed": config.seed}
    if config.run is not None:  # what was evaluated: the run, its checkpoint and its encoder

        report["run"] = {
            "folder": os.path.abspath(config.run),
            "which": config.which,
            "step": checkpoint_step(config.run, config.which),
            "encoder": config.encoder or load_run_meta(config.run).get("encoder"),
        }
    if config.server is not None:  # who answered: the server's run, checkpoint and encoder
        hello = server_metadata(config.server, config.token_file)
        report["server"] = {"url": config.server, **{k: hello[k] for k in ("run", "which", "encoder", "protocol")}}
    for a in config.agents:
        report[a] = summarize_agent(records[a], records["expert"])
    report["records"] = {a: records[a] for a in config.agents}
    return report


def server_metadata(url: str, token_file: str | None = None) -> dict[str, Any]:
    """The hello of a `jaxnav serve`: its protocol, run, encoder, scene and waypoints."""
    from jaxnav.client import PolicyClient, read_token

    with PolicyClient(url, read_token(token_file) if token_file else None) as client:
        return client.metadata


def training_seed_overlap(run_dir: str, scene: str, seeds: Sequence[int]) -> list[int]:
    """The evaluation seeds that also seeded the run's training episodes of this scene."""

    name = load_scene(scene).name
    used = {s for d in load_run_meta(run_dir).get("data", []) if d.get("scene") == name for s in d["seeds"]}
    return sorted(s for s in used if s in seeds)  # `seeds` may be a huge range: never materialized


def format_report(report: dict[str, Any]) -> str:
    """A plain table: agents x (success, SPL, decisions, ms), then success by task template."""
    agents = [a for a in ("policy", "random", "expert") if a in report]
    rows = [f"{report['scene']}: {report['episodes']} episodes from seed {report['seed']}"]
    rows.append(
        f"{'agent':8} {'success':>8} {'(95% interval)':>14} {'SPL':>6} {'collisions':>10} {'decisions':>9} "
        f"{'ms/decision':>11}"
    )
    for a in agents:
        r = report[a]
        low, high = r.get("success_interval", (math.nan, math.nan))
        rows.append(
            f"{a:8} {r['success_rate']:8.2f} {f'({low:.2f}-{high:.2f})':>14} {r['spl']:6.2f} {r['collisions']:10d} "
            f"{r['decisions']:9.1f} {r['decision_ms']:11.1f}"
        )
    templates = sorted({t for a in agents for t in report[a]["by_template"]})
    rows.append("success by template: " + "  ".join(f"{t}" for t in templates))
    for a in agents:
        by = report[a]["by_template"]
        cells = [f"{by[t]['success_rate']:.2f} ({by[t]['episodes']})" if t in by else "-" for t in templates]
        rows.append(f"  {a:8} " + "  ".join(cells))
    return "\n".join(rows)


def save_report(report: dict[str, Any], path: str) -> None:
    """The summary as JSON at path, and one JSON line per (agent, episode) beside it (.episodes.jsonl)."""

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    write_json(path, {k: v for k, v in report.items() if k != "records"})
    lines = [json.dumps({"agent": a, **r}) for a, rs in report["records"].items() for r in rs]
    write_text(os.path.splitext(path)[0] + ".episodes.jsonl", "\n".join(lines) + "\n")


def report_scalars(report: dict[str, Any]) -> dict[str, float]:
    """A report's numbers as eval/<scene>/<agent>/<metric> (and .../by_template/<template>/success_rate)."""
    out = {}
    for agent in AGENTS:
        if agent not in report:
            continue
        prefix = f"eval/{report['scene']}/{agent}"
        for key in ("success_rate", "spl", "path_length", "collisions", "decisions", "decision_ms"):
            out[f"{prefix}/{key}"] = float(report[agent][key])
        if "success_interval" in report[agent]:
            out[f"{prefix}/success_low"], out[f"{prefix}/success_high"] = report[agent]["success_interval"]
        for template, t in report[agent]["by_template"].items():
            out[f"{prefix}/by_template/{template}/success_rate"] = float(t["success_rate"])
    return out


def scene_label(scene: str) -> str:
    """A scene's name as a file name: a built-in name itself, a scene folder or file its last part."""
    return os.path.basename(os.path.normpath(scene))


def checkpoint_step(run: str, which: str) -> int | None:
    """The step of the newest checkpoint in <run>/<which>/ (None when there is none)."""

    return max(checkpoint_steps(os.path.join(run, which)), default=None)


def eval_targets(run: str | None, scene: str | None, out: str | None, which: str) -> tuple[str, str | None]:
    """(scene, report path) of `jaxnav eval`, checked before any episode is driven.

    The scene defaults to the one the run trained on (office-real without a run, or when the run's data
    came from several scenes, which must then be named); the report to <run>/eval/<scene>-<which>.json."""

    scene = run_scene(run, scene)
    if out is None and run is not None:
        out = os.path.join(run, "eval", f"{scene_label(scene)}-{which}.json")
    if out is not None:
        if os.path.isdir(out) or out.endswith(os.sep):
            example = os.path.join(out, "eval.json")
            raise ArgumentError(f"--out {out} is a folder; name the report's file (e.g. {example})")
        folder = os.path.dirname(os.path.abspath(out))
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as e:
            raise ArgumentError(f"--out {out}: cannot make its folder ({e.strerror})") from e
        if not os.access(folder, os.W_OK):
            raise ArgumentError(f"--out {out}: its folder {folder} is not writable")
    return scene, out


def track_report(report: dict[str, Any], config: EvalConfig) -> str:
    """Log the report to config.run's tracker (config.logger, else the one the run trained with), at the
    step of the checkpoint evaluated. Returns the logger used ("none": nothing logged)."""

    with open(os.path.join(config.run, "config.json")) as f:
        stored = json.load(f)
    kind = check_logger(config.logger or stored.get("train_config", {}).get("logger", "none"))
    if kind == "none":
        return kind
    name = f"eval-{scene_label(config.scene)}-{config.which}"
    tracker = open_eval_tracker(kind, config.run, name, {**stored, "eval": dataclasses.asdict(config)})
    tracker.log_summary(report_scalars(report), report["run"]["step"] or 0)
    tracker.close()
    return kind


def draw_episodes(config: EvalConfig, report: dict[str, Any], folder: str, agent: str = "policy") -> list[str]:
    """For the first episode of each task template: the decisions (state image beside the softmax)
    and the trajectory on the map, replayed from its seed (episodes are deterministic). Returns paths."""

    os.makedirs(folder, exist_ok=True)
    env, actor = make_env(config.scene), make_agent(agent, config)
    firsts = {}
    for r in report["records"][agent]:
        firsts.setdefault(r["template"], r["seed"])
    paths = []
    for template, seed in sorted(firsts.items()):
        r = run_episode(env, actor, seed, keep_frames=True)
        outcome = "success" if r["success"] else "failure"
        stem = os.path.join(folder, f"{agent}_{template}_seed{seed}")
        chosen = [c["index"] for c in r["choices"]]
        probabilities = [c["probabilities"] for c in r["choices"]]
        plot_decisions(r["frames"], probabilities, chosen, r["option_names"], r["prompt"], stem + "_decisions.png")
        title = f"{r['prompt']}\n{agent}: {' -> '.join(c['option'] for c in r['choices'])} ({outcome})"
        plot_trajectory(env.scene, env.world.grid, r["trajectory"], title, stem + "_trajectory.png")
        paths += [stem + "_decisions.png", stem + "_trajectory.png"]
    return paths
