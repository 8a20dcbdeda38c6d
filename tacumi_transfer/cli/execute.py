"""``execute``: stream a retimed trajectory (or one skill) to a Franka through libfranka."""

from __future__ import annotations

from pathlib import Path

from ..conventions import START_TOLERANCE_RAD
from ..episode.io import write_episode
from ..errors import InputError
from .common import EXIT_OK, note, number, out_file, print_json


def cmd_execute(args) -> int:
    from ..execution import (
        ExecutionStopped,
        PylibfrankaClient,
        execute,
        plan_from_retimed,
        prepare,
    )

    if not args.dry_run and args.out is None:
        raise InputError("--out is required unless --dry-run (the executed robot episode is written there)")
    series = _series_prompt(args) if args.repeat > 1 and not args.dry_run else None
    plan = plan_from_retimed(args.retimed, args.arm, skill=args.skill)
    plan.rehearsed = _rehearsal(args)
    if series is not None:
        return _execute_series(args, plan, *series)
    client = PylibfrankaClient(args.robot_ip, realtime=args.realtime)
    if args.dry_run:
        info = client.info()
        _, joined = prepare(plan, info, start_tolerance_rad=args.start_tolerance_rad)
        client.close()
        summary = {"dry_run": True, "preflight": "passed", "arm": plan.arm, "robot": plan.robot,
                   "commands": len(joined.q), "duration_s": len(joined.q) * 1e-3,
                   "lead_in_commands": joined.lead_in, "lead_out_commands": joined.lead_out,
                   "start_gap_rad": float(abs(info.q - plan.q[0]).max())}
        print_json(summary) if args.json else print(
            f"pre-flight passed: {len(joined.q)} commands ({len(joined.q) * 1e-3:.3f} s, of which a "
            f"{joined.lead_in * 1e-3:.3f}-s lead-in and a {joined.lead_out * 1e-3:.3f}-s stop) for the {plan.arm} "
            "arm; nothing sent"
        )
        return EXIT_OK
    try:
        result = execute(
            plan,
            client,
            robot_ip=args.robot_ip,
            start_tolerance_rad=args.start_tolerance_rad,
            progress=not args.json,
            on_start=lambda: note(
                f"pre-flight passed; streaming {len(plan.q)} planned commands "
                f"({len(plan.q) * 1e-3:.3f} s, with a lead-in from where the arm stands and a stop at rest) to "
                f"the {plan.arm} arm at {args.robot_ip}; Ctrl-C stops the arm"
            ),
        )
    except (KeyboardInterrupt, ExecutionStopped) as exc:
        _keep_partial(exc, args.out)
        raise
    _write_run(args.out, result, first=True)
    summary = result.summary() | {"out": str(args.out)}
    if args.json:
        print_json(summary)
    else:
        print(f"executed {_run_text(result, plan.arm)}; wrote {args.out}")
    return EXIT_OK


def _run_text(result, arm: str) -> str:
    t = result.record.tracking
    tracking = ("" if t is None else f"; tracking error max {t.max_rad * 1e3:.2f} mrad, "
                f"RMS {t.rms_rad * 1e3:.2f} mrad, final {t.final_rad * 1e3:.2f} mrad")
    return (f"{result.record.commands_sent} commands on the {arm} arm in {result.wall_s:.2f} s "
            f"(x{result.record.real_time_factor:.2f} real time){tracking}")


def _write_run(path, result, *, first: bool) -> None:
    """Write one run's recording; the first run of a recording at ``path`` drops the repeats stored beside an
    earlier one there (``PATH.ensemble/robot_NN.h5``), which would otherwise be read as this one's."""
    from ..episode.members import robot_members

    if first:
        for stale in robot_members(path):
            stale.unlink()
    Path(path).parent.mkdir(parents=True, exist_ok=True)  # a repeat's ensemble folder
    write_episode(path, result.episode)


def _keep_partial(exc: BaseException, path, *, first: bool = True) -> None:
    """The recording up to an interruption or a libfranka error, written to ``path`` (as run 1 where ``first``:
    :func:`_write_run`); the exception's own line is made to say so (the caller re-raises)."""
    from ..execution import ExecutionStopped

    if isinstance(exc, ExecutionStopped):
        if not exc.result.record.commands_sent:
            raise InputError(f"{exc.message}; nothing was recorded") from None
        _write_run(path, exc.result, first=first)
        raise InputError(f"{exc.message}; the recording up to it is in {path}") from None
    partial = getattr(exc, "result", None)
    if partial is not None and partial.record.commands_sent:
        _write_run(path, partial, first=first)
        note(f"interrupted: the arm was stopped; {partial.record.commands_sent} cycles recorded in {path}")


def _series_prompt(args) -> tuple[bool, bool]:
    """``(real arm, interactive)`` for ``--repeat``; refused, before anything connects, on a real arm that could
    not be asked between runs."""
    import sys

    from ..execution.franka import executed_platform

    real = executed_platform(args.robot_ip) == "robot"
    interactive = sys.stdin is not None and sys.stdin.isatty()
    if real and not interactive and not args.yes:
        raise InputError("--repeat on a real arm asks before each move back to the start (the scene is reset by "
                         "hand between runs); run it in a terminal, or give --yes")
    return real, interactive


