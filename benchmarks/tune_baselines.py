"""Fair tuning of the baselines (geometric, pid, smc, mpc) per vehicle class.

One procedure, applied the same way to every baseline and vehicle class:

* **vehicle classes**: ``paper`` (tuned on ``paper-circle``; the gains are
  also used on ``paper-circle-platform``) and ``hummingbird`` (tuned on
  ``manipulator-ellipse``).
* **search space**: each controller's four main knobs (:data:`KNOBS`), each a
  multiplier on the controller's own default for that vehicle (continuous
  knobs, range 1/16 .. 16) or a choice from a short list (discrete knobs:
  the geometric law's position-error limit, the MPC's tilt box).  Everything
  else stays at the controller's default.
* **objective**: position RMSE over the scenario's metrics window, 100 Hz
  (the scenario as shipped).
* **constraints** -- a candidate is rejected when
  1. it diverges (window max ``|p - p_d|`` above 5 m or not finite,
     :func:`psta.sim.health.diverged`) while the current best does not;
  2. its moment total variation exceeds 3x that of the controller's defaults
     on the same scenario (no buying RMSE with chattering);
  3. on the other vehicle variant of the class, at 100 Hz or at 1 kHz, it
     diverges or its moment total variation exceeds 3x the defaults' there.
     The variants: ``paper-circle-platform`` (the platform's true inertia) for
     ``paper``; the rigid-body hummingbird without the arm on the same
     ellipse (0.731 kg instead of 0.931 kg, Eq. (1) plant with RotorS rotors)
     for ``hummingbird``.  Checked only for candidates that would be accepted.
     (A first version checked divergence alone: its PID and SMC gains chattered
     on the platform's inertia -- 12 and 22 N m/s of moment TV.  The rigid
     hummingbird at 1 kHz does not reproduce the chatter of the tuned geometric
     law in MuJoCo at 1 kHz, about 1100 N m/s: compare.py reports it.)
* **search**: coordinate search, three rounds with step factors 2, sqrt 2,
  2^(1/4) (discrete knobs: the neighbouring choices).  In each round every
  knob in turn tries one step up and one down from the current best; the
  better valid one is accepted if it lowers the RMSE by more than 0.5 %,
  and the search then keeps stepping in that direction while it improves.
  Deterministic (the simulations are).

PSTA and PSMC are tuned the same way when asked (``--controllers psta,psmc``), for a
fair "tuned" row beside the baselines' (their knobs keep ``H = B/K``).

Run:  .venv/bin/python benchmarks/tune_baselines.py [--class paper|hummingbird]
      [--controllers geometric,pid,smc,mpc] [--smoke] [--out benchmarks/tuned_gains.toml]

With ``--class`` only that class is tuned and its tables are merged into the
existing output file (so the two classes can run in parallel processes).
"""

from __future__ import annotations

import argparse
import copy
import math
import re
import sys
import time
import tomllib
from pathlib import Path

from psta._jax import configure_process
from psta.analysis.runs import run_controllers
from psta.analysis.tables import gain_overrides, toml_value
from psta.atomic import write_text
from psta.controllers.base import build_controller
from psta.experiments.assembly import controller_context
from psta.scenarios.loader import load_scenario
from psta.sim.health import diverged

HERE = Path(__file__).resolve().parent
OUT = HERE / "tuned_gains.toml"

BASELINES = ("geometric", "pid", "smc", "mpc")

#: vehicle class -> (tuning scenario, its overrides, variant scenario, its overrides,
#: scenarios the result is written for)
CLASSES = {
    "paper": ("paper-circle", [], "paper-circle-platform", [],
              ("paper-circle", "paper-circle-platform")),
    "hummingbird": ("manipulator-ellipse", [], "manipulator-ellipse",
                    ['plant="rigid"', "manipulator={}", "plant_substeps=10"],
                    ("manipulator-ellipse",)),
}

