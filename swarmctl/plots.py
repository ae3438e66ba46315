"""Figures from run files (matplotlib, headless): the paper's Figures 6-11.

    fig = plot_curves([Path("runs/a"), Path("runs/b")], window=20)   # Fig. 6-7: returns, mean +- std
    fig = plot_trajectory(Path("runs/a"), label=None, cell=None, episode=0)   # Fig. 9
    fig = plot_coordination(Path("runs/a"), ...)                      # Fig. 8: heading, speed, distance
    fig = plot_sweep([Path("runs/a")], label=None)                    # Fig. 11: collisions, abruptness
    fig.savefig("out.png")

Every function returns the Figure, whose artists carry the plotted data (tests read them).
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from swarmctl.errors import SwarmctlError  # noqa: E402
from swarmctl.report import run_file_path  # noqa: E402
from swarmctl.store.runfile import RunFile, read_group, read_run  # noqa: E402

KINDS = ("curves", "trajectory", "coordination", "sweep")


def moving_average(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over up to `window` episodes: (E,) -> (E,)."""
    x = np.asarray(x, dtype=float)
    c = np.cumsum(np.insert(x, 0, 0.0))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def _episodes(path: Path) -> dict[str, np.ndarray]:
    eps = read_run(run_file_path(path), RunFile.episodes)
    if "episode" not in eps or len(eps["episode"]) == 0:
        raise SwarmctlError(f"{path} has no episodes to plot")
    n = min(len(v) for v in eps.values())
    return {k: v[:n] for k, v in eps.items()}


def curve_data(paths: list[Path], window: int) -> dict[str, np.ndarray]:
    """Smoothed curves over runs, cut to the shortest: episode (E,), and for each of
    return_leader, return_wingmen, success the mean and std over runs (E,)."""
    runs = [_episodes(p) for p in paths]
    n = min(len(r["episode"]) for r in runs)
    out = {"episode": np.arange(n)}
    for key in ("return_leader", "return_wingmen", "success"):
        stack = np.stack([moving_average(r[key][:n], window) for r in runs])
        out[f"{key}_mean"], out[f"{key}_std"] = stack.mean(0), stack.std(0)
    return out


def plot_curves(paths: list[Path], *, window: int = 20):
    """Returns per role and the success rate against episodes: the mean over the runs (seeds)
    of their trailing `window`-episode means, with a +-1 std band."""
    d = curve_data(paths, window)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for ax, key, title in zip(axes, ("return_leader", "return_wingmen", "success"), ("leader return", "wingman return", "success rate")):
        m, s = d[f"{key}_mean"], d[f"{key}_std"]
        ax.plot(d["episode"], m, label=f"mean of {len(paths)} run(s)")
        ax.fill_between(d["episode"], m - s, m + s, alpha=0.25, label="+-1 std")
        ax.set(title=title, xlabel="episode", ylabel=f"{window}-episode mean")
        ax.legend(loc="lower right")
    fig.tight_layout()
    return fig


def _eval_group(f, label: str | None):
    evals = f.get("eval")
    names = [k for k in (evals or {}) if not k.startswith(".tmp-")]
    if not names:
        raise SwarmctlError(f"{f.filename} has no stored evaluation (run `swarmctl eval --run ...` first)")
    if label is None:
        label = max(names, key=lambda k: str(evals[k].attrs.get("created", "")))
    if label not in names:
        raise SwarmctlError(f"{f.filename} has no evaluation {label!r} (has: {', '.join(sorted(names))})")
    return label, evals[label]


def trajectory_data(path: Path, *, label: str | None = None, cell: str | None = None) -> dict:
    """The stored trajectories of an evaluation cell (default: the newest eval, its first cell)."""

    def read(run: RunFile) -> dict:
        name, g = _eval_group(run.f, label)
        cells = [k for k in g if "trajectory" in g[k]]
        if not cells:
            raise SwarmctlError(f"evaluation {name!r} stored no trajectories")
        chosen = cell or cells[0]
        if chosen not in cells:
            raise SwarmctlError(f"evaluation {name!r} has no cell {chosen!r} (has: {', '.join(cells)})")
        out = read_group(g[chosen]["trajectory"])
        out.update(label=name, cell=chosen, steps=g[chosen]["steps"][...], outcome=g[chosen]["outcome"][...])
        return out

    return read_run(run_file_path(path), read)


