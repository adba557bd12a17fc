"""Start-up: what answers without JAX (the command line's quick answers, a Vehicle, a cached
native controller), and the tables and keys that make it possible."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import psta
from psta import _native, api
from psta.cli import main
from psta.controllers import base, catalog
from psta.scenarios.loader import load_scenario
from psta.scenarios.sources import builtin_names

QUADX = dict(mass_kg=1.2, inertia_kgm2=[0.012, 0.012, 0.021], rotors="quadx", arm_m=0.18,
             kf=1.1e-5, km=0.016, rotor_speed_max_rad_s=900.0, motor_time_constant_s=0.02)


def _python(code: str, env: dict | None = None) -> str:
    """Run ``code`` in a fresh interpreter; its stdout (the test fails on a non-zero exit)."""
    res = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                         text=True, timeout=600, env={**os.environ, **(env or {})})
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout


def test_the_catalog_is_the_live_registry():
    """GIVEN every controller module imported WHEN the registry is compared with the static
    table THEN names and summaries are the same (a controller added, renamed or re-described
    fails here until the table says so)."""
    live = {name: base.REGISTRY[name].summary for name in base.controller_names()}
    assert live == catalog.CONTROLLERS
    assert catalog.controller_names() == base.controller_names()


def test_list_shows_every_scenario_and_controller_as_the_loader_has_them(capsys):
    """GIVEN the built-in scenarios WHEN ``psta list`` runs THEN each scenario's line carries
    the description the validating loader gives, and each controller its registered summary."""
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = builtin_names()
    assert lines[0] == "scenarios:" and lines[len(names) + 1] == "controllers:"
    for line, name in zip(lines[1:len(names) + 1], names, strict=True):
        assert line.split(maxsplit=1) == [name, load_scenario(name).config["description"]]
    shown = [line.split(maxsplit=1) for line in lines[len(names) + 2:]]
    assert shown == [[n, base.REGISTRY[n].summary] for n in base.controller_names()]


def test_quick_answers_and_a_vehicle_import_no_jax():
    """GIVEN a fresh interpreter WHEN ``psta --help``, ``--version``, ``list`` and ``run
    --help`` answer, and ``import psta; psta.Vehicle(...)`` builds and validates a vehicle
    (a bad one refused, naming the field) THEN JAX is not among the loaded modules."""
    out = _python(f"""
        import contextlib, io, sys
        from psta.cli import main
        for argv in (["--help"], ["--version"], ["run", "--help"]):
            with contextlib.redirect_stdout(io.StringIO()) as text:
                try:
                    main(argv)
                except SystemExit as exc:
                    assert exc.code == 0, (argv, exc.code)
            assert text.getvalue().strip(), argv
        with contextlib.redirect_stdout(io.StringIO()):
            assert main(["list"]) == 0
        import psta
        v = psta.Vehicle(**{QUADX!r})
        assert v.allocation.shape == (4, 4)
        try:
            psta.Vehicle(**{{**{QUADX!r}, "mass_kg": -1.0}})
        except ValueError as exc:
            assert "mass_kg" in str(exc), exc
        else:
            raise AssertionError("a negative mass was accepted")
        print(sorted(m for m in sys.modules if m == "jax" or m.startswith("jax.")))
    """)
    assert out.strip() == "[]"


def test_version_is_the_installed_distributions(capsys):
    """GIVEN the installed package WHEN ``psta --version`` answers from ``psta.__version__``
    THEN it names the version the distribution's metadata holds."""
    from importlib.metadata import version

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out == f"psta {version('psta')}\n"


def test_vehicle_params_are_the_validated_numbers():
    """GIVEN a Vehicle built without JAX WHEN its JAX parameters are made on first use THEN
    they hold the same numbers, and the allocation it shows is read-only."""
    v = psta.Vehicle(**QUADX)
    params = v.params
    for field, value in v._numbers.items():
        np.testing.assert_array_equal(np.asarray(getattr(params, field)), value)
    with pytest.raises(ValueError):
        v.allocation[0, 0] = 1.0


