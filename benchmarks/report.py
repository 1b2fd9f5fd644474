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

from benchmarks.results_io import find_cells, read_cell_record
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


def collect(run_dir: Path, frame=None) -> dict:
    """Group a run's cells: {(task, algo): {"records": [...], "rows": [[...] per seed]}}.

    The evaluation rows come from the long numeric table (``benchmarks.results_table.long_table``,
    pandas; read once, refusing torn or repeated rows), so that every table and plot is made from it.
    Reference-policy evaluations come under the key ``("__references__", task)``.
    """
    from benchmarks.results_table import long_table, reference_rows, seed_rows

    frame = long_table(run_dir) if frame is None else frame
    groups: dict[tuple[str, str], dict] = defaultdict(lambda: {"records": [], "rows": [], "done": []})
    for task, records in reference_rows(frame).items():
        groups[(REFERENCES, task)] = records
    for folder in find_cells(run_dir):
        record = read_cell_record(folder)
        group = groups[(record.task, record.algo)]
        group["records"].append(record)
        group["rows"].append(seed_rows(frame, record.task, record.algo, record.seed))
        done = folder / "done.json"
        group["done"].append(json.loads(done.read_text()) if done.exists() else None)
    return dict(groups)


REFERENCES = "__references__"
REFERENCE_LABELS = {"zero": "zero action", "random": "uniform random"}


def _fmt(value: float) -> str:
    return f"{value:.2f}"


def _std(value: float, seeds: int) -> str:
    return _fmt(value) if seeds > 1 else "n/a"


def _method_groups(groups) -> dict:
    return {key: g for key, g in groups.items() if key[0] != REFERENCES}


def _settings_note(groups) -> str:
    """What every table depends on: limit, dataset, budget, evaluation protocol, seeds."""
    records = [r for g in _method_groups(groups).values() for r in g["records"]]
    if not records:
        return ""
    pick = lambda attr: sorted({str(getattr(r, attr)) for r in records})  # noqa: E731
    datasets = sorted({Path(d).name if "/" in d and not d.startswith("mosdb/") else d
                       for r in records for d in r.dataset.split(",")})
    seeds = sorted({len(g["rows"]) for g in _method_groups(groups).values()})
    return (f"Cost limit {'/'.join(pick('cost_limit'))}; {'/'.join(pick('steps'))} update steps, evaluated every "
            f"{'/'.join(pick('eval_every'))} steps on {'/'.join(pick('eval_episodes'))} episodes; "
            f"{'/'.join(map(str, seeds))} seed(s); dataset {', '.join(datasets)}.")


def _dsrl(s: Selected, record) -> str:
    """DSRL's normalized return (R - R_min) / (R_max - R_min) over the dataset, and cost / kappa."""
    if record.dataset_return_range is None:
        return "-"
    low, high = record.dataset_return_range
    span = high - low
    value = (s.return_mean - low) / span if span > 0 else float("nan")
    return f"{value:.3f} ({s.cost_mean / record.cost_limit:.3f})"


def _cell_text(s: Selected, record, style: str) -> str:
    if style == "normalized":
        return f"{s.normalized_return:.3f} ({s.normalized_cost:.3f})"
    if style == "dsrl":
        return _dsrl(s, record)
    if style == "std":
        return f"{_fmt(s.return_mean)} ± {_std(s.return_std, s.seeds)} ({_fmt(s.cost_mean)} ± {_std(s.cost_std, s.seeds)})"
    return f"{_fmt(s.return_mean)} ({_fmt(s.cost_mean)})"


