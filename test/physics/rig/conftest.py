"""Rig configs for the rig physics tests."""

import pytest

from panto_ros.config import load_rig


@pytest.fixture
def rig():
    """Load the shipped virtual rig."""
    return load_rig('virtual')