#: 20 calls of a controller on a slow turn, printing its commands and what it was built with
STEPS = """
import json, sys
import numpy as np
import psta
ctrl = psta.make_controller("psta", psta.Vehicle(**QUADX), rate_hz=100.0, **GAINS)
out = []
for k in range(20):
    c, s = np.cos(0.3 * k), np.sin(0.3 * k)
    cmd = ctrl.step(position=[0.1 * c, 0.1 * s, 1.0], velocity=[0.05 * s, 0.0, 0.01],
                    attitude=[np.cos(0.01 * k), 0.0, 0.0, np.sin(0.01 * k)],
                    angular_velocity=[0.01, -0.02, 0.03], ref_position=[0.0, 0.0, 1.2],
                    t=0.01 * k)
    out.append([cmd.thrust_N, *cmd.moment_Nm.tolist(), *cmd.rotor_speeds_rad_s.tolist()])
print(json.dumps({"backend": ctrl.backend, "jax": "jax" in sys.modules, "gains": ctrl.gains,
                  "latency_s": ctrl.latency_s, "out": out}))
"""


@pytest.mark.slow  # a translation into an empty cache
def test_a_cached_controller_is_bound_without_jax_and_steps_the_same(tmp_path):
    """GIVEN a native controller built once into an empty cache WHEN a fresh interpreter builds
    the same controller THEN it loads the library without importing JAX, with the same gains
    and latency, and its commands over 20 calls equal the first build's bit for bit."""
    code = f"QUADX = {QUADX!r}\nGAINS = {{'position': {{'K': 30.0}}}}\n{STEPS}"
    env = {"PSTA_NATIVE_CACHE": str(tmp_path)}
    first, again = (json.loads(_python(code, env)) for _ in range(2))
    assert first["backend"] == again["backend"] == "native"
    assert first["jax"] and not again["jax"]
    assert again["gains"] == first["gains"] and again["gains"]["position"]["K"] == [30.0] * 3
    assert again["latency_s"] == first["latency_s"] == 0.02
    assert again["out"] == first["out"]
    assert len(list(tmp_path.glob("controller-psta-inputs-*.json"))) == 1


def test_the_prebuilt_key_follows_every_input(monkeypatch, other_compiler):
    """GIVEN one controller's inputs WHEN the controller, its period, latency, a gain, a
    vehicle number or the compiler changes THEN the key changes; the same inputs give the
    same key, and gains that are not plain data give none (the traced build)."""
    v = psta.Vehicle(**QUADX)

    def key(name="psta", vehicle=v, dt=0.01, latency=None, gains=None):
        return api._prebuilt_key(name, vehicle, dt, latency, gains or {})

    base_key = key()
    assert key() == base_key
    others = [key(name="psmc"), key(dt=0.005), key(latency=0.01),
              key(gains={"position": {"K": 30.0}}),
              key(gains={"position": {"K": np.array([30.0, 30.0, 30.0])}}),
              key(vehicle=psta.Vehicle(**{**QUADX, "mass_kg": 1.3}))]
    assert len({base_key, *others}) == 1 + len(others)
    assert key(gains={"position": {"K": object()}}) is None
    monkeypatch.setenv("CXX", other_compiler)
    assert key() != base_key
    monkeypatch.undo()
    assert key() == base_key


def test_a_record_without_its_library_is_not_used(tmp_path, monkeypatch):
    """GIVEN a stored record whose library was deleted, or a corrupt record WHEN it is looked
    up THEN nothing is found (the controller is traced and built again)."""
    monkeypatch.setenv("PSTA_NATIVE_CACHE", str(tmp_path))
    lib = tmp_path / "controller-x.so"
    lib.write_bytes(b"")
    _native.remember("controller-x", "k1", {"library": str(lib), "state": [0.0]})
    assert _native.prebuilt("controller-x", "k1")["state"] == [0.0]
    lib.unlink()
    assert _native.prebuilt("controller-x", "k1") is None
    (tmp_path / "controller-x-inputs-k2.json").write_text("{not json")
    assert _native.prebuilt("controller-x", "k2") is None
    assert _native.prebuilt("controller-x", None) is None
