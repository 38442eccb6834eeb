"""`segctl report <run> [<run> ...]`: one self-explanatory HTML page with the thesis's figures."""

from __future__ import annotations

import html
import json
from typing import Any

from segctl.config import ReportConfig, TrainAcConfig, validate_config
from segctl.errors import SegctlError
from segctl.files import write_text_atomic
from segctl.report.evaluation_figures import evaluate_figures
from segctl.report.figures import (
    Figure,
    algorithm_curve_figure,
    collect_figures,
    learning_curve_figure,
    median_curve_figure,
    run_algorithm,
    same_config_groups,
    summary_statistic,
    train_ac_figures,
    train_sae_figures,
)
from segctl.report.sweep_figures import sweep_figures
from segctl.run_inputs import usable_run
from segctl.runner import Context, Plan
from segctl.runs import Run, display_status

FIGURES_BY_COMMAND = {
    "collect": collect_figures,
    "train-ac": train_ac_figures,
    "train-sae": train_sae_figures,
    "evaluate": evaluate_figures,
    "sweep": sweep_figures,
}
_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }
td, th { border: 1px solid #ccc; padding: 2px 8px; text-align: left; vertical-align: top; }
figure { margin: 1em 0 2em; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #444; font-size: 0.9em; } .warn { background: #fff3cd; padding: 0.5em; }
details { margin-bottom: 1em; }
"""


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, dict):
        flat: dict[str, Any] = {}
        for key, value in data.items():
            flat.update(_flatten(value, f"{prefix}{key}."))
        return flat
    return {prefix[:-1]: data}


def _format(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list) and len(value) > 8:
        return html.escape(json.dumps(value[:8])[:-1] + ", …]")
    return html.escape(json.dumps(value) if isinstance(value, (list, dict, bool)) or value is None else str(value))


def _table(data: dict[str, Any]) -> str:
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{_format(v)}</td></tr>" for k, v in data.items())
    return f"<table>{rows}</table>"


def _rows_table(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return ""
    header = "".join(f"<th>{html.escape(k)}</th>" for k in rows[0])
    body = "".join("<tr>" + "".join(f"<td>{_format(v)}</td>" for v in row.values()) + "</tr>" for row in rows)
    return f"<table><tr>{header}</tr>{body}</table>"


def _figure_html(figure: Figure) -> str:
    name, caption = figure
    return f'<figure><img src="{html.escape(name)}" alt="{html.escape(caption)}"><figcaption>{html.escape(caption)}</figcaption></figure>'


def _run_section(run: Run, index: int, figures: list[Figure], problems: list[str]) -> str:
    info = run.info()
    status = display_status(info, run.path)
    parts = [f'<h2 id="run-{index}">{html.escape(run.command)} run {html.escape(run.id)}</h2>']
    if status != "completed":
        note = f"This run is <b>{html.escape(status)}</b>"
        if info.get("error"):
            note += f": {html.escape(str(info['error']))}"
        parts.append(f'<p class="warn">{note}. The figures show what it had written so far.</p>')
    parts.append(_table({"status": status, "started": info.get("started"), "finished": info.get("finished"),
                         "seed": info.get("seed"), "git commit": info.get("git_commit"), "parents": info.get("parents")}))
    summary = run.summary()
    parts.append("<h3>Summary</h3>")
    if summary:
        table = summary.pop("table", None)
        parts.append(_table(_flatten(summary)))
        if table:
            parts.append("<h3>Rollouts (success table)</h3>" + _rows_table(table))
    else:
        parts.append("<p>(no summary yet)</p>")
    parts.append(f"<details><summary>Config</summary>{_table(_flatten(run.config()))}</details>")
    parts += [f'<p class="warn">{html.escape(p)}</p>' for p in problems]
    parts += [_figure_html(f) for f in figures]
    return "\n".join(parts)


def _learner_row(run: Run) -> dict[str, Any]:
    """A train-ac run in the comparison: its task, when it first balanced, its return against the LQR's."""
    from segctl.rl.policies.policy import lqr_return

    summary = run.summary() or {}
    config = run.config()
    final = summary.get("final_greedy_return")
    try:  # the LQR on the run's own reward, plant and start (as evaluate and the sweeps compare)
        ratio = abs(final) / abs(lqr_return(validate_config(TrainAcConfig, config))) if final is not None else None
    except (SegctlError, ValueError):  # a learner no longer registered, an old config: no ratio, still a row
        ratio = None
    return {"run": run.id, "preset": run.preset() or "-", "algorithm": run_algorithm(run),
            "observed": "the code" if "--encoder" in (run.info().get("argv") or []) else ", ".join(config.get("observed") or []),
            "status": display_status(run.info(), run.path),
            "first_balanced_trial": summary.get("first_balanced_trial"), "return / LQR's": ratio,
            **{k: summary.get(k) for k in ("trials", "ms_per_trial")}}


def _comparison(runs: list[Run], folder: Any) -> str:
    learners = [r for r in runs if r.command == "train-ac" and r.metrics()]
    if len(learners) < 2:
        return ""
    parts = ["<h2>Comparison of train-ac runs</h2>",
             "<p>Each learner's first balanced trial (every real trial counts) and its final greedy return "
             "against the saturated LQR's on the same reward, plant and start (1 is the LQR).</p>",
             _figure_html(learning_curve_figure(learners, folder, "compare"))]
    if len({run_algorithm(run) for run in learners}) > 1:
        parts.append(_figure_html(algorithm_curve_figure(learners, folder, "compare")))
    parts.append(_rows_table([_learner_row(run) for run in learners]))
    for n, group in enumerate(same_config_groups(learners)):
        parts.append(_figure_html(median_curve_figure(group, folder, f"group{n}")))
        summaries = [g.summary() or {} for g in group]
        parts.append(_table({
            "runs (seeds)": ", ".join(f"{g.id} ({g.info().get('seed')})" for g in group),
            "median first_balanced_trial": summary_statistic([s.get("first_balanced_trial") for s in summaries]),
            "median final_greedy_return": summary_statistic([s.get("final_greedy_return") for s in summaries]),
        }))
    return "\n".join(parts)


def prepare(context: Context, references: list[str]) -> Plan:
    """The runs a page covers: each must be readable (a damaged one is named, exit 2)."""
    runs = [usable_run(context.root, reference, None if reference != "latest" else "train-ac") for reference in references]
    ids = [r.id for r in runs]
    return Plan("report", ReportConfig(runs=ids), lambda config, run: run_report(runs, run), parents=ids)


def run_report(runs: list[Run], run: Run) -> dict[str, Any]:
    try:
        return _write_report(runs, run)
    except OSError:  # a full disk: no half page is left behind, and its space goes back to run.json
        for figure in run.path.glob("*.png"):
            figure.unlink(missing_ok=True)
        raise


def _write_report(runs: list[Run], run: Run) -> dict[str, Any]:
    folder = run.path
    sections, figure_files = [], []
    for index, target in enumerate(runs):
        problems: list[str] = []
        try:
            figures = FIGURES_BY_COMMAND.get(target.command, lambda *a: [])(target, folder, f"run{index}")
        except OSError:  # a full disk: the run fails, never a page without its figures
            raise
        except Exception as error:  # a half-written run: say so on the page, keep going
            figures = []
            problems.append(f"Some figures could not be drawn: {type(error).__name__}: {error}")
        figure_files += [name for name, _ in figures]
        sections.append(_run_section(target, index, figures, problems))
    comparison = _comparison(runs, folder)
    figure_files += [line.split('src="')[1].split('"')[0] for line in comparison.split("<figure>")[1:]]
    contents = "".join(f'<li><a href="#run-{i}">{html.escape(r.command)} {html.escape(r.id)}</a></li>' for i, r in enumerate(runs))
    page = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>segctl report</title><style>{_STYLE}</style></head><body>"
        f"<h1>segctl report</h1><p>{len(runs)} run(s). Figures follow the thesis <i>Deep Learning for Actor-Critic "
        f"Reinforcement Learning</i>; each caption names the figure it corresponds to.</p><ul>{contents}</ul>"
        f"{comparison}{''.join(sections)}</body></html>"
    )
    write_text_atomic(folder / "index.html", page)
    return {"page": str(folder / "index.html"), "figures": len(figure_files), "figure_files": figure_files,
            "runs": [r.id for r in runs]}
