import json
import os
import subprocess
import sys

import pytest

from jaxnav import enable_compilation_cache

# A fresh process: jax decides about its cache once per process, and this one's is the test session's.
PROGRAM = """
import json, sys
import jax, jax.numpy as jnp
hits = []
jax.monitoring.register_event_listener(
    lambda event, **kwargs: hits.append(event) if event == "/jax/compilation_cache/cache_hits" else None
)
if sys.argv[1] == "compile-first":  # a compile before the cache is turned on
    jax.jit(lambda x: x + 1)(jnp.ones(3)).block_until_ready()
from jaxnav import enable_compilation_cache
folder = enable_compilation_cache(min_compile_time_s=0)
jax.jit(lambda x: jnp.sin(x) @ x.T)(jnp.ones((8, 8))).block_until_ready()
print(json.dumps({"folder": folder, "hits": len(hits)}))
"""


def clean_env(**extra: str) -> dict[str, str]:
    """This environment without any cache setting (the session's own included), plus `extra`."""
    base = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_COMPILATION", "JAX_PERSISTENT", "JAXNAV_"))}
    return {**base, **extra}


def run(env: dict[str, str], mode: str = "plain") -> dict:
    out = subprocess.run(
        [sys.executable, "-c", PROGRAM, mode], env=clean_env(**env), capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_later_process_loads_what_an_earlier_one_compiled(tmp_path):
    folder = str(tmp_path / "xla")
    first = run({"JAXNAV_COMPILATION_CACHE": folder}, "compile-first")
    assert first == {"folder": folder, "hits": 0} and os.listdir(folder)
    assert run({"JAXNAV_COMPILATION_CACHE": folder}, "compile-first")["hits"] >= 1


@pytest.mark.slow
def test_off_turns_it_off_and_jaxs_own_folder_is_kept(tmp_path):
    off = run({"JAXNAV_COMPILATION_CACHE": "off", "XDG_CACHE_HOME": str(tmp_path)})
    assert off == {"folder": None, "hits": 0} and not os.listdir(tmp_path)
    jax_folder = str(tmp_path / "jax-own")
    kept = run({"JAX_COMPILATION_CACHE_DIR": jax_folder, "JAXNAV_COMPILATION_CACHE": str(tmp_path / "ours")})
    assert kept["folder"] == jax_folder and not os.path.exists(tmp_path / "ours")


@pytest.mark.slow
def test_the_default_folder_is_under_the_users_cache(tmp_path):
    assert run({"XDG_CACHE_HOME": str(tmp_path)})["folder"] == str(tmp_path / "jaxnav" / "xla")


def test_a_negative_threshold_is_an_error():
    with pytest.raises(ValueError, match="min_compile_time_s"):
        enable_compilation_cache(min_compile_time_s=-1)


@pytest.mark.slow
def test_the_command_runs_on_with_a_warning_when_the_cache_folder_cannot_be_made(tmp_path):
    pytest.importorskip("transformers")  # `encoder init` writes an HF model
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    proc = subprocess.run(
        [sys.executable, "-m", "jaxnav.cli", "encoder", "init", "--preset", "vilt-tiny", "--out", "enc"],
        env=clean_env(JAXNAV_COMPILATION_CACHE=str(blocker / "xla")),
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert "XLA compilation cache off" in proc.stderr and os.path.isdir(tmp_path / "enc")
