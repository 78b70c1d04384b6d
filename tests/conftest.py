"""Test configuration: float64 everywhere (the library never flips it at import; entry points do)."""

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_platforms", "cpu")
