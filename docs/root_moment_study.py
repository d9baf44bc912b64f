"""Is root-moment feedback worth it? The tuned fronts of the five gains with g13 free against
those of the four others with g13 = 0, on the paper and paper-lab presets: the figure and the
numbers of docs/root-moment-feedback.md.

    .venv/bin/python docs/root_moment_study.py     # a few minutes on two cores

Each front is the non-dominated set of every run of three seeded 500-run tunes (seeds 1-3) of
settling time, residual vibration energy and peak torque ratio, with no constraint; the script
prints, per preset and case, how much of each front the other dominates, the best settling
time among the front's gains whose residual
vibration is no more than the preset's own gains leave and whose peak torques stay within
RATIO_LIMIT times η̈max, with those gains (rounded as the lesson quotes them), and writes
docs/figures/g13_fronts.png. The same seeds give the same numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import flexarm_core as fc
from flexarm_core.sweeps import local_executor, run_point
from flexarm_core.tune import GAINS, Tune, dominates, non_dominated, tune_gains, variable

PRESETS = ("paper", "paper-lab")
SEEDS = (1, 2, 3)
BUDGET = 500
RATIO_LIMIT = 1.2  # the peak torques allowed, relative to η̈max, for "the best settling time"
FIGURE = Path(__file__).with_name("figures") / "g13_fronts.png"


def front(config: fc.Config, free_g13: bool, executor) -> tuple[np.ndarray, list[dict]]:
    """The merged front of the seeded tunes: objectives (k, 3) and each point's gains."""
    base = config if free_g13 else fc.replace_path(config, "controller.g13", 0.0)
    paths = [p for p in GAINS if free_g13 or not p.endswith("g13")]
    objectives, gains = [], []
    for seed in SEEDS:
        result = tune_gains(Tune(base, [variable(config, p) for p in paths], constraints=(),
                                 budget=BUDGET, seed=seed), executor)
        for index in np.flatnonzero(result.feasible):
            objectives.append(result.objective_values[index])
            gains.append({p.rsplit(".", 1)[1]: fc.get_path(result.config_of(index), p)
                          for p in GAINS})
    objectives = np.array(objectives)
    keep = non_dominated(objectives)
    return objectives[keep], [gains[i] for i in keep]


def best_settling(objectives: np.ndarray, gains: list[dict], residual: float
                  ) -> tuple[np.ndarray, dict] | None:
    """The point of least settling time with residual vibration <= residual and peak torque
    ratio <= RATIO_LIMIT, if any."""
    ok = np.flatnonzero((objectives[:, 1] <= residual) & (objectives[:, 2] <= RATIO_LIMIT))
    if not len(ok):
        return None
    best = ok[np.argmin(objectives[ok, 0])]
    return objectives[best], gains[best]


def coverage(a: np.ndarray, b: np.ndarray) -> float:
    """The share of front b's points that some point of front a dominates."""
    return float(np.mean([any(dominates(p, q) for p in a) for q in b]))


def main() -> None:
    fig = Figure(figsize=(11.0, 8.0), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(PRESETS), 2, squeeze=False)
    with local_executor() as executor:
        for row, preset in zip(axes, PRESETS, strict=True):
            config = fc.load_preset(preset)
            own = run_point(config).metrics
            paper = np.array([own.settling_time_s, own.residual_vibration_energy_j,
                              own.peak_torque_ratio])
            print(f"{preset}: its own gains: settling {paper[0]:.3f} s, residual "
                  f"{paper[1]:.3e} J, peak torque ratio {paper[2]:.3f}")
            fronts = []
            for free, color, label in ((True, "#d62728", "g13 free"),
                                       (False, "#1c7ed6", "g13 = 0")):
                objectives, gains = front(config, free, executor)
                fronts.append(objectives)
                best = best_settling(objectives, gains, paper[1])
                text = "none" if best is None else (
                    f"settling {best[0][0]:.3f} s, residual {best[0][1]:.3e} J, ratio "
                    f"{best[0][2]:.3f} at " + ", ".join(f"{k} = {v:.4g}"
                                                        for k, v in best[1].items()))
                print(f"  {label}: {len(objectives)} front points; best settling with "
                      f"residual <= the preset's and ratio <= {RATIO_LIMIT}: {text}")
                for ax, column in zip(row, (2, 1), strict=True):
                    ax.scatter(objectives[:, 0], objectives[:, column], s=10, color=color,
                               label=label)
            print(f"  of the g13 = 0 front, {coverage(*fronts):.0%} is dominated by the g13-free "
                  f"front; of the g13-free front, {coverage(*fronts[::-1]):.0%} by the g13 = 0 "
                  "front")
            for ax, column, name in zip(row, (2, 1), ("peak torque ratio",
                                                       "residual vibration energy [J]"),
                                        strict=True):
                ax.scatter([paper[0]], [paper[column]], s=120, marker="*", color="black",
                           label=f"{preset} gains", zorder=4)
                ax.set(xlabel="settling time [s]", ylabel=name, title=preset)
                if column == 1:
                    ax.set_yscale("log")
                if column == 2:
                    ax.axhline(RATIO_LIMIT, color="0.5", linestyle=":", linewidth=1)
                ax.grid(alpha=0.3)
                ax.legend(fontsize="small")
    fig.suptitle(f"Tuned fronts of the gains, g13 free against g13 = 0 ({len(SEEDS)} tunes of "
                 f"{BUDGET} runs each, seeds {', '.join(map(str, SEEDS))})", fontsize="medium")
    FIGURE.parent.mkdir(exist_ok=True)
    fig.savefig(FIGURE)
    print(FIGURE)


if __name__ == "__main__":
    main()
