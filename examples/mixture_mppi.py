"""MPPI over a Gaussian mixture, a new planner made of vimpc's public pieces.

    vimpc run --task examples/pendulum.py:pendulum \
        --planner examples/mixture_mppi.py:mixture_mppi --episodes 4 --json

Each component is weighted and refitted with MPPI's exponential transform of the
min-max-normalised costs (VI-MPC's MPPI row, table 1 of Okada & Taniguchi) instead of
PaETS's CEM elites; the mixture keeps several routes alive between MPC steps.
"""

from vimpc import optimality
from vimpc.distributions import mixture
from vimpc.planners import sampling_planner


def mixture_mppi(
    *,
    horizon: int,
    action_dim: int,
    num_components: int = 3,
    num_samples: int = 300,
    num_iterations: int = 3,
    temperature: float = 0.1,
    init_std: float = 0.5,
):
    """MPPI with an M-component mixture; every keyword is a ``--set`` setting."""
    dist = mixture(
        horizon=horizon,
        action_dim=action_dim,
        num_components=num_components,
        init_std=init_std,
    )
    return sampling_planner(
        distribution=dist,
        transform=optimality.exponential(temperature=temperature),
        num_samples=num_samples,
        num_iterations=num_iterations,
    )
