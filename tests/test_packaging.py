"""The package metadata: setuptools reads pyproject.toml without a deprecation warning (the
licence as an SPDX string, issue 16), and the regular dependencies hold what the CLIs import."""

from __future__ import annotations

import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_pyproject_reads_without_deprecation_warnings():
    from setuptools.config.pyprojecttoml import apply_configuration
    from setuptools.dist import Distribution

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dist = apply_configuration(Distribution(), REPO / "pyproject.toml")
    assert [str(w.message).splitlines()[0] for w in caught if "deprecat" in str(w.message).lower()] == []
    assert dist.metadata.license_expression == "MIT"


def test_pyav_is_a_regular_dependency():
    """Videos (pixnav_data.video) need PyAV: a dependency, not an extra."""
    import tomllib

    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    assert any(d.split(">")[0].split("=")[0].strip() == "av" for d in deps)
