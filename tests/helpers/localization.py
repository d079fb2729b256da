"""Protocol settings shared by the tests that localize the converted built-in sample."""

from __future__ import annotations

from relattr_viz.localization import ProtocolConfig

SMALL = ProtocolConfig(trials=6, classes=4, prototypes=4, seed=3)
