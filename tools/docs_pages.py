"""Writes the docs' generated pages (run by `make docs` before mkdocs builds): the results pages from
experiments/results/, and the changelog from CHANGELOG.md.

Each experiment script writes its numbers as JSON and its table as Markdown beside them; this copies
those tables and their pictures into docs/results/ (ignored by git: the results folder is the one
source) and writes an index naming every result, so no number is ever copied into the docs by hand.

    python tools/docs_pages.py            # then: mkdocs build --strict
"""

from __future__ import annotations

import json
import os
import shutil
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "experiments", "results")
OUT = os.path.join(ROOT, "docs", "results")


def title(path: str) -> str:
    """The first Markdown heading of a table file, else its name."""
    with open(path) as f:
        for line in f:
            if line.startswith("#"):
                return line.lstrip("#").strip()
    return os.path.splitext(os.path.basename(path))[0]


def json_page(path: str) -> str:
    """A page for a result that has no table of its own: its JSON, pretty-printed."""
    with open(path) as f:
        data = json.load(f)
    name = os.path.splitext(os.path.basename(path))[0]
    body = json.dumps(data, indent=1)
    if len(body) > 20_000:
        body = body[:20_000] + "\n... (cut; the whole file is experiments/results/" + os.path.basename(path) + ")"
    return f"# {name}\n\nThe numbers `experiments/results/{name}.json` holds.\n\n```json\n{body}\n```\n"


def main(results: str = RESULTS, out: str = OUT, changelog: str = os.path.join(ROOT, "docs", "changelog.md")) -> int:
    """Write the results pages of `results` into `out` (made afresh) and CHANGELOG.md to `changelog`."""
    if os.path.isdir(out):
        shutil.rmtree(out)
    os.makedirs(out)
    names = sorted(os.listdir(results))
    rows = []
    for name in names:
        stem, ext = os.path.splitext(name)
        source = os.path.join(results, name)
        if ext == ".png":
            shutil.copyfile(source, os.path.join(out, name))
        elif ext == ".md":
            text = open(source).read()
            pictures = [p for p in names if p.startswith(stem) and p.endswith(".png")]
            text += "".join(f"\n![{p}]({p})\n" for p in pictures)
            with open(os.path.join(out, name), "w") as f:
                f.write(text if text.startswith("#") else f"# {stem}\n\n{text}")
            rows.append((stem, title(source), name))
        elif ext == ".json" and f"{stem}.md" not in names:
            with open(os.path.join(out, f"{stem}.md"), "w") as f:
                f.write(json_page(source))
            rows.append((stem, f"{stem} (JSON)", f"{stem}.md"))
        elif ext == ".txt":
            with open(os.path.join(out, f"{stem}_printout.md"), "w") as f:
                f.write(f"# {stem}\n\n```\n{open(source).read()}\n```\n")
            rows.append((stem, f"{stem} (printout)", f"{stem}_printout.md"))
    shutil.copyfile(os.path.join(ROOT, "CHANGELOG.md"), changelog)
    index = ["# Results", "", "Every page here is generated from `experiments/results/` by `tools/docs_pages.py`.", ""]
    index += [f"- [{heading}]({page}) (`{stem}`)" for stem, heading, page in rows]
    with open(os.path.join(out, "index.md"), "w") as f:
        f.write("\n".join(index) + "\n")
    print(f"{len(rows)} results pages in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
