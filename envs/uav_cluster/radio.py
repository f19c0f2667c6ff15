"""Free-space radio link model (paper eq. 7-10), with interference from jammers.

A link between two UAVs is up when the receiver's signal-to-noise ratio is at least the
threshold. With the Friis equation the received power falls with the square of the distance,
so the condition is a distance: ``d <= max_range()`` (eq. 10).

A jammer adds interference power I at a receiver, through the same Friis loss. The link is then
up where the signal-to-interference-plus-noise ratio P_r / (P_n + I) clears the threshold at both
ends, again a distance: ``d <= max_range() * sqrt(P_n / (P_n + I))`` at each end
(:meth:`RadioModel.jammed_range_sq`). With I = 0 it is eq. 10.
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

    @classmethod
    def with_range(cls, range_m: float, **fields: float) -> RadioModel:
        """
        The radio whose noise power makes ``max_range()`` equal to ``range_m`` (the other fields as given or default).

        :param range_m: the link range d_max in metres (> 0)
        :param fields: other RadioModel fields, e.g. ``tx_power_w=0.2``
        """
        if not (isinstance(range_m, (int, float)) and math.isfinite(range_m) and range_m > 0):
            raise ValueError(f"range_m must be a finite number > 0, got {range_m!r}")
        base = cls(**fields)
        return cls(**{**fields, "noise_power_w": base.noise_power_w * (base.max_range() / range_m) ** 2})

    def interference_w(self, jammer_power_w: float, distance_sq_m2: np.ndarray) -> np.ndarray:
        """
        Interference a receiver gets from an isotropic jammer of power ``jammer_power_w`` (eq. 7 with the jammer as
        transmitter, gain 1, and this radio's receiving gain).

        :param jammer_power_w: the jammer's transmit power in watts
        :param distance_sq_m2: squared distances from the jammer to the receivers, m^2 (0 gives infinite power)
        """
        d2 = np.asarray(distance_sq_m2, dtype=np.float64)
        scale = jammer_power_w * self.gain_rx * (self.wavelength_m / (4.0 * math.pi)) ** 2
        with np.errstate(divide="ignore"):
            return scale / d2

    def jammed_range_sq(self, interference_w: np.ndarray) -> np.ndarray:
        """
        Squared range of each receiver under interference I (watts): ``max_range()**2 * P_n / (P_n + I)``, m^2.

        A link i-j is up where ``d_ij**2`` is at most this at both ends (SINR >= SNR_th, eq. 9 with P_n + I).
        """
        noise = self.noise_power_w
        return self.max_range() ** 2 * (noise / (noise + np.asarray(interference_w, dtype=np.float64)))

    def sinr_db(self, distance_m: np.ndarray | float, interference_w: np.ndarray | float) -> np.ndarray:
        """Signal-to-interference-plus-noise ratio in dB at the given distance and interference (eq. 8 with P_n + I)."""
        return 10.0 * np.log10(self.received_power_w(distance_m) / (self.noise_power_w + np.asarray(interference_w)))

    def max_range(self) -> float:
        """Maximum transmission distance d_max in metres (eq. 10)."""
        threshold = 10.0 ** (self.snr_threshold_db / 10.0)
        return (
            self.wavelength_m
            / (4.0 * math.pi)
            * math.sqrt(self.tx_power_w * self.gain_tx * self.gain_rx / (threshold * self.noise_power_w))
        )