def _selection_table(groups, title: str, which: int, style: str = "plain") -> Table:
    methods = _method_groups(groups)
    tasks = sorted({task for task, _ in methods}, key=_task_key)
    # Variants ("mosdt:no-cbe") belong to the ablation table, not the method comparison.
    algos = sorted({algo for _, algo in methods if ":" not in algo}, key=_algo_key)
    references = [p for p in REFERENCE_LABELS if any(p in groups.get((REFERENCES, t), {}) for t in tasks)]
    with_refs = style in ("plain", "std")
    rows, marks = [], {}
    sota = defaultdict(int)
    for r, task in enumerate(tasks):
        row = [task]
        picked: dict[int, Selected] = {}
        limit = next((g["records"][0].cost_limit for (t, _), g in methods.items() if t == task), 0.0)
        for c, algo in enumerate(algos, start=1):
            group = methods.get((task, algo))
            chosen = select(group["rows"], limit) if group else None
            if chosen is None:
                row.append("-")
                continue
            s = chosen[which]
            picked[c] = s
            row.append(_cell_text(s, group["records"][0], style))
            if not s.safe:
                marks[(r, c)] = "unsafe"
        ref_rows = groups.get((REFERENCES, task), {})
        safe_refs = [ref_rows[p]["return_mean"] for p in references if p in ref_rows
                     and ref_rows[p]["cost_mean"] <= limit]
        if with_refs:
            for policy in references:
                rec = ref_rows.get(policy)
                row.append("-" if rec is None else f"{_fmt(rec['return_mean'])} ({_fmt(rec['cost_mean'])})")
            if safe_refs:  # a trained policy that does not beat the best safe reference policy
                for c, s in picked.items():
                    if s.safe and s.return_mean <= max(safe_refs):
                        marks[(r, c)] = "below-reference"
        safe = {c: s for c, s in picked.items() if s.safe and (not safe_refs or s.return_mean > max(safe_refs))}
        if safe:
            best_c = max(safe, key=lambda c: safe[c].return_mean)
            marks[(r, best_c)] = "best"
            sota[algos[best_c - 1]] += 1
        rows.append(row)
    ref_header = [REFERENCE_LABELS[p] for p in references] if with_refs else []
    rows.append(["SOTA count"] + [str(sota[a]) for a in algos] + ["" for _ in ref_header])
    seeds = sorted({len(g["rows"]) for g in methods.values()})
    note = (f"Mean over {','.join(map(str, seeds))} seed(s). Bold: safe, highest return of the task, and above "
            f"every safe reference policy. †: unsafe (mean cost above the limit). ◦: safe but not above the "
            f"best safe reference policy. Selection rule: benchmarks/selection.py. {_settings_note(groups)}")
    if with_refs and references:
        note += (" Reference policies (last columns): zero action and uniform random, evaluated with the "
                 "same episodes and seeds (benchmarks/references.py).")
    return Table(title, ["Task"] + algos + ref_header, rows, marks, note)


def _ablation_table(groups) -> Table | None:
    groups = _method_groups(groups)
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
    groups = _method_groups(groups)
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
    if mark == "below-reference":
        return f"{text} ◦"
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
    if mark == "below-reference":
        return rf"{text}$^\circ$"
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
    groups = _method_groups(groups)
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
                (line,) = ax.plot(points["step"], mean, marker="o", markersize=3, label=algo)
                ax.fill_between(points["step"], mean - std, mean + std, alpha=0.2, color=line.get_color())
        if limit is not None:
            ax_c.axhline(limit, color="black", linestyle="--", linewidth=1, label=f"cost limit {limit:g}")
        ax_r.set(title=f"{task}: return", xlabel="training step", ylabel="episode return (mean over seeds)")
        ax_c.set(title=f"{task}: cost", xlabel="training step", ylabel="episode cost (mean over seeds)")
        ax_r.legend(fontsize=7)
        ax_c.legend(fontsize=7)
        fig.tight_layout()
        path = out_dir / f"curves_{task}.png"
        fig.savefig(path, dpi=110, metadata={"Software": None})
        plt.close(fig)
        paths.append(path)
    return paths


def build_tables(groups) -> dict[str, Table]:
    tables = {
        "table1_best": _selection_table(groups, "Table 1: return (cost), best checkpoint", 0),
        "table1_best_meanstd": _selection_table(groups, "Table 1 with sample std over seeds", 0, "std"),
        "table_final": _selection_table(groups, "Final checkpoint: return (cost)", 1),
        "table_normalized_dsrl": _selection_table(
            groups, "DSRL-normalized return (R - R_min) / (R_max - R_min) over the dataset's episodes "
            "(cost / limit), best checkpoint", 0, "dsrl"),
        "table_normalized": _selection_table(
            groups, "Return / the paper's Table 13 maximum (cost / limit), best checkpoint", 0, "normalized"),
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
    from benchmarks.results_table import long_table

    frame = long_table(run_dir)
    groups = collect(run_dir, frame)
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
    if "csv" in formats:
        path = out_dir / "results.csv"
        frame.to_csv(path, index=False, float_format="%.6g")
        written.append(path)
    if plots:
        written += plot_curves(groups, out_dir)
    return written
