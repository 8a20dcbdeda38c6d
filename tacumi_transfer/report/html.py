"""The demo report: one self-contained HTML file (plots embedded as data URIs, no network) + summary.json.

Sections follow the pipeline: calibration, mapping, retiming, replay and
wrench comparison, segmentation. Each reads its part of the summary dict that
:func:`tacumi_transfer.demo.run_demo` builds; a missing part is left out. The
page carries a tiny script that counts script errors into
``document.body.dataset.errors`` and marks ``data-rendered``, which the browser
test reads.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

from .._atomic import write_text_atomic
from ..compare.mount import components_text
from ..jsonio import dumps
from .grid import grid_section_html
from .style import STYLE

_SCRIPT = """
document.body.dataset.errors = "0";
window.addEventListener("error", function () {
  document.body.dataset.errors = String(Number(document.body.dataset.errors) + 1);
});
document.body.dataset.rendered = String(document.images.length);
"""


def _img(data: bytes | None, alt: str) -> str:
    if not data:
        return ""
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(data).decode()}">'


def _fmt(v, digits: int = 3) -> str:
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return html.escape(str(v))


def _table(header: list[str], rows: list[list], classes: list[str] | None = None, left: int = 1) -> str:
    head = "".join(f'<th class="{"l" if i < left else ""}">{html.escape(h)}</th>' for i, h in enumerate(header))
    body = []
    for k, row in enumerate(rows):
        # A row's class is a verdict read from a file: escaped like any text (it once let a crafted file inject markup).
        cls = f' class="{html.escape(classes[k], quote=True)}"' if classes and classes[k] else ""
        cells = "".join(f'<td class="{"l" if i < left else ""}">{_fmt(v)}</td>' for i, v in enumerate(row))
        body.append(f"<tr{cls}>{cells}</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _kpis(items: list[tuple[str, str]]) -> str:
    return "".join(f'<span class="kpi">{html.escape(k)}<b>{html.escape(v)}</b></span>' for k, v in items)


def _calibration(s: dict) -> str:
    t, p, f = s.get("calibrate_tracker"), s.get("calibrate_pivot"), s.get("calibrate_ft")
    if not (t and p and f):  # the section needs all three calibrations
        return ""
    rows = [["tracker (robot-world-hand-eye)", f"{t['residual_rms_mm']:.2f} mm / {t['residual_rms_deg']:.3f} deg",
             f"X {t['X_error_mm']:.2f} mm, {t['X_error_deg']:.3f} deg; Y {t['Y_error_mm']:.2f} mm, "
             f"{t['Y_error_deg']:.3f} deg", _transform_interval(t.get("interval")), _rejected(t, "pairs")],
            ["pivot (TCP)", f"{p['residual_rms_mm']:.2f} mm", f"TCP {p['tcp_error_mm']:.2f} mm",
             "-" if not p.get("interval") else f"TCP +-{p['interval']['tcp_mm']:.2f} mm", _rejected(p, "poses")],
            ["F/T payload", f"mass {f['mass_kg']:.4f} kg", f"mass {f['mass_error_pct']:+.3f} %, COM "
             f"{f['com_error_mm']:.3f} mm, bias {f['force_bias_error_n']:.4f} N",
             "-" if not f.get("interval") else f"mass +-{f['interval']['mass_g']:.2f} g, COM "
             f"+-{f['interval']['com_mm']:.2f} mm, bias +-{f['interval']['force_bias_n']:.3f} N", "-"]]
    if "calibrate_board" in s:
        b = s["calibrate_board"]
        rows.append(["board registration", f"{b['residual_rms_mm']:.2f} mm",
                     f"{b['error_mm']:.2f} mm, {b['error_deg']:.3f} deg", _transform_interval(b.get("interval")),
                     "-"])
    return "<h2>1. Calibration</h2>" + _table(
        ["calibration", "residual", "error against ground truth (synthetic)", "95 % interval (widest)",
         "outliers rejected"], rows, left=5)


def _transform_interval(interval: dict | None) -> str:
    if not interval:
        return "-"
    free = interval.get("unidentifiable", 0)
    return (f"+-{interval['rotation_deg']:.3f} deg, +-{interval['translation_mm']:.2f} mm"
            + (f"; {free} component(s) not determined by the data" if free else ""))


def _rejected(block: dict, what: str) -> str:
    if "inliers" not in block or what not in block:
        return "-"
    return f"{block[what] - block['inliers']} of {block[what]} {what}"


def _mapping(s: dict) -> str:
    m, r = s.get("map"), s.get("retime")
    if not m:
        return ""
    rows = [[arm, f"{v['reached_fraction'] * 100:.1f} %", v["worst_position_residual_mm"], v["min_manipulability"],
             v["min_joint_margin_rad"], v["self_collision_frames"]] for arm, v in m.items() if isinstance(v, dict)]
    out = "<h2>2. Kinematic mapping and retiming</h2>"
    out += _table(["arm", "reached", "worst residual (mm)", "min manipulability", "min joint margin (rad)",
                   "self-collision frames"], rows)
    out += f'<p class="note">Arm-arm collision frames: {m.get("arm_arm_collision_frames", 0)}.</p>'
    if r:
        out += _kpis([("skills", str(r["skills"])), ("demo", f"{r['demo_s']:.1f} s"),
                      ("robot (retimed)", f"{r['robot_s']:.1f} s"),
                      ("within 1 mm TCP", f"{r['skills_within_1mm']}/{r['skills']}")])
        lim = r["limit_ratios"]
        out += _table(["arm", "position", "velocity", "acceleration", "jerk"],
                      [[a, v["position"], v["velocity"], v["acceleration"], v["jerk"]] for a, v in lim.items()])
        out += '<p class="note">Worst ratio to Franka\'s limits over the 1 kHz trajectory (finite differences; ' \
               '&le; 1 is within).</p>'
        if r.get("per_skill"):
            out += "<details><summary>per-skill retiming</summary>" + _table(
                ["#", "skill", "demo (s)", "robot (s)", "time scale", "max TCP error (mm)"],
                [[i, k["class"], k["demo_s"], k["robot_s"], k["alpha"], k["max_tcp_error_mm"]]
                 for i, k in enumerate(r["per_skill"])]) + "</details>"
    return out


def _wrench(s: dict, images: dict) -> str:
    rp, c = s.get("replay"), s.get("compare")
    if not c:
        return ""
    out = "<h2>3. Replay and wrench comparison</h2>"
    if rp:
        out += _kpis([("replayed robot time", f"{rp['robot_s']:.1f} s"), ("real-time factor", f"{rp['rtf']:.2f}x"),
                      ("grasps caught", f"{rp['grasps_caught']}/{rp['grasps']}"),
                      ("clips holding the cable", str(rp["clips"]))])
    cal, inj, floor = c["calibrated"], c.get("injected"), c.get("floor")
    out += _kpis([("force-vector NRMSE (true calibration)", f"{cal['overall']['force_nrmse']:.3f}"),
                  ("torque-vector NRMSE", f"{cal['overall']['torque_nrmse']:.3f}")]
                 + ([("per-skill median", f"{cal['skill_force_nrmse']['median']:.3f}")]
                    if "skill_force_nrmse" in cal else [])
                 + ([("repeatability floor (10 um nudge)", f"{floor['overall']['force_nrmse']:.3f}")] if floor else [])
                 + ([(f"force NRMSE with injected error ({inj['error']})", f"{inj['overall']['force_nrmse']:.3f}")]
                    if inj else []))
    if inj and "rise" in inj:
        rise = inj["rise"]
        text = "Injected / true per-axis NRMSE: " + ", ".join(f"{a} x{v:.2f}" for a, v in rise["nrmse_ratio"].items())
        out += f'<p class="note">{html.escape(text)}.</p>'
    out += f'<p class="note">Verdicts (true calibration): {html.escape(json.dumps(cal["verdicts"]))}. ' \
           f'{html.escape(c.get("thresholds", ""))}</p>'
    out += _engine_agreement(c.get("engine_agreement"))
    out += _img(images.get("overlay"), "wrench overlay") + _img(images.get("skills"), "per-skill NRMSE")
    rows, classes = [], []
    floor_of = (cal.get("floor") or {}).get("per_skill", {})
    for k in cal["skills"]:
        floor_k = floor_of.get(k["index"], floor_of.get(str(k["index"]), float("nan")))
        rows.append([k["index"], k["class_name"], f"{k['demo_start']:.1f}-{k['demo_end']:.1f}", k["force_nrmse"],
                     floor_k, k["torque_nrmse"], k["rmse"]["fx"], k["rmse"]["fy"], k["rmse"]["fz"],
                     k["pearson"]["fy"], k["peak_force_demo_n"], k["peak_force_replay_n"], k["verdict"]])
        classes.append(k["verdict"])
    out += "<details open><summary>per-skill table</summary>" + _table(
        ["#", "skill", "demo (s)", "F NRMSE", "floor", "T NRMSE", "RMSE fx (N)", "RMSE fy", "RMSE fz", "r(fy)",
         "peak demo (N)", "peak sim (N)", "verdict"], rows, classes, left=2) + "</details>"
    return out


def _engine_agreement(a: dict | None) -> str:
    """The first demo's replay in both engines (``compare --other-engine``): each cell's settings, events re-enacted
    and verdict, then the agreement's sentences."""
    if not a:
        return ""
    rows = []
    for cell, events, ok, verdict, runs in zip(a["cells"], a["events"], a["events_ok"], a["verdicts"], a["runs"],
                                               strict=True):
        rows.append([cell.get("engine", "?"), cell.get("physics_rate_hz"), cell.get("solver_iterations"), runs,
                     f"{ok}/{len(events)}", verdict or "-"])
    lines = "".join(f"<li>{html.escape(s)}</li>" for s in a.get("sentences", []))
    return ("<h3>Engine agreement (the sim-to-sim gap)</h3>"
            + _table(["engine", "physics (Hz)", "solver iterations", "runs", "events re-enacted", "verdict"], rows)
            + f"<ul>{lines}</ul>")


