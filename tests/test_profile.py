"""A round container's wall profile from depth (``perception.profile``): a bowl's base fraction
measured on noisy one-sided wall points (its inner wall seen from above among them), and the template built from the measurement
has the floor the real object has (a test-split bowl's floor is the train template's plus 7 mm)."""

import math

import numpy as np
import pytest


def _wall_points(r_foot, r_rim, height, wall, rng, n=3000, noise_m=0.003, arc_deg=200.0, base=0.005):
    """Points on a conical wall from ``r_foot`` at ``base`` to ``r_rim`` at ``height`` (outer surface)
    and on its inner surface over the upper half (what views from above see), over an arc of
    ``arc_deg`` (the side the scan saw), with radial noise; object frame at the origin."""
    z = rng.uniform(base, height, n)
    r = r_foot + (r_rim - r_foot) * (z - base) / (height - base)
    inner = (rng.uniform(size=n) < 0.3) & (z > 0.5 * height)
    r = r - np.where(inner, wall, 0.0) + rng.normal(0.0, noise_m, n)
    a = np.radians(rng.uniform(-arc_deg / 2, arc_deg / 2, n))
    return np.stack([r * np.cos(a), r * np.sin(a), z], 1)


def _at(points, x=1.2, y=-0.4, z=0.7, yaw=0.3):
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [x, y, z]
    return points @ T[:3, :3].T + T[:3, 3], T


@pytest.mark.parametrize("base_fraction", [0.55, 0.62, 0.70])
def test_a_bowls_base_fraction_and_floor_come_from_its_wall(base_fraction):
    from tamma_lerobot.objects.family_templates import fit_template
    from tamma_lerobot.perception.profile import measured_shape

    rng = np.random.default_rng(int(base_fraction * 100))
    r_rim, h, wall = 0.084, 0.07, 0.0045
    P, T = _at(_wall_points(base_fraction * r_rim, r_rim, h, wall, rng))
    m = measured_shape("bowl", P, T, (2 * r_rim, 2 * r_rim, h))
    assert m["base_fraction"] == pytest.approx(base_fraction, abs=0.03)
    # the template's floor (its interior's lowest radius) against the real bowl's
    floor = lambda spec: float(spec.interior.profile[0][1])  # noqa: E731
    real = fit_template("bowl", (2 * r_rim, 2 * r_rim, h), measured={"base_fraction": base_fraction})
    measured = fit_template("bowl", (2 * r_rim, 2 * r_rim, h), measured=m)
    typical = fit_template("bowl", (2 * r_rim, 2 * r_rim, h))
    assert abs(floor(measured) - floor(real)) < 0.003
    if abs(base_fraction - 0.62) > 0.05:  # the train family's typical bowl misses such a floor
        assert abs(floor(typical) - floor(real)) > 0.004


def test_too_few_wall_points_measure_nothing_and_other_categories_take_nothing():
    from tamma_lerobot.objects.family_templates import fit_template
    from tamma_lerobot.perception.profile import MIN_POINTS, measured_shape

    rng = np.random.default_rng(1)
    P, T = _at(_wall_points(0.05, 0.08, 0.06, 0.0045, rng, n=MIN_POINTS // 2))
    assert measured_shape("bowl", P, T, (0.16, 0.16, 0.06)) == {}
    P, T = _at(_wall_points(0.03, 0.036, 0.1, 0.004, rng))
    assert measured_shape("cup", P, T, (0.072, 0.072, 0.1)) == {}  # a cup's taper is not measured
    with pytest.raises(ValueError, match="no measured 'taper'"):
        fit_template("bowl", (0.16, 0.16, 0.06), measured={"taper": 0.1})
    # a measurement is held to what a bowl can be
    spec = fit_template("bowl", (0.16, 0.16, 0.06), measured={"base_fraction": 1.7})
    assert spec.params["bottom_radius"] == pytest.approx(0.9 * 0.08)
