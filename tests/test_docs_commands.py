"""Every `jaxnav` command the README and the docs show parses as written with today's flags, and the
README's mission (its five commands) runs end to end, at a tiny size."""

from __future__ import annotations

import os
import re
import shlex

import pytest

from jaxnav.cli import build_parser, main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def shown_commands() -> list[tuple[str, list[str]]]:
    """(page, argv) of each `jaxnav ...` line in a ```bash block of README.md and docs/ (continuations
    joined, comments cut); lines with placeholders (<RUN>, ...) are left out."""
    pages = [os.path.join(ROOT, "README.md")]
    for folder, _, files in os.walk(os.path.join(ROOT, "docs")):
        if os.path.basename(folder) != "results":
            pages += sorted(os.path.join(folder, f) for f in files if f.endswith(".md"))
    found = []
    for page in pages:
        for block in re.findall(r"```bash\n(.*?)```", open(page).read(), re.S):
            for line in block.replace("\\\n", " ").splitlines():
                line = line.strip()
                if not line.startswith("jaxnav "):
                    continue
                words = shlex.split(line, comments=True)
                if any("<" in w or w in ("...", "[...]") for w in words):
                    continue
                found.append((os.path.relpath(page, ROOT), words[1:]))
    return found


def test_every_shown_command_parses(capsys):
    commands = shown_commands()
    assert len(commands) >= 30  # the README and the guides show this many
    parser = build_parser()
    refused = []
    for page, argv in commands:
        try:
            parser.parse_args(argv)
        except SystemExit:
            refused.append(f"{page}: jaxnav {' '.join(argv)}: {capsys.readouterr().err.strip().splitlines()[-1]}")
    assert not refused, "\n".join(refused)


def test_a_stale_flag_would_be_caught(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--data", "d", "--out", "r", "--n-layers", "3"])
    assert "--n-layers" in capsys.readouterr().err


def _mission() -> list[list[str]]:
    readme = open(os.path.join(ROOT, "README.md")).read()
    section = readme.split("## The mission in five commands", 1)[1]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    return [shlex.split(line, comments=True)[1:] for line in block.splitlines() if line.startswith("jaxnav ")]


TINY = {  # the README's sizes, made tiny: flag -> value
    "--episodes": "3",
    "--encoder": "random:vilt-tiny",
    "--workers": "1",
}


@pytest.mark.slow
def test_the_readmes_mission_runs(tmp_path, monkeypatch):
    """The five commands as the README writes them, in a fresh folder, with tiny sizes swapped in (and a
    short training); each exits 0 and leaves what the next one reads."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("JAXNAV_CACHE", str(tmp_path / "cache"))
    commands = _mission()
    assert [c[0] for c in commands] == ["collect", "encode", "train", "eval", "view"]
    for argv in commands:
        argv = [TINY.get(prev, word) for prev, word in zip(["", *argv[:-1]], argv, strict=True)]
        if argv[0] == "train":
            argv += ["--epochs", "2", "--warmup", "1", "--layers", "1", "--d-model", "16", "--heads", "2"]
        if argv[0] == "eval":
            argv += ["--no-pictures"]
        assert main(argv) == 0, argv
    assert os.path.getsize("episodes.rrd") > 0


HOUSE = os.path.join(ROOT, "..", "shared", "maps", "aws_small_house", "map.yaml")


@pytest.mark.slow
def test_the_your_building_guide_runs(tmp_path, monkeypatch):
    """docs/guides/your-building.md's commands on a real map, with two waypoints written where the
    guide has the user edit scene.yaml, and a tiny collection."""
    if not os.path.isfile(HOUSE):
        pytest.skip("../shared/maps is not beside this checkout")
    import yaml

    monkeypatch.chdir(tmp_path)
    guide = open(os.path.join(ROOT, "docs", "guides", "your-building.md")).read()
    lines = re.search(r"```bash\n(.*?)```", guide, re.S).group(1).splitlines()
    for line in lines:
        words = shlex.split(line, comments=True)
        if words[0] == "$EDITOR":  # the user's edit: two waypoints beside the start init chose
            doc = yaml.safe_load(open(words[1]))
            x, y, _ = doc["start"]
            doc["waypoints"] = [
                {"name": f"spot{i}", "description": f"the spot {i}", "pose": [x + dx, y, 0.0], "label": f"spot {i}"}
                for i, dx in enumerate((0.3, -0.3))
            ]
            yaml.safe_dump(doc, open(words[1], "w"), sort_keys=False)
            continue
        argv = [{"my_floor.yaml": HOUSE, "100": "2"}.get(w, w) for w in words[1:]]
        assert main(argv) == 0, argv
    assert os.path.isfile("scenes/lab/check.png")
    assert len(os.listdir("data/lab/episodes")) == 2
