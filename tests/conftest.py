"""Tests run on the CPU in float64 with strict dtype promotion (STYLE: Tests)."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
# Where a persistent compilation cache is set (make test sets .jax_cache), every
# compilation goes into it, not only those over JAX's default 1 s: most of the suite's
# time is many small compilations, which a warm cache then loads instead.
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)

# MuJoCo picks its OpenGL backend when first imported (test_arm.py imports it at
# collection): choose EGL now, where the user has not, so that test_render.py renders.
from jcps.paper import render  # noqa: E402

render.default_gl_backend()

# PUBSVE's native CPU kernel needs a C++ compiler (CI's machines have one). Without
# one, the XLA loop, chosen quietly: its warning would fail every test that fits V̂
# (pytest turns warnings into errors); tests/test_pubsve.py skips the kernel's tests.
from jcps.core.pubsve import sor_native  # noqa: E402

if sor_native._compiler() is None:
    os.environ["JCPS_NATIVE"] = "0"
