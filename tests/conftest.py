"""Shared fixtures (plain helper functions are in tests/helpers.py)."""

from __future__ import annotations

import sys

import numpy as np
import pytest


def pytest_configure(config):
    """With PYTHONDONTWRITEBYTECODE set, cache the session's bytecode in pytest's cache.

    Without a bytecode cache every pytest process (each xdist worker) compiles every
    module it imports and re-runs pytest's assertion rewriting of the test modules and of
    hypothesis: 6-7 s of CPU per worker. The bytecode goes to ``.pytest_cache/d/pycache``
    (``sys.pycache_prefix``), so nothing is written beside the sources; the first run
    with an empty cache compiles the site-packages modules into it too (~2 s more per
    worker, once). With the cache provider off (``-p no:cacheprovider``), or a prefix
    already chosen, the setting is left as it is. Processes the tests start keep the
    environment they inherit.
    """
    cache = getattr(config, "cache", None)
    if not sys.dont_write_bytecode or sys.pycache_prefix is not None or cache is None:
        return
    sys.pycache_prefix = str(cache.mkdir("pycache"))
    sys.dont_write_bytecode = False


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)
