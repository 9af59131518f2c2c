"""build_planner and register_planner: settings are never dropped."""

import pytest

from vimpc.planners import PLANNERS, build_planner, mppi, register_planner

H, NU = 5, 2


def valid_list(err) -> list[str]:
    return str(err.value).split("valid: ")[1].split(", ")


@pytest.mark.parametrize("where", ["defaults", "overrides"])
def test_an_unknown_setting_raises_naming_it_and_the_valid_ones(where):
    with pytest.raises(
        ValueError, match="planner 'smc_sis' has no setting 'resampling'"
    ) as err:
        build_planner(
            "smc_sis", horizon=H, action_dim=NU, **{where: {"resampling": "systematic"}}
        )
    valid = valid_list(err)
    assert "horizon" in valid and "num_samples" in valid
    assert "resampling" not in valid and "action_dim" not in valid
    assert ("(in defaults)" in str(err.value)) == (where == "defaults")


def test_every_registered_planner_rejects_an_unknown_setting():
    for name in PLANNERS:
        with pytest.raises(
            ValueError, match=f"planner '{name}' has no setting 'bogus'"
        ):
            build_planner(name, horizon=H, action_dim=NU, defaults={"bogus": 1})


def test_precedence_overrides_then_defaults_then_arguments():
    planner = build_planner("mppi", horizon=H, action_dim=NU, defaults={"horizon": 7})
    assert planner.horizon == 7
    planner = build_planner(
        "mppi",
        horizon=H,
        action_dim=NU,
        defaults={"horizon": 7},
        overrides={"horizon": 3},
    )
    assert planner.horizon == 3


def test_a_factory_with_kwargs_is_refused():
    def loose(*, horizon, action_dim, **kwargs):
        return mppi(horizon=horizon, action_dim=action_dim, **kwargs)

    with pytest.raises(ValueError, match=r"takes \*\*kwargs"):
        register_planner("loose", loose)
    assert "loose" not in PLANNERS
