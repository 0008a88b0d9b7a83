"""tools/docs_pages.py: every result file becomes a docs page or a picture on one, and the index links
each page; nothing of experiments/results/ is left out."""

import os
import re
import runpy

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_every_result_file_reaches_the_docs(tmp_path):
    main = runpy.run_path(os.path.join(ROOT, "tools", "docs_pages.py"))["main"]
    out = tmp_path / "results"
    assert main(out=str(out), changelog=str(tmp_path / "changelog.md")) == 0
    results = os.path.join(ROOT, "experiments", "results")
    names = os.listdir(results)
    index = (out / "index.md").read_text()
    linked = set(re.findall(r"\]\(([^)]+)\)", index))
    for name in names:
        stem, ext = os.path.splitext(name)
        if ext == ".png":
            assert (out / name).read_bytes() == open(os.path.join(results, name), "rb").read()
        elif ext == ".md" or (ext == ".json" and f"{stem}.md" not in names):
            assert f"{stem}.md" in linked, name
            assert (out / f"{stem}.md").read_text().startswith("# ")
        elif ext == ".txt":
            assert f"{stem}_printout.md" in linked, name
    assert all((out / page).is_file() for page in linked)
    assert (tmp_path / "changelog.md").read_text() == open(os.path.join(ROOT, "CHANGELOG.md")).read()
