"""A local instance's folder is removed even when a Ray process still writes into it (issue 33)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from relattr_viz.cluster import engine


def test_the_session_folder_is_removed_after_a_late_write(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "rv-ray-x"
    (folder / "logs").mkdir(parents=True)
    real = shutil.rmtree
    calls: list[int] = []

    def late_writer(path: str, ignore_errors: bool = False) -> None:
        real(path, ignore_errors=ignore_errors)
        calls.append(1)
        if len(calls) < 3:  # a process still closing writes its last log after each removal
            (Path(path) / "logs").mkdir(parents=True)
            (Path(path) / "logs" / "raylet.out").write_text("bye")

    monkeypatch.setattr(engine.shutil, "rmtree", late_writer)
    engine._remove_session_dir(str(folder), wait_s=30.0)
    assert not folder.exists() and len(calls) == 3


def test_a_folder_that_keeps_coming_back_is_given_up_on_after_the_wait(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "rv-ray-y"
    folder.mkdir()
    monkeypatch.setattr(engine.shutil, "rmtree", lambda path, ignore_errors=False: None)
    engine._remove_session_dir(str(folder), wait_s=0.0)  # returns: never hangs a shutdown
    assert folder.exists()