KHZ = ["control_rate_hz=1000", "plant_substeps=1"]
TV_FACTOR = 3.0  #: largest moment total variation, times the defaults'
MIN_GAIN = 0.005  #: relative RMSE improvement a move must bring
FACTORS = (2.0, math.sqrt(2.0), 2.0**0.25)  #: step factor of each round
SCALE_RANGE = (1.0 / 16.0, 16.0)
LINE_STEPS = 3  #: extra steps in an improving direction


def _scale(path, sub=None):
    """Knob multiplying the (vector) default at ``path`` (only indices ``sub`` when given)."""
    return ("scale", path, sub)


#: the four main knobs of each baseline, searched in this order (a controller's safeguard
#: against large errors or thrust saturation, where it has one, first):
#: knob -> [(kind, path(s), arg)], kind "scale" (multiplier on the default, on indices ``arg``
#: only when given), "sqrt" / "isqrt" / "pow15" (the same knob's multiplier to the power
#: 1/2, -1/2, 3/2), "choice" (``arg``
#: lists the values, every path takes the chosen one)
KNOBS = {
    "geometric": {
        "e_max": [("choice", (("position_error_max_m",),), (None, 8.0, 4.0, 2.0, 1.0, 0.5))],
        "k_x": [_scale(("position_gain_N_per_m",))],
        "k_v": [_scale(("velocity_gain_Ns_per_m",))],
        # k_R by s and k_omega by sqrt(s): the attitude loop's damping ratio is kept
        "attitude": [_scale(("attitude_gain_Nm_per_rad",)),
                     ("sqrt", ("rate_gain_Nms_per_rad",), None)],
    },
    "pid": {
        "position_p": [_scale(("position_p_per_s",))],
        "velocity_p": [_scale(("velocity_p_per_s",))],
        "velocity_i": [_scale(("velocity_i_per_s2",))],
        "attitude_p": [_scale(("attitude_p_per_s",))],
    },
    "smc": {
        "K2": [_scale(("outer", "K2"))],
        "beta2": [_scale(("outer", "beta"))],
        "boundary2": [_scale(("outer", "boundary"))],
        "K1_att": [_scale(("inner", "K1"), (1, 2))],
    },
    # the PSTA cascade (PSMC: the same without "sta"): the loop's stiffness at a kept damping
    # ratio and H = B/K (K by s, B by sqrt(s), H by 1/sqrt(s), the integral L = K B / 8 by
    # s^1.5), the position loop's damping (B, H and L by s), and the super-twisting gains
    # (F2 by s, F1 by sqrt(s), the classical ratio)
    "psta": {
        "k_pos": [_scale(("position", "K")), ("sqrt", ("position", "B"), None),
                  ("isqrt", ("position", "H"), None), ("pow15", ("position", "L"), None)],
        "damping_pos": [_scale(("position", "B")), _scale(("position", "H")),
                        _scale(("position", "L"))],
        "attitude": [_scale(("attitude", "K")), ("sqrt", ("attitude", "B"), None),
                     ("isqrt", ("attitude", "H"), None)],
        "sta": [_scale(("position", "F2")), ("sqrt", ("position", "F1"), None),
                _scale(("attitude", "F2")), ("sqrt", ("attitude", "F1"), None)],
    },
    "mpc": {
        "tilt_max": [("choice", (("roll_max_deg",), ("pitch_max_deg",)),
                      (10.0, 15.0, 20.0, 25.0, 30.0, 35.0))],
        "q_position": [_scale(("q_position",))],
        "q_velocity": [_scale(("q_velocity",))],
        "r_command": [_scale(("r_command",))],
    },
}
KNOBS["psmc"] = {k: v for k, v in KNOBS["psta"].items() if k != "sta"}


def _get(d, path):
    for k in path:
        d = d[k]
    return d


def _set(d, path, value):
    for k in path[:-1]:
        d = d.setdefault(k, {})
    d[path[-1]] = value


