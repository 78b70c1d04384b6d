"""Test configuration: float64 everywhere (the library never flips it at import; entry points do)."""

import os

import jax
from hypothesis import settings

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_platforms", "cpu")

# CI replays the same examples every run (a red build is then reproducible); locally every run
# explores new ones.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
