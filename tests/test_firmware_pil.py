"""Processor in the loop (psta.firmware.pil, firmware/pil): the Cortex-M4F build under QEMU.

The cross builds use ``-Werror``; psta's core must contain no double-precision
soft-float call; the QEMU run over a recorded flight must give the host float32
build's outputs (:data:`ULP_BOUND`); a non-finite input must hold the output on
the target as on the host.  No timing assertion: instruction counts are
benchmark figures (benchmarks/firmware.py).
"""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
import pytest

import benchmark_scripts
from psta.firmware import pil

ROOT = Path(__file__).resolve().parents[1]
#: Largest target - host difference allowed, in float32 ulps, against the host build linked
#: with newlib's float libm (psta.firmware.pil module docstring): both run the same C with
#: -ffp-contract=off on IEEE single-precision arithmetic (FPv4-SP, SSE), so every +, -, *,
#: / and sqrtf rounds identically, and the libm is the same code with the same fused
#: multiply-adds.  Against glibc's libm the outputs differ (sinf, cosf, acosf round
#: differently, and the laws carry the difference on): docs/firmware/timing.md.
ULP_BOUND = 0


@pytest.fixture(scope="module")
def toolchain():
    try:
        found = pil.tools()
    except pil.PilUnavailableError as exc:
        pytest.skip(f"no firmware toolchain: {exc}")
    if not pil.NEWLIB_SOURCE.is_file():
        pytest.skip(f"no {pil.NEWLIB_SOURCE} (Debian's newlib-source) for the host reference")
    return found


def test_ulp_distance_hand_values():
    # GIVEN float32 neighbours, signed zeros, opposite signs and NaNs
    one = np.float32(1.0)
    a = np.array([one, 0.0, -0.0, 1.0, np.nan, 2.0], np.float32)
    b = np.array([np.nextafter(one, np.float32(2)), -0.0, 0.0, -1.0, np.nan, 2.0], np.float32)
    # WHEN measured THEN 1 ulp, 0 across the zeros, 2 * 0x3F800000 across 1 and -1, 0, 0
    assert pil.ulp_distance(a, b).tolist() == [1, 0, 0, 2 * 0x3F800000, 0, 0]


def test_calibration_scales_ticks_to_instructions(tmp_path):
    # GIVEN an output header whose loops differ by 18000 instructions of 172.032 ticks
    tpi = pil.TICKS_PER_INSTRUCTION
    nop, short, long_ = round(8 * tpi), round(2011 * tpi), round(20011 * tpi)
    head = struct.pack("<8s3I5I", b"PSTAPILO", 2, pil.OUTPUT_FIELDS, 1, nop, short, long_,
                       9000, 12)
    rec = [np.zeros(pil.OUTPUT_FIELDS, "<f4").tobytes() + struct.pack("<3I", 0, t, s)
           for t, s in ((round(557 * tpi), 120), (round(100 * tpi) + 80, 12))]
    (tmp_path / "out.bin").write_bytes(head + b"".join(rec))
    # WHEN read
    r = pil.read_replay(tmp_path / "out.bin")
    # THEN instructions = round(ticks / 172.032) - 8 + 1 (pil_nop's bx lr), stack - 12 B
    assert r.instructions.tolist() == [550, 93]
    assert r.stack_bytes.tolist() == [108, 0]
    # AND a counter that does not count instructions is refused
    bad = struct.pack("<8s3I5I", b"PSTAPILO", 0, pil.OUTPUT_FIELDS, 1, nop, short,
                      long_ + round(3 * tpi), 9000, 12)
    (tmp_path / "bad.bin").write_bytes(bad)
    with pytest.raises(pil.PilError, match="did not count instructions"):
        pil.read_replay(tmp_path / "bad.bin")


def test_stack_chain_follows_the_deepest_call(tmp_path):
    # GIVEN a call graph a (16 B) -> b (40 B) -> c (8 B), and a -> d (24 B) -> sinf (no figure)
    ci = tmp_path / "x.ci"
    node = 'node: {{ title: "{0}" label: "{0}\\nx.c:1:1\\n{1} bytes (static)" }}\n'
    edge = 'edge: {{ sourcename: "{0}" targetname: "{1}" }}\n'
    ci.write_text("".join([node.format("a", 16), node.format("b", 40), node.format("c", 8),
                           node.format("d", 24), edge.format("a", "b"), edge.format("b", "c"),
                           edge.format("a", "d"), edge.format("d", "sinf")]))
    # WHEN bounded from a THEN 16 + 40 + 8 = 64 B, and sinf is named as unaccounted
    assert pil._stack_chain([ci], "a") == (64, ("sinf",))


