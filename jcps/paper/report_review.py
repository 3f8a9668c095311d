"""The report's sections for a sceptical reviewer, from the data beside the paper's
results root: Fig. 2 at the paper's configurations and both ridges
(``claims_fig2_configs``), held-out selection (``claims_heldout``,
``ROOT/../heldout``), Fig. 5's power at 3,000 runs and the rerun variance
(``claims_power``, ``ROOT/../power``) and the cross-machine agreement (``agreement``,
``ROOT/../bench/paper_h100_2026-12-23/arrays.npz``). Each section is left out where
its data is not there; ``report.build`` stores ``tables`` and ``report.markdown``
prints ``markdown``."""

from __future__ import annotations

from pathlib import Path

from jcps.paper import agreement, claims_fig2_configs, claims_heldout, claims_power


def tables(root: Path, studies: Path | None = None) -> dict:
    """Every section's data for the results root ``root``."""
    root = Path(root)
    return {
        "fig2_configs": claims_fig2_configs.tables(root, studies),
        "heldout": claims_heldout.tables(root),
        "power": claims_power.tables(root),
        "agreement": agreement.agreement(root),
    }


def markdown(t: dict) -> list[str]:
    """The sections as Markdown lines."""
    lines = claims_fig2_configs.markdown(t.get("fig2_configs") or {})
    lines += claims_heldout.markdown(t.get("heldout") or {})
    lines += claims_power.markdown(t.get("power") or {})
    return lines + agreement.markdown(t.get("agreement"))
