"""One stage over a dataset folder: per-episode results, one summary, resumable, failures kept apart.

``map``, ``retime`` and ``replay`` accept a folder of episodes with ``--out`` a folder: each input
``<name>.h5`` gives ``OUT/<name>.h5``. ``compare`` accepts a folder of demos and a folder of their
replays (paired by name; optionally a folder of nudged replays): each pair gives ``OUT/<name>.json``
and ``OUT/<name>.mount.npz``, and the summary adds the dataset's answer
(:func:`tacumi_transfer.compare.dataset.dataset_summary`). :func:`run_batch` and
:func:`run_compare_batch` run a template stage (the command's own stage object, its inputs and
outputs replaced per episode) on an executor:

- a local process pool (``--workers N``, default 1: in this process);
- Ray (``[ray]`` extra) when one machine is not enough: ``--ray auto`` starts a local Ray,
  ``--ray ADDRESS`` joins a running cluster; each episode is one Ray task.

Episodes move **by path**, on both executors: workers read their input from and write their
output to shared storage (an NFS mount on a cluster), so only the small job description and the
stage's summary cross process or node boundaries; episodes with images run to gigabytes, which
Ray's object store would otherwise copy to every worker, and a killed run leaves only complete
files (outputs are atomic).

- **Resumable**: an output that exists and carries the stage's record (``mapped``, ``retimed``,
  ``replayed``, with every ensemble member ``replay --ensemble K`` asks for; a compare report made by the
  same command, and its samples) is skipped, so rerunning the command after an interruption finishes the
  rest, and rerunning it with other options (``compare --ensemble K`` after a run without) redoes them.
- **Ensembles**: ``replay --ensemble K`` writes each episode's K members beside its replay
  (``OUT/<name>.ensemble/``) and ``compare --ensemble K`` re-enacts each simulated demo there by its hands;
  each episode's members run in its own worker, the episodes on ``--workers``.
- **Failures**: an episode that fails (bad input, or any error inside the stage) is reported with its
  one-line reason; the others run on. The command then exits 2, after writing the summary.
- **Lost workers**: a worker process that dies (killed, out of memory, a crash in a C extension) takes
  no other episode with it: its jobs run again (:data:`WORKER_RETRIES` times; in a process pool the
  jobs the broken pool took down too, the last try one job per process), and an episode whose
  worker dies in every try is reported failed with that reason while the batch finishes the rest.
- **Summary**: ``OUT/batch_<stage>.json`` (strict JSON, atomic): each episode's status, reason, wall
  time and the stage's own summary, and the counts.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._atomic import folder_lock, write_text_atomic
from ..errors import InputError, describe
from ..jsonio import dumps
from .stages import CompareStage, Stage

INPUT_FIELD = {"map": "episode", "retime": "mapped", "replay": "retimed"}
OUTPUT_RECORD = {"map": "mapped", "retime": "retimed", "replay": "replayed"}
COMPARE_SAMPLES = ".mount.npz"
"""Suffix of a compared demo's mount samples beside its ``<name>.json`` report."""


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
    dataset: dict | None = None
    """The dataset's pooled answer (``compare`` only)."""

    @property
    def failed(self) -> list[EpisodeOutcome]:
        return [e for e in self.episodes if e.status == "failed"]

    def summary(self) -> dict:
        counts = {s: sum(e.status == s for e in self.episodes) for s in ("done", "skipped", "failed")}
        out = {"stage": self.stage, "out": self.out, "episodes": len(self.episodes), **counts,
               "wall_s": self.wall_s, "per_episode": [dataclasses.asdict(e) for e in self.episodes]}
        return out | ({"dataset": self.dataset} if self.dataset is not None else {})


def _already_done(output: Path, stage: str, job: Stage) -> bool:
    """``output`` is whole and is what ``job`` (the template made this episode's) would write (module docstring)."""
    if not output.is_file():
        return False
    if stage == "compare":
        import json

        try:
            report = json.loads(output.read_text())
        except (OSError, ValueError):
            return False
        return (isinstance(report, dict) and "calibrated" in report and report.get("command") == job.command()
                and _samples_path(output).is_file())
    from ..episode.io import EpisodeFile

    try:
        with EpisodeFile(output) as ep:
            record = ep.metadata.stage
    except InputError:
        return False  # unreadable: redo it
    spec = getattr(job, "ensemble", None)
    if spec is not None:  # a replay's members, each written atomically (replay.ensemble): all there, or redo
        from ..episode.members import ensemble_dir, member_path

        if not all(member_path(ensemble_dir(output), "robot", j).is_file() for j in range(1, spec.members + 1)):
            return False
    return record is not None and record.stage == OUTPUT_RECORD[stage]


