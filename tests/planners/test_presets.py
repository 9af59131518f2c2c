"""The presets are compositions equal to the paper's VIMPC(...) notation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.planners import build_planner, presets
from vimpc.planners.presets import vimpc
from vimpc.tasks import make_task

H, NU = 6, 2

# Each preset and the VIMPC(<optimality>, <distribution>, <max_ent>) call it stands for,
# with the preset's own defaults written out (Okada & Taniguchi 2019, sec. 3 and 5).
NOTATION = {
    "cem": (("CEM", "Gaussian", False), {}),
    "mppi": (("MPPI", "Gaussian", False), {"temperature": 0.1}),
    "mppi_fixed_cov": (
        ("MPPI", "Gaussian", False),
        {"temperature": 0.1, "update_std": False},
    ),
    "prop_cem": (("PROP", "Gaussian", False), {}),
    "cmaes": (("CMAES", "Gaussian", False), {}),
    "pets": (("CEM", "GMM(M=1)", False), {}),
    "paets": (("CEM", "GMM(M=5)", True), {"kappa": 0.5}),
}


@pytest.mark.parametrize("name", sorted(NOTATION))
def test_preset_equals_the_paper_notation(name):
    task = make_task("pointmass_obstacles")
    problem = task.problem(task.initial_state(jax.random.key(0)))
    args, kwargs = NOTATION[name]
    common = dict(horizon=H, action_dim=NU, num_samples=40, num_iterations=2)
    ours = getattr(presets, name)(**common)
    paper = vimpc(*args, **common, **kwargs)
    key = jax.random.key(3)
    with jax.numpy_rank_promotion("allow"), jax.numpy_dtype_promotion("standard"):
        out_a = jax.jit(ours.plan)(key, ours.init(jax.random.key(1)), problem)
        out_b = jax.jit(paper.plan)(key, paper.init(jax.random.key(1)), problem)
    for a, b in zip(jax.tree.leaves(out_a), jax.tree.leaves(out_b), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize(
    "name, key", [("mppi", "kappa"), ("cem", "temperature"), ("pets", "selection")]
)
def test_a_setting_a_preset_does_not_use_is_an_error(name, key):
    with pytest.raises(ValueError, match=f"no setting '{key}'"):
        build_planner(name, horizon=H, action_dim=NU, overrides={key: 1})


def test_cem_update_std_false_keeps_the_spread():
    planner = presets.cem(
        horizon=H, action_dim=NU, num_samples=20, num_iterations=1, update_std=False
    )
    task = make_task("pointmass_obstacles")
    problem = task.problem(task.initial_state(jax.random.key(0)))
    with jax.numpy_rank_promotion("allow"), jax.numpy_dtype_promotion("standard"):
        _, state, _ = jax.jit(planner.plan)(
            jax.random.key(0), planner.init(None), problem
        )
    np.testing.assert_array_equal(state.dist.std, jnp.full((H, NU), 0.5))
