"""The modality x architecture grid beside the seed paper's Tables I and II, as HTML.

Reads the result of :func:`tacumi_transfer.segmentation.ablation.run_ablation`
(``ablation.json``): one row per (modality set, architecture), each metric as
``{"mean", "sd", "values"}`` over training seeds. Two renderings:

- the paper's layout, one table per domain (Table I: handheld test, Table II: robot),
  modality sets down, architectures across, each cell ``mean ± sd`` of frame-wise
  accuracy over seeds with the paper's figure beneath it;
- every metric of every row (accuracy overall and on non-idle frames, edit,
  F1@{10,25,50}) for both domains, so a cross-domain claim can be read against the
  spread over seeds.

``sd`` is the sample standard deviation (ddof 1); with one seed it is absent and
the cell shows the mean alone.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

from .._atomic import write_text_atomic
from ..segmentation.ablation import MODALITY_SETS, OURS
from .style import STYLE

_DOMAINS = (("hand", "Table I: handheld test episodes", 0), ("robot", "Table II: robot (teleop) episodes", 1))
_METRICS = (("accuracy", "acc"), ("non_idle_accuracy", "non-idle acc"), ("edit", "edit"), ("f1@10", "F1@10"),
            ("f1@25", "F1@25"), ("f1@50", "F1@50"))


def stat_text(stat: dict | None) -> str:
    """``"93.3 ± 0.4"`` from ``{"mean", "sd"}`` (percent or score points); ``"-"`` when there is no figure."""
    if not stat or stat.get("mean") is None:
        return "-"
    sd = stat.get("sd")
    return f"{stat['mean']:.1f}" + ("" if sd is None else f" ± {sd:.1f}")


def _cell(text: str) -> str:
    return f"<td>{text}</td>"


def _scored_domains(ablation: dict) -> list[tuple[str, str, int]]:
    """``_DOMAINS`` less the robot one when no row was scored cross-domain."""
    return [d for d in _DOMAINS if d[0] == "hand" or any(r.get(d[0]) for r in ablation["rows"])]


def paper_tables_html(ablation: dict) -> str:
    """Tables I and II in the paper's layout, measured (mean ± sd over seeds) above the paper's accuracy."""
    rows = [r for r in ablation["rows"] if r["modalities"] != OURS.name]
    archs = list(dict.fromkeys(r["arch"] for r in rows))
    sets = [s for s in MODALITY_SETS if any(r["modalities"] == s for r in rows)]
    by_key = {(r["modalities"], r["arch"]): r for r in rows}
    ours = [r for r in ablation["rows"] if r["modalities"] == OURS.name]
    out = []
    for domain, title, paper_index in _scored_domains(ablation):
        head = '<th class="l">modalities</th>' + "".join(f"<th>{html.escape(a)}</th>" for a in archs)
        body = []
        for s in sets:
            cells = []
            for a in archs:
                r = by_key.get((s, a))
                if r is None or not r.get(domain):
                    cells.append(_cell("-"))
                    continue
                paper = r.get("paper")
                paper_text = "paper -" if not paper else f"paper {paper[paper_index] * 100:.1f}"
                cells.append(_cell(f"<b>{stat_text(r[domain]['accuracy'])}</b><br>"
                                   f'<span class="note">{paper_text}</span>'))
            body.append(f'<tr><td class="l">{html.escape(s)}</td>{"".join(cells)}</tr>')
        for r in ours:
            if r.get(domain):
                label = f"ours ({r['arch']}; {', '.join(r['features'])}; F/T {r['ft_mode']})"
                body.append(f'<tr><td class="l">{html.escape(label)}</td>'
                            f'<td colspan="{max(len(archs), 1)}"><b>{stat_text(r[domain]["accuracy"])}</b></td></tr>')
        out.append(f"<h3>{html.escape(title)}: frame-wise accuracy (%)</h3><table><tr>{head}</tr>"
                   f"{''.join(body)}</table>")
    return "".join(out)


def metrics_table_html(ablation: dict) -> str:
    """Every metric of every row, handheld and robot, as mean ± sd over the training seeds."""
    domains = [d for d, _, _ in _scored_domains(ablation)]
    head = '<th class="l">modalities</th><th class="l">model</th>' + "".join(
        f"<th>{d} {html.escape(label)}</th>" for d in domains for _, label in _METRICS)
    body = []
    for r in ablation["rows"]:
        cells = "".join(_cell(stat_text((r.get(d) or {}).get(m))) for d in domains for m, _ in _METRICS)
        body.append(f'<tr><td class="l">{html.escape(r["modalities"])}</td>'
                    f'<td class="l">{html.escape(r["arch"])}</td>{cells}</tr>')
    return f'<table class="wide"><tr>{head}</tr>{"".join(body)}</table>'


def grid_section_html(ablation: dict) -> str:
    """The grid's protocol line, Tables I/II and the full metric table."""
    majority = ablation.get("majority_baseline") or {}

    def pct(x):
        return "-" if x is None else f"{x:.1f}"

    seeds = ablation.get("seeds", [])
    protocol = (f'{ablation["train_episodes"]} handheld training, {ablation.get("val_episodes", 0)} validation and '
                f'{ablation["test_episodes"]} test episodes; {ablation["cross_episodes"]} robot (teleop) episodes '
                f'scored cross-domain; {ablation["epochs"]} epochs at most; training seeds {seeds} (mean ± sample '
                f'sd over them); feature seed {ablation.get("feature_seed")}; F/T feature of the grid: '
                f'{ablation.get("ft_mode")}; background class: none. Always predicting idle scores '
                f'{pct(majority.get("hand"))} % hand / {pct(majority.get("robot"))} % robot. '
                "Paper figures: the seed paper's Tables I and II (frame-wise accuracy).")
    return (f'<p class="note">{html.escape(protocol)}</p>' + paper_tables_html(ablation)
            + "<h3>Every metric, mean ± sd over seeds</h3>" + metrics_table_html(ablation))


def write_grid_report(out_dir: str | Path, ablation: dict, heatmap_png: bytes | None = None) -> Path:
    """``out_dir/ablation.html``: a self-contained page (no network) of the grid; written atomically."""
    img = ("" if not heatmap_png else
           f'<img alt="per-class F1" src="data:image/png;base64,{base64.b64encode(heatmap_png).decode()}">')
    body = "<h1>Segmenter grid: trained on handheld demos, scored on handheld and robot data</h1>" \
           + grid_section_html(ablation) + img
    page = (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>tacumi-transfer segmenter grid'
            f"</title><style>{STYLE}</style></head><body>{body}</body></html>")
    path = Path(out_dir) / "ablation.html"
    write_text_atomic(path, page)
    return path