def plot_trajectory(path: Path, *, label: str | None = None, cell: str | None = None, episode: int = 0):
    """Paths of every UAV of one evaluation episode with the zones, the goal and the formation
    (leader-wingman segments every 10 % of the episode)."""
    t = trajectory_data(path, label=label, cell=cell)
    if not 0 <= episode < t["pos"].shape[1]:
        raise SwarmctlError(f"--episode must be in 0..{t['pos'].shape[1] - 1}, got {episode}")
    steps = int(t["steps"][episode])
    pos = t["pos"][: steps + 1, episode]  # (T, N, 2)
    fig, ax = plt.subplots(figsize=(8, 6.5))
    for z, (c, r) in enumerate(zip(t["obstacles"][0, episode], t["radius"][episode])):
        ax.add_patch(plt.Circle(c, r, color="tab:red", alpha=0.3, label="zone" if z == 0 else None))
    for i in range(pos.shape[1]):
        ax.plot(pos[:, i, 0], pos[:, i, 1], lw=2 if i == 0 else 1.2, label="leader" if i == 0 else f"wingman {i}")
    for k in np.linspace(0, len(pos) - 1, 11).astype(int):
        for i in range(1, pos.shape[1]):
            ax.plot(pos[k, [0, i], 0], pos[k, [0, i], 1], color="grey", lw=0.6, alpha=0.6)
    goal = t["goal"][0, episode]
    ax.plot(*goal, marker="*", ms=16, color="gold", mec="k", ls="none", label="goal")
    ax.set(aspect="equal", xlabel="x (m)", ylabel="y (m)", title=f"{t['label']} {t['cell']} episode {episode} ({steps} steps)")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def plot_coordination(path: Path, *, label: str | None = None, cell: str | None = None, episode: int = 0):
    """Heading (deg), speed (m/s) and each wingman's distance to the leader (m) over time (s)."""
    t = trajectory_data(path, label=label, cell=cell)
    if not 0 <= episode < t["pos"].shape[1]:
        raise SwarmctlError(f"--episode must be in 0..{t['pos'].shape[1] - 1}, got {episode}")
    steps = int(t["steps"][episode])
    time_s = np.arange(steps + 1) * float(t["dt"])
    pos, head, speed = (t[k][: steps + 1, episode] for k in ("pos", "heading", "speed"))
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for i in range(pos.shape[1]):
        name = "leader" if i == 0 else f"wingman {i}"
        axes[0].plot(time_s, np.degrees(head[:, i]), label=name)
        axes[1].plot(time_s, speed[:, i], label=name)
        if i:
            axes[2].plot(time_s, np.linalg.norm(pos[:, i] - pos[:, 0], axis=-1), label=name)
    for ax, ylabel in zip(axes, ("heading (deg)", "speed (m/s)", "distance to leader (m)")):
        ax.set_ylabel(ylabel)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"{t['label']} {t['cell']} episode {episode}")
    fig.tight_layout()
    return fig


def sweep_data(path: Path, *, label: str | None = None) -> dict:
    """Per obstacle count of an evaluation (its first wingmen count): collisions (J_CN, summed
    over episodes) and abruptness (J_A, mean)."""

    def read(run: RunFile) -> tuple[str, list]:
        name, g = _eval_group(run.f, label)
        return name, json.loads(g.attrs["summary_json"])

    label, cells = read_run(run_file_path(path), read)
    k = cells[0]["wingmen"]
    rows = sorted((c for c in cells if c["wingmen"] == k), key=lambda c: c["obstacles"])
    return {"label": label, "wingmen": k, "obstacles": np.array([c["obstacles"] for c in rows]),
            "collisions": np.array([c["collisions"] for c in rows]), "abruptness": np.array([c["abruptness"] for c in rows])}


def plot_sweep(paths: list[Path], *, label: str | None = None):
    """Collisions and abruptness against the obstacle count, one line per run."""
    ncol = 4 if len(paths) > 12 else 3
    legend_h = 0.25 * -(-len(paths) // ncol) if len(paths) > 6 else 0.0  # inches of shared legend below the panels
    height = 4.0 + legend_h
    fig, axes = plt.subplots(1, 2, figsize=(11, height))
    palette = np.vstack([plt.cm.tab20.colors, plt.cm.tab20b.colors])  # 40 distinct colours
    colors = palette[np.arange(len(paths)) % len(palette)] if len(paths) > 10 else [None] * len(paths)
    for p, color in zip(paths, colors):
        d = sweep_data(p, label=label)
        name = f"{Path(p).name or p} ({d['wingmen']} wingmen)"
        axes[0].plot(d["obstacles"], d["collisions"], marker="o", label=name, color=color)
        axes[1].plot(d["obstacles"], d["abruptness"], marker="o", label=name, color=color)
    axes[0].set(xlabel="obstacles", ylabel="collisions J_CN (sum over episodes)", title="collisions")
    axes[1].set(xlabel="obstacles", ylabel="abruptness J_A (steps)", title="abruptness")
    if legend_h:  # one legend for both panels, below them, so it hides no line
        fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=ncol, fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, (legend_h + 0.1) / height, 1, 1))
        return fig
    for ax in axes:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
