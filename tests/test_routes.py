import numpy as np
import pytest

from vimpc import routes
from vimpc.tasks import make_task


def arc(side, n=50, height=0.4):
    """A path from (0, 0.5) to (1, 0.5) bulging above (side=+1) or below (-1)."""
    t = np.linspace(0, 1, n)
    return np.stack([t, 0.5 + side * height * np.sin(np.pi * t)], axis=1)


def winding(path, centre):
    """Swept angle as the sum of the turns between consecutive ``p_t - c``.

    Written apart from ``np.unwrap``: each turn is ``atan2(cross, dot)`` of two
    successive relative vectors, which lies in (-pi, pi] for a finely sampled path.
    """
    rel = np.asarray(path, np.float64) - np.asarray(centre, np.float64)
    a, b = rel[:-1], rel[1:]
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    dot = np.sum(a * b, axis=1)
    return float(np.sum(np.arctan2(cross, dot)))


def test_labels_distinguish_sides():
    paths = np.stack([arc(+1), arc(-1), arc(+1)])
    labels = routes.route_labels(paths, [(0.5, 0.5)])
    assert labels[0] == labels[2] != labels[1]
    # Going above a point while travelling +x passes it on the left.
    assert labels == ["L", "R", "L"]


def test_swept_angle_of_half_turn():
    angles = routes.swept_angles(arc(+1)[None], [(0.5, 0.5)])
    assert angles[0, 0] == pytest.approx(-np.pi, abs=1e-6)


def test_swept_angles_match_a_sum_of_turns():
    # Smooth random paths around three points, one of them looping twice around
    # (0.5, 0.5); 400 samples keep every turn far below pi, so both sums agree to
    # float64 rounding (1e-9).
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 1.0, 400)[:, None]
    paths = []
    for _ in range(5):
        coeffs = rng.normal(size=(2, 4, 2))
        bumps = sum(
            coeffs[0, k] * np.sin((k + 1) * np.pi * t)
            + coeffs[1, k] * (1 - np.cos((k + 1) * np.pi * t))
            for k in range(4)
        )
        paths.append(np.concatenate([t, 0.5 + 0 * t], axis=1) + 0.3 * bumps)
    loop = 4 * np.pi * t[:, 0]
    paths.append(np.stack([0.5 + 0.3 * np.cos(loop), 0.5 + 0.3 * np.sin(loop)], axis=1))
    paths = np.stack(paths)
    points = [(0.5, 0.5), (0.2, 0.9), (0.8, 0.1)]
    angles = routes.swept_angles(paths, points)
    assert angles.shape == (6, 3)
    expected = [[winding(p, c) for c in points] for p in paths]
    np.testing.assert_allclose(angles, expected, atol=1e-9)
    # Two counter-clockwise turns around the loop's centre.
    assert angles[-1, 0] == pytest.approx(4 * np.pi, abs=1e-9)


def test_labels_have_one_letter_per_point():
    # Travelling +x along y = 0: (0, -1) lies on the path's right ("L"), (0, 1) on
    # its left ("R").
    x = np.linspace(-1.0, 1.0, 30)
    path = np.stack([x, np.zeros_like(x)], axis=1)
    assert routes.route_labels(path[None], [(0.0, -1.0), (0.0, 1.0)]) == ["LR"]
    # The same path backwards passes both points on the other side.
    assert routes.route_labels(path[::-1][None], [(0.0, -1.0), (0.0, 1.0)]) == ["RL"]


def test_opposite_sides_are_two_modes_and_one_side_is_one():
    centre = [(0.5, 0.5)]
    opposite = np.stack([arc(+1), arc(-1)])
    modes, mass = routes.mode_mass(routes.route_labels(opposite, centre))
    assert modes == 2 and mass == pytest.approx({"L": 0.5, "R": 0.5})
    # Different shapes on the same side are one route.
    same = np.stack([arc(+1, height=0.1), arc(+1, height=0.45)])
    modes, mass = routes.mode_mass(routes.route_labels(same, centre))
    assert modes == 1 and mass == pytest.approx({"L": 1.0})


def test_pointmass_wall_names_the_route_above():
    task = make_task("pointmass_wall")
    (wall,) = task.route_points()
    t = np.linspace(0.0, 1.0, 60)
    above = np.stack([t, wall[1] + 0.45 * np.sin(np.pi * t)], axis=1)
    below = np.stack([t, wall[1] - 0.45 * np.sin(np.pi * t)], axis=1)
    labels = routes.route_labels(np.stack([above, below]), task.route_points())
    assert [task.route_names()[lab] for lab in labels] == ["above", "below"]


