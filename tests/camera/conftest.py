"""Fixtures for the camera tests: the pyk4a stand-in, installed only here."""

from __future__ import annotations

import sys

import pytest

from tests.camera import fake_pyk4a
from tests.camera.scenes import kinect_scene


@pytest.fixture()
def k4a(monkeypatch):
    """The pyk4a stand-in as sys.modules['pyk4a'], with one connected device."""
    monkeypatch.setitem(sys.modules, "pyk4a", fake_pyk4a)
    fake_pyk4a.RIG.devices = [fake_pyk4a.SimDevice(scene=kinect_scene)]
    yield fake_pyk4a
    fake_pyk4a.RIG.devices = []
