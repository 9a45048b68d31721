"""Compare evaluations: several ``eval.json`` files -> a markdown table and a bar chart (PNG).

Usage::

    python -m hybridnav.evaluation.report multirun/eval/2026-01-01/12-00-00 --out comparison

Each argument is an ``eval.json`` file or a folder searched recursively for them (a Hydra multirun
folder). Writes ``<out>.md`` (the metrics table, then the outcome-breakdown table: the rate of each
class of :data:`hybridnav.rollout.outcomes.OUTCOMES` per policy) and ``<out>.png`` (a stacked bar
of the outcome classes per policy, and the average reward). An ``eval.json`` written before outcomes
were classified shows ``n/a`` in the breakdown.

Sweep mode (``--sweep [KEY]``): the evaluations of a multirun over one config key, e.g.
``python eval.py -m policy=astar env.dynamic_density=0.005,0.01,0.02``, possibly several multiruns
(one per policy) under one folder. ``<out>.md`` is a table of success (and collisions) with 95 %
intervals, one row per value of KEY, one column per policy; ``<out>.png`` draws success against KEY,
one line per policy, with the intervals as error bars. Without a KEY it is the one config key whose
value differs between the evaluations of one policy::

    python -m hybridnav.evaluation.report results/sweeps/dynamic_density --sweep --out sweep
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from hybridnav.files import write_atomic  # noqa: E402
from hybridnav.rollout.outcomes import OUTCOMES  # noqa: E402

RATES = ("success_rate", "collision_rate", "timeout_rate")
COLUMNS = (
    ("success_rate", "success"),
    ("collision_rate", "collision"),
    ("timeout_rate", "timeout"),
    ("average_reward", "avg reward"),
    ("moving_cost", "moving cost"),
    ("detour_percentage", "detour %"),
    ("ms_per_step", "ms/step"),
    ("episodes", "episodes"),
)
# Colours of the outcome classes: green success, reds for collisions, blues and greys for timeouts.
OUTCOME_COLOURS = {
    "success": "#2a9d4a",
    "collision_static": "#7f2704",
    "collision_moving_entered": "#d62728",
    "collision_moving_stayed": "#ff7f0e",
    "collision_moving_swap": "#e377c2",
    "timeout_lost": "#1f4e79",
    "timeout_stuck": "#7f7f7f",
    "timeout_wander": "#9ecae1",
}


def find_results(paths: Sequence[str | Path]) -> list[Path]:
    """``eval.json`` files named by ``paths`` (files, or folders searched recursively), sorted.

    Raises:
        FileNotFoundError: a path does not exist, or a folder holds no ``eval.json``.
    """
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_file():
            found.append(p)
        elif p.is_dir():
            hits = sorted(p.rglob("eval.json"))
            if not hits:
                raise FileNotFoundError(f"no eval.json under {p}")
            found += hits
        else:
            raise FileNotFoundError(f"no such eval.json or folder: {p}")
    return found


def load_results(paths: Sequence[str | Path], dir_labels: bool = False) -> list[dict[str, Any]]:
    """The parsed ``eval.json`` files, each with its ``path`` and a short ``label`` added (with
    ``dir_labels`` the name of the folder holding the file, e.g. ``results/dynamic50/hybrid``)."""
    out = []
    for path in find_results(paths):
        try:
            data = json.loads(Path(path).read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{path} is not valid JSON: {err}") from err
        missing = [k for k, _ in COLUMNS if k not in data]
        if missing or "policy" not in data:
            raise ValueError(f"{path} is not an eval.json of eval.py (missing {missing or ['policy']})")
        data["path"] = str(path)
        data["label"] = Path(data["path"]).parent.name if dir_labels else label_of(data)
        out.append(data)
    return out


def label_of(result: dict[str, Any]) -> str:
    """``policy`` plus, for learned ones, the checkpoint's file name (and ``sampled`` for
    ``eval.actions=sample``; ``flips`` / ``dihedral`` for ``eval.symmetry``), ``escape N`` for a run with
    ``eval.escape_after=N`` and ``cycle M`` for one with ``eval.escape_cycle=M``."""
    label = str(result["policy"])
    extra = [Path(result["checkpoint"]).stem] if result.get("checkpoint") else []
    if result.get("actions") == "sample":
        extra.append("sampled")
    ev = (result.get("config") or {}).get("eval") or {}
    if ev.get("symmetry") is not None:
        extra.append(str(ev["symmetry"]))
    if ev.get("escape_after") is not None:
        extra.append(f"escape {ev['escape_after']}")
    if ev.get("escape_cycle") is not None:
        extra.append(f"cycle {ev['escape_cycle']}")
    return label + (f" ({', '.join(extra)})" if extra else "")


def _cell(key: str, result: dict[str, Any]) -> str:
    value = result.get(key)
    if value is None:
        return "n/a"
    if key in RATES:
        lo, hi = result[f"{key}_ci95"]
        return f"{100 * value:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]"
    if key == "episodes":
        return str(value)
    if key == "ms_per_step":
        return f"{value:.3f}"
    return f"{value:.2f}"


def _setting(result: dict[str, Any]) -> str:
    cfg = result.get("config", {})
    m, e = cfg.get("map", {}), cfg.get("env", {})
    kind = m.get("kind", "random")
    where = Path(m["path"]).stem if kind == "movingai" else f"{kind} {m.get('height')}x{m.get('width')}"
    return f"{where}, {e.get('name', '?')}"


def markdown_table(results: Sequence[dict[str, Any]]) -> str:
    """One row per evaluation; rates with their 95 % Wilson intervals in brackets."""
    head = ["policy", "map, env"] + [name for _, name in COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        cells = [r["label"], _setting(r)] + [_cell(k, r) for k, _ in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def outcome_table(results: Sequence[dict[str, Any]]) -> str:
    """One row per evaluation, one column per outcome class: its rate and 95 % Wilson interval."""
    head = ["policy", "map, env"] + list(OUTCOMES)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        got = r.get("outcomes") or {}
        cells = [r["label"], _setting(r)]
        for name in OUTCOMES:
            o = got.get(name)
            lo, hi = o["ci95"] if o else (None, None)
            cells.append("n/a" if o is None else f"{100 * o['rate']:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def bar_chart(results: Sequence[dict[str, Any]], path: str | Path, title: str = "") -> None:
    """A stacked bar of the outcome classes per evaluation (success at the bottom, with its 95 % CI),
    and the average reward (with its 95 % CI). Evaluations without a breakdown get no bar."""
    labels = [r["label"] if r.get("outcomes") else f"{r['label']}\n(no breakdown)" for r in results]
    n = len(results)
    fig, (ax_rate, ax_rew) = plt.subplots(
        1, 2, figsize=(max(7.0, 1.6 * n + 5.0), 4.6), gridspec_kw={"width_ratios": [2.2, 1]}
    )
    bottom = [0.0] * n
    for name in OUTCOMES:
        vals = [100 * ((r.get("outcomes") or {}).get(name) or {"rate": 0.0})["rate"] for r in results]
        ax_rate.bar(range(n), vals, 0.6, bottom=bottom, label=name, color=OUTCOME_COLOURS[name])
        bottom = [b + v for b, v in zip(bottom, vals, strict=True)]
    ok = [i for i, r in enumerate(results) if r.get("outcomes")]
    if ok:
        s = [results[i]["outcomes"]["success"] for i in ok]
        ax_rate.errorbar(
            ok,
            [100 * o["rate"] for o in s],
            yerr=[
                [max(0.0, 100 * (o["rate"] - o["ci95"][0])) for o in s],
                [max(0.0, 100 * (o["ci95"][1] - o["rate"])) for o in s],
            ],
            fmt="none",
            ecolor="black",
            capsize=3,
            linewidth=0.8,
        )
    ax_rate.set_xticks(range(n), labels, rotation=15, ha="right")
    ax_rate.set_ylabel("% of episodes")
    ax_rate.set_ylim(0, 100)
    ax_rate.set_xlim(-0.6, n - 0.4)
    handles, names = ax_rate.get_legend_handles_labels()  # top of the stack first, as drawn
    ax_rate.legend(
        handles[::-1], names[::-1], loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False
    )
    ax_rate.set_title("outcomes (success with 95% Wilson CI)")
    rew = [r["average_reward"] for r in results]
    rew_err = [
        [max(0.0, r["average_reward"] - r["average_reward_ci95"][0]) for r in results],
        [max(0.0, r["average_reward_ci95"][1] - r["average_reward"]) for r in results],
    ]
    ax_rew.bar(range(n), rew, 0.6, yerr=rew_err, capsize=3, color="#1f77b4")
    ax_rew.axhline(0, color="black", linewidth=0.6)
    ax_rew.set_xticks(range(n), labels, rotation=15, ha="right")
    ax_rew.set_title("average reward")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(
    paths: Sequence[str | Path], out: str | Path, title: str = "", dir_labels: bool = False
) -> tuple[Path, Path]:
    """Write ``<out>.md`` and ``<out>.png`` comparing the evaluations found in ``paths``."""
    results = load_results(paths, dir_labels)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    md, png = out.with_suffix(".md"), out.with_suffix(".png")
    md.write_text(markdown_table(results) + "\n" + outcome_table(results))
    bar_chart(results, png, title=title)
    return md, png


def update_document(doc: str | Path, name: str, text: str) -> Path:
    """Replace what lies between ``<!-- results:NAME -->`` and ``<!-- /results:NAME -->`` in ``doc``
    (the README) by ``text``; written atomically. Raises ``ValueError`` when the markers are missing."""
    doc = Path(doc)
    content = doc.read_text()
    start, end = f"<!-- results:{name} -->", f"<!-- /results:{name} -->"
    i, j = content.find(start), content.find(end)
    if i < 0 or j < i:
        raise ValueError(f"{doc}: markers {start} ... {end} not found")
    new = content[: i + len(start)] + "\n" + text.strip() + "\n" + content[j:]
    tmp = doc.with_name(doc.name + ".tmp")
    tmp.write_text(new)
    tmp.replace(doc)
    return doc


def _leaves(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        out: dict[str, Any] = {}
        for k, v in node.items():
            out.update(_leaves(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: json.dumps(node, sort_keys=True)}


def swept_key(results: Sequence[dict[str, Any]]) -> str:
    """The config key a sweep varies: the one dotted key of ``config`` whose value differs between
    evaluations of the same policy (label).

    Raises:
        ValueError: no key or several keys vary (the message lists them; name one with ``--sweep KEY``).
    """
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault(r["label"], []).append(_leaves(r.get("config", {})))
    varied: set[str] = set()
    for leaves in groups.values():
        for key in set().union(*leaves):
            if len({lv.get(key) for lv in leaves}) > 1:
                varied.add(key)
    if len(varied) != 1:
        found = ", ".join(sorted(varied)) or "none"
        raise ValueError(f"--sweep: expected one config key that varies between evaluations, found {found}")
    return varied.pop()


def sweep_value(result: dict[str, Any], key: str) -> Any:
    """The value of the dotted ``key`` in the evaluation's resolved ``config``.

    Raises:
        ValueError: the evaluation's config has no such key (names the key and the file).
    """
    node: Any = result.get("config", {})
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ValueError(f"--sweep: {result['path']} has no config key {key!r}")
        node = node[part]
    return node


def sweep_table(results: Sequence[dict[str, Any]], key: str) -> tuple[list[Any], list[str], dict]:
    """(sorted values of ``key``, policy labels in first-seen order, {(label, value): result}).

    Raises:
        ValueError: two evaluations of one policy at one value (names both files).
    """
    cells: dict[tuple[str, Any], dict[str, Any]] = {}
    labels: list[str] = []
    for r in results:
        value = sweep_value(r, key)
        at = (r["label"], value)
        if at in cells:
            raise ValueError(
                f"--sweep: {cells[at]['path']} and {r['path']} both evaluate {at[0]} at {key}={value}"
            )
        cells[at] = r
        if r["label"] not in labels:
            labels.append(r["label"])
    values = sorted({v for _, v in cells})
    return values, labels, cells


def sweep_markdown(results: Sequence[dict[str, Any]], key: str) -> str:
    """Success and collision rates with 95 % Wilson intervals: a row per value of ``key``, a column
    per policy; ``-`` where a policy was not evaluated at that value."""
    values, labels, cells = sweep_table(results, key)
    parts = []
    for rate, name in (("success_rate", "success"), ("collision_rate", "collisions")):
        head = [key] + [f"{label} {name}" for label in labels]
        lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * len(labels)]
        for v in values:
            row = [str(v)] + [_cell(rate, cells[(lb, v)]) if (lb, v) in cells else "-" for lb in labels]
            lines.append("| " + " | ".join(row) + " |")
        parts.append("\n".join(lines) + "\n")
    episodes = sorted({r["episodes"] for r in results})
    parts.append(f"Episodes per cell: {', '.join(map(str, episodes))}.\n")
    return "\n".join(parts)


def sweep_chart(results: Sequence[dict[str, Any]], key: str, path: str | Path, title: str = "") -> None:
    """Success (%) against ``key``, one line per policy, the 95 % Wilson intervals as error bars."""
    values, labels, cells = sweep_table(results, key)
    fig, ax = plt.subplots(figsize=(7.0, 4.4))
    for label in labels:
        xs = [v for v in values if (label, v) in cells]
        rs = [cells[(label, v)] for v in xs]
        ys = [100 * r["success_rate"] for r in rs]
        err = [
            [max(0.0, 100 * (r["success_rate"] - r["success_rate_ci95"][0])) for r in rs],
            [max(0.0, 100 * (r["success_rate_ci95"][1] - r["success_rate"])) for r in rs],
        ]
        ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, linewidth=1.2, label=label)
    ax.set_xlabel(key)
    ax.set_ylabel("success (% of episodes, 95% Wilson CI)")
    ax.set_ylim(0, 102)
    ax.set_xticks(values, [str(v) for v in values])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, frameon=False)
    ax.set_title(title or f"success against {key}")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def write_sweep_report(
    paths: Sequence[str | Path], out: str | Path, key: str | None = None, title: str = ""
) -> tuple[Path, Path, str]:
    """Write ``<out>.md`` and ``<out>.png`` for a sweep over ``key`` (found by :func:`swept_key` when
    None); returns them and the key."""
    results = load_results(paths)
    key = key or swept_key(results)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    md, png = out.with_suffix(".md"), out.with_suffix(".png")
    text = sweep_markdown(results, key)
    write_atomic(md, lambda tmp: tmp.write_text(text))
    write_atomic(png, lambda tmp: sweep_chart(results, key, tmp, title))
    return md, png, key


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="+", help="eval.json files or folders holding them")
    parser.add_argument("--out", default="comparison", help="output stem: writes OUT.md and OUT.png")
    parser.add_argument("--title", default="", help="chart title")
    parser.add_argument(
        "--readme", default=None, help="also put the tables into this file, between results markers"
    )
    parser.add_argument("--section", default=None, help="marker name: <!-- results:SECTION -->")
    parser.add_argument("--dir-labels", action="store_true", help="label each row by its eval.json's folder")
    parser.add_argument(
        "--sweep",
        nargs="?",
        const="",
        default=None,
        metavar="KEY",
        help="sweep mode: success against config KEY, one line per policy (KEY: the one that varies)",
    )
    args = parser.parse_args(argv)
    if args.sweep is not None:
        md, png, _ = write_sweep_report(args.paths, args.out, args.sweep or None, args.title)
    else:
        md, png = write_report(args.paths, args.out, args.title, args.dir_labels)
    print(md.read_text())
    print(f"wrote {md} and {png}")
    if args.readme:
        if not args.section:
            parser.error("--readme needs --section")
        print(f"updated {update_document(args.readme, args.section, md.read_text())}")


if __name__ == "__main__":
    main()
