"""``egoseek eval --table1``: the paper's Table 1, the head-movement ablation and the baselines.

Rows are policies, columns are cells ``(split, height, placement)``. The main policy is
evaluated at the three heights and both placements on training-seed homes and on held-out
seeds; the ablation (the same recipe trained with the head locked, section 6.2) and the
baselines (``noisy``, ``frontier``, ``planner``, ``random``) at 1.65 m, where the paper's targets are. Every
row meets the same seeded scenarios. Writes ``table1.md``, ``table1.json`` and ``table1.png``.
"""

from __future__ import annotations

import json
from pathlib import Path

from .evaluate import HEIGHTS, PLACEMENTS

PAPER = {  # Table 1 of the paper: success, abstract model, one home
    (0.45, "no-cabinets"): 0.50,
    (0.45, "everywhere"): 0.58,
    (1.05, "no-cabinets"): 0.92,
    (1.05, "everywhere"): 0.75,
    (1.65, "no-cabinets"): 0.90,
    (1.65, "everywhere"): 0.76,
}


ROW_LABELS = {
    "search": "search (learned: its own map from its frames and odometry)",
    "no-head (ablation)": "no-head ablation (the same recipe, head locked)",
    "frontier": "frontier (hand-written: map, frontiers, sweeps)",
    "planner": "planner (hand-written: map, Dijkstra, head scan)",
    "random": "random actions",
    "noisy": "noisy search (random until seen, then the policy)",
}
"""How the picture names a row (``report["labels"]`` adds or overrides: what a policy is)."""


def cells(full: bool) -> list[tuple[str, float, str]]:
    heights = HEIGHTS if full else (1.65,)
    return [(split, h, p) for split in ("train", "held-out") for h in heights for p in PLACEMENTS]


def run_table1(rows: dict[str, object], out: str | Path, episodes: int = 100, seed: int = 0,
               homes: int = 50, progress: bool = True, odometry_noise=None,
               pool=None) -> dict:  # fmt: skip
    """Evaluate every row (name -> policy); the first row gets all heights. Writes the files.
    ``odometry_noise`` (``sim.body_sense.OdometryNoise``): every cell with that noise. With
    ``pool`` (a ``workers.Pool``) every episode of every cell is a Ray task."""
    from .evaluate import cell_batch, report_rerun, summarise
    from .workers import run_batches

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plan = [(name, cell) for i, name in enumerate(rows) for cell in cells(full=i == 0)]
    batches = [cell_batch(rows[name], episodes, camera_height=height, placement=placement,
                          split=split, seed=seed, homes=homes, odometry_noise=odometry_noise)
               for name, (split, height, placement) in plan]  # fmt: skip
    outcome = run_batches(batches, pool, progress=progress, desc="table1")
    if outcome.rerun:
        report_rerun(outcome.rerun)
    results: dict[str, dict] = {name: {} for name in rows}
    for (name, (split, height, placement)), episodes_of in zip(plan, outcome.results, strict=True):
        results[name][f"{split} {height:.2f} {placement}"] = summarise(episodes_of)
    noise = [odometry_noise.xy, odometry_noise.yaw] if odometry_noise is not None else [0.0, 0.0]
    report = {"episodes": episodes, "seed": seed, "homes": homes, "odometry_noise": noise,
              "rows": results,
              "paper": {f"{h:.2f} {p}": v for (h, p), v in PAPER.items()}}  # fmt: skip
    (out / "table1.json").write_text(json.dumps(report, indent=2))
    (out / "table1.md").write_text(markdown(report))
    plot(report, out / "table1.png")
    return report


def noise_text(report: dict) -> str:
    """``", odometry noise X m / Y rad per moving step"``, or "" for a noise-free report."""
    xy, yaw = report.get("odometry_noise", (0.0, 0.0))
    return f", odometry noise {xy:g} m / {yaw:g} rad per moving step" if xy or yaw else ""


def markdown(report: dict) -> str:
    noise = noise_text(report)
    lines = [
        f"# Table 1 (success rate / SPL), {report['episodes']} episodes per cell, seed "
        f"{report['seed']}{noise}",
        "",
        "| policy | homes | height | no-cabinets | everywhere | paper (no-cab / every) |",
        "|---|---|---|---|---|---|",
    ]
    for name, row in report["rows"].items():
        for split in ("train", "held-out"):
            for h in HEIGHTS:
                cols = [row.get(f"{split} {h:.2f} {p}") for p in PLACEMENTS]
                if all(c is None for c in cols):
                    continue
                text = [f"{c['success_rate']:.0%} / {c['spl']:.2f}" if c else "" for c in cols]
                paper = f"{PAPER[(h, PLACEMENTS[0])]:.0%} / {PAPER[(h, PLACEMENTS[1])]:.0%}"
                lines.append(f"| {name} | {split} | {h:.2f} m | {text[0]} | {text[1]} | {paper} |")
    return "\n".join(lines) + "\n"


def plot(report: dict, path: Path) -> None:
    """Grouped bars of success at 1.65 m per policy, training and held-out homes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    keys = [f"{s} 1.65 {p}" for s in ("train", "held-out") for p in PLACEMENTS]
    names = list(report["rows"])
    labels = {**ROW_LABELS, **report.get("labels", {})}
    fig, ax = plt.subplots(figsize=(12, 4.4))
    width = 0.8 / max(1, len(names))
    for i, name in enumerate(names):
        values = [report["rows"][name].get(k, {}).get("success_rate", np.nan) for k in keys]
        ax.bar(np.arange(len(keys)) + i * width, values, width, label=labels.get(name, name))
    centre = 0.4 - width / 2  # the middle of each group of bars
    paper = [PAPER[(1.65, "no-cabinets")], PAPER[(1.65, "everywhere")]]
    ax.plot(np.arange(2) + centre, paper, "k*", ms=12,
            label="paper's learned policy (one scanned home)")  # fmt: skip
    ax.set_xticks(np.arange(len(keys)) + centre, keys, fontsize=8)
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title(report.get("title", f"Search success at 1.65 m, {report['homes']} procedural homes "
                                     f"per split, {report['episodes']} episodes per bar"
                                     f"{noise_text(report)}"),
                 fontsize=10)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")  # the title is wider than the axes
    plt.close(fig)
