"""Experiment files to results folders: ``config`` (TOML), ``sweep`` (grid runs,
resumable), ``results`` (the folder format), ``protocol`` (the best-configuration
rule), ``provenance`` (commit, machine and versions) and ``hashing`` (what a stored
result was computed with)."""