def _samples_path(report: Path) -> Path:
    return report.with_name(report.stem + COMPARE_SAMPLES)


def _run_job(job: tuple) -> EpisodeOutcome:
    """One episode (top level so it pickles into a worker): ``(stage, template, name, fields, output)``,
    ``fields`` the template's inputs and outputs for this episode."""
    stage, template, name, fields, output = job
    source = fields.get(INPUT_FIELD.get(stage, "demo"))
    t0 = time.perf_counter()
    try:
        obj = dataclasses.replace(template, **fields)
        report = obj.run(progress=False) if stage == "replay" else obj.run()
        summary = None if stage == "compare" else report.summary()  # compare's report is its own file
        return EpisodeOutcome(name, str(source), str(output), "done", None, time.perf_counter() - t0, summary)
    except InputError as exc:
        return EpisodeOutcome(name, str(source), str(output), "failed", exc.one_line(), time.perf_counter() - t0)
    except Exception as exc:  # one episode's failure must not lose the others; its reason is reported
        return EpisodeOutcome(name, str(source), str(output), "failed", describe(exc), time.perf_counter() - t0)


WORKER_RETRIES = 2
"""A job whose worker process dies (killed, out of memory, a crash in a C extension) is run again this many
times; then it alone is reported failed and the batch finishes the others."""


def _lost(job: tuple, why: str) -> EpisodeOutcome:
    stage, _, name, fields, output = job
    return EpisodeOutcome(name, str(fields.get(INPUT_FIELD.get(stage, "demo"))), str(output), "failed", why)


def _pool_results(jobs: list[tuple], workers: int) -> Iterator[EpisodeOutcome]:
    """Each job in a process pool of ``workers``, results as they finish. A worker that dies breaks the whole
    pool (every job still running in it fails with ``BrokenProcessPool``, which job killed it is unknown), so the
    jobs it broke run again in a fresh pool, up to :data:`WORKER_RETRIES` times, the last try one job per
    process: only a job that dies on its own then fails, and it fails alone."""
    todo = list(jobs)
    for attempt in range(WORKER_RETRIES + 1):
        alone = attempt == WORKER_RETRIES
        broken = []
        groups = [[j] for j in todo] if alone else [todo]
        for group in groups:
            with ProcessPoolExecutor(max_workers=1 if alone else workers) as pool:
                futures = {pool.submit(_run_job, j): j for j in group}
                for fut in as_completed(futures):
                    try:
                        yield fut.result()
                    except BrokenProcessPool:
                        broken.append(futures[fut])
        if not broken:
            return
        todo = broken
    for job in todo:
        yield _lost(job, f"its worker process died in {WORKER_RETRIES + 1} tries (killed or crashed)")


def _check_ray_address(address: str, timeout_s: float = 5.0) -> None:
    """Refuse a ``host:port`` (or ``ray://host:port``) where nothing listens, in one line: ``ray.init`` itself
    waits on such an address without end (measured: still waiting after 120 s)."""
    import socket

    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        return  # another form (a cluster's own resolution): left to ray.init
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise InputError(f"no Ray cluster answers at {address} ({exc.strerror or type(exc).__name__}); start one "
                         "(`ray start --head`) or run without --ray") from None


def _ray_results(jobs: list[tuple], address: str, workers: int) -> Iterator[EpisodeOutcome]:
    """Each job as a Ray task, results as they finish; ``address`` ``auto`` starts a local Ray."""
    from .._extras import require

    ray = require("ray", "ray", purpose="--ray")
    started = False
    if not ray.is_initialized():
        kwargs = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if address == "auto":
            ray.init(num_cpus=workers, **kwargs)
        else:
            _check_ray_address(address)
            try:
                ray.init(address=address, **kwargs)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise InputError(f"cannot join the Ray cluster at {address}: {str(exc).splitlines()[0]}") from None
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=WORKER_RETRIES)(_run_job)
        refs = {task.remote(j): j for j in jobs}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            try:
                yield ray.get(done[0])
            except ray.exceptions.RayError as exc:  # its worker died in every try: that episode fails alone
                yield _lost(refs[done[0]], f"its Ray worker was lost in {WORKER_RETRIES + 1} tries "
                                           f"({type(exc).__name__})")
    finally:
        if started:
            ray.shutdown()


