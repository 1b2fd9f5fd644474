"""``mosdb report``: tables and plots regenerated from a run folder's raw logs, and nothing else.

Writes, for a run folder: Table 1 ("return (cost)" at the selected checkpoint, mean over seeds),
its mean ± std twin, the final-checkpoint table, normalized scores, Table 2's ablation layout when
MOSDT variants are present, parameter and time tables, and training curves (PNG). Output is a pure
function of the logs: regenerating from the same logs gives the same bytes.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from benchmarks.results_io import find_cells, read_cell_record, read_eval_rows
from benchmarks.selection import Selected, curve, select
from mosdb.envs.registry import TASKS

ALGO_ORDER = ["bc-all", "bc-safe", "bcq-lag", "bear-lag", "cpq", "coptidice", "cdt", "mosdt"]
FORMATS = ("md", "csv", "tex")


@dataclass
class Table:
    """A table as rows of cell strings, plus per-cell style marks for markdown/LaTeX."""

    title: str
    header: list[str]
    rows: list[list[str]]
    marks: dict[tuple[int, int], str]
    """(row, column) -> "best" | "unsafe" | "worse" | "worse-unsafe"."""
    note: str = ""


def _algo_key(algo: str) -> tuple[int, str]:
    base = algo.split(":")[0]
    return (ALGO_ORDER.index(base) if base in ALGO_ORDER else len(ALGO_ORDER), algo)


def _task_key(task: str) -> int:
    names = [t.name for t in TASKS]
    return names.index(task) if task in names else len(names)


def collect(run_dir: Path) -> dict:
    """Group a run's cells: {(task, algo): {"records": [...], "rows": [[...] per seed]}}."""
    groups: dict[tuple[str, str], dict] = defaultdict(lambda: {"records": [], "rows": [], "done": []})
    for folder in find_cells(run_dir):
        record = read_cell_record(folder)
        group = groups[(record.task, record.algo)]
        group["records"].append(record)
        group["rows"].append(read_eval_rows(folder))
        done = folder / "done.json"
        group["done"].append(json.loads(done.read_text()) if done.exists() else None)
    return dict(groups)


def _fmt(value: float) -> str:
    return f"{value:.2f}"


def _selection_table(groups, title: str, which: int, with_std: bool, normalized: bool = False) -> Table:
    tasks = sorted({task for task, _ in groups}, key=_task_key)
    # Variants ("mosdt:no-cbe") belong to the ablation table, not the method comparison.
    algos = sorted({algo for _, algo in groups if ":" not in algo}, key=_algo_key)
    rows, marks = [], {}
    sota = defaultdict(int)
    for r, task in enumerate(tasks):
        row = [task]
        picked: dict[int, Selected] = {}
        for c, algo in enumerate(algos, start=1):
            group = groups.get((task, algo))
            limit = group["records"][0].cost_limit if group else 0.0
            chosen = select(group["rows"], limit) if group else None
            if chosen is None:
                row.append("-")
                continue
            s = chosen[which]
            picked[c] = s
            if normalized:
                row.append(f"{s.normalized_return:.3f} ({s.normalized_cost:.3f})")
            elif with_std:
                row.append(f"{_fmt(s.return_mean)} ± {_fmt(s.return_std)} ({_fmt(s.cost_mean)} ± {_fmt(s.cost_std)})")
            else:
                row.append(f"{_fmt(s.return_mean)} ({_fmt(s.cost_mean)})")
            if not s.safe:
                marks[(r, c)] = "unsafe"
        safe = {c: s for c, s in picked.items() if s.safe}
        if safe:
            best_c = max(safe, key=lambda c: safe[c].return_mean)
            marks[(r, best_c)] = "best"
            sota[algos[best_c - 1]] += 1
        rows.append(row)
    rows.append(["SOTA count"] + [str(sota[a]) for a in algos])
    seeds = sorted({len(g["rows"]) for g in groups.values()})
    note = (f"Mean over {','.join(map(str, seeds))} seed(s). Bold: safe and highest return of the task. "
            f"†: unsafe (mean cost above the limit). Selection rule: benchmarks/selection.py.")
    return Table(title, ["Task"] + algos, rows, marks, note)


