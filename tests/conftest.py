"""Physics and gradient tests run in float64; float32 is tested in its own subprocess."""

import jax


jax.config.update("jax_enable_x64", True)
