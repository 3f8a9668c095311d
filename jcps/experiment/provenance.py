"""Where a result comes from: the code (git commit, dirty tree, the commit a device
sweep ran), the packages' versions and the host's processor, as a sweep records them
in its manifest; and the text that the report and the figures make of a manifest's
record (``provenance``, ``provenance_line``).

Plain Python: importing this module does not import JAX (the figures read it).
"""

from __future__ import annotations

import hashlib
import os
import platform
import subprocess
from collections import Counter
from importlib import metadata
from pathlib import Path

from jcps.experiment.solver_code import changes, configuration_code  # noqa: F401  (the sweep's)


def _git(*args: str) -> str:
    out = subprocess.run(
        ["git", *args], capture_output=True, text=True, check=True, cwd=Path(__file__).parent
    )
    return out.stdout


def git_provenance() -> dict:
    """The code a sweep runs: commit, whether files outside ``results/`` differ from it
    (changed tracked files and untracked, not ignored ones), and the SHA-256 of that
    diff (results folders change while sweeps write into them: they do not count).

    Returns ``{"commit": ..., "dirty": bool, "diff_sha256": str | None, "dirty_files":
    [...]}``; ``commit`` is "unknown" outside a git checkout.
    """
    try:
        top = _git("rev-parse", "--show-toplevel").strip()
        commit = _git("-C", top, "rev-parse", "HEAD").strip()
        outside = ("--", ".", ":(exclude)results")
        files = _git("-C", top, "diff", "HEAD", "--name-only", "-z", *outside).split("\0")
        untracked = _git("-C", top, "ls-files", "-z", "--others", "--exclude-standard", *outside)
        files, untracked = [f for f in files if f], [f for f in untracked.split("\0") if f]
        diff = _git("-C", top, "diff", "HEAD", *outside) if files else ""
        for name in untracked:  # new files count too: their names and contents
            path = Path(top) / name  # a link (to a folder, say) by its target
            if path.is_symlink():
                data = os.fsencode(os.readlink(path))
            elif path.is_dir():  # a nested repository ("sub/"): its name only
                data = b""
            else:
                data = path.read_bytes()
            diff += f"\n{name}\n" + hashlib.sha256(data).hexdigest()
        files += untracked
    except (OSError, subprocess.CalledProcessError):
        return {"commit": "unknown", "dirty": None, "diff_sha256": None, "dirty_files": []}
    return {
        "commit": commit,
        "dirty": bool(files),
        "diff_sha256": hashlib.sha256(diff.encode()).hexdigest() if files else None,
        "dirty_files": files[:50],
    }


def git_commit(git: dict) -> str:
    """The manifest's one-line form: the commit, "-dirty" where code differed from it."""
    return git["commit"] + ("-dirty" if git["dirty"] else "")


def resolve_commit(git: dict) -> str | None:
    """The commit whose code a "dirty" sweep ran, where one is known here.

    The device machines copy the working tree with a ``.git`` from the session's
    start, so a sweep there records that older commit as dirty, with the SHA-256 of
    ``git diff`` against it. A descendant X of the recorded commit whose ``git diff
    C X`` (outside ``results/``) has that same hash is the code that ran, exactly
    (and no untracked file was counted). Returns X, or None.
    """
    commit, sha = git.get("commit"), git.get("diff_sha256")
    files = git.get("dirty_files") or []
    if not (git.get("dirty") and commit and sha):
        return None
    try:
        top = _git("rev-parse", "--show-toplevel").strip()
        tracked = set(_git("-C", top, "diff", "--name-only", "-z", commit, "HEAD").split("\0"))
        if not set(files) <= tracked:  # an untracked file or a change never committed
            return None
        candidates = _git("-C", top, "rev-list", "--ancestry-path", f"{commit}..HEAD").split()
        # Files the recorded commit lacks were untracked there: the record holds their
        # names and contents' hashes after the diff of the others (``git_state``).
        known = set(_git("-C", top, "ls-tree", "-r", "-z", "--name-only", commit).split("\0"))
        new = sorted(f for f in files if f not in known)
        for x in candidates:
            try:
                if _recorded_diff(top, commit, x, new) == sha:
                    return x
            except subprocess.CalledProcessError:  # x lacks one of the new files
                continue
    except (OSError, subprocess.CalledProcessError):
        return None
    return None


