"""Writing files so that a reader never sees half of one (write a temporary file, then rename it), and
reading the YAML and JSON-lines files users and runs leave, each problem naming the file."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from typing import IO, Any

from jaxnav.errors import FileError, one_line


def atomic_write(path: str, write: Callable[[IO[bytes]], Any]) -> None:
    """Call write(f) on a temporary binary file beside path, then rename it to path."""
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "wb") as f:
            write(f)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_json(path: str, obj: Any, indent: int = 1) -> None:
    atomic_write(path, lambda f: f.write(json.dumps(obj, indent=indent).encode()))


def write_text(path: str, text: str) -> None:
    atomic_write(path, lambda f: f.write(text.encode()))


def read_yaml(path: str, error: type[Exception], what: str, folder_file: str | None = None) -> tuple[Any, str]:
    """(document, path) of a YAML file; a folder stands for its `folder_file` (a scene folder's
    scene.yaml). A missing file or bad YAML raises `error` naming the file (`what` says which kind)."""
    import yaml


    if folder_file and os.path.isdir(path):
        path = os.path.join(path, folder_file)
    if not os.path.isfile(path):
        raise error(f"{what} not found: {path}")
    try:
        with open(path) as f:
            return yaml.safe_load(f), path
    except yaml.YAMLError as e:
        raise error(f"{path}: not valid YAML: {one_line(e)}") from e


def read_jsonl(path: str) -> list[dict[str, Any]]:
    """The rows of a JSON-lines log that is appended to (metrics.jsonl). A cut last line, which a kill
    while appending leaves, is dropped with a warning (its row is written again when the work it
    records is redone); a bad line before the last is a FileError naming the line."""
    import warnings


    if not os.path.isfile(path):
        return []
    with open(path) as f:
        lines = [(n, line) for n, line in enumerate(f, 1) if line.strip()]
    rows = []
    for i, (n, line) in enumerate(lines):
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as e:
            if i < len(lines) - 1:
                raise FileError(f"{path}:{n}: not a JSON row ({e.msg}); the log is damaged before its end") from e
            warnings.warn(f"{path}:{n}: the last line was cut (a kill while writing); it is dropped", stacklevel=2)
    return rows
