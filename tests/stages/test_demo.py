"""The built-in demo end to end at a small size: it runs, repeats exactly, and beats chance."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from relattr_viz.localization import ProtocolConfig
from relattr_viz.stages.demo import DemoResult, run_demo

CONFIG = ProtocolConfig(trials=20, seed=0, methods=("brs", "rrs", "nn-feature", "chance"))


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> DemoResult:
    out = tmp_path_factory.mktemp("demo")
    return run_demo(out, recording=out / "demo.rrd", frames_per_session=100, config=CONFIG, workers=2)


def test_demo_writes_mcaps_results_and_a_valid_recording(demo_run: DemoResult) -> None:
    assert [s.frames_written for s in demo_run.converted] == [100, 100]
    assert demo_run.results_path.is_file()
    assert demo_run.recording is not None and demo_run.recording.stat().st_size > 10_000
    rerun = Path(sys.executable).with_name("rerun")
    if rerun.exists():
        env = dict(os.environ, CI="true")
        subprocess.run(
            [str(rerun), "rrd", "verify", str(demo_run.recording)], check=True, env=env, timeout=120
        )


def test_brs_and_rrs_beat_chance_by_a_clear_margin(demo_run: DemoResult) -> None:
    trials = demo_run.run.results.trials
    for method in ("brs", "rrs"):
        gain = np.array([t.metrics[method].map - t.metrics["chance"].map for t in trials])
        assert gain.mean() > 0.05, (method, gain.mean())
        assert np.mean(gain > 0) >= 0.9, (method, gain)
    s = demo_run.run.results.summary
    assert s["nn-feature"]["map_mean"] > s["chance"]["map_mean"] + 0.1


def test_same_seed_same_results(demo_run: DemoResult, tmp_path: Path) -> None:
    again = run_demo(tmp_path, recording=None, frames_per_session=100, config=CONFIG, workers=1)
    assert again.run.results.to_dict() == demo_run.run.results.to_dict()
