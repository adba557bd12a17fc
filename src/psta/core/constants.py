"""Numbers several layers default to (each states its unit)."""

#: standard gravity the vehicles, scenarios and the public API default to, m/s^2
#: (a vehicle's ``gravity_m_s2`` overrides it)
GRAVITY_M_S2 = 9.81
#: latency the default gains are designed to tolerate (:mod:`psta.controllers.design`),
#: the default of a scenario's ``latency_budget_s`` and of the API's ``latency_s``, s
LATENCY_BUDGET_S = 0.02
#: a run whose ``|p - p_d|`` exceeds this anywhere in the metrics window (or is not finite)
#: has diverged (:func:`psta.sim.health.diverged`): the sweeps' and the tables' default, m
DIVERGED_ERROR_M = 5.0
