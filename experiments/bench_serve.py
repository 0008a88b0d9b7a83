"""The policy server's costs: a decision's round trip beside the same decision in-process, and many
robots at once with and without batching their encoder calls.

    python experiments/bench_serve.py           # random:vilt-small (the demo's encoder), 16 robots
    python experiments/bench_serve.py --quick   # vilt-tiny, 4 robots (the suite runs this)

It collects office-virtual episodes and trains a small run on them (or takes --run), then serves it twice
(`--max-batch 16` and `--max-batch 1`) in child processes on localhost. Round trips alternate with
in-process decisions (encoder + Decoder step, as `jaxnav eval` takes them) on the same state images;
the robots' rounds alternate between the two servers, and each robot's choices are checked against its
own in-process run (no crossed or lost sessions). Writes experiments/results/bench_serve{,_quick}.{json,md}.
"""

import argparse
import os
import platform
import tempfile
import threading
import time

import numpy as np
from common import save_json, save_table

from jaxnav.client import EOS, PolicyClient
from jaxnav.serve.process import ServerProcess


def build_run(folder: str, encoder: str, episodes: int) -> str:
    from common import train_fresh

    from jaxnav.data.episodes import collect

    data = os.path.join(folder, "data")
    collect("office-virtual", episodes, data, seed=0, progress=False)
    run = os.path.join(folder, "run")
    train_fresh(run, data=(data,), encoder=encoder, epochs=20, warmup=2, layers=2, d_model=64, heads=4)
    return run


def state_bank(data: str, n: int) -> list[tuple[str, list[np.ndarray]]]:
    """(prompt, state images) per episode of a dataset, each cycled to n decisions."""
    from jaxnav.data.episodes import read_dataset

    out = []
    for e in read_dataset(data).episodes:
        states = [np.asarray(e.image(t)) for t in range(len(e.actions))]
        out.append((e.prompt, (states * n)[:n]))
    return out


def in_process(policy, names, option_tokens, prompt, states):
    """The choices and each decision's wall time, taken as `jaxnav eval` takes them."""
    decoder = policy.decoder(option_tokens)
    choices, ms = [], []
    for state in states:
        t0 = time.perf_counter()
        logits = np.asarray(decoder.observe(policy.embed([state], [prompt])[0]))
        k = int(np.argmax(logits))
        decoder.act(k)
        ms.append(1e3 * (time.perf_counter() - t0))
        choices.append([*names, EOS][k])
        if k == len(names):
            break
    return choices, ms


def round_trip(server, policy, names, option_tokens, bank, repeats):
    """Alternating in-process and remote episodes on the same states: their decision times."""
    local, remote = [], []
    with PolicyClient(server.url) as client:
        for r in range(repeats):
            prompt, states = bank[r % len(bank)]
            choices, ms = in_process(policy, names, option_tokens, prompt, states)
            local += ms
            client.start(prompt, names)
            for state, want in zip(states, choices, strict=False):
                t0 = time.perf_counter()
                d = client.decide(state_image=state)
                remote.append(1e3 * (time.perf_counter() - t0))
                assert d.choice == want, (d.choice, want)
                if d.done:
                    break
            if not d.done:
                client.end()
    return local, remote


def robots(server, names, jobs, wants):
    """len(jobs) robots deciding at once: (decisions per second, each decision's latency in ms)."""
    latencies: list[float] = []
    errors: list[BaseException] = []
    barrier = threading.Barrier(len(jobs) + 1)

    def robot(i):
        try:
            with PolicyClient(server.url) as client:
                client.start(jobs[i][0], names)
                barrier.wait()
                got = []
                for state in jobs[i][1]:
                    t0 = time.perf_counter()
                    d = client.decide(state_image=state)
                    latencies.append(1e3 * (time.perf_counter() - t0))
                    got.append(d.choice)
                    if d.done:
                        break
                assert got == wants[i], f"robot {i}: {got} != {wants[i]}"  # its own session's choices
        except BaseException as e:
            errors.append(e)
            barrier.abort()

    threads = [threading.Thread(target=robot, args=(i,)) for i in range(len(jobs))]
    for t in threads:
        t.start()
    try:
        barrier.wait()
    except threading.BrokenBarrierError:
        for t in threads:
            t.join()
        raise errors[0] from None
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    if errors:
        raise errors[0]
    return len(latencies) / wall, latencies


def encoder_ceiling(policy, bank, n, repeats=5):
    """The encoder alone, n states at batch n against one at a time (interleaved): the most batching can
    gain on this machine."""
    states = [s for _, ss in bank for s in ss][:n]
    prompts = [p for p, ss in bank for _ in ss][:n]
    policy.embed(states, prompts), [policy.embed([s], [p]) for s, p in zip(states, prompts, strict=True)]
    together, apart = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        policy.embed(states, prompts)
        together.append(1e3 * (time.perf_counter() - t0))
        t0 = time.perf_counter()
        for s, p in zip(states, prompts, strict=True):
            policy.embed([s], [p])
        apart.append(1e3 * (time.perf_counter() - t0))
    return {"batch_ms": stats(together), "one_by_one_ms": stats(apart),
            "ceiling": float(np.median(apart) / np.median(together))}  # fmt: skip


def server_batches(url):
    with PolicyClient(url) as c:
        s = c.request({"type": "stats"})
    return s["batches"], s["mean_batch"] * s["batches"], s["largest_batch"]