def _execute_series(args, plan, real: bool, interactive: bool) -> int:
    """``--repeat K``: K runs of the plan, the arm brought back to its start between them; run 1 is written to
    ``--out``, run k to ``OUT.ensemble/robot_{k-1:02d}.h5``, where ``compare DEMO OUT`` finds them as the robot's
    runs (the reference a verdict on hardware tests against)."""
    from ..episode.members import ensemble_dir, member_path
    from ..execution import ExecutionStopped, PylibfrankaClient
    from ..execution.franka import execute_repeated

    folder = ensemble_dir(args.out)

    def path_of(k: int):
        return args.out if k == 1 else member_path(folder, "robot", k - 1)

    def before_return(k: int) -> None:
        if real and interactive and not args.yes:
            note(f"run {k - 1} of {args.repeat} done. Reset the scene, then press Enter: the arm moves back to the "
                 "trajectory's start (Ctrl-C ends the series; the runs so far are kept)")
            input()
        else:
            note(f"run {k - 1} of {args.repeat} done; moving the arm back to the trajectory's start")

    runs: list = []
    try:
        for result in execute_repeated(
                plan, lambda: PylibfrankaClient(args.robot_ip, realtime=args.realtime), args.repeat,
                robot_ip=args.robot_ip, start_tolerance_rad=args.start_tolerance_rad, progress=not args.json,
                before_return=before_return,
                on_start=lambda k: note(f"run {k} of {args.repeat}: streaming {len(plan.q)} planned commands to the "
                                        f"{plan.arm} arm at {args.robot_ip}; Ctrl-C stops the arm")):
            k = result.record.run
            _write_run(path_of(k), result, first=k == 1)
            runs.append(result)
            if not args.json:
                print(f"run {k} of {args.repeat}: {_run_text(result, plan.arm)}; wrote {path_of(k)}")
    except (KeyboardInterrupt, ExecutionStopped) as exc:
        k = len(runs) + 1  # the run the interruption or the error ended
        _keep_partial(exc, path_of(k), first=k == 1)
        raise
    if args.json:
        print_json(runs[0].summary() | {"out": str(args.out), "runs": [
            {"run": r.record.run, "out": str(path_of(r.record.run)), "completed": r.record.completed,
             "lost_cycles": r.record.lost_cycles,
             "tracking_error_max_rad": None if r.record.tracking is None else r.record.tracking.max_rad}
            for r in runs]})
    return EXIT_OK


def _rehearsal(args) -> str | None:
    """``--rehearsed REPLAYED``: refuse, before connecting, a trajectory whose rehearsal in simulation met
    what the arm must not (:func:`~tacumi_transfer.pipeline.checks.check_rehearsal`); without it, a real arm
    (an FCI address) gets a warning that nothing was rehearsed."""
    from ..execution.franka import executed_platform
    from ..pipeline.checks import check_rehearsal

    if args.rehearsed is None:
        if executed_platform(args.robot_ip) == "robot":
            note("warning: no --rehearsed REPLAYED: this trajectory's replay in simulation is not checked")
        return None
    rehearsal = check_rehearsal(args.retimed, args.rehearsed, skill=args.skill)
    if not rehearsal.ok:
        more = len(rehearsal.problems) - 1
        raise InputError(f"--rehearsed: not a clean rehearsal of {args.retimed}: {rehearsal.problems[0]}"
                         + (f" (and {more} more)" if more else ""), file=str(args.rehearsed))
    note(f"rehearsed: {args.rehearsed} ran this trajectory in {rehearsal.engine} with every task event, no "
         "reflex and no contact between the arms")
    return str(args.rehearsed)


def register(sub) -> None:
    p = sub.add_parser("execute", help="stream a retimed trajectory to a Franka (libfranka, joint impedance)")
    p.add_argument("retimed", help="retimed episode (tacumi-transfer retime)")
    p.add_argument("--robot-ip", required=True, help="the robot's FCI address (or a franky-sim loopback address)")
    p.add_argument("--arm", choices=("left", "right"), default="right", help="which arm's trajectory (default right)")
    p.add_argument("--skill", type=number(0, None, integer=True), help="execute only this skill (index in the record)")
    p.add_argument("--start-tolerance-rad", type=number(0, 1, lo_open=True), default=START_TOLERANCE_RAD,
                   help=f"largest joint gap between the robot and the trajectory's start (default "
                        f"{START_TOLERANCE_RAD:g} rad)")
    p.add_argument("--rehearsed", metavar="REPLAYED",
                   help="a replay of the same retimed file (tacumi-transfer replay): refuse unless it ran to its "
                        "end with every task event, no collision reflex and no contact between the arms")
    p.add_argument("--dry-run", action="store_true", help="connect, read the robot and run the pre-flight; no motion")
    p.add_argument(
        "--realtime", action="store_true", help="require a real-time kernel (libfranka kEnforce; real robots)"
    )
    p.add_argument("--repeat", type=number(1, 100, integer=True), default=1, metavar="K",
                   help="execute it K times, the arm moved back to the start between runs (asked first on a real "
                        "arm: the scene is reset by hand); run 1 goes to --out, run k to OUT.ensemble/robot_NN.h5, "
                        "where compare finds them as the robot's runs")
    p.add_argument("--yes", action="store_true", help="with --repeat on a real arm: do not ask between runs")
    p.add_argument("--out", type=out_file, help="executed robot episode (.h5)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_execute)
