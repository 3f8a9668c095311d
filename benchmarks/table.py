"""The paper-scale cost table: ``python -m benchmarks.table [RESULTS] [GPU_JSON] [CPU_JSON]``.

Reads what the sweeps recorded (each configuration's compile and run time, episodes
per second and device, in ``RESULTS/*/manifest.json``) and the reference rates that
``python -m benchmarks.run`` measured on the machine that ran the configuration
(``GPU_JSON`` for GPU rows, ``CPU_JSON`` for CPU rows: the NumPy / scikit-learn loop
of C-REPS and aC-REPS on the contextual Rastrigin, one run, updating every 200
episodes, and C MuJoCo's ``mujoco.rollout`` on all CPU cores for the arm's throws).
Writes a Markdown table next to ``GPU_JSON`` and prints it.

The reference columns are estimates for the same work, not measurements of it: the
reference loop's episodes per second stand for C-REPS / aC-REPS on every benchmark
(the update, not the reward, is what costs there), scaled by update_every / 200 since
a configuration that updates more often does more updates per episode; for the arm
the C simulator's throws per second bound the reference from above.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def rows(results: Path, benches: dict[str, dict]) -> list[dict]:
    out = []
    for manifest_path in sorted(results.glob("*/manifest.json")):
        manifest = json.loads(manifest_path.read_text())
        exp = manifest["config"]["name"]
        last = manifest.get("last_sweep", {})
        covered = set(last.get("configurations", [])) >= set(manifest["configurations"])
        for name, c in sorted(manifest["configurations"].items()):
            method = c["method"].split("+")[0]
            device = c.get("device", manifest["device"]["kind"])
            bench = benches["cpu" if device == "cpu" else "gpu"]
            ref = bench[method]["reference"]["episodes_per_s"] * c["update_every"] / 200
            if manifest["config"]["env"] == "arm":
                ref = min(ref, bench["arm"]["c_throws_per_s"])
            episodes = c["episodes_per_s"] * c["run_time_s"]
            out.append(
                dict(
                    experiment=exp,
                    configuration=name.removesuffix(".npz"),
                    device=device,
                    runs=c["n_runs_total"],
                    episodes=episodes,
                    compile_s=c["compile_time_s"],
                    # Compiled ahead in parallel: the part the sweep waited for.
                    wait_s=c.get("compile_wait_s", c["compile_time_s"]),
                    run_s=c["run_time_s"],
                    episodes_per_s=c["episodes_per_s"],
                    reference_episodes_per_s=ref,
                    reference_s=episodes / ref,
                    planned_bytes=c.get("memory_planned_bytes"),
                    peak_bytes=c.get("peak_bytes_in_use"),
                    # After its run: arrays and file (recorded by sweeps since 3631e55).
                    files_s=(
                        c["prepare_time_s"] + c["write_time_s"] if "write_time_s" in c else None
                    ),
                    # The experiment's last sweep and its folder (figure data, summary),
                    # where that sweep ran every configuration (not a partial resume).
                    sweep_s=last.get("wall_time_s") if covered else None,
                    folder_s=last.get("write_folder_s") if covered else None,
                )
            )
    return out


def markdown(table: list[dict], benches: dict[str, dict], timing: dict | None = None) -> str:
    lines = [
        "| experiment | configuration | device | runs | episodes | compile s | run s "
        "| episodes/s | reference episodes/s | speed-up | reference would take "
        "| planned MiB | peak GiB so far |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]

    def size(b, unit=2**20, fmt="{:,.0f}"):  # bytes in MiB (default) or another unit
        return "" if b is None else fmt.format(b / unit)

    for r in table:
        lines.append(
            f"| {r['experiment']} | {r['configuration']} | {r['device']} | {r['runs']} "
            f"| {r['episodes']:,.0f} | {r['compile_s']:.1f} | {r['run_s']:.1f} "
            f"| {r['episodes_per_s']:,.0f} | {r['reference_episodes_per_s']:,.0f} "
            f"| {r['episodes_per_s'] / r['reference_episodes_per_s']:,.0f}x "
            f"| {r['reference_s'] / 3600:,.1f} h | {size(r['planned_bytes'])} "
            f"| {size(r['peak_bytes'], 2**30, '{:.2f}')} |"
        )
    by_exp: dict[str, list[dict]] = {}
    for r in table:
        by_exp.setdefault(r["experiment"], []).append(r)
    lines += [
        "",
        "| experiment | configurations | compile s (each its own) | waited for compiles s "
        "| run s | waited + run s | files s | sweep s | folder s | peak GiB |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]

    def secs(x):
        return "" if x is None else f"{x:.0f}"

    total = 0.0
    for exp, rs in by_exp.items():
        c, w = sum(r["compile_s"] for r in rs), sum(r["wait_s"] for r in rs)
        t = sum(r["run_s"] for r in rs)
        total += w + t
        peaks = [r["peak_bytes"] for r in rs if r["peak_bytes"] is not None]
        peak = size(max(peaks), 2**30, "{:.2f}") if peaks else ""
        files = [r["files_s"] for r in rs]
        files_s = None if None in files else sum(files)
        lines.append(
            f"| {exp} | {len(rs)} | {c:.0f} | {w:.0f} | {t:.0f} | {w + t:.0f} | {secs(files_s)} "
            f"| {secs(rs[0]['sweep_s'])} | {secs(rs[0]['folder_s'])} | {peak} |"
        )
    lines += [
        f"| **all** | {len(table)} | | | | **{total:.0f}** | | | | |",
        "",
        "Files s: after each configuration's run, its arrays and file (empty where an "
        "entry lacks the record: written before 3631e55, or taken back from its file on "
        "a resume); sweep s: the experiment's last sweep, compile waits, runs and files "
        "included; folder s: its folder after the sweep (figure data, summary); both "
        "empty where that sweep ran only some configurations.",
        "",
        "Peak GiB: the device's peak bytes in use after the experiment's last "
        "configuration. Experiments run one after another in one process (in the order "
        "of the timing line below), so where it "
        "rose above the previous experiment's it is this experiment's own peak, and "
        "otherwise an upper bound of it (planned MiB, from XLA's memory analysis, is "
        "each configuration's own).",
    ]
    if timing:
        per = ", ".join(f"{k} {v:.0f} s" for k, v in timing["experiments_s"].items())
        lines += [
            "",
            f"`python -m jcps.reproduce` wall time {timing['wall_s']:.0f} s: set-up and "
            f"compile submission {timing['set_up_s']:.0f} s; experiments ({per}); figures "
            f"{timing['figures_s']:.0f} s; report {timing['report_s']:.0f} s "
            "(`reproduce_timing.json`; Python's and JAX's start-up not included).",
        ]
    for platform, bench in benches.items():
        once = "all_seconds" not in bench["acreps"]["reference"]
        lines += [
            "",
            f"Reference rates ({platform} rows), measured by `python -m benchmarks.run` on "
            f"the host of {bench['device']}: C-REPS "
            f"{bench['creps']['reference']['episodes_per_s']:,.0f} episodes/s, aC-REPS "
            f"{bench['acreps']['reference']['episodes_per_s']:,.0f} episodes/s (NumPy/SciPy/"
            f"scikit-learn, one run, update every 200), C MuJoCo "
            f"{bench['arm']['c_throws_per_s']:,.0f} throws/s (`mujoco.rollout`, all cores); "
            f"MJX {bench['arm']['mjx_throws_per_s']:,.0f} throws/s ({bench['arm']['ratio']:.2f}x)."
            + (
                " These reference loops were timed once, before 8e36ed6: the aC-REPS rate "
                "includes scikit-learn's import, so its speed-ups are too high."
                if once
                else ""
            ),
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    results = Path(argv[0] if argv else "results/paper")
    bench_path = Path(argv[1] if len(argv) > 1 else "results/bench/gpu.json")
    cpu_path = Path(argv[2] if len(argv) > 2 else "results/bench/cpu.json")
    benches = {"gpu": json.loads(bench_path.read_text())}
    if cpu_path.exists():
        benches["cpu"] = json.loads(cpu_path.read_text())
    timing_path = results / "reproduce_timing.json"
    timing = json.loads(timing_path.read_text()) if timing_path.exists() else None
    text = markdown(rows(results, benches), benches, timing)
    out = bench_path.with_name("paper_table.md")
    out.write_text(text)
    print(text)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
