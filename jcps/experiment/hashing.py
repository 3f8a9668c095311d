"""What a stored result was computed with: the configuration hash of a (method,
update_every) configuration (the resolved config, the solvers' versions, the numerical
switches the backend resolves, the device count) and the schemes of hashes stored
before (``hash_status``), which decide whether ``--resume`` may keep a file and
whether ``--verify`` calls it current or stale (``verify_numerics``).

The hashes are part of the stored results: a change here that alters one makes every
stored file of that configuration stale.
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path

from jcps.experiment import config, results
from jcps.experiment.provenance import git_commit, resolved_git

# The traced values' defaults when hash scheme 2 began (a file leaves out what it
# leaves at its default, so its hash does not see a default). A default changed since
# is hashed for every configuration that leaves it at its default: a result computed
# with the old default is never resumed as one of the new.
HASHED_DEFAULTS = {
    "sigma0": 1.0,
    "ridge": 1e-4,  # 1e-10 since the defaults study (docs/tuning.md)
    "ridge_constant": 1.0,
    "epsilon": 1.0,
    "eta_min": 1e-8,
    "H": 100.0,
    "gamma": 0.0,
    "omega": 1.0,
    "svr_C": 1.0,
    "svr_epsilon": 0.1,
    "ducb_gamma": 0.99,
    "ducb_B": 10.0,
    "ducb_xi": 1e-4,
    "tau": 10.0,
    "continuous_width": 100.0,
}


# Settings added since hash scheme 2 began, with the value that does what the code did
# before they existed: hashed only where a configuration's value differs from it, so
# that an experiment file that pins the old behaviour keeps its stored hashes.
NEW_SETTINGS = {
    "eta_floor": "absolute",  # the C-REPS dual's η_min, in reward units (the paper's)
    "value_features": "policy",  # the dual's value baseline on the policy's features
}


def changed_defaults(exp: config.Experiment) -> dict:
    """What ``exp`` leaves to a default that differs from the one its hash scheme began
    with: traced values (``HASHED_DEFAULTS``; a value added since is hashed at its
    default) and settings added since (``NEW_SETTINGS``)."""
    from jcps.engine import schema

    explicit = set(exp.hyper) | set(exp.grid)
    out = {}
    for name, value in schema.flat_hyper(schema.make_hyper()).items():
        if name not in explicit and HASHED_DEFAULTS.get(name, None) != float(value):
            out[name] = float(value)
    comps, names = schema.components(), schema.flat_setting_names()
    for name, before in NEW_SETTINGS.items():
        group, field = names[name]
        default = getattr(comps[group].settings(), field)
        if name not in exp.algorithm and default != before:
            out[name] = default
    return out


def switches(exp: config.Experiment, backend: str, method: str | None = None) -> dict:
    """The numerical switches that ``exp`` leaves to the backend, resolved: PUBSVE's
    implementation (the Pallas kernel on GPUs, the XLA loop elsewhere, unless
    [algorithm] pubsve_impl or ``--pubsve-impl`` names one; for ``method``, only where
    its configuration fits PUBSVE) and the environment's own (the arm's simulator).
    Recorded in the manifest and part of the configuration hash."""
    from jcps import envs
    from jcps.core import pubsve

    out = {}
    if method is None or exp.static(method, exp.update_every[0]).needs_upper:
        out["pubsve_impl"] = exp.algorithm.get("pubsve_impl", pubsve.default_impl(backend))
    return out | envs.switches(exp.env, backend, **exp.env_kwargs)


def _config_hash(
    exp: config.Experiment,
    method: str,
    update_every: int,
    n_devices: int = 1,
    sw: dict | None = None,
) -> str:
    """What determines one configuration's arrays (not the profile's name): the
    resolved config (dtype included), the solvers' versions, the numerical switches
    ``sw`` (``switches``) and, where it is not 1, the device count (float32 runs
    vectorised for other shard shapes differ by rounding, which chaotic learning runs
    amplify; single-device hashes predate this key).

    ``sw=None`` gives the hash from before the switches were recorded (hash scheme
    1), which ``hash_status`` still accepts where they resolve as they did then. A
    user's ``module:function`` environment adds its ``envs.digest``."""
    from jcps import envs
    from jcps.engine import runner

    payload = exp.resolved() | {"method": method, "update_every": update_every}
    # An explicit [algorithm] pubsve_impl is hashed as a switch (the same arrays as the
    # default that resolves to it), not as a setting.
    payload["algorithm"] = {
        k: v
        for k, v in exp.algorithm.items()
        if k != "pubsve_impl" and not (k in NEW_SETTINGS and v == NEW_SETTINGS[k])
    }
    payload["numerics"] = runner.numerics(exp.static(method, update_every))
    defaults = changed_defaults(exp)
    if defaults:
        payload["defaults"] = defaults
    if n_devices != 1:
        payload["n_devices"] = n_devices
    if sw is not None:
        payload["switches"] = sw
    if envs.is_factory_name(exp.env):  # a user's task: its code and data too
        payload["env_digest"] = _env_digest(exp.env, json.dumps(exp.env_kwargs, sort_keys=True))
    payload.pop("profile")
    payload.pop("paper_scale")
    payload.pop("chosen_at")
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


