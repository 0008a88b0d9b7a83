"""The `jaxnav` command: collect or import demonstrations, build or encode with an encoder, train, evaluate,
export, demo."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import warnings


def _collect(args: argparse.Namespace) -> int:
    from jaxnav.data.episodes import collect

    dataset = collect(args.scene, args.episodes, args.out, seed=args.seed, workers=args.workers)
    ok = sum(e.success for e in dataset.episodes)
    print(f"{len(dataset.episodes)} episodes of {dataset.scene} in {args.out} ({ok} judged successful by the expert)")
    return 0


def _encoder_init(args: argparse.Namespace) -> int:
    from jaxnav.encoders.random_init import write_random_encoder

    folder = write_random_encoder(args.preset, args.out, seed=args.seed)
    print(
        f"random-init {args.preset} (seed {args.seed}) written to {folder}; transformers loads it with from_pretrained"
    )
    return 0


def _encoder_probe(args: argparse.Namespace) -> int:
    from jaxnav.atomic import write_json
    from jaxnav.data.episodes import read_dataset
    from jaxnav.data.probe import probe_inputs
    from jaxnav.encoders import load_encoder
    from jaxnav.encoders.probe import format_probe, probe_encoder

    images, prompts = probe_inputs(read_dataset(args.data), args.images)
    report = probe_encoder(load_encoder(args.encoder, require_processor=True), images, prompts)
    print(f"token probe of {args.encoder} on {args.data}:\n{format_probe(report)}")
    if args.out:
        write_json(args.out, {"encoder": args.encoder, "data": args.data, **report.to_dict()})
        print(f"report in {args.out}")
    return 0


def _encoder_pretrain(args: argparse.Namespace) -> int:
    from jaxnav.data.episodes import read_dataset
    from jaxnav.data.pretrain_corpus import pretrain_pairs
    from jaxnav.encoders.pretrain import PretrainConfig
    from jaxnav.encoders.pretrain_run import pretrain_encoder
    from jaxnav.settings import from_flags

    cfg = from_flags(PretrainConfig, args, args.config_leaves)
    pairs = pretrain_pairs([read_dataset(path) for path in args.data.split(",")])
    folder = pretrain_encoder(pairs, cfg)
    print(
        f"pretrained {args.encoder} on {len(pairs)} image-text pairs: {folder} (load_encoder and transformers load it)"
    )
    return 0


def _encode(args: argparse.Namespace) -> int:
    from jaxnav.data.episodes import read_dataset
    from jaxnav.data.tokens import encode_dataset
    from jaxnav.encoders import load_encoder

    encoder = load_encoder(args.encoder, require_processor=True)
    for path in args.data.split(","):
        tokens = encode_dataset(read_dataset(path), encoder, args.cache, batch_size=args.batch_size)
        n = sum(len(s) for s in tokens.states)
        print(f"{path}: {len(tokens.options)} options and {n} states as {tokens.dim}-d tokens in {tokens.cache_dir}")
    return 0


def _train(args: argparse.Namespace) -> int:
    from jaxnav.settings import build, flags_named, given
    from jaxnav.train.config import RunConfig
    from jaxnav.train.demonstrations import train_on_demonstrations, training_memory
    from jaxnav.train.sharding import initialize_distributed

    initialize_distributed()  # a multi-host launch sets JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID

    values = given(args, args.config_leaves)
    with flags_named(RunConfig):
        cfg = RunConfig.from_file(args.config, **values) if args.config else build(RunConfig, values)
    if args.memory:
        from jaxnav.train.memory import format_memory, free_memory
        from jaxnav.train.sharding import data_mesh

        figures = training_memory(cfg)
        free, what = free_memory(list(data_mesh(cfg.train.devices).devices.flat))
        print(f"training step memory (XLA's analysis, per device) of {cfg.encoder}, {cfg.policy.n_layers} layers:")
        print(format_memory(figures))
        fits = "fits" if figures["total"] <= free else "does NOT fit"
        print(f"{fits}: {free / 2**20:.1f} MiB available a device ({what})")
        return 0
    result = train_on_demonstrations(cfg)
    last = result.fit.history[-1] if result.fit.history else {}
    train_acc, val_acc = (last.get(k, {}).get("step_accuracy", float("nan")) for k in ("train", "val"))
    print(
        f"run {cfg.out}: {result.train_episodes} train / {result.val_episodes} validation episodes "
        f"({result.excluded} unsuccessful left out); step accuracy {train_acc:.3f} train, {val_acc:.3f} validation"
    )
    return 0


def _eval(args: argparse.Namespace) -> int:
    from jaxnav.eval.closed_loop import (
        EvalConfig,
        draw_episodes,
        eval_targets,
        evaluate_closed_loop,
        format_report,
        save_report,
        scene_label,
        server_metadata,
        track_report,
        training_seed_overlap,
    )
    from jaxnav.settings import from_flags

    cfg = from_flags(EvalConfig, args, args.config_leaves)  # every flag checked before a run is read
    scene = args.scene  # None: the run's own (or the server's)
    if cfg.server and not scene and not cfg.run:
        scene = server_metadata(cfg.server, cfg.token_file)["scene"]  # the server's own scene
    scene, out = eval_targets(cfg.run, scene, args.out, cfg.which)  # before any episode is driven
    cfg = dataclasses.replace(cfg, scene=scene)
    if cfg.run:
        overlap = training_seed_overlap(cfg.run, scene, range(cfg.seed, cfg.seed + cfg.episodes))
        if overlap:
            warnings.warn(
                f"{len(overlap)} evaluation seeds ({overlap[:5]}...) also seeded training episodes of {scene}: "
                "the evaluation is not on held-out episodes; choose another --seed",
                stacklevel=1,
            )
    report = evaluate_closed_loop(cfg)
    if cfg.run:
        report["run"]["seed_overlap"] = overlap  # evaluation seeds that also seeded training episodes
    print(format_report(report))
    if out:
        save_report(report, out)
        print(f"report in {out}")
    if cfg.run and track_report(report, cfg) != "none":
        print(f"report logged to the run's {cfg.logger or 'own'} tracker")
    if not args.no_pictures and "policy" in cfg.agents and (cfg.run or args.pictures):
        folder = args.pictures or os.path.join(cfg.run, "pictures", scene_label(scene))
        paths = draw_episodes(cfg, report, folder)
        print(f"{len(paths)} pictures in {folder}")
    return 0


def _import_bag(args: argparse.Namespace) -> int:
    from jaxnav.data.rosbag import BagImportConfig, import_bags
    from jaxnav.settings import from_flags

    cfg = from_flags(BagImportConfig, args, args.config_leaves)
    print(import_bags(args.bags, args.map, args.waypoints, args.out, cfg).summary())
    return 0


def _import_hdf5(args: argparse.Namespace) -> int:
    from jaxnav.data.hdf5 import Hdf5ImportConfig, import_hdf5
    from jaxnav.settings import from_flags

    cfg = from_flags(Hdf5ImportConfig, args, args.config_leaves)
    print(import_hdf5(args.file, args.waypoints, args.out, cfg).summary())
    return 0


def _export(args: argparse.Namespace) -> int:
    from jaxnav.data.lerobot import export_lerobot

    print(f"{args.format} dataset written to {export_lerobot(args.data, args.out, fps=args.fps)}")
    return 0


def _record_bag(args: argparse.Namespace) -> int:
    from jaxnav.data.bag_recorder import record_bag

    episodes = record_bag(
        args.out, args.scene, args.episodes, args.seed, args.storage, args.image, args.pose_source, args.camera_size
    )
    print(f"{len(episodes)} expert episodes of {args.scene} recorded in {args.out} ({args.storage})")
    return 0


def _scene_init(args: argparse.Namespace) -> int:
    from jaxnav.sim.authoring import init_scene

    path = init_scene(args.map, args.out, args.name)
    print(f"{path} written: add waypoints (and objects, tasks), then `jaxnav scene check {args.out}`")
    return 0


def _scene_check(args: argparse.Namespace) -> int:
    from jaxnav.sim.authoring import check_scene
    from jaxnav.viz.pictures import plot_scene_check

    report = check_scene(args.scene)
    picture = plot_scene_check(report, args.picture) if report.scene is not None else None
    for problem in report.problems:
        print(f"problem: {problem}")
    verdict = "ready" if report.ok else f"{len(report.problems)} problems"
    print(verdict + (f"; picture {picture}" if picture else ""))
    return 0 if report.ok else 1


def _view(args: argparse.Namespace) -> int:
    from jaxnav.viz import view

    n = view(args.source, args.out, args.scene, args.map, args.agent, args.episodes, args.spawn)
    print(f"{n} episodes of {args.source} in {args.out} (open it with `rerun {args.out}`)")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from jaxnav.demo import DemoConfig, run_demo
    from jaxnav.settings import build_from_file, flags_named, given

    values = given(args, args.config_leaves)
    with flags_named(DemoConfig):
        cfg = build_from_file(DemoConfig, args.config, values) if args.config else DemoConfig.load(args.quick, **values)
    run_demo(cfg)
    return 0


def _serve(args: argparse.Namespace) -> int:
    import asyncio
    import signal

    from jaxnav.serve.config import ServeConfig, require_serving_extra
    from jaxnav.settings import from_flags

    config = from_flags(ServeConfig, args, args.config_leaves)
    require_serving_extra()
    from jaxnav.serve.server import PolicyServer

    server = PolicyServer(config)

    async def run() -> None:
        loop = asyncio.get_running_loop()
        stop = loop.create_future()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, lambda: stop.done() or stop.set_result(None))

        def ready(port: int) -> None:
            where = f"ws://{config.host}:{port}"
            print(f"jaxnav serve: listening on {where} ({server.scene_name}, {config.run})", flush=True)

        await server.serve(ready, stop)

    asyncio.run(run())
    return 0


def _ros_bridge(args: argparse.Namespace) -> int:
    from jaxnav.serve.ros_bridge import run

    return run(args)


def at_least(low: int):
    """An argparse type: an integer >= low, refused at parse time (argparse names the flag, exit 2)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low:
            wanted = "a positive integer" if low == 1 else f"an integer >= {low}"
            raise argparse.ArgumentTypeError(f"must be {wanted}, got {text!r}")
        return value

    return parse


