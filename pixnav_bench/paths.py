"""The shipped benchmark files (``manifests/benchmarks``, found by ``pixnav_core.paths``)."""

from __future__ import annotations

from pixnav_core.paths import MANIFESTS_DIR, shipped

BENCHMARKS_DIR = MANIFESTS_DIR / "benchmarks"


def shipped_benchmarks() -> list[str]:
    """Ids of the benchmark files that ship with the toolkit."""
    return shipped("benchmarks")