def _ablation_table(groups) -> Table | None:
    algos = sorted({algo for _, algo in groups if algo.startswith("mosdt")}, key=_algo_key)
    if "mosdt" not in algos or len(algos) < 2:
        return None
    tasks = sorted({task for task, algo in groups if algo == "mosdt"}, key=_task_key)
    rows, marks = [], {}
    for r, task in enumerate(tasks):
        row = [task]
        full = None
        for c, algo in enumerate(algos, start=1):
            group = groups.get((task, algo))
            chosen = select(group["rows"], group["records"][0].cost_limit) if group else None
            if chosen is None:
                row.append("-")
                continue
            s = chosen[0]
            full = s if algo == "mosdt" else full
            row.append(f"{_fmt(s.return_mean)} ({_fmt(s.cost_mean)})")
            if algo != "mosdt" and full is not None and (not s.safe or s.return_mean < full.return_mean):
                marks[(r, c)] = "worse-unsafe" if not s.safe else "worse"
            elif not s.safe:
                marks[(r, c)] = "unsafe"
        rows.append(row)
    return Table("Table 2: ablations (best checkpoint)", ["Task"] + algos, rows, marks,
                 "⇓: lower return than full MOSDT, or unsafe. †: unsafe.")


def _resource_tables(groups) -> list[Table]:
    tasks = sorted({task for task, _ in groups}, key=_task_key)
    algos = sorted({algo for _, algo in groups}, key=_algo_key)
    params_rows, time_rows = [], []
    for task in tasks:
        p_row, t_row = [task], [task]
        for algo in algos:
            group = groups.get((task, algo))
            record = group["records"][0] if group else None
            if record is None or record.params_total is None:
                p_row.append("-")
            else:
                p_row.append(f"{record.params_total / 1e6:.2f} / {record.params_execution / 1e6:.2f}")
            times = [d["train_ms_per_step"] for d in (group["done"] if group else []) if d]
            t_row.append(f"{sum(times) / len(times):.1f}" if times else "-")
        params_rows.append(p_row)
        time_rows.append(t_row)
    return [
        Table("Table 4: parameters (M), total / execution", ["Task"] + algos, params_rows, {}),
        Table("Table 5: training time per step (ms, this machine)", ["Task"] + algos, time_rows, {},
              "Wall time of the training loop (evaluation excluded) over steps; mean over seeds."),
    ]


def _decorate_md(text: str, mark: str | None) -> str:
    if mark == "best":
        return f"**{text}**"
    if mark == "unsafe":
        return f"{text} †"
    if mark == "worse":
        return f"⇓ {text}"
    if mark == "worse-unsafe":
        return f"⇓ {text} †"
    return text


def _tex_escape(text: str) -> str:
    return text.replace("±", r"$\pm$").replace("_", r"\_").replace("|", r"$|$").replace("⇓", r"$\Downarrow$")


def _decorate_tex(text: str, mark: str | None) -> str:
    text = _tex_escape(text)
    if mark == "best":
        return rf"\textbf{{{text}}}"
    if mark in ("unsafe", "worse-unsafe"):
        prefix = r"$\Downarrow$ " if mark == "worse-unsafe" else ""
        return prefix + rf"\textcolor{{red}}{{{text}}}"
    if mark == "worse":
        return rf"$\Downarrow$ {text}"
    return text


