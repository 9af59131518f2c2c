"""The VI-MPC family as presets: CEM, MPPI, Prop-CEM, CMA-ES, PETS, PaETS, random shooting.

Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202) write a planner as
``VIMPC(<optimality>, <distribution>, <max_ent>)`` (sec. 3 and 5). Each named preset
is one composition ``sampling_planner(distribution=..., transform=..., kappa=...)`` of
public pieces with an explicit signature; :func:`vimpc` takes the paper's notation
itself as a convenience:

* ``cem``      = VIMPC('CEM', 'Gaussian', False)
* ``mppi``     = VIMPC('MPPI', 'Gaussian', False): mean and covariance by moment
  matching (eq. 4), the covariance reset at each MPC step
* ``mppi_fixed_cov``: MPPI with a fixed covariance, as in Williams et al. and
  pytorch_mppi (not a member of the family's moment matching of the covariance)
* ``prop_cem`` = VIMPC('PROP', 'Gaussian', False)
* ``cmaes``    = VIMPC('CMAES', 'Gaussian', False) (rank weights, diagonal covariance)
* ``pets``     = VIMPC('CEM', 'GMM(M=1)', False)
* ``paets``    = VIMPC('CEM', 'GMM(M=5)', True)

The defaults are the paper's rules: plain moment matching or EM (no smoothing, eq. 4
and 29-33) and, for the Gaussian ones, the covariance reset to ``init_std`` at each
MPC step (alg. 2, l. 12). ``smoothing`` and ``reset_std=False`` are options; their
measured effect is in ``docs/planners.md``.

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
    smoothing: float = 0.0,
    update_std: bool = True,
    reset_std: bool = True,
    fill: str = "last",
    selection: str = "heaviest",
    aggregation: str = "mean_cost",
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
        smoothing: share of the old parameters kept in the moment update (PETS uses 0.1).
        update_std: match the variance (Gaussian only; a mixture always does).
        reset_std: reset the variance at each MPC step (Gaussian only; a mixture
            always does, alg. 2, l. 12).
        fill: shift fill, ``"last"`` or ``"init"``.
        selection: mixture action selection: ``"heaviest"``, ``"weighted"``,
            ``"sample"`` (see :func:`vimpc.distributions.mixture`) or ``"best"``, the
            component whose mean scored best (the means are evaluated as samples).
        aggregation: ``"mean_cost"`` (W') or ``"mean_likelihood"`` (W).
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
            smoothing=smoothing,
            update_std=update_std,
            reset_std=reset_std,
            fill=fill,
        )
    else:
        dist = mixture(
            horizon=horizon,
            action_dim=action_dim,
            num_components=num_components,
            init_std=init_std,
            std_min=std_min,
            smoothing=smoothing,
            fill=fill,
            selection=selection,
        )
    return sampling_planner(
        distribution=dist,
        transform=transform,
        num_samples=num_samples,
        num_iterations=num_iterations,
        kappa=kappa if max_ent else 0.0,
        aggregation=aggregation,
        include_nominal=include_nominal,
        select_best_component=selection == "best",
    )


def _gaussian_planner(
    transform: opt.Transform,
    *,
    horizon: int,
    action_dim: int,
    num_samples: int,
    num_iterations: int,
    init_std: float,
    std_min: float,
    smoothing: float,
    update_std: bool,
    reset_std: bool,
    fill: str,
    aggregation: str,
    include_nominal: bool,
) -> Planner:
    """``sampling_planner`` with a diagonal Gaussian: the body of the Gaussian presets."""
    return sampling_planner(
        distribution=gaussian(
            horizon=horizon,
            action_dim=action_dim,
            init_std=init_std,
            std_min=std_min,
            smoothing=smoothing,
            update_std=update_std,
            reset_std=reset_std,
            fill=fill,
        ),
        transform=transform,
        num_samples=num_samples,
        num_iterations=num_iterations,
        aggregation=aggregation,
        include_nominal=include_nominal,
    )


def cem(
    *,
    horizon: int,
    action_dim: int,
    num_samples: int = 500,
    num_iterations: int = 5,
    elite_fraction: float = 0.1,
    num_elites: int | None = None,
    init_std: float = 0.5,
    std_min: float = 1e-3,
    smoothing: float = 0.0,
    update_std: bool = True,
    reset_std: bool = True,
    fill: str = "last",
    aggregation: str = "mean_cost",
    include_nominal: bool = False,
) -> Planner:
    """CEM: VIMPC('CEM', 'Gaussian', False); top 10 % elites, eq. (4) unsmoothed.

    Args:
        horizon: H.
        action_dim: nu.
        num_samples: K, sequences per iteration.
        num_iterations: U, iterations per MPC step.
        elite_fraction: e, the share of samples kept.
        num_elites: the elite count (overrides ``elite_fraction``).
        init_std: initial standard deviation (normalised units).
        std_min: floor of the updated standard deviation.
        smoothing: share of the old parameters kept in the moment update (PETS's
            CEM keeps 0.1).
        update_std: match the variance (False keeps the sampling spread fixed, as
            the CEM baseline of SV-MPC's table 6 does).
        reset_std: reset the spread to ``init_std`` at each MPC step (alg. 2,
            l. 12); False carries the matched spread into the next step.
        fill: shift fill, ``"last"`` or ``"init"``.
        aggregation: ``"mean_cost"`` (W') or ``"mean_likelihood"`` (W).
        include_nominal: evaluate the current mean as sample 0.

    Returns:
        The planner.
    """
    return _gaussian_planner(
        opt.elites(num_elites=num_elites, elite_fraction=elite_fraction),
        horizon=horizon,
        action_dim=action_dim,
        num_samples=num_samples,
        num_iterations=num_iterations,
        init_std=init_std,
        std_min=std_min,
        smoothing=smoothing,
        update_std=update_std,
        reset_std=reset_std,
        fill=fill,
        aggregation=aggregation,
        include_nominal=include_nominal,
    )


def mppi(
    *,
    horizon: int,
    action_dim: int,
    num_samples: int = 500,
    num_iterations: int = 5,
    temperature: float = 0.1,
    normalize: bool = True,
    init_std: float = 0.5,
    std_min: float = 1e-3,
    smoothing: float = 0.0,
    update_std: bool = True,
    reset_std: bool = True,
    fill: str = "last",
    aggregation: str = "mean_cost",
    include_nominal: bool = False,
) -> Planner:
    """MPPI: VIMPC('MPPI', 'Gaussian', False); λ = 0.1 on normalised costs (app. G).

    Mean and covariance by moment matching under exponential weights (eq. 4), the
    covariance reset at each MPC step (alg. 2, l. 12), as the paper's MPPI is;
    :func:`mppi_fixed_cov` is the fixed-covariance MPPI of Williams et al.

    Args:
        horizon: H.
        action_dim: nu.
        num_samples: K, sequences per iteration.
        num_iterations: U, iterations per MPC step.
        temperature: λ > 0.
        normalize: the min-max cost normalisation of eq. (34).
        init_std: the initial (and reset) standard deviation (normalised units).
        std_min: floor of the updated standard deviation (with ``update_std``).
        smoothing: share of the old parameters kept in the moment update.
        update_std: match the variance too (False: the fixed covariance of
            :func:`mppi_fixed_cov`).
        reset_std: reset the spread to ``init_std`` at each MPC step (alg. 2,
            l. 12); False carries the matched spread into the next step.
        fill: shift fill, ``"last"`` or ``"init"``.
        aggregation: ``"mean_cost"`` (W') or ``"mean_likelihood"`` (W).
        include_nominal: evaluate the current mean as sample 0.

    Returns:
        The planner.
    """
    return _gaussian_planner(
        opt.exponential(temperature=temperature, normalize=normalize),
        horizon=horizon,
        action_dim=action_dim,
        num_samples=num_samples,
        num_iterations=num_iterations,
        init_std=init_std,
        std_min=std_min,
        smoothing=smoothing,
        update_std=update_std,
        reset_std=reset_std,
        fill=fill,
        aggregation=aggregation,
        include_nominal=include_nominal,
    )


def mppi_fixed_cov(
    *,
    horizon: int,
    action_dim: int,
    num_samples: int = 500,
    num_iterations: int = 1,
    temperature: float = 0.1,
    normalize: bool = True,
    init_std: float = 0.5,
    fill: str = "last",
    aggregation: str = "mean_cost",
    include_nominal: bool = False,
) -> Planner:
    """MPPI with a fixed sampling covariance (Williams et al. 2017; pytorch_mppi).

    Only the mean moves (eq. 4's mean under exponential weights); the spread is
    ``init_std`` throughout, and one iteration per MPC step is the classic setting.

    Args:
        horizon: H.
        action_dim: nu.
        num_samples: K, sequences per iteration.
        num_iterations: U, iterations per MPC step.
        temperature: λ > 0.
        normalize: the min-max cost normalisation of eq. (34).
        init_std: the fixed sampling standard deviation (normalised units).
        fill: shift fill, ``"last"`` or ``"init"``.
        aggregation: ``"mean_cost"`` (W') or ``"mean_likelihood"`` (W).
        include_nominal: evaluate the current mean as sample 0.

    Returns:
        The planner.
    """
    return _gaussian_planner(
        opt.exponential(temperature=temperature, normalize=normalize),
        horizon=horizon,
        action_dim=action_dim,
        num_samples=num_samples,
        num_iterations=num_iterations,
        init_std=init_std,
        std_min=0.0,
        smoothing=0.0,
        update_std=False,
        reset_std=False,
        fill=fill,
        aggregation=aggregation,
        include_nominal=include_nominal,
    )


def prop_cem(
    *,
    horizon: int,
    action_dim: int,
    num_samples: int = 500,
    num_iterations: int = 5,
    init_std: float = 0.5,
    std_min: float = 1e-3,
    smoothing: float = 0.0,
    reset_std: bool = True,
    fill: str = "last",
    aggregation: str = "mean_cost",
    include_nominal: bool = False,
) -> Planner:
    """Prop-CEM: VIMPC('PROP', 'Gaussian', False) (Goschin et al. 2013).

    Args:
        horizon: H.
        action_dim: nu.
        num_samples: K, sequences per iteration.
        num_iterations: U, iterations per MPC step.
        init_std: initial standard deviation (normalised units).
        std_min: floor of the updated standard deviation.
        smoothing: share of the old parameters kept in the moment update.
        reset_std: reset the spread to ``init_std`` at each MPC step (alg. 2,
            l. 12); False carries the matched spread into the next step.
        fill: shift fill, ``"last"`` or ``"init"``.
        aggregation: ``"mean_cost"`` (W') or ``"mean_likelihood"`` (W).
        include_nominal: evaluate the current mean as sample 0.

    Returns:
        The planner.
    """
    return _gaussian_planner(
        opt.proportional(),
        horizon=horizon,
        action_dim=action_dim,
        num_samples=num_samples,
        num_iterations=num_iterations,
        init_std=init_std,
        std_min=std_min,
        smoothing=smoothing,
        update_std=True,
        reset_std=reset_std,
        fill=fill,
        aggregation=aggregation,
        include_nominal=include_nominal,
    )


def cmaes(
    *,
    horizon: int,
    action_dim: int,
    num_samples: int = 500,
    num_iterations: int = 5,
    num_parents: int | None = None,
    init_std: float = 0.5,
    std_min: float = 1e-3,
    smoothing: float = 0.0,
    reset_std: bool = True,
    fill: str = "last",
    aggregation: str = "mean_cost",
    include_nominal: bool = False,
) -> Planner:
    """CMA-ES-style rank weights: VIMPC('CMAES', 'Gaussian', False), diagonal covariance.

    Args:
        horizon: H.
        action_dim: nu.
        num_samples: K (λ), sequences per iteration.
        num_iterations: U, iterations per MPC step.
        num_parents: μ, the ranked samples kept (default half).
        init_std: initial standard deviation (normalised units).
        std_min: floor of the updated standard deviation.
        smoothing: share of the old parameters kept in the moment update.
        reset_std: reset the spread to ``init_std`` at each MPC step (alg. 2,
            l. 12); False carries the matched spread into the next step.
        fill: shift fill, ``"last"`` or ``"init"``.
        aggregation: ``"mean_cost"`` (W') or ``"mean_likelihood"`` (W).
        include_nominal: evaluate the current mean as sample 0.

    Returns:
        The planner.
    """
    return _gaussian_planner(
        opt.rank_weights(num_parents=num_parents),
        horizon=horizon,
        action_dim=action_dim,
        num_samples=num_samples,
        num_iterations=num_iterations,
        init_std=init_std,
        std_min=std_min,
        smoothing=smoothing,
        update_std=True,
        reset_std=reset_std,
        fill=fill,
        aggregation=aggregation,
        include_nominal=include_nominal,
    )


def paets(
    *,
    horizon: int,
    action_dim: int,
    num_components: int = 5,
    kappa: float = 0.5,
    num_samples: int = 500,
    num_iterations: int = 5,
    optimality: str = "CEM",
    elite_fraction: float = 0.1,
    num_elites: int | None = None,
    temperature: float = 0.1,
    normalize: bool = True,
    init_std: float = 0.5,
    std_min: float = 1e-3,
    smoothing: float = 0.0,
    fill: str = "last",
    selection: str = "heaviest",
    aggregation: str = "mean_cost",
    include_nominal: bool = False,
    random_init: bool | str | None = None,
    component_sampling: str = "systematic",
    min_weight: float = 0.0,
) -> Planner:
    """PaETS: VIMPC('CEM', 'GMM(M=5)', True), κ = 0.5 (table 4).

    Args:
        horizon: H.
        action_dim: nu.
        num_components: M, mixture components.
        kappa: κ >= 0, the weight of the normalised entropy bonus (eq. 35-36).
        num_samples: K, sequences per iteration.
        num_iterations: U, iterations per MPC step.
        optimality: ``"CEM"`` (sec. 5.1, the default) or ``"MPPI"``,
            VIMPC('MPPI', 'GMM(M)', True) of the paper's app. E (fig. 8); the other
            names of table 1 work too.
        elite_fraction: e, the share of samples kept (CEM).
        num_elites: the elite count (overrides ``elite_fraction``; CEM).
        temperature: λ (MPPI).
        normalize: the min-max cost normalisation of eq. (34) (MPPI).
        init_std: initial (and reset) standard deviation (normalised units).
        std_min: floor of the updated standard deviations.
        smoothing: share of the old parameters kept in the EM update (eq. 29-33
            have none; PETS's CEM keeps 0.1).
        fill: shift fill, ``"last"`` or ``"init"``.
        selection: the executed sequence: ``"heaviest"``, ``"weighted"``,
            ``"sample"`` (see :func:`vimpc.distributions.mixture`) or ``"best"``,
            the component whose mean scored best (the means are evaluated as
            samples).
        aggregation: ``"mean_cost"`` (W') or ``"mean_likelihood"`` (W).
        include_nominal: evaluate the executed sequence as sample 0.
        random_init: the initial means (alg. 2, l. 4): white noise of std
            ``init_std`` (default, ``True`` when M > 1) or ``"heading"`` (one random
            constant control per component); see :func:`vimpc.distributions.mixture`.
        component_sampling: ``"systematic"`` or ``"categorical"`` allotment of the
            samples to the components, or ``"stratified"``: ``K / M`` samples per
            component, each component weighted among its own samples (the
            planner's ``per_component``), so that a losing route keeps its samples
            and elites; not the paper's rule (docs/rules.md measures it); best with
            ``selection="best"``, since pi then no longer ranks the routes.
        min_weight: an updated component weight below this empties the component
            until the next reset of pi (:func:`vimpc.distributions.mixture.em_step`).

    Returns:
        The planner.
    """
    return sampling_planner(
        distribution=mixture(
            horizon=horizon,
            action_dim=action_dim,
            num_components=num_components,
            init_std=init_std,
            std_min=std_min,
            smoothing=smoothing,
            fill=fill,
            selection=selection,
            random_init=random_init,
            component_sampling=component_sampling,
            min_weight=min_weight,
        ),
        transform=make_transform(
            optimality,
            temperature=temperature,
            normalize=normalize,
            elite_fraction=elite_fraction,
            num_elites=num_elites,
        ),
        num_samples=num_samples,
        num_iterations=num_iterations,
        kappa=kappa,
        aggregation=aggregation,
        include_nominal=include_nominal,
        select_best_component=selection == "best",
        per_component=component_sampling == "stratified",
    )


def pets(
    *,
    horizon: int,
    action_dim: int,
    num_samples: int = 500,
    num_iterations: int = 5,
    elite_fraction: float = 0.1,
    num_elites: int | None = None,
    init_std: float = 0.5,
    std_min: float = 1e-3,
    smoothing: float = 0.0,
    fill: str = "last",
    aggregation: str = "mean_cost",
    include_nominal: bool = False,
) -> Planner:
    """PETS's CEM: VIMPC('CEM', 'GMM(M=1)', False) (Chua et al. 2018).

    Args:
        horizon: H.
        action_dim: nu.
        num_samples: K, sequences per iteration.
        num_iterations: U, iterations per MPC step.
        elite_fraction: e, the share of samples kept.
        num_elites: the elite count (overrides ``elite_fraction``).
        init_std: initial (and reset) standard deviation (normalised units).
        std_min: floor of the updated standard deviation.
        smoothing: share of the old parameters kept in the EM update (eq. 29-33
            have none; PETS's CEM keeps 0.1).
        fill: shift fill, ``"last"`` or ``"init"``.
        aggregation: ``"mean_cost"`` (W') or ``"mean_likelihood"`` (W).
        include_nominal: evaluate the current mean as sample 0.

    Returns:
        The planner.
    """
    return paets(
        horizon=horizon,
        action_dim=action_dim,
        num_components=1,
        kappa=0.0,
        num_samples=num_samples,
        num_iterations=num_iterations,
        elite_fraction=elite_fraction,
        num_elites=num_elites,
        init_std=init_std,
        std_min=std_min,
        smoothing=smoothing,
        fill=fill,
        aggregation=aggregation,
        include_nominal=include_nominal,
    )


def random_shooting(
    *, horizon: int, action_dim: int, num_samples: int = 500, num_iterations: int = 1
) -> Planner:
    """Random shooting: uniform sequences, the best one executed.

    Args:
        horizon: H.
        action_dim: nu.
        num_samples: sequences per iteration.
        num_iterations: iterations per MPC step (the uniform does not adapt).

    Returns:
        The planner.
    """
    return sampling_planner(
        distribution=uniform(horizon=horizon, action_dim=action_dim),
        transform=opt.elites(num_elites=1),
        num_samples=num_samples,
        num_iterations=num_iterations,
    )