def default_gains(scenario: str, controller: str) -> dict:
    """The controller's resolved default gains on ``scenario`` (as it builds them)."""
    sc = load_scenario(scenario)
    return copy.deepcopy(build_controller(controller, controller_context(sc)).gains)


def start_point(controller: str, defaults: dict) -> dict:
    """Knob values of the defaults: multipliers 1, the default's index in each choice list."""
    point = {}
    for name, parts in KNOBS[controller].items():
        kind, path, arg = parts[0]
        if kind == "choice":  # path: the paths that all take the chosen value
            cur = _get(defaults, path[0])
            point[name] = arg.index(cur) if cur in arg else arg.index(min(
                (a for a in arg if a is not None), key=lambda a: abs(a - cur)))
        else:
            point[name] = 1.0
    return point


def overrides_of(controller: str, defaults: dict, point: dict) -> dict:
    """The gain overrides (nested dict, controller's schema) of a knob point."""
    out = {}
    for name, parts in KNOBS[controller].items():
        x = point[name]
        for kind, path, arg in parts:
            if kind == "choice":
                for p in path:
                    if arg[x] is not None:
                        _set(out, p, arg[x])
                continue
            base = _get(defaults, path)
            f = {"sqrt": math.sqrt(x), "isqrt": 1.0 / math.sqrt(x), "pow15": x**1.5}.get(kind, x)
            if isinstance(base, list):
                val = [b * f if (arg is None or i in arg) else b for i, b in enumerate(base)]
            else:
                val = base * f
            _set(out, path, val)
    return _clean(out)


