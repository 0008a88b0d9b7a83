"""Does the frozen token hold what a new waypoint needs? Held-out place names, found by a linear map.

    python experiments/name_retrieval.py --quick   # random and in-domain vilt-small, office-real: minutes
    python experiments/name_retrieval.py --tiny    # seconds-long, for the test suite

No head drives to a waypoint it never trained on (experiments/dynamic_vocabulary.py). This asks whether
the encoder's tokens are the reason. For N place names (dynamic_vocabulary.INVENTED, the desk and the
shelf), each name gets a state token ("Go to the <name>." over several camera frames of the
collection) and an option token (one of the collection's waypoint images with a sentence naming it).
Leaving one name out at a time, a ridge regression from state tokens to option tokens is fitted on the
other names; the held-out name's state tokens, mapped, must be nearest (cosine) to its own option among
all N ("retrieval", chance 1/N), and nearer to it than to the same image under another name ("against
the same image": the match is read from the text, not the picture). "raw cosine" is the same
retrieval with no map. Writes experiments/results/name_retrieval_<size>.{md,json}.
"""

import argparse
import dataclasses
import os
from typing import Any

import numpy as np
from common import experiment_size, in_domain_encoder, save_json, save_table, size_flags
from dynamic_vocabulary import INVENTED, PLACES

from jaxnav.data.episodes import Dataset, collect, read_dataset

NAMES = (*INVENTED, "desk", "shelf")


@dataclasses.dataclass(frozen=True)
class Size:
    """One size of the experiment (its values: jaxnav/configs/experiments/name_retrieval.yaml)."""

    encoder: str  # random:<preset>, a folder or a hub id
    episodes: int  # office-real episodes collected (the frames, the waypoint images, the in-domain corpus)
    frames: int  # camera frames each name's prompt is encoded over
    ridge: float  # the ridge penalty of the state -> option map (on standardized tokens)
    pretrain: dict[str, Any] | None = None  # PretrainConfig settings of the in-domain arm (None: no such arm)


def name_tokens(encoder: Any, dataset: Dataset, frames: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    """(state tokens [N, F, d], option tokens [N, d], decoys [N, d]) of NAMES: each name's prompt over
    `frames` first frames of seeded episodes; its option is waypoint image n (cycling) with sentence
    PLACES[n] (cycling); its decoy is the same image and sentence naming name n + 1."""
    rng = np.random.default_rng(seed)
    images = [dataset.episodes[i].image(0) for i in rng.choice(len(dataset.episodes), frames, replace=False)]
    states = np.stack([np.asarray(encoder.embed(images, [f"Go to the {n}."] * frames)) for n in NAMES])
    pictures = [dataset.options[i % len(dataset.options)].image() for i in range(len(NAMES))]

    def sentences(shift: int) -> list[str]:
        return [PLACES[i % len(PLACES)].format(NAMES[(i + shift) % len(NAMES)]) for i in range(len(NAMES))]

    return states, np.asarray(encoder.embed(pictures, sentences(0))), np.asarray(encoder.embed(pictures, sentences(1)))


def retrieval(states: np.ndarray, options: np.ndarray, decoys: np.ndarray, ridge: float) -> dict[str, float]:
    """Leave-one-name-out: the fraction of a held-out name's frames whose mapped state token is nearest
    its own option (among all), nearer its option than its decoy, and nearest with no map (raw cosine);
    tokens standardized by the statistics of all states and of all options. states [N, F, d]."""
    n, frames, d = states.shape
    flat = states.reshape(-1, d)
    s = (states - flat.mean(0)) / (flat.std(0) + 1e-6)
    mean, std = options.mean(0), options.std(0) + 1e-6
    o, decoy = (options - mean) / std, (decoys - mean) / std
    found = {"retrieval": 0.0, "against the same image": 0.0, "raw cosine": 0.0}
    for held in range(n):
        rest = [i for i in range(n) if i != held]
        x, y = s[rest].reshape(-1, d), np.repeat(o[rest], frames, axis=0)
        mapped = s[held] @ np.linalg.solve(x.T @ x + ridge * np.eye(d), x.T @ y)  # [F, d]
        found["retrieval"] += np.mean(np.argmax(cosine(mapped, o), axis=1) == held)
        found["against the same image"] += np.mean(
            cosine(mapped, o[held : held + 1])[:, 0] > cosine(mapped, decoy[held : held + 1])[:, 0]
        )
        found["raw cosine"] += np.mean(np.argmax(cosine(s[held], o), axis=1) == held)
    return {k: float(v / n) for k, v in found.items()}


def cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[A, B] cosine similarities of rows."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    return a @ (b / np.linalg.norm(b, axis=-1, keepdims=True)).T


def main() -> None:
    from jaxnav.encoders import load_encoder

    parser = argparse.ArgumentParser()
    size_flags(parser, "name_retrieval")
    parser.add_argument("--data", help="an office-real collection (default: collect the size's episodes)")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "checkpoints", "names"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    size, sized = experiment_size("name_retrieval", Size, args)
    data = args.data or os.path.join(args.out, "data", "office-real")
    if not args.data:
        collect("office-real", sized.episodes, data, seed=0, workers=args.workers, progress=False)
    dataset = read_dataset(data)
    dataset = dataclasses.replace(dataset, episodes=dataset.episodes[: sized.episodes])
    arms = {"random": sized.encoder}
    if sized.pretrain is not None:
        folder = os.path.join(args.out, "encoder-in-domain")
        arms["in-domain"] = in_domain_encoder(sized.encoder, [data], folder, sized.pretrain, sized.episodes)
    rows = []
    for arm, weights in arms.items():
        tokens = name_tokens(load_encoder(weights), dataset, sized.frames)
        rows.append({"encoder": arm, **retrieval(*tokens, sized.ridge)})
        print(rows[-1], flush=True)
    setting = {
        "scene": "office-real",
        "encoder": sized.encoder,
        "in-domain pretraining": sized.pretrain,
        "episodes": sized.episodes,
        "names": len(NAMES),
        "frames": sized.frames,
        "ridge": sized.ridge,
    }
    save_json(f"name_retrieval_{size}", {"setting": setting, "rows": rows})
    save_table(f"name_retrieval_{size}", table(rows, setting))


def table(rows: list[dict], setting: dict) -> list[str]:
    keys = ("retrieval", "against the same image", "raw cosine")
    lines = ["| encoder | " + " | ".join(keys) + " |", "|---|" + "---|" * len(keys)]
    lines += [f"| {r['encoder']} | " + " | ".join(f"{r[k]:.2f}" for k in keys) + " |" for r in rows]
    text = "; ".join(f"{k}: {v}" for k, v in setting.items())
    return [*lines, "", f"Held-out names found, leave-one-name-out (chance {1 / len(NAMES):.2f}). Setting: {text}."]


if __name__ == "__main__":
    main()
