"""`ObserverBackstepping`: the reference law as a stateful policy for the single envs."""

from __future__ import annotations

import numpy as np

from ..core.actuation import actuate_force
from ..core.state import ETA_HAT, NU_HAT, ZETA_HAT, LawParams, zero_state
from .law import control_law, control_update, law_poses, predict_packets
from .params import ControlParams
from .. import _validate as V


def check_force_env(env, name: str) -> None:
    """ValueError unless `env` (unwrapped) takes body forces as its action: a residual or gain-scheduled env runs
    its own law under the action, and an actuator-level env takes actuator commands."""
    cfg = getattr(env, "config", None)
    if cfg is None:
        return
    if cfg.residual:
        raise ValueError(f"{name} drives the pure envs (ASVFormation-v0, parallel_env()), whose action is the force: "
                         f"this env is residual (residual_mode={cfg.residual_mode!r}) and runs its own law under the "
                         "action, so the law would act twice; give its gains to the residual env instead "
                         "(control_params=..., a zero action)")
    if cfg.action_level != "force":
        raise ValueError(f"{name} gives body forces; this env takes actuator commands (action_level="
                         f"{cfg.action_level!r}): use action_level='force', whose allocation turns forces into commands")


class ObserverBackstepping:
    """The paper's law as a stateful policy for `ASVFormation-v0` and `parallel_env`.

    Built from an environment (`ObserverBackstepping(env.unwrapped)`), it reads the
    scenario, the actuator limits and the timing from it. At each call it takes
    the measured poses (`info["eta_meas"]`), the leader's path variable
    (`info["theta"]`, broadcast to the vessels with a_i0 = 1) and the time, runs
    the law of `control_law` for every vessel (with the neighbours' communicated
    nu_hat), clips tau to what the env can apply and advances its observer and
    TD over one agent step with that applied tau. It never reads true
    velocities or disturbances. With `ControlParams(observer_pose=True)` its law
    reads the poses its observers estimate (`law_poses`); the virtual leader's path
    update stays the env's (on measured poses), and links are refused (the env's
    vessels would send measured poses).

    The law runs once per agent step: the paper's gains need dt = control_dt =
    0.005 s (spec section 5). For larger agent steps use the residual env, which
    runs the same law at control_dt inside each step.

    Example:
        >>> env = gym.make("ASVFormation-v0", dt=0.005)
        >>> obs, info = env.reset(seed=0)
        >>> pi = ObserverBackstepping(env.unwrapped)
        >>> obs, r, term, trunc, info = env.step(pi(obs, info))
    """

    def __init__(self, env, params: ControlParams | None = None):
        env = getattr(env, "unwrapped", env)
        sim = getattr(env, "sim", None)
        if sim is None or sim.B != 1:
            raise ValueError("ObserverBackstepping needs an asv_envs environment (ASVFormationEnv or ASVFormationParallelEnv)")
        check_force_env(env, "ObserverBackstepping")
        self.env = env
        self.params = params if params is not None else ControlParams()
        if not isinstance(self.params, ControlParams):
            raise TypeError(f"params must be a ControlParams, got {type(self.params).__name__}")
        self.dt = sim.dt
        if sim.dt > 0.0051:
            import warnings

            warnings.warn(f"ObserverBackstepping runs once per agent step (dt = {sim.dt} s); the paper's gains need "
                          "0.005 s. Use dt=0.005 or the residual env.", stacklevel=2)
        self._law = LawParams(self.params.vector(), sim.law.plant_nominal)
        self._st = zero_state(1, sim.N)  # the policy's own view: measured poses, time, theta, its observer and TD
        self._zero = np.zeros((sim.N, 3))
        self._predicted = None  # its own link prediction of the held packets (params.link_prediction), not the env's
        if self.params.dead_reckoning:
            raise ValueError("ObserverBackstepping cannot use ControlParams(dead_reckoning=True): it reads the "
                             "observations' poses and does not know a vessel's fix status; use the residual env with "
                             "control_params=... instead")
        if self.params.observer_pose and sim.net is not None:
            raise ValueError("ObserverBackstepping with ControlParams(observer_pose=True) needs the paper's perfect "
                             "exchange: with links (comm or faults) the pure env's vessels send measured poses and its "
                             "path update reads them; use the residual env with control_params=... instead")

    @property
    def cs(self) -> np.ndarray:
        """The (N, CTRL_LEN) observer and TD states (columns of `asv_envs.core.state`)."""
        return self._st.ctrl[0]

    @property
    def initialised(self) -> bool:
        return bool(self._st.ctrl_init[0])

    def reset(self):
        """Forget the observer and TD states (call after env.reset)."""
        self._st.ctrl_init[0] = False
        self._st.ctrl[0] = 0.0

    @property
    def nu_hat(self):
        return self.cs[:, NU_HAT:NU_HAT + 3].copy()

    @property
    def zeta_hat(self):
        return self.cs[:, ZETA_HAT:ZETA_HAT + 3].copy()

    def _fleet_measurements(self, info):
        """(eta_meas (N, 3), t, theta) of a Gymnasium info or PettingZoo infos, checked before any state changes.

        PettingZoo: every live agent's info is needed; for an agent that has ended (a lost vessel, which drifts
        on and stays an obstacle) the law reads the pose the env measures of it, as the Gymnasium info has it."""
        if not isinstance(info, dict):
            raise TypeError(f"info must be the env's info dict (Gymnasium) or infos {{agent: info}} (PettingZoo), "
                            f"got {type(info).__name__}")
        n = self.env.sim.N
        if "eta_meas" in info:  # Gymnasium info
            missing = [k for k in ("t", "theta") if k not in info]
            if missing:
                raise ValueError(f"ObserverBackstepping needs info['eta_meas'], info['t'] and info['theta']; missing {missing}")
            eta, first = np.array(info["eta_meas"], dtype=np.float64), info
        else:
            agents = getattr(self.env, "possible_agents", None)
            if agents is None:
                raise ValueError("ObserverBackstepping needs the env's info with 'eta_meas', 't' and 'theta'")
            live = getattr(self.env, "agents", agents) or agents
            missing = [a for a in live if a not in info]
            if missing:
                raise ValueError(f"ObserverBackstepping needs the infos of every live agent (eta_meas, t, theta); "
                                 f"missing {missing}")
            bad = [a for a in agents if a in info and not all(k in info[a] for k in ("eta_meas", "t", "theta"))]
            if bad:
                raise ValueError(f"the infos of {bad} lack 'eta_meas', 't' or 'theta'")
            eta = np.array(self.env.sim.state.eta_m[0], dtype=np.float64)  # what the env measures (eta_meas)
            for i, a in enumerate(agents):
                if a in info:
                    row = np.asarray(info[a]["eta_meas"], dtype=np.float64)
                    if row.shape != (3,):
                        raise ValueError(f"info[{a!r}]['eta_meas'] must be a pose (3,), got shape {row.shape}")
                    eta[i] = row
            first = info[next(a for a in agents if a in info)]
        if eta.shape != (n, 3):
            raise ValueError(f"eta_meas must be ({n}, 3) measured poses, got shape {eta.shape}")
        if not np.isfinite(eta).all():
            raise ValueError("eta_meas contains NaN or infinite values")
        t, theta = V.real("info['t']", first["t"]), V.real("info['theta']", first["theta"])
        return eta, t, theta

    def tau(self, info) -> np.ndarray:
        """Applied forces (N, 3) [N, N, N m] for this instant; advances the internal states."""
        s = self.env.sim
        st = self._st
        st.eta_m[0], st.t[0], st.theta[0] = self._fleet_measurements(info)
        if not st.ctrl_init[0]:
            st.ctrl[0] = 0.0
            st.ctrl[0, :, ETA_HAT:ETA_HAT + 3] = st.eta_m[0]  # eta_hat(0) = measured eta(0)
        lim = np.minimum(s.task.limits[0], s.task.action_scale[0])  # what the env can apply through a normalised action
        net = s.net
        if net is not None and self.params.link_prediction > 0.0:
            # what it received, carried forward by its own horizon (the env's law may have another); without a
            # horizon its law reads the held packets (`law_packets`)
            lk = net.links
            if self._predicted is None or self._predicted.shape != lk.predicted[:1].shape:
                self._predicted = np.zeros_like(lk.predicted[:1])
            predict_packets(lk.held[0], lk.age[0], lk.topo[0], self.params.link_prediction, self._predicted[0])
            net = net._replace(links=lk._replace(predicted=self._predicted))
        if self.params.observer_pose:  # the law reads its observer's pose estimates; the observer the measurements
            meas = st.eta_m[0].copy()
            law_poses(meas, st.ctrl[0], self._law.gains, st.eta_m[0])  # eta_hat written into the law's view
        control_law(0, st, s.task, self._law, net)  # the same law, stages and bundles as the residual env
        if self.params.observer_pose:
            st.eta_m[0] = meas
        actuate_force(self._zero, st.tau_ref[0], True, np.zeros(3), s.task.action_scale[0], lim, st.tau[0])
        control_update(0, st, self._law, self.dt)
        st.ctrl_init[0] = True
        return st.tau[0].copy()

    def __call__(self, obs, info):
        """Map the env's (observation, info) to its action: (3N,) for Gymnasium, {agent: (3,)} for PettingZoo."""
        a = self.tau(info) / self.env.sim.task.action_scale[0]
        if isinstance(obs, dict):
            return {ag: a[i].astype(np.float32) for i, ag in enumerate(self.env.possible_agents) if ag in obs}
        return a.reshape(-1).astype(np.float32)
