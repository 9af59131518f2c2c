"""The VI-MPC family as presets: CEM, MPPI, Prop-CEM, CMA-ES, PETS, PaETS, random shooting.

Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202) write a planner as
``VIMPC(<optimality>, <distribution>, <max_ent>)``; :func:`vimpc` takes exactly that
and every named preset is one call of it (sec. 3 and 5):

* ``cem``      = VIMPC('CEM', 'Gaussian', False)
* ``mppi``     = VIMPC('MPPI', 'Gaussian', False), fixed covariance as in Williams et al.
* ``prop_cem`` = VIMPC('PROP', 'Gaussian', False)
* ``cmaes``    = VIMPC('CMAES', 'Gaussian', False) (rank weights, diagonal covariance)
* ``pets``     = VIMPC('CEM', 'GMM(M=1)', False)
* ``paets``    = VIMPC('CEM', 'GMM(M=5)', True)

All take keyword arguments only; the shape-defining ints are Python ints.
"""

from __future__ import annotations

import re

from vimpc import optimality as opt
from vimpc.distributions import gaussian, mixture, uniform
from vimpc.planners.sampling import sampling_planner
from vimpc.types import Planner

OPTIMALITIES = ("CEM", "MPPI", "PROP", "CMAES")


def make_transform(
    optimality: str,
    *,
    temperature: float = 0.1,
    normalize: bool = True,
    elite_fraction: float = 0.1,
    num_elites: int | None = None,
    num_parents: int | None = None,
) -> opt.Transform:
    """The optimality transform of table 1 called ``optimality``.

    Args:
        optimality: one of ``OPTIMALITIES``.
        temperature: MPPI's λ.
        normalize: MPPI's min-max cost normalisation (eq. 34).
        elite_fraction: CEM's e.
        num_elites: CEM's elite count (overrides the fraction).
        num_parents: CMA-ES's μ.

    Returns:
        The transform.
    """
    key = optimality.upper().replace("-", "_")
    if key == "CEM":
        return opt.elites(num_elites=num_elites, elite_fraction=elite_fraction)
    if key == "MPPI":
        return opt.exponential(temperature=temperature, normalize=normalize)
    if key in ("PROP", "PROP_CEM"):
        return opt.proportional()
    if key in ("CMAES", "CMA_ES"):
        return opt.rank_weights(num_parents=num_parents)
    raise ValueError(
        f"unknown optimality {optimality!r}; valid: {', '.join(OPTIMALITIES)}"
    )


def _parse_distribution(name: str) -> tuple[str, int]:
    match = re.fullmatch(r"\s*GMM\s*\(\s*M\s*=\s*(\d+)\s*\)\s*", name, re.IGNORECASE)
    if match:
        return "mixture", int(match.group(1))
    if name.strip().lower() == "gaussian":
        return "gaussian", 1
    raise ValueError(
        f"unknown distribution {name!r}; valid: 'Gaussian', 'GMM(M=<int>)'"
    )


def vimpc(
    optimality: str = "CEM",
    distribution: str = "Gaussian",
    max_ent: bool = False,
    *,
    horizon: int,
    action_dim: int,
    num_samples: int = 500,
    num_iterations: int = 5,
    kappa: float = 0.5,
    temperature: float = 0.1,
    normalize: bool = True,
    elite_fraction: float = 0.1,
    num_elites: int | None = None,
    num_parents: int | None = None,
    init_std: float = 0.5,
    std_min: float = 1e-3,
    alpha: float = 0.0,
    update_std: bool = True,
    fill: str = "last",
    selection: str = "heaviest",
    likelihood: str = "mean_cost",
    include_nominal: bool = False,
) -> Planner:
    """``VIMPC(<optimality>, <distribution>, <max_ent>)`` of Okada & Taniguchi 2019.

    Args:
        optimality: ``"CEM"``, ``"MPPI"``, ``"PROP"`` or ``"CMAES"`` (table 1).
        distribution: ``"Gaussian"`` or ``"GMM(M=<int>)"``.
        max_ent: add the entropy bonus with weight ``kappa`` (eq. 35-36).
        horizon: H.
        action_dim: nu.
        num_samples: K, sequences per iteration.
        num_iterations: U, iterations per MPC step.
        kappa: κ, used when ``max_ent``.
        temperature: MPPI's λ.
        normalize: MPPI's min-max normalisation (eq. 34).
        elite_fraction: CEM's e (10 % in the paper).
        num_elites: CEM's elite count (overrides ``elite_fraction``).
        num_parents: CMA-ES's μ.
        init_std: initial (and reset) standard deviation, normalised units.
        std_min: variance floor.
        alpha: smoothing of the moment update (PETS uses 0.1).
        update_std: match the variance (Gaussian only; a mixture always does).
        fill: shift fill, ``"last"`` or ``"init"``.
        selection: mixture action selection: ``"heaviest"``, ``"weighted"``,
            ``"sample"`` (see :func:`vimpc.distributions.mixture`) or ``"best"``, the
            component whose mean scored best (the means are evaluated as samples).
        likelihood: ``"mean_cost"`` (W') or ``"mean_likelihood"`` (W).
        include_nominal: evaluate the current mean as sample 0.

    Returns:
        The planner.
    """
    kind, num_components = _parse_distribution(distribution)
    transform = make_transform(
        optimality,
        temperature=temperature,
        normalize=normalize,
        elite_fraction=elite_fraction,
        num_elites=num_elites,
        num_parents=num_parents,
    )
    if kind == "gaussian":
        dist = gaussian(
            horizon=horizon,
            action_dim=action_dim,
            init_std=init_std,
            std_min=std_min,
            alpha=alpha,
            update_std=update_std,
            fill=fill,
        )
    else:
        dist = mixture(
            horizon=horizon,
            action_dim=action_dim,
            num_components=num_components,
            init_std=init_std,
            std_min=std_min,
            alpha=alpha,
            fill=fill,
            selection=selection,
        )
    return sampling_planner(
        distribution=dist,
        transform=transform,
        num_samples=num_samples,
        num_iterations=num_iterations,
        kappa=kappa if max_ent else 0.0,
        likelihood=likelihood,
        include_nominal=include_nominal,
        select_best_component=selection == "best",
    )


