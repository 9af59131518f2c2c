"""The tuned settings of the MuJoCo tasks of Lambert et al.: table 3, every planner."""

import numpy as np
import pytest

from vimpc.planners import PLANNERS
from vimpc.tuning import TUNING, tuned_settings

TASKS = ("arm7_reach", "stochastic_halfcheetah")


@pytest.mark.parametrize("task", TASKS)
def test_every_registry_planner_has_an_entry(task):
    assert set(TUNING[task]) == set(PLANNERS)


def test_manipulation_column_of_table3():
    sv = tuned_settings("arm7_reach", "svmpc")
    assert (sv["num_particles"], sv["samples_per_particle"]) == (4, 32)
    assert (sv["num_iterations"], sv["warmstart_iterations"]) == (1, 25)
    np.testing.assert_allclose(sv["noise_std"] ** 2, 0.25)  # sigma^2
    # epsilon = sigma^2, the documented deviation from table 3's 0.1.
    np.testing.assert_allclose(sv["step_size"], sv["noise_std"] ** 2)
    assert sv["kernel_normalisation"] == "kernel_sum"
    np.testing.assert_allclose(1.0 / sv["temperature"], 0.1)  # alpha
    for name in ("mppi_fixed_cov", "cem"):
        other = tuned_settings("arm7_reach", name)
        # The same number of sampled sequences per iteration as SV-MPC.
        assert other["num_samples"] == 4 * 32 == 128
        np.testing.assert_allclose(other["init_std"] ** 2, 0.25)
    np.testing.assert_allclose(
        1.0 / tuned_settings("arm7_reach", "mppi_fixed_cov")["temperature"], 0.1
    )
    cem = tuned_settings("arm7_reach", "cem")
    assert cem["elite_fraction"] == 0.1 and cem["update_std"] is False


def test_stochastic_halfcheetah_column_of_table3():
    for name in ("svmpc", "svmpc_plc"):
        sv = tuned_settings("stochastic_halfcheetah", name)
        assert (sv["num_particles"], sv["samples_per_particle"]) == (5, 32)
        assert (sv["num_iterations"], sv["warmstart_iterations"]) == (5, 20)
        np.testing.assert_allclose(sv["noise_std"] ** 2, 1.0)
        np.testing.assert_allclose(sv["step_size"], 1.0)
        assert sv["elite_fraction"] == 0.1
        # The uniform prior of app. F (docs/mujoco.md: the shifted mixture at
        # prior_std = sigma undoes the 5 iterations per step).
        assert sv["prior"] == "uniform"
    # PLC has no temperature; EU's alpha is 1.
    assert "temperature" not in tuned_settings("stochastic_halfcheetah", "svmpc_plc")
    assert tuned_settings("stochastic_halfcheetah", "svmpc")["temperature"] == 1.0
    for name in ("mppi_fixed_cov", "cem"):
        other = tuned_settings("stochastic_halfcheetah", name)
        assert other["num_samples"] == 5 * 32 == 160
        assert other["num_iterations"] == 5
    assert tuned_settings("stochastic_halfcheetah", "cem")["elite_fraction"] == 0.1