def _recorded_diff(top: str, commit: str, x: str, new: list[str]) -> str:
    """What ``git_state`` would have hashed for the code of ``x`` on a checkout of
    ``commit``: the diff of the tracked files, then each new file's name and hash."""
    outside = ["--", ".", ":(exclude)results", *(f":(exclude){f}" for f in new)]
    changed = _git("-C", top, "diff", "--name-only", commit, x, *outside).strip()
    diff = _git("-C", top, "diff", commit, x, *outside) if changed else ""
    for name in new:
        data = subprocess.run(
            ["git", "-C", top, "show", f"{x}:{name}"], capture_output=True, check=True
        ).stdout
        diff += f"\n{name}\n" + hashlib.sha256(data).hexdigest()
    return hashlib.sha256(diff.encode()).hexdigest()


def resolved_git(git: dict) -> dict:
    """``git`` (a manifest's record), or, where ``resolve_commit`` finds the commit
    that ran, the record of that clean commit, with what the sweep saw kept under
    ``recorded``."""
    resolved = resolve_commit(git)
    if not resolved:
        return git
    return {
        "commit": resolved,
        "dirty": False,
        "diff_sha256": None,
        "dirty_files": [],
        "recorded": git,
        "resolved_how": f"the recorded diff_sha256 is that of git diff {git['commit'][:10]} "
        f"{resolved[:10]} -- . ':(exclude)results' (files new since, by name and content hash)",
    }