def cem(*, horizon: int, action_dim: int, alpha: float = 0.1, **kwargs) -> Planner:
    """CEM: VIMPC('CEM', 'Gaussian', False); top 10 % elites, smoothing 0.1."""
    return vimpc(
        "CEM",
        "Gaussian",
        False,
        horizon=horizon,
        action_dim=action_dim,
        alpha=alpha,
        **kwargs,
    )


def mppi(
    *,
    horizon: int,
    action_dim: int,
    temperature: float = 0.1,
    update_std: bool = False,
    **kwargs,
) -> Planner:
    """MPPI: VIMPC('MPPI', 'Gaussian', False); λ = 0.1 on normalised costs (app. G).

    The covariance stays fixed by default, as in Williams et al.; ``update_std=True``
    gives the moment-matched variant of the paper's eq. (4).
    """
    return vimpc(
        "MPPI",
        "Gaussian",
        False,
        horizon=horizon,
        action_dim=action_dim,
        temperature=temperature,
        update_std=update_std,
        **kwargs,
    )


def prop_cem(*, horizon: int, action_dim: int, **kwargs) -> Planner:
    """Prop-CEM: VIMPC('PROP', 'Gaussian', False) (Goschin et al. 2013)."""
    return vimpc(
        "PROP", "Gaussian", False, horizon=horizon, action_dim=action_dim, **kwargs
    )


def cmaes(*, horizon: int, action_dim: int, **kwargs) -> Planner:
    """CMA-ES-style rank weights: VIMPC('CMAES', 'Gaussian', False), diagonal covariance."""
    return vimpc(
        "CMAES", "Gaussian", False, horizon=horizon, action_dim=action_dim, **kwargs
    )


def pets(*, horizon: int, action_dim: int, alpha: float = 0.1, **kwargs) -> Planner:
    """PETS's CEM: VIMPC('CEM', 'GMM(M=1)', False) (Chua et al. 2018)."""
    return vimpc(
        "CEM",
        "GMM(M=1)",
        False,
        horizon=horizon,
        action_dim=action_dim,
        alpha=alpha,
        **kwargs,
    )


def paets(
    *,
    horizon: int,
    action_dim: int,
    num_components: int = 5,
    kappa: float = 0.5,
    alpha: float = 0.1,
    **kwargs,
) -> Planner:
    """PaETS: VIMPC('CEM', 'GMM(M=5)', True), κ = 0.5 (table 4)."""
    return vimpc(
        "CEM",
        f"GMM(M={num_components})",
        True,
        horizon=horizon,
        action_dim=action_dim,
        kappa=kappa,
        alpha=alpha,
        **kwargs,
    )


def random_shooting(
    *, horizon: int, action_dim: int, num_samples: int = 500, num_iterations: int = 1
) -> Planner:
    """Random shooting: uniform sequences, the best one executed."""
    return sampling_planner(
        distribution=uniform(horizon=horizon, action_dim=action_dim),
        transform=opt.elites(num_elites=1),
        num_samples=num_samples,
        num_iterations=num_iterations,
    )
