"""A batch whose worker processes die: the episode that kills its worker fails alone, one that died once is
run again and done, the rest finish; in a process pool and on Ray."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from tacumi_transfer.pipeline.batch import WORKER_RETRIES, BatchReport, _execute


@dataclass
class _DyingStage:
    """A stage whose run kills its own process: always, or the first time (a marker file remembers)."""

    demo: Path = Path("demo.h5")
    out: Path = Path("out.h5")
    dies: str = "never"
    """``never``, ``once`` or ``always``."""

    def run(self):
        marker = self.out.with_suffix(".died")
        if self.dies == "always" or (self.dies == "once" and not marker.exists()):
            marker.touch()
            os._exit(1)  # as SIGKILL or the OOM killer would: no exception, no cleanup
        self.out.write_text("done")
        return self


def _jobs(tmp_path: Path, kinds: dict[str, str]) -> list[tuple]:
    return [("compare", _DyingStage(dies=dies), name,
             {"demo": tmp_path / f"{name}.h5", "out": tmp_path / f"{name}.out"}, tmp_path / f"{name}.out")
            for name, dies in kinds.items()]


KINDS = {"a_dies_always": "always", "b_dies_once": "once", "c": "never", "d": "never", "e": "never"}


def _check(report: BatchReport, tmp_path: Path, lost: str) -> None:
    status = {e.name: e.status for e in report.episodes}
    assert status == {"a_dies_always": "failed", "b_dies_once": "done", "c": "done", "d": "done", "e": "done"}
    failed = next(e for e in report.episodes if e.status == "failed")
    assert lost in failed.error and f"{WORKER_RETRIES + 1} tries" in failed.error
    assert all((tmp_path / f"{n}.out").read_text() == "done" for n in KINDS if n != "a_dies_always")
    assert report.summary()["failed"] == 1 and report.summary()["done"] == 4


def test_a_pool_worker_that_dies_fails_only_its_episode_and_the_batch_finishes(tmp_path):
    """Regression: one dead pool worker broke the ProcessPoolExecutor, and every episode still running or queued
    failed with BrokenProcessPool (the whole batch lost)."""
    report = _execute(BatchReport("compare", str(tmp_path)), _jobs(tmp_path, KINDS), workers=2, progress=False,
                      ray=None, write=False)
    _check(report, tmp_path, "worker process died")


def test_a_ray_worker_that_dies_fails_only_its_episode_and_the_batch_finishes(tmp_path):
    """Regression: a Ray worker lost during a task raised out of ray.get and ended the batch with a traceback."""
    ray = pytest.importorskip("ray", reason="the [ray] extra is not installed")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # Ray's workers cannot import this test file
    report = _execute(BatchReport("compare", str(tmp_path)), _jobs(tmp_path, KINDS), workers=2, progress=False,
                      ray="auto", write=False)
    _check(report, tmp_path, "Ray worker was lost")
