"""The plant and sensor stages of the sampled-data loop: RK4 of every vessel, then a pose measurement."""

from __future__ import annotations

from numba import njit

from .disturbances import sinusoid_force
from .dynamics import rk4_vessel
from .state import DIST_SINUSOID

DIVERGENCE_SPEED = 100.0  # [m/s] or [rad/s]: a state beyond this is numerically diverged
DIVERGENCE_POSITION = 1e6  # [m]


@njit(cache=True, inline="always")
def plant_step(b, st, task, net, t, dt):
    """One RK4 step of every vessel of fleet b with tau and w held over dt [s]; True if it diverged.

    The plant receives st.tau_plant[b] (the applied force through any actuator fault).
    w = the scenario's time-varying disturbance at t (the same for every vessel), plus
    a current step (faults) when `net` is given, plus each vessel's slowly varying force
    st.bias[b, i]; the plant uses the true (possibly mismatched) parameters task.plant[b, i].
    """
    w0, w1, w2 = 0.0, 0.0, 0.0
    if task.dist_kind[b] == DIST_SINUSOID:
        w0, w1, w2 = sinusoid_force(t, task.dist_scale[b])
    if net is not None:
        cur = net.faults.current[b]
        w0, w1, w2 = w0 + cur[0], w1 + cur[1], w2 + cur[2]
    return rk4_fleet(st.eta[b], st.nu[b], st.tau_plant[b], st.bias[b], task.plant[b], w0, w1, w2, dt)


@njit(cache=True)
def rk4_fleet(eta, nu, tau, bias, plant, w0, w1, w2, dt):
    """RK4 of every vessel of one fleet with tau + w + bias held; True if a state diverged.

    (The worker of `plant_step`, on plain arrays: numba compiles a call with a few arrays
    much better than an inlined stage over the whole bundles.)
    """
    bad = False
    for i in range(eta.shape[0]):
        rk4_vessel(eta[i], nu[i], tau[i, 0] + w0 + bias[i, 0], tau[i, 1] + w1 + bias[i, 1],
                   tau[i, 2] + w2 + bias[i, 2], dt, plant[i])
        for d in range(3):
            if not (abs(nu[i, d]) < DIVERGENCE_SPEED and abs(eta[i, d]) < DIVERGENCE_POSITION):
                bad = True
    return bad


@njit(cache=True, inline="always")
def measure(b, k, st, task, net, noise):
    """Pose measurement of fleet b after control step k: sample and hold every meas_every steps.

    noise is the pre-drawn (n_inner, B, N, 3) sensor noise, or an empty (0, B, N, 3) array.
    With faults (`net` given): a vessel in sensor dropout keeps its last measurement (a GNSS
    outage), an outlier adds its offset.
    """
    st.meas_count[b] += 1
    if st.meas_count[b] >= task.meas_every[b]:
        st.meas_count[b] = 0
        if net is None:
            sample_poses(st.eta[b], st.eta_m[b], noise, k, b)
            return
        has_noise = noise.shape[0] > 0
        eta, eta_m = st.eta[b], st.eta_m[b]
        for i in range(eta.shape[0]):
            if net is not None:
                if net.faults.sensor_dropout[b, i]:
                    continue
            for d in range(3):
                eta_m[i, d] = eta[i, d] + (noise[k, b, i, d] if has_noise else 0.0)
            if net is not None:
                for d in range(3):
                    eta_m[i, d] += net.faults.outlier[b, i, d]


@njit(cache=True)
def sample_poses(eta, eta_m, noise, k, b):
    """eta_m = eta + noise[k, b] (or + 0 without noise): one fleet's new measurement."""
    has_noise = noise.shape[0] > 0
    for i in range(eta.shape[0]):
        for d in range(3):
            eta_m[i, d] = eta[i, d] + (noise[k, b, i, d] if has_noise else 0.0)
