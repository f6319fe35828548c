"""Shared pytest options: ``--update-golden`` regenerates golden/ instead of comparing.

The suite renders every scene with the all-features shading kernel
(``TEXRENDER_SHADE_VARIANT=full``, texrender/features.py), so that its hundreds of small
scenes share one compiled kernel instead of compiling a variant each on a cold cache (11:40
for the suite instead of ~5 min). The scenes' own variants are what tests/test_goldens.py
renders, and it checks them against the full kernel bit for bit; tests/test_features.py tests
the variant selection itself. Subprocesses inherit the setting.
"""

import os

import pytest

from texrender.features import VARIANT_ENV

os.environ[VARIANT_ENV] = "full"


@pytest.fixture
def exact_variants(monkeypatch):
    """Render with each scene's own kernel variant, as users do."""
    monkeypatch.setenv(VARIANT_ENV, "exact")


def pytest_addoption(parser):
    parser.addoption("--update-golden", action="store_true", default=False,
                     help="re-render golden/<scene>.exr for every scene test instead of "
                          "comparing (the same as `texrender golden update`)")
