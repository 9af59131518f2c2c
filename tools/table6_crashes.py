"""Why the trials of ``svmpc-table6`` fail, from the arrays it saves.

    PYTHONPATH=src python tools/table6_crashes.py DIR [open|walled] ...

``DIR`` holds the ``trials_<row>.npz`` of ``run_table6(..., save_trials=True)``
(several directories are pooled). For each failed trial: where and when it crashed
(the obstacle, or the wall of the walled map), its speed, the particle executed at
that step (the heaviest, eq. 24) with its weight and how often the executed particle
changed in the 10 steps before; a trial that did not crash gets its final distance.
The figures are in docs/svmpc_table6.md.
"""

from __future__ import annotations

import glob
import sys
from collections import defaultdict

import jax.numpy as jnp
import numpy as np

from vimpc.tasks import make_task


def main(dirs: list[str], map_name: str) -> None:
    """Print the failed trials of every row found in ``dirs``."""
    task = make_task("planar_nav", **({"wall": 10.8} if map_name == "walled" else {}))
    obstacles = np.asarray(task.obstacles)
    goal = np.asarray(task.goal)
    files = defaultdict(list)
    for d in dirs:
        for path in sorted(glob.glob(f"{d}/trials_*.npz")):
            files[path.split("trials_")[1][:-4]].append(np.load(path))
    for label, parts in files.items():
        z = {k: np.concatenate([p[k] for p in parts]) for k in parts[0].files}
        states, success, crashed = z["states"], z["success"], z["crashed"]
        heaviest, weight, seed = z["heaviest"], z["heaviest_weight"], z["seed"]
        hit = np.asarray(task.in_collision(jnp.asarray(states[..., :2])))
        print(
            f"== {label}: {success.sum()}/{success.size} succeed, {crashed.sum()} "
            f"crash, {(~success & ~crashed).sum()} fail without a crash"
        )
        for e in np.flatnonzero(~success):
            if not crashed[e]:
                p = states[e, -1, :2]
                print(
                    f"  trial {e} (seed {seed[e]}): no crash, final ({p[0]:+.2f}, "
                    f"{p[1]:+.2f}), {np.linalg.norm(p - goal):.2f} from the goal"
                )
                continue
            t = int(hit[e].argmax())  # states[t] is the first inside an obstacle
            p, v = states[e, t, :2], states[e, t, 2:4]
            if task.wall is not None and np.any(np.abs(p) >= task.wall):
                where = "the wall"
            else:
                gap = (
                    np.max(np.abs(obstacles[:, :2] - p[None]), axis=1) - obstacles[:, 2]
                )
                i = int(np.argmin(gap))
                where = f"obstacle ({obstacles[i, 0]:+.0f}, {obstacles[i, 1]:+.0f})"
            step = t - 1
            lo = max(0, step - 10)
            switches = int(
                np.sum(heaviest[e, lo + 1 : step + 1] != heaviest[e, lo:step])
            )
            print(
                f"  trial {e} (seed {seed[e]}): crash at step {step}, ({p[0]:+.2f}, "
                f"{p[1]:+.2f}), speed {np.linalg.norm(v):.1f}, {where}; executed "
                f"particle {heaviest[e, step]} (weight {weight[e, step]:.2f}), "
                f"{switches} switches in the 10 steps before"
            )
        if success.any():
            switches = np.sum(heaviest[success, 1:] != heaviest[success, :-1], axis=1)
            print(
                f"  successes: the executed particle changes {switches.mean():.1f} "
                f"times per episode; its mean weight {weight[success].mean():.2f}"
            )


if __name__ == "__main__":
    args = sys.argv[1:]
    map_arg = args.pop() if args and args[-1] in ("open", "walled") else "open"
    main(args, map_arg)
