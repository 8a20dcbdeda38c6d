"""One stage over a dataset folder: per-episode results, one summary, resumable, failures kept apart.

``map``, ``retime`` and ``replay`` accept a folder of episodes with ``--out`` a folder: each input
``<name>.h5`` gives ``OUT/<name>.h5``. :func:`run_batch` runs a template stage (the command's own
stage object, its input and output replaced per episode) on an executor:

- a local process pool (``--workers N``, default 1: in this process);
- Ray (``[ray]`` extra) when one machine is not enough: ``--ray auto`` starts a local Ray,
  ``--ray ADDRESS`` joins a running cluster; each episode is one Ray task.

Episodes move **by path**, on both executors: workers read their input from and write their
output to shared storage (an NFS mount on a cluster), so only the small job description and the
stage's summary cross process or node boundaries; episodes with images run to gigabytes, which
Ray's object store would otherwise copy to every worker, and a killed run leaves only complete
files (outputs are atomic).

- **Resumable**: an output that exists and carries the stage's record (``mapped``, ``retimed``,
  ``replayed``) is skipped, so rerunning the command after an interruption finishes the rest.
- **Failures**: an episode that fails (bad input, or any error inside the stage) is reported with its
  one-line reason; the others run on. The command then exits 2, after writing the summary.
- **Summary**: ``OUT/batch_<stage>.json`` (strict JSON, atomic): each episode's status, reason, wall
  time and the stage's own summary, and the counts.
"""

from __future__ import annotations

import dataclasses
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from .._atomic import write_text_atomic
from ..errors import InputError, describe
from ..jsonio import dumps

INPUT_FIELD = {"map": "episode", "retime": "mapped", "replay": "retimed"}
OUTPUT_RECORD = {"map": "mapped", "retime": "retimed", "replay": "replayed"}


@dataclass
class EpisodeOutcome:
    name: str
    input: str
    output: str
    status: str
    """``done``, ``skipped`` (already done: resumed) or ``failed``."""
    error: str | None = None
    wall_s: float = 0.0
    summary: dict | None = None


@dataclass
class BatchReport:
    stage: str
    out: str
    episodes: list[EpisodeOutcome] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def failed(self) -> list[EpisodeOutcome]:
        return [e for e in self.episodes if e.status == "failed"]

    def summary(self) -> dict:
        counts = {s: sum(e.status == s for e in self.episodes) for s in ("done", "skipped", "failed")}
        return {"stage": self.stage, "out": self.out, "episodes": len(self.episodes), **counts,
                "wall_s": self.wall_s, "per_episode": [dataclasses.asdict(e) for e in self.episodes]}


def _already_done(output: Path, stage: str) -> bool:
    if not output.is_file():
        return False
    from ..episode.io import EpisodeFile

    try:
        with EpisodeFile(output) as ep:
            record = ep.metadata.stage
    except InputError:
        return False  # unreadable: redo it
    return record is not None and record.stage == OUTPUT_RECORD[stage]


def _run_job(job: tuple) -> EpisodeOutcome:
    """One episode (top level so it pickles into a worker)."""
    stage, template, name, source, output = job
    t0 = time.perf_counter()
    try:
        obj = dataclasses.replace(template, **{INPUT_FIELD[stage]: source, "out": output})
        report = obj.run(progress=False) if stage == "replay" else obj.run()
        summary = report.summary()
        return EpisodeOutcome(name, str(source), str(output), "done", None, time.perf_counter() - t0, summary)
    except InputError as exc:
        return EpisodeOutcome(name, str(source), str(output), "failed", exc.one_line(), time.perf_counter() - t0)
    except Exception as exc:  # one episode's failure must not lose the others; its reason is reported
        return EpisodeOutcome(name, str(source), str(output), "failed", describe(exc), time.perf_counter() - t0)


def _ray_results(jobs: list[tuple], address: str, workers: int):
    """Each job as a Ray task, results as they finish; ``address`` ``auto`` starts a local Ray."""
    from .._extras import require

    ray = require("ray", "ray", purpose="--ray")
    started = False
    if not ray.is_initialized():
        kwargs = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if address == "auto":
            ray.init(num_cpus=workers, **kwargs)
        else:
            try:
                ray.init(address=address, **kwargs)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise InputError(f"cannot join the Ray cluster at {address}: {str(exc).splitlines()[0]}") from None
        started = True
    try:
        task = ray.remote(num_cpus=1)(_run_job)
        pending = [task.remote(j) for j in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


def run_batch(stage: str, template, inputs: list[Path], out_dir: Path, *, workers: int = 1,
              progress: bool = True, ray: str | None = None) -> BatchReport:
    """Run ``template`` (a ``MapStage``/``RetimeStage``/``ReplayStage``) on every input into ``out_dir``.

    ``ray``: None (process pool of ``workers``), ``"auto"`` (a local Ray with ``workers`` CPUs) or a
    cluster address.
    """
    from tqdm import tqdm

    if stage not in INPUT_FIELD:
        raise InputError(f"no batch mode for {stage!r} (have: {', '.join(INPUT_FIELD)})")
    if workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    report = BatchReport(stage, str(out_dir))
    t0 = time.perf_counter()
    jobs = []
    for src in inputs:
        output = out_dir / src.name
        if output.resolve() == src.resolve():
            raise InputError("--out is the input folder; give another folder (inputs are never modified)",
                             file=str(out_dir))
        if _already_done(output, stage):
            report.episodes.append(EpisodeOutcome(src.stem, str(src), str(output), "skipped"))
        else:
            jobs.append((stage, template, src.stem, src, output))
    with tqdm(total=len(jobs), desc=f"{stage} dataset", unit="episode", disable=None if progress else True) as bar:
        if ray is not None and jobs:
            for outcome in _ray_results(jobs, ray, workers):
                report.episodes.append(outcome)
                bar.update()
        elif workers > 1 and len(jobs) > 1:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                for fut in as_completed([pool.submit(_run_job, j) for j in jobs]):
                    report.episodes.append(fut.result())
                    bar.update()
        else:
            for job in jobs:
                report.episodes.append(_run_job(job))
                bar.update()
    report.episodes.sort(key=lambda e: e.name)
    report.wall_s = time.perf_counter() - t0
    write_text_atomic(out_dir / f"batch_{stage}.json", dumps(report.summary()))
    return report
