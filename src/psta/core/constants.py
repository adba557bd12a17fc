"""Numbers several layers default to (each states its unit)."""

GRAVITY_M_S2 = 9.81
"""Standard gravity the vehicles, scenarios and the public API default to, m/s^2 (a
vehicle's ``gravity_m_s2`` overrides it)."""

LATENCY_BUDGET_S = 0.02
"""Latency the default gains are designed to tolerate (:mod:`psta.controllers.design`),
the default of a scenario's ``latency_budget_s`` and of the API's ``latency_s``, s."""

DIVERGED_ERROR_M = 5.0
"""A run whose ``|p - p_d|`` exceeds this anywhere in the metrics window (or is not
finite) has diverged (:func:`psta.sim.health.diverged`): the sweeps' and the tables'
default, m."""
