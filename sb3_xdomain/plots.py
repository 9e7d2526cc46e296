"""
Training curves of a zoo log folder as PNG files, without a display: ``python -m sb3_xdomain.plots``.

    python -m sb3_xdomain.zoo train --algo cdpgella --env xdomain/PaperSuite-v0 -f logs
    python -m sb3_xdomain.plots --folder logs --out plots

Every run folder under ``--folder`` that holds a Monitor file (``*.monitor.csv``: the zoo writes
``logs/<algo>/<env>_<n>/0.monitor.csv``, one row per trajectory with its ``task`` and ``group``, see
:class:`~sb3_xdomain.zoo.callbacks.MonitorRecordCallback`) gives two figures in ``--out``:

- ``<algo>-<run>-tasks.png``: one panel per domain, one curve per task: the task's return (a moving average over
  ``--window`` of its trajectories) against the environment steps spent on that task;
- ``<algo>-<run>-domains.png``: one panel per domain: the moving average of its trajectories' returns against the
  run's environment steps (all tasks), so that one sees when each domain learned during the lifelong run.

The returns stay on each task's own scale (the domains' costs differ by 100×), hence one panel per domain. The
figures are drawn with matplotlib's Agg canvas, which needs no display and does not change the global backend.
A folder without any Monitor file is an error (exit status 1) that says so, rather than an empty success.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

MONITOR_SUFFIX = "monitor.csv"


def run_folders(folder: str | pathlib.Path) -> list[pathlib.Path]:
    """The folders under ``folder`` (itself included) that hold a Monitor file, sorted."""
    root = pathlib.Path(folder)
    return sorted({path.parent for path in root.rglob(f"*{MONITOR_SUFFIX}")})


def _moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """The mean of each value and up to ``window − 1`` before it (a short series is averaged over what it has)."""
    cumulative = np.concatenate([[0.0], np.cumsum(values, dtype=np.float64)])
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(ends - window, 0)
    return (cumulative[ends] - cumulative[starts]) / (ends - starts)


def _figure(n_panels: int) -> tuple[Any, list[Any]]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    columns = min(n_panels, 3)
    rows = -(-n_panels // columns)
    figure = Figure(figsize=(4.5 * columns, 3.2 * rows), layout="constrained")
    FigureCanvasAgg(figure)
    axes = [figure.add_subplot(rows, columns, i + 1) for i in range(n_panels)]
    return figure, axes


def plot_run(run: pathlib.Path, out: pathlib.Path, window: int = 10, name: str | None = None) -> list[pathlib.Path]:
    """
    The two figures of one run folder (module docstring).

    :param run: A folder holding Monitor files (they are read with SB3's ``load_results``).
    :param out: Where the PNG files go (created if missing).
    :param window: Trajectories of the moving average.
    :param name: The files' prefix (default: the run folder's parent and own name, e.g. ``cdpgella-PaperSuite_1``).
    :return: The files written.
    :raises ValueError: When the Monitor files have no ``task``/``group`` columns or no rows.
    """
    from stable_baselines3.common.monitor import load_results

    frame = load_results(str(run))
    if len(frame) == 0:
        raise ValueError(f"The Monitor files of {run} have no rows: nothing was trained there yet.")
    if "group" not in frame or "task" not in frame:
        raise ValueError(f"The Monitor files of {run} have no 'task' and 'group' columns: they were not written by "
                         "a lifelong learner of this package (plot them with rl_zoo3.plots.plot_train instead).")
    frame = frame.sort_values("t", kind="stable").reset_index(drop=True)
    frame["run_steps"] = frame["l"].cumsum()
    groups = list(dict.fromkeys(str(g) for g in frame["group"]))
    prefix = name or f"{run.parent.name}-{run.name}".replace("/", "-")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for kind in ("tasks", "domains"):
        figure, axes = _figure(len(groups))
        for axis, group in zip(axes, groups):
            rows = frame[frame["group"].astype(str) == group]
            if kind == "tasks":
                for task, own in rows.groupby("task", sort=False):
                    axis.plot(own["l"].cumsum(), _moving_average(own["r"].to_numpy(), window), label=str(task))
                axis.set_xlabel("steps on the task")
                axis.legend(fontsize="small")
            else:
                axis.plot(rows["run_steps"], _moving_average(rows["r"].to_numpy(), window))
                axis.set_xlabel("steps of the run")
            axis.set_title(f"{group} (moving average of {window} trajectories)", fontsize="medium")
            axis.set_ylabel("return (higher is better)")
        path = out / f"{prefix}-{kind}.png"
        figure.savefig(path, dpi=100)
        written.append(path)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m sb3_xdomain.plots``."""
    parser = argparse.ArgumentParser(prog="python -m sb3_xdomain.plots", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--folder", "-f", required=True, help="A zoo log folder (searched recursively).")
    parser.add_argument("--out", "-o", default="plots", help="Where the PNG files go (default: plots).")
    parser.add_argument("--window", "-w", type=int, default=10, help="Trajectories of the moving average.")
    args = parser.parse_args(argv)
    if args.window < 1:
        parser.error(f"--window must be at least 1, got {args.window}")
    runs = run_folders(args.folder)
    if not runs:
        print(f"No Monitor file (*{MONITOR_SUFFIX}) under {args.folder}: train with `python -m sb3_xdomain.zoo train "
              "... -f FOLDER` first, or point --folder at the zoo's log folder.", file=sys.stderr)
        return 1
    status = 0
    for run in runs:
        try:
            for path in plot_run(run, pathlib.Path(args.out), args.window):
                print(path)
        except ValueError as error:
            print(f"Skipped {run}: {error}", file=sys.stderr)
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