def stats(ms: list[float]) -> dict:
    return {"n": len(ms), "min": float(np.min(ms)), "median": float(np.median(ms)), "p99": float(np.percentile(ms, 99))}


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--run", help="a run of office-virtual to serve (default: collect and train one)")
    p.add_argument("--quick", action="store_true", help="vilt-tiny, 4 robots, fewer repeats")
    args = p.parse_args(argv)
    encoder = "random:vilt-tiny" if args.quick else "random:vilt-small"
    n_robots, decisions, repeats, rounds = (4, 3, 4, 2) if args.quick else (16, 8, 30, 3)
    from jaxnav.train.trained import TrainedPolicy

    with tempfile.TemporaryDirectory() as tmp:
        run = args.run or build_run(tmp, encoder, 6)
        from jaxnav.train.checkpoint import load_run_meta

        data = load_run_meta(run)["data"][0]["path"]
        bank = state_bank(data, decisions)
        policy = TrainedPolicy(run, "last")
        with ServerProcess(run) as batched, ServerProcess(run, "--max-batch", "1") as single:
            with PolicyClient(batched.url) as c:
                names = list(c.metadata["waypoints"])
            from jaxnav.sim import make_env

            option_tokens = policy.embed_options(make_env("office-virtual").options)
            # Untimed first passes: every prompt's text bucket compiled, in this process and in the servers.
            round_trip(batched, policy, names, option_tokens, bank, len(bank))
            local, remote = round_trip(batched, policy, names, option_tokens, bank, repeats)
            jobs = [bank[i % len(bank)] for i in range(n_robots)]
            wants = [in_process(policy, names, option_tokens, *job)[0] for job in jobs]
            robots(batched, names, jobs, wants), robots(single, names, jobs, wants)  # warm both
            before = server_batches(batched.url)
            many = {"batched": [], "single": []}
            for _ in range(rounds):  # interleaved rounds
                for name, server in (("batched", batched), ("single", single)):
                    many[name].append(robots(server, names, jobs, wants))
            after = server_batches(batched.url)
            batches = {"batches": after[0] - before[0], "mean_batch": (after[1] - before[1]) / (after[0] - before[0]),
                       "largest_batch": after[2]}  # fmt: skip
        ceiling = encoder_ceiling(policy, bank, n_robots)
    report = summarize(encoder, local, remote, many, batches, n_robots)
    report["encoder_alone"] = ceiling
    write(report, "bench_serve_quick" if args.quick else "bench_serve")
    return report


def summarize(encoder, local, remote, many, batches, n_robots):
    rates = {k: [r for r, _ in v] for k, v in many.items()}
    lat = {k: [ms for _, m in v for ms in m] for k, v in many.items()}
    return {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "encoder": encoder,
        "round_trip": {"in_process_ms": stats(local), "server_ms": stats(remote),
                       "overhead_median_ms": float(np.median(remote) - np.median(local))},  # fmt: skip
        "robots": n_robots,
        "many": {k: {"decisions_per_s": {"min": min(rates[k]), "median": float(np.median(rates[k]))},
                     "latency_ms": stats(lat[k])} for k in many},  # fmt: skip
        "batching_speedup_median": float(np.median(rates["batched"]) / np.median(rates["single"])),
        "server_batches": batches,  # of the batched server, in the measured rounds
    }


def write(report, name):
    rt, m = report["round_trip"], report["many"]
    lines = [
        f"Machine: {report['machine']}; encoder {report['encoder']}; server and clients on localhost.",
        "",
        "| one decision | min (ms) | median (ms) | p99 (ms) |",
        "|---|---|---|---|",
        *[f"| {label} | {s['min']:.1f} | {s['median']:.1f} | {s['p99']:.1f} |"
          for label, s in (("in-process", rt["in_process_ms"]), ("through the server", rt["server_ms"]))],
        "",
        f"Round trip over in-process (medians): {rt['overhead_median_ms']:+.1f} ms (target: within 5 ms; "
        f"{'met' if rt['overhead_median_ms'] <= 5 else 'missed'}).",
        "",
        f"| {report['robots']} robots at once | decisions/s (min, median) | latency median (ms) | p99 (ms) |",
        "|---|---|---|---|",
        *[f"| {k} | {m[k]['decisions_per_s']['min']:.1f}, {m[k]['decisions_per_s']['median']:.1f} | "
          f"{m[k]['latency_ms']['median']:.1f} | {m[k]['latency_ms']['p99']:.1f} |" for k in ("batched", "single")],
        "",
        f"Batching: {report['batching_speedup_median']:.2f}x the decisions per second (medians; target: at least "
        f"2x, {'met' if report['batching_speedup_median'] >= 2 else 'missed'}); in the measured "
        f"rounds the batched server encoded {report['server_batches']['mean_batch']:.1f} decisions a call on "
        f"average (largest {report['server_batches']['largest_batch']}).",
        "",
        f"The encoder alone, {report['robots']} states: at batch {report['robots']} "
        f"{report['encoder_alone']['batch_ms']['median']:.0f} ms, one at a time "
        f"{report['encoder_alone']['one_by_one_ms']['median']:.0f} ms (medians): batching can gain at most "
        f"{report['encoder_alone']['ceiling']:.2f}x on this machine.",
    ]  # fmt: skip
    save_table(name, lines)
    save_json(name, report)


if __name__ == "__main__":
    main()
