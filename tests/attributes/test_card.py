"""Model cards (relattr_viz/attributes/card.py): the shipped cards record no absolute path."""

from __future__ import annotations

import json
from pathlib import Path

from tests.helpers.paths import REPO


def test_shipped_cards_record_no_absolute_path() -> None:
    models = REPO / "relattr_viz" / "models"
    cards = sorted(models.glob("*.card.json"))
    assert cards
    for c in cards:
        folder = json.loads(c.read_text())["data"]["folder"]
        assert not Path(folder).is_absolute() and "/" not in folder, (c.name, folder)
