"""Figures of any task over time: state, action and cost per step, with legends.

These need nothing from a task but its arrays, so ``vimpc run`` and ``vimpc plan``
draw them for every task (a 2-D task also gets its paths, :mod:`.planar`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vimpc.plotting import plt, save

#: Legends list at most this many lines (state dimensions, episodes).
MAX_LEGEND = 10


def _names(prefix: str, count: int, names: Sequence[str] | None) -> list[str]:
    if names is not None and len(names) == count:
        return list(names)
    return [f"{prefix}[{i}]" for i in range(count)]


def _legend(ax, title: str | None = None) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(
            handles[:MAX_LEGEND],
            labels[:MAX_LEGEND],
            fontsize=7,
            title=title,
            title_fontsize=7,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0.0,
        )


def _draw_dims(ax, series: np.ndarray, names: list[str], *, alpha: float) -> None:
    # series [E, T, d]: one colour per dimension, every episode drawn in it.
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for dim, name in enumerate(names):
        colour = colours[dim % len(colours)]
        for episode in range(series.shape[0]):
            ax.plot(
                series[episode, :, dim],
                color=colour,
                lw=1.0,
                alpha=alpha,
                label=name if episode == 0 and dim < MAX_LEGEND else None,
            )


def episodes_timeseries(
    states: np.ndarray,
    actions: np.ndarray,
    costs: np.ndarray,
    path: str | os.PathLike,
    *,
    title: str = "",
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    steps: Sequence[int] | None = None,
) -> Path:
    """State, action and cost of every episode against the step, saved to ``path``.

    Args:
        states: ``[E, T + 1, nx]`` (NaN after the end of a shorter episode).
        actions: ``[E, T, nu]`` in the planner's normalised units ``[-1, 1]``.
        costs: ``[E, T]`` true step costs (a non-finite one is left out and
            counted in the cost panel's title).
        path: destination; its suffix picks the format.
        title: the figure's title.
        state_names: names of the ``nx`` state dimensions (default ``x[i]``).
        action_names: names of the ``nu`` action dimensions (default ``u[i]``).
        steps: ``[E]`` steps of each episode where some ended early (the rest of
            its rows is padding); default all ``T``.

    Returns:
        The path written.
    """
    states = np.asarray(states, np.float64)
    actions = np.asarray(actions, np.float64)
    costs = np.asarray(costs, np.float64)
    num_episodes = states.shape[0]
    alpha = 0.9 if num_episodes == 1 else max(0.25, 0.9 / np.sqrt(num_episodes))
    fig, (ax_x, ax_u, ax_c) = plt.subplots(
        3, 1, figsize=(8.0, 7.5), sharex=True, constrained_layout=True
    )
    _draw_dims(ax_x, states, _names("x", states.shape[-1], state_names), alpha=alpha)
    ax_x.set_ylabel("state")
    _legend(ax_x, "state dim" if states.shape[-1] <= MAX_LEGEND else "first dims")
    _draw_dims(ax_u, actions, _names("u", actions.shape[-1], action_names), alpha=alpha)
    ax_u.set_ylabel("action (normalised)")
    ax_u.set_ylim(-1.1, 1.1)
    _legend(ax_u, "action dim")
    finite = np.where(np.isfinite(costs), costs, np.nan)
    for episode in range(num_episodes):
        ax_c.plot(
            finite[episode],
            lw=1.0,
            label=f"episode {episode}" if episode < MAX_LEGEND else None,
        )
    lengths = np.full(num_episodes, costs.shape[1]) if steps is None else steps
    real = np.arange(costs.shape[1])[None, :] < np.asarray(lengths)[:, None]
    bad = int(np.sum(~np.isfinite(costs) & real))
    ax_c.set_ylabel("step cost")
    ax_c.set_xlabel("step")
    ax_c.set_title(
        f"{bad} non-finite step costs not drawn" if bad else "", fontsize=8, loc="left"
    )
    _legend(ax_c, f"{num_episodes} episodes" if num_episodes > MAX_LEGEND else None)
    fig.suptitle(title, fontsize=10)
    return save(fig, path)


def plan_timeseries(
    plan_states: np.ndarray,
    controls: np.ndarray,
    sample_states: np.ndarray,
    path: str | os.PathLike,
    *,
    title: str = "",
    max_samples: int = 64,
) -> Path:
    """One open-loop plan over its horizon: planned states and controls, posterior draws.

    Args:
        plan_states: ``[H + 1, nx]`` states along the plan.
        controls: ``[H, nu]`` the plan, normalised units.
        sample_states: ``[S, H + 1, nx]`` states along posterior draws (thin lines,
            the first ``max_samples`` of them).
        path: destination; its suffix picks the format.
        title: the figure's title.
        max_samples: posterior draws drawn at most.

    Returns:
        The path written.
    """
    plan_states = np.asarray(plan_states, np.float64)
    controls = np.asarray(controls, np.float64)
    samples = np.asarray(sample_states, np.float64)[:max_samples]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, (ax_x, ax_u) = plt.subplots(
        2, 1, figsize=(8.0, 5.5), sharex=True, constrained_layout=True
    )
    for dim in range(plan_states.shape[-1]):
        colour = colours[dim % len(colours)]
        for sample in samples:
            ax_x.plot(sample[:, dim], color=colour, lw=0.5, alpha=0.15)
        ax_x.plot(
            plan_states[:, dim],
            color=colour,
            lw=2.0,
            label=f"x[{dim}]" if dim < MAX_LEGEND else None,
        )
    ax_x.plot([], [], color="0.5", lw=0.5, label=f"{len(samples)} posterior draws")
    ax_x.set_ylabel("state")
    _legend(ax_x, "plan (thick)")
    for dim in range(controls.shape[-1]):
        # The last control is held over the last step, [H - 1, H].
        ax_u.step(
            np.arange(controls.shape[0] + 1),
            np.append(controls[:, dim], controls[-1, dim]),
            where="post",
            color=colours[dim % len(colours)],
            label=f"u[{dim}]" if dim < MAX_LEGEND else None,
        )
    ax_u.set_ylim(-1.1, 1.1)
    ax_u.set_ylabel("control (normalised)")
    ax_u.set_xlabel("step of the horizon")
    _legend(ax_u, "planned control")
    fig.suptitle(title, fontsize=10)
    return save(fig, path)


__all__ = ["MAX_LEGEND", "episodes_timeseries", "plan_timeseries"]
