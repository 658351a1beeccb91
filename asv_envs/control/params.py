"""Gains of the reference law (`ControlParams`), defaults the paper's, its link prediction horizon, pose source and dead reckoning."""

from __future__ import annotations

import dataclasses

import numpy as np

from .. import _validate as V


@dataclasses.dataclass(frozen=True)
class ControlParams:
    """Gains of the reference law; defaults are the paper's (section V, spec section 2).

    `link_prediction` [s] is not a gain of the paper: the horizon up to which the law carries each
    received neighbour position and theta forward by its age (`asv_envs.control.law.predict_packets`);
    0 (the default) uses them as received, the paper's law. It acts wherever held packets age (a comm
    model, or `link_down` / `leader_outage` faults) and wherever the consensus errors z1 are computed:
    the law, the path update law and the observation's z1 features, in the residual and the pure envs.

    `observer_pose` is not the paper's either: with True the law reads each vessel's pose as its
    observer's estimate eta_hat (eq. 16), not the raw measurement, everywhere it reads a pose (the
    errors z1 and potentials of eq. 22, the rotations of eqs. 25 and 29, the path update law,
    eq. 27), and each vessel sends that estimate to its neighbours; the observer itself still
    runs on the measurements. The observer is then also the law's pose filter (bandwidth
    about 3 omega), which makes it a filter-controller (README "The static line"). It needs a
    law with its observer: the residual env with reference="backstepping", or `ObserverBackstepping`
    (there only the policy's own law reads the estimates; the pure env's path update and packets
    stay on the measurements, so links are refused).
    False (the default) is the paper's law.

    `dead_reckoning` is not the paper's either: with True a vessel whose pose measurement is missing
    (a GNSS outage, the `sensor_dropout` fault: its receiver reports no fix) runs its observer on its
    own prediction, without the innovation (eta_hat from nu_hat, nu_hat from zeta_hat and the applied
    force, zeta_hat held), and the law reads and sends that vessel's eta_hat in place of the held
    measurement (`asv_envs.control.law.dead_reckoned`); when the fix returns, the observer's pose
    restarts at it, keeping nu_hat and zeta_hat (`restart_on_fix`). Where every fix is present it changes
    nothing. It needs the residual env with reference="backstepping" (the env knows each vessel's
    fix status; `ObserverBackstepping`, on the observations' poses only, refuses it) and a pose
    measurement at every control step (a scenario with a longer sensor period is refused: after an
    outage its held pose would pass for a fresh one until the next sample).
    False (the default) is the paper's law.
    """

    K1: tuple = (0.2, 0.2, 0.2)
    Delta1: float = 1.0
    Delta2: float = 1.0
    K2: tuple = (129.0, 169.0, 13.8)
    omega: float = 20.0  # observer bandwidth [rad/s]
    gamma: float = 10.0  # TD gain
    k1: float = 1.0
    k2: float = 1.0
    rho1: float = 0.5
    # horizon [s] of the link prediction: each received position and theta is carried forward by
    # min(age, horizon) with the velocity it came with (`predict_packets`); 0, the paper's law (and
    # the default): used as received
    link_prediction: float = 0.0
    # True: the law reads the observer's pose estimates eta_hat in place of the measured poses (see above)
    observer_pose: bool = False
    # True: a vessel without a pose fix (sensor dropout) dead-reckons on its observer (see above)
    dead_reckoning: bool = False

    def __post_init__(self):
        for name in ("K1", "K2"):
            object.__setattr__(self, name, V.vector(f"ControlParams.{name}", getattr(self, name), 3, positive=True))
        for name in ("Delta1", "Delta2", "omega", "gamma", "k1", "k2"):
            object.__setattr__(self, name, V.real(f"ControlParams.{name}", getattr(self, name), positive=True))
        object.__setattr__(self, "link_prediction", V.real("ControlParams.link_prediction", self.link_prediction,
                                                           nonneg=True))
        object.__setattr__(self, "observer_pose", V.flag("ControlParams.observer_pose", self.observer_pose))
        object.__setattr__(self, "dead_reckoning", V.flag("ControlParams.dead_reckoning", self.dead_reckoning))
        object.__setattr__(self, "rho1", V.real("ControlParams.rho1", self.rho1, lo=0.0, hi=1.0, lo_open=True, hi_open=True))

    @property
    def rho2(self) -> float:
        return 2 * self.rho1 / (1 + self.rho1)

    def vector(self) -> np.ndarray:
        return np.array(
            [*self.K1, self.Delta1, self.Delta2, *self.K2, self.omega, self.gamma, self.k1, self.k2, self.rho1, self.rho2,
             self.link_prediction, float(self.observer_pose), float(self.dead_reckoning)],
            dtype=np.float64,
        )