def _num(x) -> str:
    return "-" if x is None else f"{x:.1f}"


def _dataset(s: dict) -> str:
    d = s.get("dataset_transfer")
    if not d or not d.get("dataset"):
        return ""
    out = f"<h3>Every handheld demo ({d['demos']}), as a dataset</h3>"
    cal, inj = d["dataset"].get("calibrated"), d["dataset"].get("injected")
    if cal is None:
        return out
    f, ev = cal["force_nrmse"], cal["events"]
    out += _kpis([("verdicts (true calibration)", json.dumps(cal["verdicts"])),
                  ("force NRMSE over demos", f"{_fmt(f['mean'])} +- {'-' if f['sd'] is None else _fmt(f['sd'])}"),
                  ("task events re-enacted", f"{ev['re_enacted']}/{ev['total']}"),
                  ("replay real-time factor (median)", f"{_fmt(d['replay'].get('rtf_median'), 2)}x")])
    rows = []
    for name, block in (("true calibration", cal), ("injected error", inj)):
        est = (block or {}).get("calibration_estimate")
        if est:
            rows.append([name, est["demos_pooled"], est["samples"], components_text(est["rotation_deg"]),
                         components_text(est["offset_mm"]), est["note"]])
    if rows:
        out += "<p class=\"note\">The F/T-mount correction pooled over every demo's usable samples " \
               "(one rig, one mount).</p>" + _table(["comparison", "demos", "samples", "rotation (deg)",
                                                   "offset (mm)", "note"], rows)
    rig_rows = []
    for name, block in (("true calibration", cal), ("injected error", inj)):
        rig = (block or {}).get("rig")
        if rig:
            effects = "; ".join(f"{k} {_fmt(e['value'], 3)} ({_fmt(e['ci'][0], 3)} to {_fmt(e['ci'][1], 3)}, "
                                f"{e['demos']} demos)" for k, e in rig["effects"].items())
            rig_rows.append([name, ", ".join(rig["faults"]) or "none", effects or "-",
                             (rig["reasons"] or [""])[0]])
    if rig_rows:
        out += "<p class=\"note\">The rig's faults: every demo's payload check and force scale pooled by a " \
               "random-effects meta-analysis, with the pooled mount (one rig, one calibration); a fault caps " \
               "every demo at marginal.</p>" + _table(["comparison", "faults named", "pooled effects", "first reason"],
                                                     rig_rows)
    per = [[n, v["overall"], v["force_nrmse"], v["skill_median"], v["first_reason"] or ""]
           for n, v in cal["per_demo"].items()]
    out += _table(["demo", "verdict", "F NRMSE", "per-skill median", "first reason"], per,
                  [r[1] or "" for r in per])
    return out


