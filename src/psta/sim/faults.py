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


class FaultyState(NamedTuple):
    inner: Any  #: the wrapped plant's state
    key: jnp.ndarray  #: PRNG key of the measurement noise
    buffer: Measurement  #: the last ``latency + 1`` measurements, oldest first


def _stack(meas: Measurement, n: int) -> Measurement:
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), meas)


class FaultyPlant:
    """A plant with the faults of a scenario's ``[faults]`` table (module docstring)."""

    def __init__(self, inner: Plant, faults: dict, seed: int):
        self.inner, self.faults = inner, faults
        self.dt, self.params = inner.dt, inner.params
        self.latency = int(faults["latency_steps"])
        self.noise = jnp.asarray([faults["position_noise_m"], faults["velocity_noise_m_s"],
                                  faults["attitude_noise_rad"], faults["rate_noise_rad_s"],
                                  faults["accel_noise_m_s2"]])
        self.accel_bias = jnp.asarray(faults["accel_bias_m_s2"])  #: m/s^2, body
        self.seed = int(seed)
        rl, pl = faults["rotor_loss"], faults["payload"]
        self._varies = rl["time_s"] is not None or pl["time_s"] is not None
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
        key = jax.random.key(self.seed)
        key, sub = jax.random.split(key)
        first = self._noisy(self.inner.measure(x0), sub)
        return FaultyState(inner=x0, key=key, buffer=_stack(first, self.latency + 1))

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
        return self._observed(state, x1, self.inner.measure), applied

    def _observed(self, state: FaultyState, x1, measure) -> FaultyState:
        """The state after the inner plant reached ``x1``: its noisy measurement queued."""
        key, sub = jax.random.split(state.key)
        new = self._noisy(measure(x1), sub)
        buffer = jax.tree_util.tree_map(lambda b, m: jnp.concatenate([b[1:], m[None]]),
                                        state.buffer, new)
        return FaultyState(inner=x1, key=key, buffer=buffer)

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
        return self._observed(state, x1, self.inner.measure_traced)

    def _noisy(self, m: Measurement, key) -> Measurement:
        n = jax.random.normal(key, (4, 3)) * self.noise[:4, None]
        # the accelerometer's noise from its own key: the other sensors' draws stay as they were
        n_acc = jax.random.normal(jax.random.fold_in(key, 1), (3,)) * self.noise[4]
        return Measurement(p=m.p + n[0], v=m.v + n[1], R=m.R @ so3.exp(n[2]), w=m.w + n[3],
                           f_sp=m.f_sp + self.accel_bias + n_acc)

    def measure(self, state: FaultyState) -> Measurement:
        """What the controller sees: the measurement of ``latency`` steps ago, with noise."""
        return jax.tree_util.tree_map(lambda b: b[0], state.buffer)

    def truth(self, state: FaultyState) -> Measurement:
        """The true state of the base (for metrics and logs)."""
        return self.inner.measure(state.inner)