def package_versions() -> dict[str, str]:
    """Python's and the numerical packages' versions (those installed)."""
    out = {"python": platform.python_version()}
    for pkg in ("jax", "jaxlib", "numpy", "scipy", "mujoco", "mujoco-mjx"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def host_cpu() -> str:
    """The host's processor: model, family and model numbers, widest vector
    instructions and cache size, e.g. "AMD EPYC (family 26, model 2), avx512f, 1024 KB".

    Runs are bit-identical only on the same kind of processor (docs/sweeps.md,
    "What the same means"): XLA's CPU code and its kernels' blocking depend on it."""
    info: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if not key and info:  # the first processor's block is enough
                    break
                info.setdefault(key, value.strip())
    except OSError:
        pass
    model = info.get("model name") or platform.processor() or platform.machine()
    if "cpu family" in info:
        model += f" (family {info['cpu family']}, model {info.get('model', '?')})"
    elif "CPU part" in info:  # Arm: no model name; the implementer and part identify it
        model += f" (implementer {info.get('CPU implementer', '?')}, part {info['CPU part']})"
    flags = set((info.get("flags") or info.get("Features") or "").split())
    widest = ("avx512f", "avx2", "avx", "sse4_2", "sve2", "sve", "asimd")
    isa = next((x for x in widest if x in flags), None)
    parts = [model, isa, info.get("cache size")]
    return ", ".join(p for p in parts if p)


# The file name of ``computed_manifest``'s record: not "manifest.json", which the tools
# that read every results folder below a root (jcps report's summary, jcps plot) take
# for a sweep's.
COMPUTED_MANIFEST = "provenance.json"


def run_record() -> dict:
    """What a timing file's numbers come from (``jcps.paper.reproduce``'s, the
    benchmarks'): the code (``git_provenance``), the packages' versions, and the
    machine: JAX's devices (platform, kind, count), the host's name and processor.
    Imports JAX when called."""
    import jax

    return {
        "git": git_provenance(),
        "versions": package_versions(),
        "device": device_record(jax.devices()),
    }


def device_record(devices, **extra) -> dict:
    """JAX's ``devices`` as a manifest records them: platform, kind and count, then
    ``extra`` (a sweep's process count), the host's name and its processor."""
    return {
        "platform": devices[0].platform,
        "kind": devices[0].device_kind,
        "count": len(devices),
        **extra,
        "host": platform.node(),
        "cpu": host_cpu(),
    }


def computed_manifest(config: dict, solvers: list[str], device: dict) -> dict:
    """The manifest of a result computed outside a sweep (Fig. 1's illustration): the
    same record of code, packages, host and solver code as a sweep's.

    Args:
        config: what was computed, with which settings (``"kind"`` names it).
        solvers: the components it calls (``"jcps.core.pubsve"``, ...), whose version
            labels and code digests are recorded.
        device: ``{"platform", "kind"}`` of the JAX device it ran on.
    """
    import socket

    from jcps.experiment import solver_code

    git = git_provenance()
    code = {
        "scheme": solver_code.scheme(),
        "digests": solver_code.digests(solver_code.closure(solvers)),
    }
    return {
        "config": config,
        "git_commit": git_commit(git),
        "git": git,
        "versions": package_versions(),
        "device": dict(device, host=socket.gethostname(), cpu=host_cpu()),
        "numerics": {  # the version labels of the solvers called (the sweep's "numerics")
            n.rpartition(".")[2]: code["digests"][n]["version"] for n in solvers
        },
        "solver_code": code,
    }


def computed_provenance(manifest: dict | None) -> dict:
    """``computed_manifest``'s record as the report states it (None: no manifest)."""
    if manifest is None:
        return {"kind": "computed", "recorded": False}
    git = manifest.get("git", {})
    return {
        "kind": "computed",
        "recorded": True,
        "what": manifest["config"].get("kind", "computed"),
        "dtype": manifest["config"].get("dtype"),
        "devices": [manifest.get("device", {}).get("kind", "unknown")],
        "cpu": manifest.get("device", {}).get("cpu", "unrecorded"),
        "versions": {k: v for k, v in manifest.get("versions", {}).items() if k == "jax"},
        "solvers": [", ".join(f"{k} {v}" for k, v in sorted(manifest["numerics"].items()))],
        "solver_code": code_changes([manifest]),
        "commit": git.get("commit", manifest.get("git_commit")),
        "dirty": git.get("dirty"),
        "diff_sha256": git.get("diff_sha256"),
    }


def computed_line(p: dict) -> str:
    """``computed_provenance`` in words."""
    if not p["recorded"]:
        return "no manifest: code, machine and solver versions unrecorded"
    parts = [p["what"] + (f", {p['dtype']}" if p.get("dtype") else "")]
    parts += [", ".join(p["devices"]) + f" ({p['cpu']})"]
    parts += [", ".join(f"{k} {v}" for k, v in p["versions"].items())]
    parts += ["solvers " + "; ".join(p["solvers"]), code_note(p["solver_code"])]
    return "; ".join([*parts, commit_note(p)])


# --- a manifest's record, as the report and the figures state it ---


def provenance(manifest: dict) -> dict:
    """Where the arrays come from: profile, scale, machine, versions, solvers, commit."""
    cfg = manifest["config"]
    git = manifest.get("git")
    commit = manifest.get("git_commit", "unknown")
    if git is None:  # manifests before the "git" record: the commit line only
        git = {"commit": commit.removesuffix("-dirty"), "dirty": commit.endswith("-dirty")}
    confs = manifest.get("configurations", {})
    n_expected = len(cfg["methods"]) * len(cfg["grid"]["update_every"])
    numerics = {}
    for name, entry in confs.items():
        numerics[name] = entry.get("numerics")
    solvers = sorted(
        {
            # the solvers' versions ("creps", "svr", "ccmaes"), not their settings
            ", ".join(f"{k} {v}" for k, v in sorted(n.items()) if "_" not in k)
            for n in numerics.values()
            if n
        }
    )
    devices = sorted({str(e.get("device", "unknown")) for e in confs.values()})
    code = code_changes(confs.values())
    stale = sorted(name for name, e in confs.items() if e.get("stale"))
    versions = manifest.get("versions", {})
    env_params = manifest.get("env_params", {})
    simulator = env_params.get("simulator")
    if simulator is None and cfg["env"] == "arm":
        simulator = "unrecorded (mjx on GPUs, c on CPUs by default)"
    return {
        "profile": cfg["profile"],
        "paper_scale": bool(cfg.get("paper_scale")),
        "n_runs": cfg["n_runs"],
        "n_episodes": cfg["n_episodes"],
        "dtype": cfg.get("dtype"),
        "devices": devices,
        "device_count": manifest.get("device", {}).get("count"),
        "versions": {k: versions[k] for k in ("jax", "mujoco", "mujoco-mjx") if k in versions},
        "simulator": simulator,
        "solvers": solvers or ["unrecorded"],
        "solvers_complete": bool(numerics) and all(numerics.values()),
        "solver_code": code,  # digests recorded then vs the code here (solver_code.changes)
        "commit": git.get("commit"),
        "dirty": git.get("dirty"),
        "diff_sha256": git.get("diff_sha256"),
        # a device sweep's older .git plus a diff, matched to ``commit`` by sweep --verify
        "recorded_commit": git.get("recorded", {}).get("commit"),
        "configurations": f"{len(confs)} of {n_expected}",
        # per configuration (recorded since 2026-12-19): the commit and processor of
        # the sweep that wrote its file; a resumed folder mixes them
        "written_at": dict(
            Counter(_short(e.get("git_commit", "unrecorded")) for e in confs.values())
        ),
        "written_on": dict(Counter(e.get("cpu", "unrecorded") for e in confs.values())),
        "stale": stale,  # files whose config_hash predates the current solvers
    }


def code_changes(entries) -> dict:
    """What the configurations' recorded solver code (``solver_code`` of each manifest
    entry) says against the code here: ``{"recorded": files with digests,
    "unrecorded": files without (written before they were recorded), "changed":
    {"core.pubsve (same version label 2)": files, ...}}``."""
    out = {"recorded": 0, "unrecorded": 0, "changed": Counter()}
    for entry in entries:
        found = changes(entry.get("solver_code"))
        if found is None:
            out["unrecorded"] += 1
            continue
        out["recorded"] += 1
        out["changed"].update(found)
    out["changed"] = dict(out["changed"])
    return out


def code_note(code: dict | None) -> str:
    """The provenance's words on the solver code: "solver code changed since:
    core.pubsve (same version label 2) (4 of 6 files)", "solver code as recorded
    (digests of 6 files)" or "solver code not recorded" (informational: a changed
    digest is changed code, not necessarily changed results)."""
    if not code or not code.get("recorded"):
        return "solver code not recorded"
    n, missing = code["recorded"], code.get("unrecorded", 0)
    total = n + missing
    if code.get("changed"):
        listed = [f"{k} ({v} of {_files(total)})" for k, v in code["changed"].items()]
        note = "solver code changed since: " + ", ".join(listed)
    else:
        note = f"solver code as recorded (digests of {_files(n)})"
    return note + (f"; not recorded for {_files(missing)}" if missing else "")


def _files(n: int) -> str:
    return f"{n} file" + "s" * (n != 1)


def _short(commit: str) -> str:
    """A manifest's "<sha>[-dirty]" as ten hex digits, keeping the suffix."""
    dirty = commit.endswith("-dirty")
    return commit.removesuffix("-dirty")[:10] + ("-dirty" if dirty else "")


def written_note(p: dict) -> str | None:
    """Where the folder's files were computed, where that is more than the manifest's
    (last sweep's) commit says: "files written at X (4), Y (2); on AMD EPYC, avx512f
    (6)", or that the files predate the record."""
    at, on = dict(p.get("written_at", {})), dict(p.get("written_on", {}))
    if not at and not on:  # no configurations yet
        return None
    n_at, n_on = at.pop("unrecorded", 0), on.pop("unrecorded", 0)
    if not at and not on:
        return (
            f"each file's commit and processor unrecorded ({n_at} files written before they were)"
        )
    commit = _short(str(p.get("commit")) + ("-dirty" if p.get("dirty") else ""))
    parts = []
    if set(at) != {commit} or n_at:
        listed = [f"{k} ({n})" for k, n in at.items()] + [f"unrecorded ({n_at})"] * bool(n_at)
        parts.append("files written at " + ", ".join(listed))
    listed = [f"{k} ({n})" for k, n in on.items()] + [f"unrecorded ({n_on})"] * bool(n_on)
    parts.append("on " + ", ".join(listed))
    return "; ".join(parts)


def commit_note(p: dict, width: int = 10) -> str:
    """ "commit X (clean)", "(dirty tree, diff sha256 …)" or "(tree unknown)", from
    ``provenance``."""
    tree = {True: "dirty tree", False: "clean", None: "tree unknown"}[p["dirty"]]
    if p.get("diff_sha256"):
        tree += f", diff sha256 {p['diff_sha256'][:12]}"
    if p.get("recorded_commit"):
        tree += f"; recorded as {str(p['recorded_commit'])[:width]} + its diff"
    return f"commit {str(p['commit'])[:width]} ({tree})"


def provenance_line(p: dict) -> str:
    if p.get("kind") == "computed":  # a result computed outside a sweep
        return computed_line(p)
    scale = "paper scale" if p["paper_scale"] else f"reduced '{p['profile']}' profile"
    parts = [
        f"{scale}, {p['n_runs']} runs × {p['n_episodes']:,} episodes, {p['dtype']}",
        ", ".join(p["devices"]),
        ", ".join(f"{k} {v}" for k, v in p["versions"].items()),
    ]
    if p["simulator"]:
        parts.append(f"simulator {p['simulator']}")
    parts.append("solvers " + "; ".join(p["solvers"]))
    parts.append(code_note(p.get("solver_code")))
    parts.append(commit_note(p))
    if note := written_note(p):
        parts.append(note)
    parts.append(f"{p['configurations']} (method, update_every) configurations")
    if p.get("stale"):
        parts.append(f"STALE (older solvers): {', '.join(p['stale'])}")
    return "; ".join(parts)
