"""A guard around any controller: a non-finite measurement never reaches the actuators.

:func:`guarded` returns a controller with the same interface whose step

* checks the measurement: if any of ``p, v, R, w`` is not finite, the inner
  controller is **not** stepped (its state is kept), and the previous
  command is repeated;
* checks the command: if the inner controller returned a non-finite thrust or
  moment, its new state is dropped and the previous command is repeated;
* counts such steps (``faults``) and says whether this step was one
  (``held``), so the runner can flag them in the log.

Before the first good step the "previous command" is the documented safe
hover command ``(m g, 0)`` of the nominal model.  With finite inputs the
guard is exact: the inner controller's outputs pass through bit for bit.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from psta._jax import jax, jnp
from psta.controllers.base import ControllerContext, ControllerFns
from psta.core.types import Measurement, Reference, Wrench


class GuardState(NamedTuple):
    inner: Any  #: the wrapped controller's state
    last: Wrench  #: last command sent to the actuators (N, N m)
    faults: Any  #: number of held steps so far
    held: Any  #: 1.0 when this step repeated the last command, else 0.0


def _finite_tree(tree):
    leaves = jax.tree_util.tree_leaves(tree)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


def _guarded_step(inner_step, params, state: GuardState, meas: Measurement, ref: Reference):
    """Jittable guard (module docstring)."""
    ok_in = _finite_tree(meas)
    safe_meas = jax.tree_util.tree_map(lambda x: jnp.where(jnp.isfinite(x), x, 0.0), meas)
    inner, cmd = inner_step(params, state.inner, safe_meas, ref)
    ok = ok_in & _finite_tree(cmd)
    keep = lambda new, old: jnp.where(ok, new, old)  # noqa: E731
    inner = jax.tree_util.tree_map(keep, inner, state.inner)
    out = Wrench(thrust=keep(cmd.thrust, state.last.thrust),
                 moment=keep(cmd.moment, state.last.moment))
    held = jnp.where(ok, 0.0, 1.0)
    return GuardState(inner=inner, last=out, faults=state.faults + held, held=held), out


def _host_guarded_step(inner_step, params, state: GuardState, meas: Measurement,
                       ref: Reference):
    """The same guard for host (non-jittable) controllers, without calling them on NaN."""
    def finite(tree):
        return all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(tree))

    if finite(meas):
        inner, cmd = inner_step(params, state.inner, meas, ref)
        if finite(cmd):
            return GuardState(inner, cmd, state.faults, 0.0), cmd
    return GuardState(state.inner, state.last, state.faults + 1.0, 1.0), state.last


def guarded(ctrl: ControllerFns, ctx: ControllerContext) -> ControllerFns:
    """``ctrl`` behind the guard of the module docstring."""
    import functools

    m = ctx.model
    hover = Wrench(thrust=jnp.asarray(float(m.mass) * float(m.g)), moment=jnp.zeros(3))
    state = GuardState(inner=ctrl.state, last=hover, faults=jnp.asarray(0.0),
                       held=jnp.asarray(0.0))
    step = _guarded_step if ctrl.jittable else _host_guarded_step
    return ctrl._replace(state=state, step=functools.partial(step, ctrl.step))
