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


def _tables(text: str) -> set[str]:
    """The body rows of every Markdown table in text (header and rule rows left out)."""
    lines, rows = text.splitlines(), set()
    for i, line in enumerate(lines):
        if line.startswith("|") and i >= 2 and lines[i - 1].startswith("|") and any(c.isdigit() for c in line):
            rows.add(line.strip())
    return rows


def test_no_result_is_copied_into_a_page_by_hand():
    """A result's rows live in experiments/results/ (or are rendered from its JSON); a docs page or the
    README includes them, and the README's generated tables are the ones tools/docs_pages.py writes."""
    results = set()
    for name in os.listdir(os.path.join(ROOT, "experiments", "results")):
        if name.endswith(".md"):
            results |= _tables(open(os.path.join(ROOT, "experiments", "results", name)).read())
    tools = runpy.run_path(os.path.join(ROOT, "tools", "docs_pages.py"))
    for stem, render in tools["TABLES"].items():
        with open(os.path.join(ROOT, "experiments", "results", f"{stem}.json")) as f:
            results |= _tables(render(__import__("json").load(f)))
    pages = [os.path.join(ROOT, "README.md")]
    for folder, _, files in os.walk(os.path.join(ROOT, "docs")):
        if os.path.basename(folder) != "results":  # docs/results/ is generated
            pages += [os.path.join(folder, f) for f in files if f.endswith(".md")]
    readme = open(os.path.join(ROOT, "README.md")).read()
    generated = [readme[readme.index(start) : readme.index(end)] for (start, end), _ in tools["README_BLOCKS"].values()]
    for page in pages:
        text = open(page).read()
        for block in generated if page.endswith("README.md") else []:
            text = text.replace(block, "")
        copied = _tables(text) & results
        assert not copied, (page, sorted(copied)[:3])
    assert tools["readme_with_tables"](readme) == readme  # the README's tables are up to date


def test_no_two_pages_share_an_address():
    """mkdocs builds docs/x.md and docs/x/index.md to the same x/index.html, one silently lost."""
    docs = os.path.join(ROOT, "docs")
    addresses = {}
    for folder, _, files in os.walk(docs):
        for f in files:
            if f.endswith(".md"):
                rel = os.path.relpath(os.path.join(folder, f), docs)[: -len(".md")]
                address = rel[: -len("index")].rstrip("/") if rel.endswith("index") else rel
                assert address not in addresses, (addresses.get(address), rel)
                addresses[address] = rel


def test_the_settings_table_has_a_row_per_result_sorted_with_each_seeds_gain(tmp_path):
    """One README block from every JSON a pattern matches: a row per pretraining setting, ordered by
    objectives (the most first), steps and lr; a result from before its JSON named objectives or lr
    counts as the defaults'."""
    import json

    tools = runpy.run_path(os.path.join(ROOT, "tools", "docs_pages.py"))

    def result(steps, lr, objectives, pretrained):
        runs = [{"seed": s, "pretrain_s": 10.0 * (s + 1), "random": {"one_word": 1.0, "order": 2.0},
                 "pretrained": {"one_word": p, "order": 2 * p}} for s, p in enumerate(pretrained)]  # fmt: skip
        gain = {k: sum(r["pretrained"][k] / r["random"][k] for r in runs) / len(runs) for k in ("one_word", "order")}
        summary = {"pretrained": {"one_word": (0.5, 0.1), "order": (1.0, 0.2), "linear": (0.9, 0.05)}}
        if steps == 300:  # the closed-loop run
            summary["pretrained"] |= {"overall": (0.6, 0.05), "unconditional": (0.75, 0.1), "conditional": (0.5, 0.25)}
            summary["random"] = {"one_word": (1.0, 0.0), "overall": (0.7, 0.15)}
        out = {"steps": steps, "seeds": [0, 1], "runs": runs, "gain": gain, "summary": summary}
        return out | ({"lr": lr, "objectives": objectives} if objectives else {})

    for name, r in {"quick": result(300, None, None, [0.4, 0.6]),
                    "quick_itm_steps100_lr0.001": result(100, 1e-3, ["itm"], [2.0, 3.0]),
                    "quick_mlm-itm_steps100": result(100, 3e-4, ["mlm", "itm"], [1.0, 0.5])}.items():  # fmt: skip
        (tmp_path / f"pretrain_in_domain_{name}.json").write_text(json.dumps(r))
    (tmp_path / "pretrain_in_domain_tiny.json").write_text("{}")  # another size: not matched
    table = tools["settings_table"](tools["read_results"](str(tmp_path), "pretrain_in_domain_quick*"))
    rows = table.splitlines()[2:]
    assert [r.split(" | ")[:3] for r in rows] == [
        ["| mlm, itm, pooled_text", "300", "0.0003"], ["| mlm, itm", "100", "0.0003"], ["| itm", "100", "0.001"]
    ]  # fmt: skip
    assert "(0.5x, 0.4x)" in rows[0] and "(0.8x, 0.5x)" in rows[1] and "(2.5x, 2.0x)" in rows[2]
    assert rows[2].endswith("| 0.90 +- 0.05 |  |  |  |  | 15 (min 10) |")  # probe only: no closed loop
    closed = "| 0.60 +- 0.05 | 0.75 +- 0.10 | 0.50 +- 0.25 | 0.70 +- 0.15 |"  # the random encoder's last
    assert rows[0].endswith(f"| 0.90 +- 0.05 {closed} 15 (min 10) |")
