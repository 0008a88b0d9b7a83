"""The encoder families jaxnav knows, by HF's model_type. Each is defined whole in its own module;
a new family is one module ending in its `ModelKind`, and one entry here."""

from jaxnav.encoders.flava import FLAVA
from jaxnav.encoders.kind import ModelKind
from jaxnav.encoders.vilt import VILT

KINDS: dict[str, ModelKind] = {kind.name: kind for kind in (VILT, FLAVA)}
