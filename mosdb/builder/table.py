"""The datasets table: one row per dataset card, against the lite targets, generated (never typed).

    python -m mosdb.builder.table benchmarks/results/datasets             # writes its README.md table
    python -m mosdb.builder.table benchmarks/results/datasets --readme README.md   # also the README's
    ... --rates mosdb/builder/recipes/rates.json     # the measured rates mosdb build --dry-run uses

The table goes between the markers ``<!-- datasets-table:start -->`` and ``<!-- datasets-table:end -->``
of each file; text outside them is kept.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

START, END = "<!-- datasets-table:start -->", "<!-- datasets-table:end -->"


def load_cards(folder: Path) -> list[dict[str, Any]]:
    """Every ``<folder>/<task>/card.json``, in the registry's task order."""
    from mosdb.envs import task_names

    order = {name: k for k, name in enumerate(task_names())}
    cards = [json.loads(p.read_text()) for p in sorted(Path(folder).glob("*/card.json"))]
    return sorted(cards, key=lambda c: order.get(c["task"], len(order)))


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.0f}%"


def _mark(ok: bool) -> str:
    return "yes" if ok else "**no**"


def _ref(refs: dict[str, Any], name: str) -> str:
    return f"{refs[name]['return_mean']:.1f} / {refs[name]['cost_mean']:.1f}" if name in refs else "-"


def table(cards: list[dict[str, Any]]) -> str:
    """Markdown table of the cards' quality figures and build times."""
    head = ("| task | dataset | episodes (raw) | dup. | cost <= d | > d | > 2d | max cost | best safe return "
            "(x paper) | zero action R / C | uniform random R / C | targets: dup / cover / 4d / 0.8x | collect CPU-h |")
    lines = [head, "|" + "---|" * 13]
    for card in cards:
        q = card["quality"]
        refs = q.get("references", {})
        best = "-" if q["best_safe_return"] is None else (
            f"{q['best_safe_return']:.2f} ({q['best_safe_fraction_of_paper']:.2f}x of {q['paper_max_return']:g})")
        met = q["targets"]
        cpu = card.get("collect_cpu_s")
        lines.append(
            f"| {card['task']} | `{card['name']}` | {q['episodes']} ({card['raw_quality']['episodes']}) | "
            f"{q['duplicates']} | {_pct(q['frac_safe'])} | {_pct(q['frac_above_limit'])} | "
            f"{_pct(q['frac_above_2x_limit'])} | {q['cost_max']:.0f} | {best} | {_ref(refs, 'zero')} | {_ref(refs, 'random')} | "
            f"{_mark(met['duplicates'])} / {_mark(met['coverage'])} / {_mark(met['cost_reach'])} / "
            f"{_mark(met['best_safe'])} | {'-' if cpu is None else f'{cpu / 3600:.2f}'} |")
    return "\n".join(lines) + "\n"


def replace_between_markers(text: str, body: str) -> str:
    if START not in text or END not in text:
        raise ValueError(f"markers {START} ... {END} not found")
    before, rest = text.split(START, 1)
    _, after = rest.split(END, 1)
    return f"{before}{START}\n{body}{END}{after}"


def rates(cards: list[dict[str, Any]]) -> dict[str, float]:
    """Recorded env steps (training and evaluation) per collection CPU-second, per task."""
    return {c["task"]: round(c["raw_quality"]["steps"] / c["collect_cpu_s"], 1) for c in cards
            if c.get("collect_cpu_s")}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Write the datasets table from dataset cards.")
    parser.add_argument("folder", type=Path, help="folder of <task>/card.json (e.g. benchmarks/results/datasets)")
    parser.add_argument("--readme", type=Path, action="append", default=[],
                        help="another markdown file whose table to replace (repeatable)")
    parser.add_argument("--rates", type=Path, default=None,
                        help="also write the measured collection rates (for mosdb build --dry-run) to this JSON")
    args = parser.parse_args(argv)
    cards = load_cards(args.folder)
    body = table(cards)
    if args.rates is not None:
        record = {"about": "env steps per collection CPU-second, from the cards in " + args.folder.as_posix(),
                  "steps_per_cpu_s": rates(cards)}
        args.rates.write_text(json.dumps(record, indent=1) + "\n")
    for path in [args.folder / "README.md", *args.readme]:
        path.write_text(replace_between_markers(path.read_text(), body))
    print(body, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