@functools.lru_cache(maxsize=64)
def _env_digest(name: str, kwargs_json: str) -> str:
    """``envs.digest`` once per (environment, arguments) and process: a sweep hashes
    each of its configurations, and a user's factory may be slow to build."""
    from jcps import envs

    return envs.digest(name, **json.loads(kwargs_json))


def config_hash(exp: config.Experiment, method: str, ue: int, n_dev: int, backend: str) -> str:
    """The hash of a configuration computed on ``backend`` with its default switches."""
    return _config_hash(exp, method, ue, n_dev, switches(exp, backend, method))


def _platform(device_kind: str) -> str:
    """A manifest's device kind ("cpu", "NVIDIA H100 80GB HBM3") -> its backend."""
    return "cpu" if device_kind.lower() == "cpu" else "gpu"


def hash_status(
    exp: config.Experiment, method: str, ue: int, stored: str, n_dev: int, sw: dict, entry: dict
) -> tuple[str | None, dict | None]:
    """Whether a stored configuration file holds what this code computes with the
    switches ``sw``: ("current", sw) where its hash is today's; ("scheme 1",
    switches then) for a hash from before the switches were hashed, where they
    resolved as ``sw`` on the same kind of backend (``entry``'s device); else
    (None, None).

    A scheme-1 file used the backend's defaults: the arm's simulator by platform,
    PUBSVE's XLA loop on a CPU, and on a GPU the Pallas kernel unless the device
    script's probe had switched to the loop (unrecorded then: it is recorded so).
    """
    if stored == _config_hash(exp, method, ue, n_dev, sw):
        return "current", sw
    if stored != _config_hash(exp, method, ue, n_dev, None):
        return None, None
    if "pubsve_impl" in sw and "pubsve_impl" in exp.algorithm:  # chosen: not a default
        return None, None
    from jcps import envs

    written_on = _platform(entry.get("device", "cpu"))
    then = dict(sw) | envs.switches(exp.env, written_on, **exp.env_kwargs)
    if "pubsve_impl" in sw:
        then["pubsve_impl"] = "xla" if written_on == "cpu" else "unrecorded (GPU, hash scheme 1)"
    same = {k: v for k, v in then.items() if k != "pubsve_impl"} == {
        k: v for k, v in sw.items() if k != "pubsve_impl"
    }
    now_default = switches(exp, written_on, method).get("pubsve_impl")
    if same and sw.get("pubsve_impl") == now_default:
        return "scheme 1", then
    return None, None


def verify_numerics(exp: config.Experiment, out: str | Path) -> dict[str, bool]:
    """Check every configuration file of ``out`` against the current solvers: its stored
    config_hash is what the current code computes for it (``hash_status``, on the
    backend that wrote it) or it is not. The manifest's entries get ``numerics``
    (verified) or ``stale: true``, so that the report can say which results predate a
    solver change; a device sweep's git record is resolved to the commit that ran
    (``resolved_git``).

    Returns:
        {file name: whether it matches the current solvers}.
    """
    from jcps.engine import runner

    out = Path(out)
    manifest = results.load_json(out / "manifest.json")
    found = {}
    for method, ue in ((m, ue) for m in exp.methods for ue in exp.update_every):
        name = results.config_file(method, ue)
        if not (out / name).exists():
            continue
        stored = str(results.load_npz(out / name).get("config_hash"))
        entry = manifest.setdefault("configurations", {}).setdefault(name, {})
        n_dev = entry.get("device_count", manifest.get("device", {}).get("count", 1))
        entry.setdefault("device", manifest.get("device", {}).get("kind", "cpu"))
        written_on = _platform(entry["device"])
        # A scheme-2 file's own switches (e.g. --pubsve-impl xla), else the defaults.
        sw = entry.get("switches") if entry.get("hash_scheme") == 2 else None
        sw = sw or switches(exp, written_on, method)
        status, sw_then = hash_status(exp, method, ue, stored, n_dev, sw, entry)
        entry["stale"] = status is None
        if status:
            entry["numerics"] = runner.numerics(exp.static(method, ue))
            entry["numerics_verified"] = "config_hash recomputed with the current solvers"
            entry["hash_scheme"] = 2 if status == "current" else 1
            entry["switches"] = sw_then
        found[name] = status is not None
    manifest["git"] = resolved_git(manifest.get("git", {}))
    if "commit" in manifest["git"]:
        manifest["git_commit"] = git_commit(manifest["git"])
    _resolve_entries(manifest)
    results.save_json(out / "manifest.json", manifest)
    return found


def _resolve_entries(manifest: dict) -> None:
    """Each configuration's own ``git_commit`` (where its file was computed) follows
    the resolved record: an entry written by the recorded dirty tree names the clean
    commit that ran, and keeps what it said under ``git_commit_recorded``."""
    recorded = manifest["git"].get("recorded")
    if not recorded:
        return
    dirty = git_commit(recorded)
    for entry in manifest.get("configurations", {}).values():
        if entry.get("git_commit") == dirty:
            entry["git_commit_recorded"] = dirty
            entry["git_commit"] = manifest["git_commit"]
