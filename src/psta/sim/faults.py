"""Faults in flight as a plant wrapper: sensor noise, latency, rotor loss, payload step.

:class:`FaultyPlant` wraps any :class:`~psta.vehicles.plant.Plant`:

* **measurement noise**: zero-mean Gaussian, seeded, added to the position
  (m), velocity (m/s), attitude (rotation vector, rad: ``R exp(n^)``) and
  body rates (rad/s) and the accelerometer's specific force (m/s^2, body,
  plus a constant bias); drawn with JAX's counter-based PRNG from the
  scenario's ``seed``, so a seed gives the same noise on every machine;
* **latency**: the controller sees the (noisy) measurement of ``k`` control
  steps ago (a ring buffer in the state; before ``k`` steps have passed it
  sees the initial measurement);
* **rotor loss** (rigid plant with rotors): from ``time_s`` on, rotor
  ``rotor`` produces ``effectiveness`` times its thrust and reaction moment
  (its column of the allocation matrix is scaled);
* **payload step** (rigid plant): from ``time_s`` on, the mass is
  ``(1 + mass_fraction)`` times the nominal (a payload at the centre of mass).

Gusts are disturbances (``[[disturbance]] kind = "gusts"``).  The wrapper's
:meth:`truth` is the noise-free, undelayed state the metrics use.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from psta._jax import jax, jnp
from psta.core.types import Measurement, Wrench
from psta.geometry import so3
from psta.vehicles.plant import Plant, PlantCapabilities
from psta.vehicles.quadrotor import quad_step


class SensorFaults(NamedTuple):
    """The sensors' faults of one flight (constant through it)."""

    #: (5,) standard deviations of the noise on the position (m), velocity (m/s), attitude
    #: (rad, rotation vector), body rates (rad/s) and the accelerometer (m/s^2)
    noise: jnp.ndarray
    accel_bias: jnp.ndarray  #: (3,) m/s^2, body: added to the accelerometer's reading


class FaultyState(NamedTuple):
    inner: Any  #: the wrapped plant's state
    key: jnp.ndarray  #: PRNG key of the measurement noise
    buffer: Measurement  #: the last ``latency + 1`` measurements, oldest first
    #: the flight's sensor faults: in the state, so that a compiled loop (the batch's, one
    #: program for every sample) takes them as inputs rather than as constants
    sensors: SensorFaults


def sensor_faults_only(faults: dict) -> bool:
    """Whether a validated ``[faults]`` table holds the sensors' faults only (noise, bias,
    latency), no rotor loss or payload step (which change the plant in flight)."""
    return faults["rotor_loss"]["time_s"] is None and faults["payload"]["time_s"] is None


def sensor_faults(faults: dict) -> SensorFaults:
    """The :class:`SensorFaults` of a validated ``[faults]`` table (float64 NumPy)."""
    return SensorFaults(
        noise=np.asarray([faults["position_noise_m"], faults["velocity_noise_m_s"],
                          faults["attitude_noise_rad"], faults["rate_noise_rad_s"],
                          faults["accel_noise_m_s2"]], np.float64),
        accel_bias=np.asarray(faults["accel_bias_m_s2"], np.float64))


def noisy(m: Measurement, key, sensors: SensorFaults) -> Measurement:
    """``m`` with the sensors' noise drawn from ``key`` and the accelerometer's bias."""
    n = jax.random.normal(key, (4, 3)) * sensors.noise[:4, None]
    # the accelerometer's noise from its own key: the other sensors' draws stay as they were
    n_acc = jax.random.normal(jax.random.fold_in(key, 1), (3,)) * sensors.noise[4]
    return Measurement(p=m.p + n[0], v=m.v + n[1], R=m.R @ so3.exp(n[2]), w=m.w + n[3],
                       f_sp=m.f_sp + sensors.accel_bias + n_acc)


def faulty_start(x0, first: Measurement, seed: int, latency: int,
                 sensors: SensorFaults) -> FaultyState:
    """The :class:`FaultyState` of a flight from the inner plant's state ``x0`` and its
    measurement ``first``: the noise's key from ``seed``, the delay line filled with the
    first noisy measurement."""
    key = jax.random.key(seed)
    key, sub = jax.random.split(key)
    return FaultyState(inner=x0, key=key, buffer=_stack(noisy(first, sub, sensors), latency + 1),
                       sensors=jax.tree_util.tree_map(jnp.asarray, sensors))