def run_batch(stage: str, template: Stage, inputs: list[Path], out_dir: Path, *, workers: int = 1,
              progress: bool = True, ray: str | None = None) -> BatchReport:
    """Run ``template`` (a ``MapStage``/``RetimeStage``/``ReplayStage``) on every input into ``out_dir``.

    ``ray``: None (process pool of ``workers``), ``"auto"`` (a local Ray with ``workers`` CPUs) or a
    cluster address.
    """
    if stage not in INPUT_FIELD:
        raise InputError(f"no batch mode for {stage!r} (have: {', '.join(INPUT_FIELD)}, compare)")
    out_dir = _out_folder(out_dir, inputs)
    with folder_lock(out_dir):  # a second batch into the same folder is refused, not interleaved
        report = BatchReport(stage, str(out_dir))
        jobs = []
        for src in inputs:
            output = out_dir / src.name
            if _already_done(output, stage, template):  # a replay's members: the template's spec
                report.episodes.append(EpisodeOutcome(src.stem, str(src), str(output), "skipped"))
            else:
                jobs.append((stage, template, src.stem, {INPUT_FIELD[stage]: src, "out": output}, output))
        return _execute(report, jobs, workers, progress, ray)


def run_compare_batch(template: CompareStage, demos: list[Path], replayed_dir: Path, out_dir: Path, *,
                      floor_dir: Path | None = None, workers: int = 1, progress: bool = True,
                      ray: str | None = None) -> BatchReport:
    """``compare`` (``template``, a ``CompareStage``) of every demo with the replay of its name in
    ``replayed_dir`` (and the nudged replay of its name in ``floor_dir``); the summary's ``dataset``
    pools them (module docstring). A demo without a replay is reported as failed."""
    out_dir = _out_folder(out_dir, [*demos, Path(replayed_dir)])
    with folder_lock(out_dir):
        return _compare_batch(template, demos, replayed_dir, out_dir, floor_dir, workers, progress, ray)


def _compare_batch(template: CompareStage, demos: list[Path], replayed_dir: Path, out_dir: Path, floor_dir: Path | None,
                   workers: int, progress: bool, ray: str | None) -> BatchReport:
    from ..compare.dataset import dataset_summary, load_mount_samples

    report = BatchReport("compare", str(out_dir))
    jobs, missing = [], []
    for demo in demos:
        output = out_dir / f"{demo.stem}.json"
        replayed = Path(replayed_dir) / demo.name
        floor = None if floor_dir is None else Path(floor_dir) / demo.name
        absent = next((p for p in (replayed, floor) if p is not None and not p.is_file()), None)
        if absent is not None:
            what = "replay" if absent == replayed else "nudged replay (--floor)"
            missing.append(EpisodeOutcome(demo.stem, str(demo), str(output), "failed",
                                          f"{absent}: no {what} of this demo (named like it)"))
            continue
        fields: dict[str, Any] = {"demo": demo, "replayed": replayed, "floor": floor, "out": output,
                                  "samples_out": _samples_path(output), "plots": None}
        if _already_done(output, "compare", dataclasses.replace(template, **fields)):
            report.episodes.append(EpisodeOutcome(demo.stem, str(demo), str(output), "skipped"))
        else:
            jobs.append(("compare", template, demo.stem, fields, output))
    report.episodes += missing
    report = _execute(report, jobs, workers, progress, ray, write=False)
    import json

    reports, samples = {}, {}
    for e in report.episodes:
        if e.status != "failed":
            reports[e.name] = json.loads(Path(e.output).read_text())
            samples[e.name] = load_mount_samples(_samples_path(Path(e.output)))
    report.dataset = dataset_summary(reports, samples) if reports else None
    write_text_atomic(out_dir / "batch_compare.json", dumps(report.summary()))
    return report


def _out_folder(out_dir: Path, inputs: list[Path]) -> Path:
    out_dir = Path(out_dir)
    for src in inputs:
        if (src if src.is_dir() else src.parent).resolve() == out_dir.resolve():
            raise InputError("--out is an input folder; give another folder (inputs are never modified)",
                             file=str(out_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    return out_dir


def _execute(report: BatchReport, jobs: list[tuple], workers: int, progress: bool, ray: str | None,
             write: bool = True) -> BatchReport:
    """Run ``jobs`` on the chosen executor into ``report`` (sorted by name); write its summary file."""
    from tqdm import tqdm

    if workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    t0 = time.perf_counter()
    stage = report.stage
    with tqdm(total=len(jobs), desc=f"{stage} dataset", unit="episode", disable=None if progress else True) as bar:
        if ray is not None and jobs:
            for outcome in _ray_results(jobs, ray, workers):
                report.episodes.append(outcome)
                bar.update()
        elif workers > 1 and len(jobs) > 1:
            for outcome in _pool_results(jobs, workers):
                report.episodes.append(outcome)
                bar.update()
        else:
            for job in jobs:
                report.episodes.append(_run_job(job))
                bar.update()
    report.episodes.sort(key=lambda e: e.name)
    report.wall_s = time.perf_counter() - t0
    if write:
        write_text_atomic(Path(report.out) / f"batch_{stage}.json", dumps(report.summary()))
    return report
