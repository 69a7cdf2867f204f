"""Fixtures of the inference tests (the helpers live in infer_rig.py, imported by name)."""

import pytest

from infer_rig import build_rig


@pytest.fixture
def rig(tmp_path):
    return build_rig(tmp_path)
