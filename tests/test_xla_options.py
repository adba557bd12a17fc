"""psta's XLA options (psta._jax.psta_xla_flags) and the suite's own: LLVM's optimisation
level changes no value of a closed-loop flight."""

import hashlib
import os
import subprocess
import sys
import textwrap

import pytest

from psta._jax import MAX_ISA_KEY, SMALL_LOOP_KEY, psta_xla_flags


def test_options_are_added_to_an_empty_flag_string():
    # GIVEN no XLA_FLAGS, WHEN psta adds its options, THEN both appear with the values given
    flags = psta_xla_flags("", "1000", "AVX")
    assert f"--{MAX_ISA_KEY}=AVX" in flags.split()
    assert f"--xla_backend_extra_options={SMALL_LOOP_KEY}=1000" in flags.split()


def test_options_the_user_set_are_kept_and_extra_options_joined():
    # GIVEN a user's ISA and extra options, THEN the ISA stays theirs and the threshold joins
    # their extra options instead of a second --xla_backend_extra_options
    flags = psta_xla_flags("--xla_cpu_max_isa=AVX2 --xla_backend_extra_options=a=1", "7", "AVX")
    assert flags.split() == ["--xla_cpu_max_isa=AVX2",
                             f"--xla_backend_extra_options=a=1,{SMALL_LOOP_KEY}=7"]


def test_an_empty_value_leaves_the_option_to_xla():
    assert psta_xla_flags("--foo", "", "") == "--foo"


FLIGHT = textwrap.dedent("""
    import hashlib
    import numpy as np
    from psta._jax import configure_process
    configure_process()
    from psta.controllers.base import build_controller
    from psta.experiments.assembly import controller_context, fly
    from psta.scenarios.loader import load_scenario
    sc = load_scenario("disturbance-gusts", ["duration_s=1.5", "metrics_window_s=[0.5, 1.5]",
                                              "control_rate_hz=200"])
    log = fly(sc, build_controller("psta-obs", controller_context(sc)))
    h = hashlib.sha256()
    for a in (log.p, log.v, log.R, log.w, log.cmd_thrust, log.cmd_moment, log.thrust):
        h.update(np.ascontiguousarray(np.asarray(a)).tobytes())
    print(h.hexdigest())
""")


@pytest.mark.slow  # two processes that each compile a flight
def test_the_suites_optimisation_level_changes_no_value(tmp_path):
    """The same flight (gusts, noise-free, PSTA-obs) at XLA's default optimisation level and
    at the suite's level 0, each in a process of its own with an empty compilation cache:
    the logs are equal bit for bit."""
    digests = []
    for i, option in enumerate(("", "--xla_backend_optimization_level=0")):
        env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
        env.update(XLA_FLAGS=option, PSTA_JAX_CACHE=str(tmp_path / f"jax{i}"),
                   JAX_PLATFORMS="cpu")
        res = subprocess.run([sys.executable, "-c", FLIGHT], capture_output=True, text=True,
                             env=env, timeout=600)
        assert res.returncode == 0, res.stderr[-2000:]
        digests.append(res.stdout.split()[-1])
    assert len(digests[0]) == len(hashlib.sha256().hexdigest())
    assert digests[0] == digests[1]