def observed(state: FaultyState, x1, measure) -> FaultyState:
    """The state after the inner plant reached ``x1``: its noisy measurement queued."""
    key, sub = jax.random.split(state.key)
    new = noisy(measure(x1), sub, state.sensors)
    buffer = jax.tree_util.tree_map(lambda b, m: jnp.concatenate([b[1:], m[None]]),
                                    state.buffer, new)
    return state._replace(inner=x1, key=key, buffer=buffer)


def delayed(state: FaultyState) -> Measurement:
    """What the controller sees: the measurement of ``latency`` steps ago, with noise."""
    return jax.tree_util.tree_map(lambda b: b[0], state.buffer)


def _stack(meas: Measurement, n: int) -> Measurement:
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), meas)


class FaultyPlant:
    """A plant with the faults of a scenario's ``[faults]`` table (module docstring)."""

    def __init__(self, inner: Plant, faults: dict, seed: int):
        self.inner, self.faults = inner, faults
        self.dt, self.params = inner.dt, inner.params
        self.latency = int(faults["latency_steps"])
        self.sensors = sensor_faults(faults)
        self.seed = int(seed)
        rl, pl = faults["rotor_loss"], faults["payload"]
        self._varies = not sensor_faults_only(faults)
        if self._varies:
            p = inner.params
            A = np.asarray(p.allocation).copy()
            if rl["time_s"] is not None:
                A[:, rl["rotor"]] *= rl["effectiveness"]
            self._faulty = p._replace(
                allocation=jnp.asarray(A),
                mass=p.mass * (1.0 + (pl["mass_fraction"] if pl["time_s"] is not None else 0.0)))
            self._t_rotor = jnp.inf if rl["time_s"] is None else rl["time_s"]
            self._t_payload = jnp.inf if pl["time_s"] is None else pl["time_s"]
        cap = inner.capabilities
        # noise and latency wrap the compiled loop of a native plant; the host-split loop
        # (advance on the inner state) does not know the wrapper's state
        self.capabilities = PlantCapabilities(
            jittable=cap.jittable, compiled_period=cap.compiled_period,
            native_handle=cap.native_handle and not self._varies)

    def initial_state(self, x0) -> FaultyState:
        return faulty_start(x0, self.inner.measure(x0), self.seed, self.latency, self.sensors)

    @property
    def sensor_only(self) -> bool:
        """Whether the faults are the sensors' only (noise, bias, latency): the rigid plant
        inside is the scenario's, the faults' values in the state (:func:`psta.sim.batch`
        batches such flights)."""
        return not self._varies

    def _params_at(self, t):
        p, f = self.inner.params, self._faulty
        rotor, payload = t >= self._t_rotor, t >= self._t_payload
        return p._replace(allocation=jnp.where(rotor, f.allocation, p.allocation),
                          mass=jnp.where(payload, f.mass, p.mass))

    def step(self, state: FaultyState, cmd: Wrench, t):
        if self._varies:
            inner = self.inner
            x1, applied = quad_step(self._params_at(t), state.inner, cmd, t, inner.dt,
                                    inner.substeps, inner.forcing)
        else:
            x1, applied = self.inner.step(state.inner, cmd, t)
        return observed(state, x1, self.inner.measure), applied

    # --- the compiled MuJoCo loop (psta.sim.runner.NativeLoop), noise and latency only ---

    @property
    def forcing_data(self):
        return getattr(self.inner, "forcing_data", None)

    def compiled_handle(self, log=None):
        """The inner plant's handle (noise and latency wrap any native plant), or why not."""
        if self._varies:
            return None, "rotor loss and payload faults change the rigid plant only"
        if not self.capabilities.native_handle:
            return None, "the inner plant has no compiled loop"
        return self.inner.compiled_handle(log)

    def actuation_at(self, state: FaultyState, cmd: Wrench, t, data):
        return self.inner.actuation_at(state.inner, cmd, t, data)

    def mujoco_controls(self, act):
        return self.inner.mujoco_controls(act)

    def measure_traced(self, state: FaultyState) -> Measurement:
        return self.measure(state)

    def truth_traced(self, state: FaultyState) -> Measurement:
        return self.inner.measure_traced(state.inner)

    def compiled_advance(self, state: FaultyState, rotor_speed, controls, t, handle, row=None,
                         k=0) -> FaultyState:
        x1 = self.inner.compiled_advance(state.inner, rotor_speed, controls, t, handle, row, k)
        return observed(state, x1, self.inner.measure_traced)

    def measure(self, state: FaultyState) -> Measurement:
        """What the controller sees (:func:`delayed`)."""
        return delayed(state)

    def truth(self, state: FaultyState) -> Measurement:
        """The true state of the base (for metrics and logs)."""
        return self.inner.measure(state.inner)
