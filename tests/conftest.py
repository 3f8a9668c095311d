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

# JCPS_TEST_COMPILE_LOG=FILE: each test's tracing, lowering and XLA compilation seconds
# (JAX's monitoring events), one JSON line per test appended to FILE (every xdist
# worker appends its own lines): where a cold suite's time goes.
if os.environ.get("JCPS_TEST_COMPILE_LOG"):
    import json
    import time

    import pytest
    from jax import monitoring

    _compile_seconds: dict[str, float] = {}

    def _record(event: str, seconds: float, **_) -> None:
        if event.startswith("/jax/core/compile/"):
            name = event.rsplit("/", 1)[1]
            _compile_seconds[name] = _compile_seconds.get(name, 0.0) + seconds

    monitoring.register_event_duration_secs_listener(_record)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        _compile_seconds.clear()
        t0 = time.perf_counter()
        yield
        row = {"test": item.nodeid, "wall": time.perf_counter() - t0, **_compile_seconds}
        with open(os.environ["JCPS_TEST_COMPILE_LOG"], "a") as f:
            f.write(json.dumps(row) + "\n")
