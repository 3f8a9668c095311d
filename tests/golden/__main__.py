"""Store the golden outputs of every case whose current version label has none:
``python -m tests.golden [--overwrite CASE ...]`` (from the repository root).

An existing version's file is kept: outputs that change under the same label are
what tests/test_golden_solvers.py catches (bump the solver's VERSION instead).
``--overwrite`` replaces a file on purpose (an unversioned component's intended
change, or a case's inputs changed), and says what it replaced.
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

from jcps.core.files import atomic_write_bytes
from jcps.experiment import provenance, solver_code
from tests import golden


def record(case: str, seed: int) -> dict:
    """The golden record of ``case``: inputs, float32 outputs and their float64 gap."""
    module, make_inputs, _ = golden.CASES[case]
    inputs = make_inputs(np.random.default_rng(seed))
    out32, out64 = golden.compute(case, inputs), golden.compute(case, inputs, "float64")
    gap = {}
    for k, v in out32.items():
        if v.dtype.kind == "f":
            scale = max(float(np.max(np.abs(out64[k]), initial=0.0)), 1e-30)
            gap[k] = float(np.max(np.abs(v.astype(np.float64) - out64[k]), initial=0.0)) / scale
    return {
        "case": case,
        "component": module,
        "version": golden.version(case),
        "sha256": solver_code.current(module)["sha256"],  # the code that made it
        "made_on": {"cpu": provenance.host_cpu(), **provenance.package_versions()},
        # max |float32 − float64| / max |float64| per output: float32 rounding's reach
        "float64_gap": gap,
        "inputs": {k: golden._encode(v) for k, v in inputs.items()},
        "outputs": {k: golden._encode(v) for k, v in out32.items()},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.golden", description=__doc__)
    ap.add_argument("--overwrite", nargs="*", default=[], choices=sorted(golden.CASES))
    args = ap.parse_args(argv)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    import jax

    jax.config.update("jax_enable_x64", True)  # the float64 twin that sizes the tolerance
    for seed, case in enumerate(golden.CASES):
        label = golden.version(case)
        f = golden.path(case, label)
        if f.exists() and case not in args.overwrite:
            print(f"{f.name}: kept")
            continue
        rec = record(case, seed)
        worst = max(rec["float64_gap"].values(), default=0.0)
        atomic_write_bytes(f, (json.dumps(rec, indent=1) + "\n").encode())
        print(f"{f.name}: written (float32 vs float64: at most {worst:.2g} of an output's scale)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
