"""Each encoder family owns itself: its module ends with its ModelKind, and KINDS is built from them."""

from __future__ import annotations

import ast
import dataclasses
import pathlib

import jaxnav.encoders
from jaxnav.encoders import flava, vilt
from jaxnav.encoders.families import KINDS
from jaxnav.encoders.kind import ModelKind

PACKAGE = pathlib.Path(jaxnav.encoders.__file__).parent


def test_every_family_is_its_modules_last_word():
    assert KINDS == {"vilt": vilt.VILT, "flava": flava.FLAVA}
    for module in (vilt, flava):
        tree = ast.parse(pathlib.Path(module.__file__).read_text())
        last = tree.body[-1]
        assert isinstance(last, ast.Assign) and isinstance(last.value, ast.Call)
        assert last.value.func.id == "ModelKind" and all(k.arg for k in last.value.keywords)  # keywords only


def test_only_the_family_modules_name_a_family():
    """Nothing outside a family's module branches on its name (`kind == "vilt"`): the registry answers."""
    offenders = []
    own = {pathlib.Path(vilt.__file__), pathlib.Path(flava.__file__)}
    for path in sorted(set(PACKAGE.parent.rglob("*.py")) - own):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare) and any(
                isinstance(c, ast.Constant) and c.value in KINDS for c in node.comparators
            ):
                offenders.append(f"{path.relative_to(PACKAGE.parent.parent)}:{node.lineno}")
    assert not offenders, offenders


def test_a_kind_names_every_field_it_needs():
    required = [f.name for f in dataclasses.fields(ModelKind) if f.default is dataclasses.MISSING]
    for kind in KINDS.values():
        assert all(getattr(kind, name) is not None for name in required)
        assert kind.default_embedding in kind.embeddings
    assert all(kind.pretrain_model is not None for kind in KINDS.values())  # both pretrain (pretrain_heads)
