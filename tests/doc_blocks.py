"""The shell lines the README and the docs show, for the tests that run them as written."""

import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def bash_lines(page: str, section: str | None = None) -> list[str]:
    """Each line of the page's ```bash blocks (continuations joined); with `section` (a heading), of the
    first block after it only."""
    text = open(os.path.join(ROOT, page)).read()
    blocks = re.findall(r"```bash\n(.*?)```", text.split(section, 1)[1] if section else text, re.S)
    return [x for b in (blocks[:1] if section else blocks) for x in b.replace("\\\n", " ").splitlines()]