def _clean(d):
    """Round floats to 6 significant digits (readable TOML; far below any effect)."""
    if isinstance(d, dict):
        return {k: _clean(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_clean(v) for v in d]
    if isinstance(d, float) and math.isfinite(d):
        return float(f"{d:.6g}")
    return d


def evaluate(scenario: str, extra: list, controller: str, gains: dict) -> dict:
    """Metrics of one run (the same :func:`run_controllers` as ``compare.py``), + ``diverged``."""
    sc = load_scenario(scenario, [*extra, *gain_overrides(controller, gains)])
    _, metrics = run_controllers(sc, [controller], show_progress=False)
    m = metrics[controller]
    m["diverged"] = diverged(m)
    return m


class Search:
    """The coordinate search of the module docstring for one controller and class."""

    def __init__(self, cls: str, controller: str, smoke: bool = False, log=print):
        self.cls, self.controller, self.log = cls, controller, log
        scen, extra, var, var_extra, _ = CLASSES[cls]
        short = ["duration_s=4", "metrics_window_s=[2, 4]"] if smoke else []
        self.target = (scen, [*extra, *short])
        # the other vehicle variant at 100 Hz and at 1 kHz
        self.checks = [(var, [*var_extra, *short]), (var, [*var_extra, *KHZ, *short])]
        self.defaults = default_gains(scen, controller)
        self.evals = 0
        self.memo = {}

    def run(self, rounds=FACTORS) -> dict:
        c = self.controller
        point = start_point(c, self.defaults)
        m0 = self._eval(point)
        self.default_metrics = m0
        self.tv_limit = TV_FACTOR * m0["tv_moment_Nm_per_s"]
        self.check_tv = [TV_FACTOR * self._eval(point, i)["tv_moment_Nm_per_s"]
                         for i in range(len(self.checks))]
        best, bm = dict(point), m0
        self.log(f"[{self.cls}/{c}] default: {self._fmt(bm)}; TV limit {self.tv_limit:.3f}")
        for factor in rounds:
            for knob in KNOBS[c]:
                best, bm = self._knob(knob, factor, best, bm)
        self.best, self.best_metrics = best, bm
        return overrides_of(c, self.defaults, best)

    def _knob(self, knob, factor, best, bm):
        moved = True
        direction = None
        steps = 0
        while moved and steps <= LINE_STEPS:
            moved = False
            dirs = (direction,) if direction else (+1, -1)
            cands = []
            for d in dirs:
                cand = self._step(knob, best, factor, d)
                if cand is None:
                    continue
                m = self._eval(cand)
                ok, why = self._valid(m, bm)
                self.log(f"  {knob} {'up' if d > 0 else 'down'} -> {self._fmt(m)}"
                         f"{'' if ok else '  rejected: ' + why}")
                if ok:
                    cands.append((m["pos_rmse_m"], d, cand, m))
            for _, d, cand, m in sorted(cands, key=lambda x: x[0]):
                if not m["diverged"]:
                    why = self._check(cand)
                    if why:
                        self.log(f"  {knob} rejected: {why}")
                        continue
                best, bm, direction, moved = cand, m, d, True
                self.log(f"  accept {knob}={_knob_text(self.controller, knob, cand[knob])}: "
                         f"{self._fmt(m)}")
                break
            steps += 1
        return best, bm

    def _step(self, knob, point, factor, d):
        kind, _, arg = KNOBS[self.controller][knob][0]
        new = dict(point)
        if kind == "choice":
            i = point[knob] + d
            if not 0 <= i < len(arg):
                return None
            new[knob] = i
        else:
            x = point[knob] * factor**d
            if not SCALE_RANGE[0] - 1e-12 <= x <= SCALE_RANGE[1] + 1e-12:
                return None
            new[knob] = x
        return new

    def _valid(self, m, bm):
        if m["diverged"] and not bm["diverged"]:
            return False, "diverged"
        if not m.get("tv_moment_Nm_per_s", math.inf) <= self.tv_limit:
            return False, f"TV moment {m['tv_moment_Nm_per_s']:.3f} > {self.tv_limit:.3f}"
        if not m["pos_rmse_m"] < (1.0 - MIN_GAIN) * bm["pos_rmse_m"]:
            return False, "no improvement"
        return True, ""

    def _check(self, point) -> str:
        """Why ``point`` fails on the other variant (100 Hz, 1 kHz), or ``""``."""
        for i, (scen, extra) in enumerate(self.checks):
            m = self._eval(point, i)
            where = f"{scen}{' at 1 kHz' if KHZ[0] in extra else ''} {extra[:1]}"
            if m["diverged"]:
                return f"diverges on the variant {where} ({self._fmt(m)})"
            if not m.get("tv_moment_Nm_per_s", math.inf) <= self.check_tv[i]:
                return (f"TV moment {m['tv_moment_Nm_per_s']:.3f} > {self.check_tv[i]:.3f} "
                        f"on the variant {where}")
        return ""

    def _eval(self, point, check=None):
        key = (check, tuple(sorted((k, round(v, 9)) for k, v in point.items())))
        if key not in self.memo:
            scen, extra = self.target if check is None else self.checks[check]
            self.evals += 1
            self.memo[key] = evaluate(scen, extra, self.controller,
                                      overrides_of(self.controller, self.defaults, point))
        return self.memo[key]

    @staticmethod
    def _fmt(m):
        tag = " DIVERGED" if m["diverged"] else ""
        return (f"RMSE {m['pos_rmse_m'] * 1e3:.1f} mm, max {m['pos_max_m'] * 1e3:.1f} mm, "
                f"TV M {m.get('tv_moment_Nm_per_s', math.nan):.3f}{tag}")


def _toml_table(prefix: str, d: dict) -> list[str]:
    """``[prefix]`` with the scalar keys of ``d``, then its sub-tables."""
    lines = [f"[{prefix}]"]
    subs = []
    for k, v in d.items():
        if isinstance(v, dict):
            subs.append((k, v))
        elif v is not None:
            lines.append(f"{k} = {toml_value(v)}")
    for k, v in subs:
        lines += ["", *_toml_table(f"{prefix}.{k}", v)]
    return lines


def write_toml(path: Path, results: dict, notes: dict) -> None:
    """``results[scenario][controller] = overrides``; ``notes[(scenario, controller)]`` comments."""
    head = [
        "# Tuned gains of the baselines, written by benchmarks/tune_baselines.py (see its",
        "# docstring for the procedure).  Tables [SCENARIO.CONTROLLER] hold gain overrides in the",
        "# controller's own schema; benchmarks/compare.py applies them as controllers.NAME",
        "# overrides for its \"tuned\" rows.  Each table lists the knob values the search chose",
        "# (multipliers on the controller's defaults for that vehicle, or a choice) and the",
        "# 100 Hz result on the tuning scenario.",
        "",
    ]
    body = []
    for scen in sorted(results):
        for ctrl in sorted(results[scen]):
            body += [f"# {line}" for line in notes.get((scen, ctrl), [])]
            body += [*_toml_table(f"{_key(scen)}.{ctrl}", results[scen][ctrl]), ""]
    write_text(path, "\n".join(head + body))


def _key(name: str) -> str:
    return name if name.replace("-", "").replace("_", "").isalnum() else f'"{name}"'


def main(argv=None) -> None:
    configure_process()  # a psta program: float64 and psta's XLA options
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--class", dest="cls", choices=sorted(CLASSES), action="append",
                    help="vehicle class to tune (default: both)")
    ap.add_argument("--controllers", default=",".join(BASELINES))
    ap.add_argument("--smoke", action="store_true",
                    help="4 s runs, one round (checks the script, not for use)")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    classes = args.cls or sorted(CLASSES)
    results, notes = {}, {}
    t_all = time.perf_counter()
    for cls in classes:
        scens = CLASSES[cls][4]
        for ctrl in args.controllers.split(","):
            t0 = time.perf_counter()
            s = Search(cls, ctrl, smoke=args.smoke,
                       log=lambda x: print(x, flush=True))
            over = s.run(FACTORS[:1] if args.smoke else FACTORS)
            knobs = ", ".join(f"{k}={_knob_text(ctrl, k, v)}" for k, v in s.best.items())
            note = [f"{ctrl} on {s.target[0]} (class {cls}): {knobs}",
                    f"100 Hz: default {Search._fmt(s.default_metrics)} -> tuned "
                    f"{Search._fmt(s.best_metrics)}; {s.evals} runs, "
                    f"{time.perf_counter() - t0:.0f} s"]
            print("  => " + "; ".join(note), flush=True)
            for scen in scens:
                results.setdefault(scen, {})[ctrl] = over
                notes[(scen, ctrl)] = note
    if args.out.exists():  # merge: keep the other class's tables (re-read just before writing)
        text = args.out.read_text()
        old, old_notes = tomllib.loads(text), _old_notes(text)
        for scen, tables in old.items():
            for ctrl, over in tables.items():
                if ctrl not in results.get(scen, {}):
                    results.setdefault(scen, {})[ctrl] = over
                    notes[(scen, ctrl)] = old_notes.get((scen, ctrl), [])
    write_toml(args.out, results, notes)
    print(f"wrote {args.out} ({time.perf_counter() - t_all:.0f} s)")


def _knob_text(ctrl, knob, v):
    kind, _, arg = KNOBS[ctrl][knob][0]
    return f"{arg[v]}" if kind == "choice" else f"x{v:.4g}"


def _old_notes(text: str) -> dict:
    """The comment lines directly above each ``[SCENARIO.CONTROLLER]`` table of a file."""
    notes, pending = {}, []
    for line in text.splitlines():
        if line.startswith("# "):
            pending.append(line[2:])
            continue
        m = re.fullmatch(r'\[("?)([^".\]]+)\1\.([\w-]+)\]', line.strip())
        if m:
            notes[(m[2], m[3])] = pending
        pending = []
    return notes


if __name__ == "__main__":
    sys.exit(main())
