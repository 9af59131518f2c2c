import numpy as np
import pytest

from vimpc import routes


def arc(side, n=50):
    """A path from (0, 0.5) to (1, 0.5) bulging above (side=+1) or below (-1)."""
    t = np.linspace(0, 1, n)
    return np.stack([t, 0.5 + side * 0.4 * np.sin(np.pi * t)], axis=1)


def test_labels_distinguish_sides():
    paths = np.stack([arc(+1), arc(-1), arc(+1)])
    labels = routes.route_labels(paths, [(0.5, 0.5)])
    assert labels[0] == labels[2] != labels[1]
    # Going above a point while travelling +x passes it on the left.
    assert labels == ["L", "R", "L"]


def test_swept_angle_of_half_turn():
    angles = routes.swept_angles(arc(+1)[None], [(0.5, 0.5)])
    assert angles[0, 0] == pytest.approx(-np.pi, abs=1e-6)


def test_mode_mass_threshold():
    modes, mass = routes.mode_mass(
        ["L", "R", "L", "L"], np.array([0.5, 0.05, 0.25, 0.2])
    )
    assert mass == pytest.approx({"L": 0.95, "R": 0.05})
    assert modes == 1
    modes, _ = routes.mode_mass(["L", "R"], np.array([0.5, 0.5]))
    assert modes == 2
    with pytest.raises(ValueError, match="weights"):
        routes.mode_mass(["L"], np.array([np.nan]))
