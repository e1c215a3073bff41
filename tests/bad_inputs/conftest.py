"""The bad-input tests run with numpy's RuntimeWarnings (overflow, invalid value) as
errors: a bad input must end in its one-line message, never print warning lines
before it (issue 21, list item 9)."""

from __future__ import annotations

from pathlib import Path

import pytest

_HERE = Path(__file__).parent


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.is_relative_to(_HERE):
            item.add_marker(pytest.mark.filterwarnings("error::RuntimeWarning"))