def test_record_layout_matches_the_harness_header():
    header = (ROOT / "firmware" / "pil" / "pil.h").read_text()
    fields = int(re.search(r"#define PIL_INPUT_FIELDS (\d+)", header).group(1))
    outputs = int(re.search(r"#define PIL_OUTPUT_FIELDS (\d+)", header).group(1))
    assert sum(w for _, w in pil.INPUT_FIELDS) == fields
    assert outputs == pil.OUTPUT_FIELDS


@pytest.mark.parametrize("opt", pil.OPT_LEVELS)
@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_core_cross_build_has_no_double_precision(toolchain, tmp_path, opt):
    # GIVEN psta's core in the harness, cross-built with -Werror at the level
    image = pil.build("psta-core", opt, tmp_path)
    # THEN the image links no __aeabi_d* soft-float routine, and its stack chain is bounded
    assert image.double_calls == ()
    assert image.static_stack_bytes > 0
    assert image.controller_text_bytes > 0


def _bench():
    return benchmark_scripts.load("firmware")


@pytest.fixture(scope="module")
def flights():
    """Short recorded flights of two vehicles, one turning to a 0.7 rad heading (psta flying,
    float64)."""
    bench = _bench()
    return {"hummingbird-circle": bench.record("hummingbird-circle", 120,
                                               ["trajectory.yaw_rad=0.7"]),
            "paper-circle": bench.record("paper-circle", 120)}, bench


@pytest.fixture(scope="module")
def firmware_tree(toolchain):
    try:
        return pil.firmware_tree()
    except pil.PilUnavailableError as exc:
        pytest.skip(f"no Crazyflie firmware tree for Mellinger and Lee: {exc}")


@pytest.mark.slow
@pytest.mark.parametrize("opt", pil.OPT_LEVELS)
def test_qemu_outputs_equal_the_host_build(firmware_tree, flights, tmp_path, opt):
    recorded, bench = flights
    images = {p: pil.build(p, opt, tmp_path / p) for p in pil.PROGRAMS}
    if images["psta-core"].host_newlib is None:
        pytest.skip("this host cannot fuse multiply-adds as the target's libm does")
    for scen, (flight, sc) in recorded.items():
        cases = [(c, images["psta-core"], flight._replace(params=bench.core_params(sc, c)))
                 for c in pil.CORE_CONTROLLERS]
        cases += [(f"{c}-lead", images["psta-core"],  # the Crazyflie's motor lead on
                   flight._replace(params=bench.core_params(sc, c, bench.LEAD)))
                  for c in bench.GOALS]
        cases += [(p, images[p], flight) for p in ("cf-mellinger", "cf-lee")]
        for name, image, fl in cases:
            # WHEN the same program runs on QEMU and on the host
            where = tmp_path / f"{name}-{scen}"
            target = pil.replay(image, fl, where)
            host = pil.replay(image, fl, where, on="host-newlib")
            # THEN the outputs agree within the stated ulps, the flags exactly
            assert np.all(np.isfinite(target.u)), (name, scen)
            worst = int(pil.ulp_distance(target.u, host.u).max())
            assert worst <= ULP_BOUND, (name, scen, opt, worst)
            assert np.array_equal(target.flags, host.flags), (name, scen)
            assert target.instructions.min() > 0 and target.stack_bytes.min() > 0


@pytest.mark.slow
def test_nonfinite_input_holds_the_output_on_the_target(toolchain, flights, tmp_path):
    recorded, bench = flights
    flight, sc = recorded["hummingbird-circle"]
    # GIVEN the recorded flight with a NaN position at step 50 and an infinite rate at 80
    rows = flight.rows.copy()
    rows[50, 1] = np.nan
    rows[80, 11] = np.inf
    image = pil.build("psta-core", "-Os", tmp_path / "core")
    runners = [on for on in pil.RUNNERS if on != "host-newlib" or image.host_newlib]
    for name in pil.CORE_CONTROLLERS:
        fl = flight._replace(rows=rows, params=bench.core_params(sc, name))
        for on in runners:
            # WHEN replayed
            r = pil.replay(image, fl, tmp_path / name, on=on)
            # THEN those steps repeat the previous output bit for bit, PSTA_FLAG_HELD_INPUT set
            for k in (50, 80):
                assert np.array_equal(r.u[k].view(np.uint32), r.u[k - 1].view(np.uint32))
                assert r.flags[k] & 0x1
            # AND the other steps are not held
            assert not np.any(np.delete(r.flags, [50, 80]) & 0x1)
