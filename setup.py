"""Builds coevolve's one compiled part, the episode loop (coevolve/world/_bullet.c); everything
else is in pyproject.toml.

The extension is optional: where no C compiler is present the install goes on without it, and
episodes run the Python loop (coevolve/world/compiled.py says so, once per process).
"""

import hashlib
from pathlib import Path

from setuptools import Extension, setup

SOURCE = Path("coevolve/world/_bullet.c")

setup(ext_modules=[Extension(
    "coevolve.world._bullet", [SOURCE.as_posix()], optional=True, libraries=["dl", "m"],
    # the build knows its source, so a build older than the source is not used
    define_macros=[("SOURCE_DIGEST", f'"{hashlib.sha256(SOURCE.read_bytes()).hexdigest()}"')],
    # episode.py's arithmetic bit for bit: no fused multiply-adds, no built-in libm replacements
    extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-fno-builtin"],
)])
