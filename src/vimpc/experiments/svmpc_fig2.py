"""The figure of ``vimpc plan`` for SV-MPC on ``planar_nav``: fig. 2 of Lambert et al.

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, fig. 2.

One colour per particle: the rollouts of the particle's sampled policies (thin) and
the particle's own path (width by its weight, eq. 22). Everything drawn comes from
the one plan that ``vimpc plan --json`` summarises
(:func:`vimpc.experiments.planning.open_loop`): its posterior draws and its
components, whose routes and weights give ``modes`` and ``mode_mass``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np


def particle_rollouts(plan: Mapping[str, Any]) -> np.ndarray:
    """The posterior draws of an SV-MPC plan, grouped by particle.

    SV-MPC's ``posterior`` draws row ``i`` from particle ``i mod m`` (rows ``0 ..
    m - 1`` are the particles themselves), so the draws regroup into ``S // m``
    rollouts per particle; the ``S mod m`` last draws are left out.

    Args:
        plan: the dict of :func:`~vimpc.experiments.planning.open_loop` for an
            ``svmpc*`` planner (``sample_states[S, H + 1, nx]``,
            ``component_weights[m]``).

    Returns:
        ``positions[m, S // m, H + 1, 2]``.

    Raises:
        ValueError: fewer draws than particles.
    """
    task = plan["task"]
    num_particles = len(plan["component_weights"])
    positions = np.asarray(task.positions(np.asarray(plan["sample_states"])))
    per_particle = positions.shape[0] // num_particles
    if per_particle < 1:
        raise ValueError(
            f"{positions.shape[0]} posterior draws for {num_particles} particles; "
            "need at least one per particle"
        )
    grouped = positions[: per_particle * num_particles].reshape(
        (per_particle, num_particles) + positions.shape[1:]
    )
    return grouped.transpose(1, 0, 2, 3)


def plan_figure(plan: Mapping[str, Any], out: str | os.PathLike) -> str:
    """Draw fig. 2 for the plan of ``vimpc plan`` (an ``svmpc*`` planner).

    Args:
        plan: the dict of :func:`~vimpc.experiments.planning.open_loop`.
        out: the image path.

    Returns:
        The path written.
    """
    from vimpc.plotting.svmpc import plot_particle_rollouts

    task = plan["task"]
    weights = np.asarray(plan["component_weights"])
    title = f"SV-MPC, {weights.shape[0]} particles, modes {plan.get('modes')} (fig. 2)"
    return plot_particle_rollouts(
        task,
        particle_rollouts(plan),
        weights,
        out,
        means=np.asarray(task.positions(np.asarray(plan["component_states"]))),
        title=title,
    )
