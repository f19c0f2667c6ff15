"""Free-space radio link model (paper eq. 7-10).

A link between two UAVs is up when the receiver's signal-to-noise ratio is at least the
threshold. With the Friis equation the received power falls with the square of the distance,
so the condition is a distance: ``d <= max_range()`` (eq. 10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SPEED_OF_LIGHT = 299_792_458.0


@dataclass(frozen=True)
class RadioModel:
    """
    Homogeneous free-space radio of every UAV.

    :param tx_power_w: transmit power P_t in watts (> 0)
    :param frequency_hz: carrier frequency in hertz (> 0); the wavelength is c / f
    :param gain_tx: transmitting antenna gain G_t, linear (> 0)
    :param gain_rx: receiving antenna gain G_r, linear (> 0)
    :param noise_power_w: noise and interference power P_n in watts (> 0)
    :param snr_threshold_db: SNR_th in dB: a signal is detectable when SNR >= SNR_th (eq. 9)
    """

    tx_power_w: float = 0.1
    frequency_hz: float = 2.4e9
    gain_tx: float = 1.0
    gain_rx: float = 1.0
    noise_power_w: float = 1e-9
    snr_threshold_db: float = 10.0

    def __post_init__(self) -> None:
        for name in ("tx_power_w", "frequency_hz", "gain_tx", "gain_rx", "noise_power_w"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"RadioModel.{name} must be a finite number > 0, got {value!r}")
        if not (isinstance(self.snr_threshold_db, (int, float)) and math.isfinite(self.snr_threshold_db)):
            raise ValueError(f"RadioModel.snr_threshold_db must be a finite number, got {self.snr_threshold_db!r}")

    @property
    def wavelength_m(self) -> float:
        """Wavelength lambda = c / f in metres."""
        return SPEED_OF_LIGHT / self.frequency_hz

    def received_power_w(self, distance_m: np.ndarray | float) -> np.ndarray:
        """Received power P_r = P_t G_t G_r (lambda / (4 pi d))^2 (eq. 7)."""
        d = np.asarray(distance_m, dtype=np.float64)
        return self.tx_power_w * self.gain_tx * self.gain_rx * (self.wavelength_m / (4.0 * math.pi * d)) ** 2

    def snr_db(self, distance_m: np.ndarray | float) -> np.ndarray:
        """Signal-to-noise ratio in dB at the given distance (eq. 8)."""
        return 10.0 * np.log10(self.received_power_w(distance_m) / self.noise_power_w)

    def link_up(self, distance_m: np.ndarray | float) -> np.ndarray:
        """Whether the signal is detectable at the given distance (eq. 9)."""
        return self.snr_db(distance_m) >= self.snr_threshold_db

    def max_range(self) -> float:
        """Maximum transmission distance d_max in metres (eq. 10)."""
        threshold = 10.0 ** (self.snr_threshold_db / 10.0)
        return (
            self.wavelength_m
            / (4.0 * math.pi)
            * math.sqrt(self.tx_power_w * self.gain_tx * self.gain_rx / (threshold * self.noise_power_w))
        )