def _segmentation(s: dict, images: dict) -> str:
    g = s.get("segmentation")
    if not g:
        return ""
    out = "<h2>4. Event segmentation: trained on handheld, scored on handheld and robot (teleop)</h2>"
    seeds = g.get("seeds", [])
    majority = g.get("majority_baseline", {})
    out += f'<p class="note">{g["train_episodes"]} handheld training episodes, {g["test_episodes"]} handheld test, ' \
           f'{g["cross_episodes"]} teleop episodes; {g["epochs"]} epochs; training seeds {seeds} (figures are ' \
           f'means over them); background: none. Always predicting idle scores ' \
           f'{_num(majority.get("hand"))} % hand / {_num(majority.get("robot"))} % robot. Paper numbers: ' \
           'frame-wise accuracy hand / robot from the seed paper\'s Tables I and II.</p>'
    rows = []
    for r in g["rows"]:
        h, rb = r["hand"], r.get("robot", {})
        paper = r.get("paper") or [None, None]
        rows.append([r["modalities"], r["arch"], h["accuracy"], _num(h.get("non_idle_accuracy")), h["edit"],
                     h["f1@50"], rb.get("accuracy", float("nan")), _num(rb.get("non_idle_accuracy")),
                     rb.get("edit", float("nan")), rb.get("f1@25", float("nan")), rb.get("f1@50", float("nan")),
                     "-" if paper[0] is None else f"{paper[0] * 100:.1f}",
                     "-" if paper[1] is None else f"{paper[1] * 100:.1f}"])
    out += _table(["modalities", "model", "hand acc", "hand non-idle", "hand edit", "hand F1@50", "robot acc",
                   "robot non-idle", "robot edit", "robot F1@25", "robot F1@50", "paper hand", "paper robot"],
                  rows, left=2)
    if g.get("grid"):
        out += "<h3>The grid beside the seed paper's Tables I and II</h3>" + grid_section_html(g["grid"])
    for key, alt in (("per_class_f1", "per-class F1"), ("confusion", "confusion matrices"),
                     ("timelines", "timelines")):
        out += _img(images.get(key), alt)
    return out


def render_report(summary: dict, images: dict[str, bytes]) -> str:
    s = summary.get("stages", {})
    head = _kpis([(k, v) for k, v in summary.get("headline", {}).items()])
    body = (f"<h1>tacumi-transfer: will these handheld demos transfer to a robot?</h1>"
            f'<p class="note">Built-in simulated cable-mounting task, seed {summary.get("seed")}; '
            f'wall time {summary.get("wall_time_s", 0):.0f} s on this machine.</p>{head}'
            + _calibration(s) + _mapping(s) + _wrench(s, images) + _dataset(s) + _segmentation(s, images)
            + "<h2>Rerun a stage</h2><pre>" + html.escape("\n".join(summary.get("commands", []))) + "</pre>")
    return (f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>tacumi-transfer report</title>"
            f"<style>{STYLE}</style></head><body>{body}<script>{_SCRIPT}</script></body></html>")


def write_report(out_dir: str | Path, summary: dict, images: dict[str, bytes]) -> Path:
    """``report.html`` and ``summary.json`` in ``out_dir``, each written atomically."""
    out_dir = Path(out_dir)
    write_text_atomic(out_dir / "summary.json", dumps(summary))
    path = out_dir / "report.html"
    write_text_atomic(path, render_report(summary, images))
    return path