@pytest.mark.parametrize(
    "minor, modes",
    [(0.05, 1), (0.0999, 1), (0.1, 2), (0.15, 2), (0.5, 2)],
)
def test_mode_threshold_is_ten_percent_of_the_mass(minor, modes):
    # A route with 5 % of the mass is not a mode, one with 15 % is; exactly 10 %
    # is ("at least the threshold").
    labels = ["L"] * 3 + ["R"]
    weights = np.array([1 - minor, 0.0, 0.0, minor]) * 7.0  # unnormalised
    count, mass = routes.mode_mass(labels, weights)
    assert count == modes
    assert mass == pytest.approx({"L": 1 - minor, "R": minor})


def test_mode_mass_sums_weights_per_route_largest_first():
    labels = ["RR", "LR", "RR", "LL", "LR", "RR"]
    weights = np.array([1.0, 2.0, 3.0, 0.5, 2.0, 0.5])
    modes, mass = routes.mode_mass(labels, weights)
    assert list(mass) == ["RR", "LR", "LL"]
    assert mass == pytest.approx({"RR": 4.5 / 9, "LR": 4.0 / 9, "LL": 0.5 / 9})
    assert modes == 2  # LL carries 5.6 %
    assert sum(mass.values()) == pytest.approx(1.0, abs=1e-12)
    # A custom threshold.
    assert routes.mode_mass(labels, weights, threshold=0.05)[0] == 3
    # All-zero weights fall back to uniform mass.
    modes, mass = routes.mode_mass(["L", "R", "R", "R"], np.zeros(4))
    assert mass == pytest.approx({"R": 0.75, "L": 0.25}) and modes == 2


@pytest.mark.parametrize(
    "labels, weights",
    [
        ([], None),
        (["L"], np.array([np.nan])),
        (["L", "R"], np.array([1.0, -0.1])),
        (["L", "R"], np.array([1.0])),
        (["L", "R"], np.array([1.0, np.inf])),
    ],
)
def test_mode_mass_rejects_bad_input(labels, weights):
    with pytest.raises(ValueError):
        routes.mode_mass(labels, weights)


def _bend(side, end=(4.0, 0.0), n=80):
    """A path from (-4, 0) to ``end`` bulging above (+1) or below (-1) the origin."""
    t = np.linspace(0.0, 1.0, n)
    start = np.array([-4.0, 0.0])
    line = start + t[:, None] * (np.asarray(end) - start)
    return line + np.stack([0 * t, side * 2.0 * np.sin(np.pi * t)], axis=1)


def test_feasible_routes_counts_the_routes_of_feasible_paths():
    points, goal = [(0.0, 0.0)], (4.0, 0.0)
    ok = np.zeros(4, bool)
    # Two above and two below: two routes.
    paths = np.stack([_bend(+1), _bend(+1), _bend(-1), _bend(-1)])
    assert routes.feasible_routes(paths, points, goal, ok) == ["L", "R"]
    # All on one side: one route.
    same = np.stack([_bend(+1)] * 4)
    assert routes.feasible_routes(same, points, goal, ok) == ["L"]
    # The paths below collide, or stop 2 short of the goal: they do not count.
    collide = np.array([False, False, True, True])
    assert routes.feasible_routes(paths, points, goal, collide) == ["L"]
    short = np.stack([_bend(+1), _bend(+1), _bend(-1, (2.0, 0.0)), _bend(-1, (2.0, 0))])
    assert routes.feasible_routes(short, points, goal, ok) == ["L"]
    # ... unless the tolerance admits them.
    assert routes.feasible_routes(short, points, goal, ok, tolerance=2.5) == ["L", "R"]
    assert routes.feasible_routes(paths, points, goal, np.ones(4, bool)) == []


def test_feasible_routes_routes_on_the_task_name_both_route_points():
    # motion_planning_2d's route points are (0, 0.6) and (0, -0.6): above both,
    # between them, below both are three routes.
    task = make_task("motion_planning_2d")
    assert task.route_points() == ((0.0, 0.6), (0.0, -0.6))
    paths = np.stack([_bend(+1), _bend(0), _bend(-1), _bend(0)])
    found = routes.feasible_routes(
        paths, task.route_points(), task.goal, np.zeros(4, bool)
    )
    assert found == ["LL", "RL", "RR"]
