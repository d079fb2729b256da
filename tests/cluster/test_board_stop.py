"""An interrupted run stops its tasks through the progress board, never through ``ray.cancel``
(which aborted Ray 2.61's driver: issue 33)."""

from __future__ import annotations

import time
from types import SimpleNamespace
from typing import Any

import pytest

from relattr_viz.cluster import engine
from relattr_viz.cluster.board import BoardReporter, ProgressBoard, RunStopped
from tests.conftest import RayTestCluster


class _Ref:
    def __init__(self, value: Any, ready: bool = True) -> None:
        self.value, self.ready = value, ready


class _FakeRay:
    """What the reporter uses of Ray: wait (with timeout 0) and get, and its error type."""

    class RayError(Exception):
        pass

    exceptions = SimpleNamespace(RayError=RayError)

    def wait(self, refs: list[_Ref], timeout: float) -> tuple[list[_Ref], list[_Ref]]:
        assert timeout == 0  # a progress call never waits
        return [r for r in refs if r.ready], [r for r in refs if not r.ready]

    def get(self, ref: _Ref) -> Any:
        if isinstance(ref.value, BaseException):
            raise ref.value
        return ref.value


class _Board:
    def __init__(self, answers: list[_Ref]) -> None:
        self.answers = answers
        self.report = SimpleNamespace(remote=lambda *_a: self.answers.pop(0))


def _reporter(monkeypatch: pytest.MonkeyPatch, answers: list[_Ref]) -> BoardReporter:
    monkeypatch.setattr(engine, "import_ray", lambda: _FakeRay())
    return BoardReporter(_Board(answers), index=3, describer=None, interval_s=0.0)


def test_the_call_after_a_stopped_answer_raises(monkeypatch: pytest.MonkeyPatch) -> None:
    rep = _reporter(monkeypatch, [_Ref(False), _Ref(True), _Ref(False)])
    rep(1, 10)  # sends; no answer read yet
    rep(2, 10)  # reads False, sends again
    with pytest.raises(RunStopped, match="session 3"):
        rep(3, 10)  # reads True


def test_an_answer_not_yet_back_or_a_failed_board_is_no_stop(monkeypatch: pytest.MonkeyPatch) -> None:
    rep = _reporter(
        monkeypatch,
        [_Ref(True, ready=False), _Ref(_FakeRay.RayError("board lost")), _Ref(False), _Ref(False)],
    )
    rep(1, 10)
    rep(2, 10)  # the first answer is not back: never waited for (the next one replaces it)
    rep(3, 10)  # the board failed to answer: progress is for display, the run goes on
    rep(4, 10)  # reads False
    assert rep._answer is not None and rep._answer.value is False  # the last one sent


def test_the_board_tells_every_task_to_stop() -> None:
    board = ProgressBoard()
    assert board.report(0, 1, 2, 0) is False
    board.stop()
    assert board.report(1, 1, 2, 0) is True and board.snapshot() == {0: (1, 2, 0), 1: (1, 2, 0)}


def test_tasks_on_a_real_cluster_end_on_their_own_when_stopped(ray_cluster: RayTestCluster) -> None:
    """On the suite's loopback cluster: running tasks whose progress calls read the board end by
    themselves within seconds of stop_tasks, each returning its own stop, with no ray.cancel."""
    with engine.ray_cluster(ray_cluster.address):
        ray = engine.import_ray()

        def looping(board: Any, index: int) -> str:  # defined here: pickled by value
            rep = BoardReporter(board, index, None, interval_s=0.05)
            deadline = time.monotonic() + 120
            try:
                while time.monotonic() < deadline:
                    rep(1, None)
                    time.sleep(0.01)
            except RunStopped as exc:
                return str(exc)
            return "never stopped"

        board = ray.remote(ProgressBoard).options(num_cpus=0).remote()
        refs = [ray.remote(looping).options(num_cpus=1).remote(board, i) for i in range(2)]
        deadline = time.monotonic() + 60
        while len(ray.get(board.snapshot.remote())) < 2:  # both tasks are running
            assert time.monotonic() < deadline, "the tasks did not start"
            time.sleep(0.1)
        cancels: list[Any] = []
        real_cancel = ray.cancel
        ray.cancel = lambda *a, **k: cancels.append(a)  # type: ignore[assignment]
        try:
            t0 = time.monotonic()
            engine.stop_tasks(ray, board, refs, wait_s=30.0)
            took = time.monotonic() - t0
        finally:
            ray.cancel = real_cancel  # type: ignore[assignment]
        assert ray.get(refs, timeout=5) == [
            f"stopped: the run was interrupted (session {i})" for i in range(2)
        ]
        assert took < 10.0 and not cancels
