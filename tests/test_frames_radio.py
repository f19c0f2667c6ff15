"""Frames (eq. 2-6) and the radio model (eq. 7-10)."""

import math

import numpy as np
import pytest

from uav_cluster import RadioModel, frames


@pytest.mark.parametrize("beta", [-1.2, -0.4, 0.0, 0.3, 1.4])
@pytest.mark.parametrize("zeta", [0.0, 0.7, 2.5, -2.0, 3.1])
def test_matrix_maps_navigator_velocity_to_x(beta: float, zeta: float) -> None:
    speed = 3.7
    v_o = speed * np.array([math.cos(beta) * math.cos(zeta), math.cos(beta) * math.sin(zeta), -math.sin(beta)])
    m = frames.world_to_cluster_matrix(v_o)
    np.testing.assert_allclose(m @ v_o, [speed, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(m), 1.0)
    recovered_beta, recovered_zeta = frames.velocity_angles(v_o)
    assert np.isclose(recovered_beta, beta) and np.isclose(math.remainder(recovered_zeta - zeta, 2 * math.pi), 0.0, atol=1e-12)


def test_cluster_z_axis_points_down_in_the_vertical_plane() -> None:
    m = frames.world_to_cluster_matrix(np.array([1.0, 1.0, -0.5]))
    z_world = m.T @ np.array([0.0, 0.0, 1.0])
    x_world = m.T @ np.array([1.0, 0.0, 0.0])
    assert z_world[2] > 0  # down component
    # z lies in the vertical plane through x: (x, z, down) are coplanar, and y is horizontal.
    assert abs(np.linalg.det(np.stack([x_world, z_world, [0.0, 0.0, 1.0]]))) < 1e-12
    assert abs((m.T @ np.array([0.0, 1.0, 0.0]))[2]) < 1e-12


def test_round_trips() -> None:
    rng = np.random.default_rng(0)
    m = frames.world_to_cluster_matrix(np.array([2.0, -1.0, 0.4]))
    origin = np.array([10.0, -5.0, -100.0])
    points = rng.normal(size=(7, 4, 3)) * 50
    back = frames.cluster_to_world(frames.world_to_cluster(points, origin, m), origin, m)
    np.testing.assert_allclose(back, points, atol=1e-9)
    v_o = np.array([2.0, -1.0, 0.4])
    v_rel = rng.normal(size=(4, 3))
    v_world = frames.cluster_velocity_to_world(v_rel, v_o, m)
    np.testing.assert_allclose((v_world - v_o) @ m.T, v_rel, atol=1e-12)  # eq. (6)


def test_polar_direction() -> None:
    np.testing.assert_allclose(frames.polar_direction(np.array(0.0), np.array(0.0)), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(frames.polar_direction(np.array(math.pi / 2), np.array(1.0)), [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(frames.polar_direction(np.array(0.0), np.array(math.pi / 2)), [0, 1, 0], atol=1e-12)


def test_velocity_angles_refuse_zero() -> None:
    with pytest.raises(ValueError, match="non-zero"):
        frames.velocity_angles(np.zeros(3))


def test_snr_at_max_range_is_the_threshold() -> None:
    radio = RadioModel(
        tx_power_w=0.2, frequency_hz=5.8e9, gain_tx=2.0, gain_rx=1.5, noise_power_w=3e-10, snr_threshold_db=12.0
    )
    d_max = radio.max_range()
    assert np.isclose(radio.snr_db(d_max), radio.snr_threshold_db)
    assert radio.link_up(d_max * 0.999) and not radio.link_up(d_max * 1.001)
    # Friis: doubling the distance costs 20 log10(2) dB.
    assert np.isclose(radio.snr_db(10.0) - radio.snr_db(20.0), 20 * math.log10(2))


@pytest.mark.parametrize("field", ["tx_power_w", "frequency_hz", "gain_tx", "gain_rx", "noise_power_w"])
def test_radio_refuses_non_positive(field: str) -> None:
    with pytest.raises(ValueError, match=field):
        RadioModel(**{field: 0.0})
