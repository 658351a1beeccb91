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
    if net is None:
        return plant_fleet(st.eta[b], st.nu[b], st.tau_plant[b], st.bias[b], task.plant[b], task.dist_kind[b],
                           task.dist_scale[b], None, t, dt)
    return plant_fleet(st.eta[b], st.nu[b], st.tau_plant[b], st.bias[b], task.plant[b], task.dist_kind[b],
                       task.dist_scale[b], net.faults.current[b], t, dt)


@njit(cache=True)
def plant_fleet(eta, nu, tau, bias, plant, dist_kind, dist_scale, current, t, dt):
    """The worker of `plant_step` on one fleet's arrays; current (3,) (faults) or None. True if it diverged."""
    w0, w1, w2 = plant_force(t, dist_kind, dist_scale, current)
    return rk4_fleet(eta, nu, tau, bias, plant, w0, w1, w2, dt)


@njit(cache=True)
def plant_force(t, dist_kind, dist_scale, current):
    """w at t [N, N, N m], the same for every vessel: the scenario's disturbance plus a current step (or None)."""
    w0, w1, w2 = 0.0, 0.0, 0.0
    if dist_kind == DIST_SINUSOID:
        w0, w1, w2 = sinusoid_force(t, dist_scale)
    if current is not None:
        w0, w1, w2 = w0 + current[0], w1 + current[1], w2 + current[2]
    return w0, w1, w2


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
    if net is None:
        st.meas_count[b] = measure_fleet(st.eta[b], st.eta_m[b], noise, k, b, st.meas_count[b], task.meas_every[b],
                                         None, None)
    else:
        st.meas_count[b] = measure_fleet(st.eta[b], st.eta_m[b], noise, k, b, st.meas_count[b], task.meas_every[b],
                                         net.faults.sensor_dropout[b], net.faults.outlier[b])


@njit(cache=True)
def measure_fleet(eta, eta_m, noise, k, b, count, every, dropout, outlier):
    """The worker of `measure` on fleet b's arrays; dropout (N,), outlier (N, 3) (faults) or None.

    Returns the new count of control steps since the last measurement.
    """
    count += 1
    if count < every:
        return count
    has_noise = noise.shape[0] > 0
    for i in range(eta.shape[0]):
        if dropout is not None:
            if dropout[i]:
                continue
        for d in range(3):
            eta_m[i, d] = eta[i, d] + (noise[k, b, i, d] if has_noise else 0.0)
        if outlier is not None:
            for d in range(3):
                eta_m[i, d] += outlier[i, d]
    return 0