def image_size(text: str) -> tuple[int, int]:
    """An argparse type: WxH in pixels, both positive."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.isdigit() and int(p) > 0 for p in parts):
        raise argparse.ArgumentTypeError(f"must be WIDTHxHEIGHT in pixels (e.g. 224x112), got {text!r}")
    return int(parts[0]), int(parts[1])


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(command_of(argv)).parse_args(argv)
    from jaxnav.compile_cache import enable_compilation_cache

    try:  # compiled programs outlive the command ($JAXNAV_COMPILATION_CACHE=off: not)
        enable_compilation_cache()
    except OSError as e:  # an unwritable cache folder must not stop the command
        warnings.warn(f"XLA compilation cache off: {e}", stacklevel=1)
    return run_command(args)


def command_of(argv: list[str]) -> str:
    """The subcommand argv names ("" when none does): the only global flag, --debug, takes no value."""
    return next((a for a in argv if not a.startswith("-")), "")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The `jaxnav` command's parser: every subcommand and its flags (the CLI's argument table).

    With `command`, only that subcommand gets its flags (the others keep their help line): the settings
    behind the flags live beside the code that runs them, and importing every one (JAX, transformers,
    torch) would cost a `jaxnav collect` or a `jaxnav --help` seconds. None builds every one."""
    from jaxnav.settings import add_flags

    def full(name: str) -> bool:
        return command is None or command == name

    parser = argparse.ArgumentParser(prog="jaxnav", description=__doc__)
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (or JAXNAV_DEBUG=1)")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="the whole loop: collect, build an encoder, encode, train, evaluate")
    if full("demo"):
        from jaxnav.demo import DemoConfig

        demo.add_argument("--quick", action="store_true", help="the smoke-test sizes (jaxnav/configs/demo_quick.yaml)")
        demo.add_argument("--config", help="a YAML/JSON file of DemoConfig settings (default jaxnav/configs/demo.yaml)")
        demo.set_defaults(func=_demo, config_leaves=add_flags(demo, DemoConfig))

    collect = sub.add_parser("collect", help="collect expert demonstrations in closed loop (resumable)")
    collect.add_argument("--scene", default="office-real")
    collect.add_argument("--episodes", type=at_least(1), required=True)
    collect.add_argument("--out", required=True)
    collect.add_argument("--seed", type=at_least(0), default=0)
    collect.add_argument("--workers", type=at_least(1), default=1)
    collect.set_defaults(func=_collect)

    def add_import(p: argparse.ArgumentParser, config: str) -> None:
        from jaxnav.data.hdf5 import Hdf5ImportConfig
        from jaxnav.data.rosbag import BagImportConfig

        p.add_argument("--waypoints", required=True, help="WAYPOINTS.yaml (the scene file's format) or a scene.yaml")
        p.add_argument("--out", required=True, help="the dataset folder to write (resumable)")
        p.set_defaults(config_leaves=add_flags(p, {"bag": BagImportConfig, "hdf5": Hdf5ImportConfig}[config]))

    bag = sub.add_parser("import-bag", help="ROS 1 / ROS 2 bags of a teleoperated robot -> a dataset")
    bag.add_argument("bags", nargs="+", help=".bag files, or ROS 2 bag folders (sqlite3 or mcap)")
    bag.add_argument("--map", required=True, help="the map_server map.yaml the robot was localised on")
    if full("import-bag"):
        add_import(bag, "bag")
    bag.set_defaults(func=_import_bag)

    h5 = sub.add_parser("import-hdf5", help="the paper's HDF5 recordings -> a dataset")
    h5.add_argument("file")
    if full("import-hdf5"):
        add_import(h5, "hdf5")
    h5.set_defaults(func=_import_hdf5)

    export = sub.add_parser("export", help="write a dataset in another ecosystem's layout")
    export.add_argument("--format", choices=["lerobot"], required=True)
    export.add_argument("--data", required=True)
    export.add_argument("--out", required=True)
    export.add_argument("--fps", type=at_least(1), default=1, help="decisions per second stated in the metadata")
    export.set_defaults(func=_export)

    record = sub.add_parser("record-bag", help="record simulated expert episodes as a ROS bag (to try import-bag)")
    record.add_argument("--scene", default="office-real")
    record.add_argument("--episodes", type=at_least(1), default=10)
    record.add_argument("--seed", type=at_least(0), default=0)
    record.add_argument("--out", required=True, help="a new .bag file, or a ROS 2 bag folder")
    record.add_argument("--storage", choices=["ros1", "sqlite3", "mcap"], default="ros1")
    record.add_argument("--image", choices=["raw", "compressed", "jpeg"], default="raw")
    record.add_argument("--pose-source", choices=["amcl", "odom"], default="amcl")
    record.add_argument("--camera-size", type=image_size, default=(224, 112), help="WxH the camera publishes")
    record.set_defaults(func=_record_bag)

    scene = sub.add_parser("scene", help="a scene of your own building: init from a map, check before collecting")
    scene_sub = scene.add_subparsers(dest="scene_command", required=True)
    scene_init = scene_sub.add_parser("init", help="write scene.yaml (a start, no waypoints) beside a copy of the map")
    scene_init.add_argument("--map", required=True, help="a map_server map.yaml")
    scene_init.add_argument("--out", required=True, help="the scene folder to create")
    scene_init.add_argument("--name", help="the scene's name (default: the folder's)")
    scene_init.set_defaults(func=_scene_init)
    scene_check = scene_sub.add_parser("check", help="validate a scene and draw it; exit 1 when anything is wrong")
    scene_check.add_argument("scene", help="a scene folder or scene.yaml")
    scene_check.add_argument("--picture", help="where to draw it (default <scene>/check.png)")
    scene_check.set_defaults(func=_scene_check)

    encoder = sub.add_parser("encoder", help="encoder tools")
    encoder_sub = encoder.add_subparsers(dest="encoder_command", required=True)
    init = encoder_sub.add_parser("init", help="write a random-init encoder folder that transformers loads")
    init.add_argument("--preset", required=True)
    init.add_argument("--out", required=True)
    init.add_argument("--seed", type=at_least(0), default=0)
    init.set_defaults(func=_encoder_init)
    probe = encoder_sub.add_parser("probe", help="how much of the prompt the encoder's token holds (no training)")
    probe.add_argument("--data", required=True, help="a dataset folder: its state images and prompts")
    probe.add_argument("--encoder", required=True, help="random:<preset>[:<seed>], a folder or a hub id")
    probe.add_argument("--images", type=at_least(2), default=16, help="state images, spread over the episodes")
    probe.add_argument("--out", help="write the report (JSON) here")
    probe.set_defaults(func=_encoder_probe)
    pretrain = encoder_sub.add_parser("pretrain", help="self-supervised in-domain pretraining on datasets' pairs")
    pretrain.add_argument("--data", required=True, help="dataset folder(s), comma-separated")
    if full("encoder"):
        from jaxnav.encoders.pretrain import PretrainConfig

        pretrain.set_defaults(config_leaves=add_flags(pretrain, PretrainConfig, required=("out",)))
    pretrain.set_defaults(func=_encoder_pretrain)

    encode = sub.add_parser("encode", help="encode a dataset's states and options once (cached)")
    encode.add_argument("--data", required=True, help="dataset folder(s), comma-separated")
    encode.add_argument("--encoder", required=True, help="random:<preset>[:<seed>], a folder or a hub id")
    encode.add_argument("--cache", default=None, help="cache folder (default: <data>/tokens)")
    encode.add_argument("--batch-size", type=at_least(1), default=16)
    encode.set_defaults(func=_encode)

    train = sub.add_parser(
        "train",
        help="train the policy on demonstrations (behaviour cloning)",
        description="Every RunConfig field is a flag: sections by their dotted path (--policy.n_layers), "
        "with the short names kept as aliases (--layers).",
    )
    train.add_argument("--config", help="a YAML/JSON file of RunConfig settings (nested, dotted or short names); "
                       "flags override it")  # fmt: skip
    train.add_argument("--memory", action="store_true", help="print XLA's memory analysis of the step; no training")
    if full("train"):
        from jaxnav.train.config import RunConfig

        train.set_defaults(config_leaves=add_flags(train, RunConfig, required=("out",)))
    train.set_defaults(func=_train)

    ev = sub.add_parser("eval", help="closed-loop evaluation of a run beside a random policy and the expert")
    if full("eval"):
        from jaxnav.eval.closed_loop import EvalConfig

        ev.set_defaults(config_leaves=add_flags(ev, EvalConfig))
    ev.add_argument(
        "--out", help="the report (JSON), one line per episode beside it (default <run>/eval/<scene>-<which>.json)"
    )
    ev.add_argument(
        "--pictures", help="folder for the decision and trajectory pictures (default <run>/pictures/<scene>)"
    )
    ev.add_argument("--no-pictures", action="store_true", help="skip the pictures (they replay one episode a template)")
    ev.set_defaults(func=_eval)

    serve = sub.add_parser("serve", help="a trained run's policy over websockets, for robots and the simulator")
    if full("serve"):
        from jaxnav.serve.config import ServeConfig

        serve.set_defaults(config_leaves=add_flags(serve, ServeConfig, required=("run",)))
    serve.set_defaults(func=_serve)

    bridge = sub.add_parser("ros-bridge", help="a ROS 1 node: the server's decisions as move_base goals (robot side)")
    from jaxnav.serve.ros_bridge import add_arguments

    add_arguments(bridge)
    bridge.set_defaults(func=_ros_bridge)

    view = sub.add_parser("view", help="a dataset's or an evaluation's episodes as a Rerun recording (.rrd)")
    view.add_argument("source", help="a dataset folder, or the .episodes.jsonl `jaxnav eval --out` writes")
    view.add_argument("--out", required=True, help="the .rrd file to write")
    view.add_argument("--scene", help="the scene (default: the dataset's, or the evaluation report's)")
    view.add_argument("--map", help="a map_server map.yaml to draw instead of the scene's (imported bags)")
    view.add_argument("--agent", default="policy", help="which agent's evaluation episodes (default policy)")
    view.add_argument("--episodes", type=at_least(1), help="only the first N episodes")
    view.add_argument("--spawn", action="store_true", help="open the Rerun viewer on the file (needs a display)")
    view.set_defaults(func=_view)
    return parser


def run_command(args: argparse.Namespace) -> int:
    """args.func(args); a user's mistake (jaxnav's errors, and the OSError and ValueError beneath them)
    becomes one line on stderr and exit 1 (2 for a bad argument), the traceback only with --debug."""
    from jaxnav.errors import exit_code, one_line

    name = " ".join(
        part for part in (args.command, getattr(args, "encoder_command", None), getattr(args, "scene_command", None))
        if part
    )  # fmt: skip
    try:
        return args.func(args)
    except (ValueError, OSError) as e:
        if args.debug or os.environ.get("JAXNAV_DEBUG") == "1":
            raise
        print(f"jaxnav {name}: error: {one_line(e)}", file=sys.stderr)
        return exit_code(e)
    except KeyboardInterrupt:
        print(f"jaxnav {name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