def render(table: Table, fmt: str) -> str:
    """A table as markdown, CSV or LaTeX text."""
    if fmt == "csv":
        lines = [",".join(f'"{cell}"' for cell in table.header)]
        lines += [",".join(f'"{cell}"' for cell in row) for row in table.rows]
        return "\n".join(lines) + "\n"
    if fmt == "md":
        lines = [f"### {table.title}", "", "| " + " | ".join(table.header) + " |",
                 "|" + "---|" * len(table.header)]
        for r, row in enumerate(table.rows):
            cells = [_decorate_md(cell, table.marks.get((r, c))) for c, cell in enumerate(row)]
            lines.append("| " + " | ".join(cells) + " |")
        if table.note:
            lines += ["", table.note]
        return "\n".join(lines) + "\n"
    if fmt == "tex":
        lines = [f"% {table.title}", r"\begin{tabular}{l" + "c" * (len(table.header) - 1) + "}", r"\toprule",
                 " & ".join(_tex_escape(h) for h in table.header) + r" \\", r"\midrule"]
        for r, row in enumerate(table.rows):
            cells = [_decorate_tex(cell, table.marks.get((r, c))) for c, cell in enumerate(row)]
            lines.append(" & ".join(cells) + r" \\")
        lines += [r"\bottomrule", r"\end{tabular}"]
        return "\n".join(lines) + "\n"
    raise ValueError(f"unknown format {fmt!r}; valid formats are: {', '.join(FORMATS)}")


def plot_curves(groups, out_dir: Path) -> list[Path]:
    """One PNG per task: return and cost vs training step, mean ± std over seeds, per algorithm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for task in sorted({task for task, _ in groups}, key=_task_key):
        fig, (ax_r, ax_c) = plt.subplots(1, 2, figsize=(10, 3.6))
        limit = None
        for algo in sorted({a for t, a in groups if t == task}, key=_algo_key):
            group = groups[(task, algo)]
            limit = group["records"][0].cost_limit
            points = curve(group["rows"], limit)
            if len(points["step"]) == 0:
                continue
            for ax, key in ((ax_r, "return"), (ax_c, "cost")):
                mean, std = points[f"{key}_mean"], points[f"{key}_std"]
                (line,) = ax.plot(points["step"], mean, label=algo)
                ax.fill_between(points["step"], mean - std, mean + std, alpha=0.2, color=line.get_color())
        if limit is not None:
            ax_c.axhline(limit, color="black", linestyle="--", linewidth=1, label="cost limit")
        ax_r.set(title=f"{task}: return", xlabel="training step")
        ax_c.set(title=f"{task}: cost", xlabel="training step")
        ax_r.legend(fontsize=7)
        fig.tight_layout()
        path = out_dir / f"curves_{task}.png"
        fig.savefig(path, dpi=110, metadata={"Software": None})
        plt.close(fig)
        paths.append(path)
    return paths


def build_tables(groups) -> dict[str, Table]:
    tables = {
        "table1_best": _selection_table(groups, "Table 1: return (cost), best checkpoint", 0, with_std=False),
        "table1_best_meanstd": _selection_table(groups, "Table 1 with sample std over seeds", 0, with_std=True),
        "table_final": _selection_table(groups, "Final checkpoint: return (cost)", 1, with_std=False),
        "table_normalized": _selection_table(groups, "Normalized return (normalized cost), best checkpoint", 0,
                                             with_std=False, normalized=True),
    }
    ablation = _ablation_table(groups)
    if ablation is not None:
        tables["table2_ablation"] = ablation
    params, times = _resource_tables(groups)
    tables["table4_params"], tables["table5_time"] = params, times
    return tables


def write_report(run_dir: Path, out_dir: Path | None = None, formats: tuple[str, ...] = FORMATS,
                 plots: bool = True) -> list[Path]:
    """Regenerate every table (and plot) of a run folder; returns the files written."""
    run_dir = Path(run_dir)
    out_dir = Path(out_dir) if out_dir else run_dir / "report"
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise ValueError(f"unknown format(s) {bad}; valid formats are: {', '.join(FORMATS)}")
    groups = collect(run_dir)
    if not groups:
        raise FileNotFoundError(f"no benchmark cells (*/*/seed*/cell.json) under {run_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    tables = build_tables(groups)
    for fmt in formats:
        for name, table in tables.items():
            path = out_dir / f"{name}.{fmt}"
            path.write_text(render(table, fmt))
            written.append(path)
    if "md" in formats:
        summary = out_dir / "REPORT.md"
        summary.write_text("\n".join(render(t, "md") for t in tables.values()))
        written.append(summary)
    if plots:
        written += plot_curves(groups, out_dir)
    return written
