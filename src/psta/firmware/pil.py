"""Processor in the loop: controllers cross-compiled for the Crazyflie's Cortex-M4F, run in QEMU.

The harness (``firmware/pil``, its README) replays a recorded flight through one
controller and writes every output with the instructions and the stack of each
step.  This module builds it twice, for the target (``arm-none-eabi-gcc``, the
firmware's ``-mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard``) and for the
host (``cc``, the float32 reference), writes a :class:`Flight` (recorded inputs:
``benchmarks/firmware.py`` records them from psta rollouts), runs the target
image on QEMU's ``netduinoplus2`` (an STM32F405, the Crazyflie 2.x
microcontroller) with semihosting, and reads the results back.

Counting: QEMU's ``-icount shift=S`` advances the virtual clock by ``2**S`` ns
per executed instruction, and the harness reads SysTick, clocked by the 168 MHz
processor clock, before and after the counted call.  With ``S`` =
:data:`ICOUNT_SHIFT` one instruction is ``2**S * 0.168`` = 172.032 ticks, so the
rounded quotient is the exact instruction count (``shift=0`` gives 0.168 ticks
per instruction, a resolution of six instructions).  Every run checks this on two
loops of known length (``pil_calib.S``): their difference must be exactly
``2 (n_long - n_short)`` instructions.  These are instructions, not cycles: QEMU
models no pipeline, wait states or FPU latencies.

Both builds use ``-ffp-contract=off`` (no fused multiply-add, as psta's JAX
reference) and ``-fno-math-errno`` (``sqrtf`` becomes ``vsqrt.f32``), so every
``+ - * /`` and ``sqrtf`` rounds the same on the FPv4-SP unit and in SSE.  Only
the maths library differs: the target links newlib's ``sinf``, ``cosf``,
``acosf``, ... (fdlibm's float code, built with fused multiply-adds), the host
glibc's.  The host program is therefore linked twice: with glibc, and with the
same newlib 3.3.0 functions compiled for the host from Debian's
``newlib-source`` with ``-ffp-contract=fast`` (and ``-mfma`` on x86-64), which
reproduces the target library's arithmetic (:data:`NEWLIB_LIBM`).
"""

from __future__ import annotations

import atexit
import functools
import platform
import re
import shutil
import struct
import subprocess
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[3]
PIL_DIR = REPO_ROOT / "firmware" / "pil"
CORE_DIR = REPO_ROOT / "firmware" / "core"

CPU_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")
MATH_FLAGS = ("-fno-math-errno", "-ffp-contract=off")
OPT_LEVELS = ("-O2", "-Os")
MACHINE = "netduinoplus2"
CPU_CLOCK_HZ = 168_000_000  #: SysTick's processor clock on QEMU's STM32F405
ICOUNT_SHIFT = 10
TICKS_PER_INSTRUCTION = 2**ICOUNT_SHIFT * CPU_CLOCK_HZ / 1e9

#: psta's own warnings for the harness and the core; the firmware's (tools/kbuild) for its files.
STRICT_WARNINGS = ("-Wall", "-Wextra", "-Wdouble-promotion", "-Wfloat-conversion", "-Werror")
FIRMWARE_FLAGS = ("-std=gnu11", "-Wall", "-Wmissing-braces", "-Wdouble-promotion",
                  "-fno-strict-aliasing", "-DCRAZYFLIE_FW", "-Werror")
#: The firmware tree's include folders the controllers need (its Makefile's INCLUDES).
FIRMWARE_INCLUDES = ("src/modules/interface", "src/modules/interface/controller",
                     "src/utils/interface", "src/utils/interface/lighthouse",
                     "src/platform/interface", "src/hal/interface", "src/config",
                     "src/drivers/interface")

#: One record of the input file: (field, width), in ``struct pil_input``'s order (pil.h).
INPUT_FIELDS = (("t", 1), ("p", 3), ("v", 3), ("q", 4), ("w", 3), ("ref_p", 3),
                ("ref_v", 3), ("ref_a", 3), ("ref_j", 3), ("ref_yaw", 1),
                ("ref_yaw_rate", 1))
OUTPUT_FIELDS = 8
_OUT_HEAD = struct.Struct("<8s3I5I")
_OUT_WORDS = OUTPUT_FIELDS + 3


#: Debian's newlib-source: the source of the target's libm (libnewlib-arm-none-eabi 3.3.0).
NEWLIB_SOURCE = Path("/usr/src/newlib/newlib-3.3.0.tar.xz")
#: The float functions the programs call and what they call, under ``newlib/libm/``.
NEWLIB_LIBM = ("math/sf_sin.c", "math/sf_cos.c", "math/kf_sin.c", "math/kf_cos.c",
               "math/ef_rem_pio2.c", "math/kf_rem_pio2.c", "math/wf_acos.c", "math/ef_acos.c",
               "math/wf_asin.c", "math/ef_asin.c", "math/wf_atan2.c", "math/ef_atan2.c",
               "math/sf_atan.c", "math/ef_sqrt.c", "common/sf_scalbn.c")
#: Host objects call sinf and cosf, not glibc's fused sincosf, so either libm can serve.
HOST_FLAGS = ("-O2", *MATH_FLAGS, "-fno-builtin-sinf", "-fno-builtin-cosf")


class PilUnavailableError(RuntimeError):
    """A tool or source the harness needs is missing (the message says which)."""


class PilError(RuntimeError):
    """A build or a run failed, or the counter did not count instructions."""


@dataclass(frozen=True)
class Program:
    """One harness program: an adapter and the controller code it links.

    ``adapter`` is the file in ``firmware/pil/adapters``; ``firmware`` the
    controller sources in the Crazyflie tree (none: psta's core, every
    ``firmware/core/psta_*.c``); ``entry`` the function whose call graph the
    static stack bound follows; ``ram`` the adapter's statics the controller
    keeps between steps (its parameters and state).
    """

    adapter: str
    entry: str
    ram: tuple[str, ...]
    firmware: tuple[str, ...] = ()


PROGRAMS = {
    "psta-core": Program("core.c", "psta_step", ("params", "state")),
    "cf-mellinger": Program("cf_mellinger.c", "controllerMellinger", ("self",),
                            ("src/modules/src/controller/controller_mellinger.c",)),
    "cf-lee": Program("cf_lee.c", "controllerLee", ("self",),
                      ("src/modules/src/controller/controller_lee.c",)),
}
#: psta's core controllers: one program, the controller chosen by ``psta_params_t.kind``.
CORE_CONTROLLERS = ("psta", "psta-obs", "psmc")


def tools() -> dict[str, str]:
    """Paths of the cross compiler, its binutils, QEMU and the host compiler.

    Raises :class:`PilUnavailableError` naming what is missing (``scripts/setup-system.sh``
    installs them: ``gcc-arm-none-eabi``, ``libnewlib-arm-none-eabi``, ``qemu-system-arm``).
    """
    names = ("arm-none-eabi-gcc", "arm-none-eabi-nm", "arm-none-eabi-size",
             "arm-none-eabi-addr2line", "qemu-system-arm", "cc")
    found = {n: shutil.which(n) for n in names}
    missing = [n for n, p in found.items() if p is None]
    if missing:
        raise PilUnavailableError(f"missing {', '.join(missing)} (scripts/setup-system.sh "
                                  "installs gcc-arm-none-eabi, libnewlib-arm-none-eabi, "
                                  "qemu-system-arm)")
    return found


def firmware_tree() -> Path:
    """The vendored Crazyflie firmware (:func:`psta.crazyflie.firmware.source_tree`)."""
    from psta.crazyflie.firmware import FirmwareUnavailableError, source_tree

    try:
        return source_tree()
    except FirmwareUnavailableError as exc:
        raise PilUnavailableError(str(exc)) from exc


class Image(NamedTuple):
    """A built harness: the target ELF and the host program of one :data:`PROGRAMS` entry."""

    program: str
    opt: str
    elf: Path
    host: Path  #: the host program with glibc's libm
    host_newlib: Path | None  #: the host program with newlib's float libm (None: no source)
    text_bytes: int  #: flash: .text + .data of the target image, bytes
    controller_text_bytes: int  #: the controller's own code and constants, bytes
    ram_bytes: int  #: the controller's parameters and state between steps, bytes
    static_stack_bytes: int  #: deepest -fstack-usage call chain from the entry, bytes
    library_calls: tuple[str, ...]  #: callees without stack figures (newlib, libgcc)
    double_calls: tuple[str, ...]  #: ``__aeabi_d*`` symbols in the image


def _run(cmd: list[str], cwd: Path, what: str) -> str:
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if res.returncode != 0:
        raise PilError(f"{what} failed ({' '.join(cmd[:1])}, exit {res.returncode}):\n"
                       f"{res.stdout}{res.stderr}")
    return res.stdout


def _sources(prog: Program, tree: Path | None):
    """``(role, flavour, path)`` of every C file of a program but the platform layer.

    ``role`` is "controller" for the controller's own code (its flash figure),
    "harness" otherwise.
    """
    yield "harness", "strict-c11", PIL_DIR / "pil_main.c"
    yield "harness", "strict-c11", PIL_DIR / "adapters" / prog.adapter
    if not prog.firmware:
        for src in sorted(CORE_DIR.glob("psta_*.c")):
            if src.name != "psta_params_presets.c":
                yield "controller", "strict-c99", src
        return
    yield "harness", "strict-c11", PIL_DIR / "adapters" / "cf_common.c"
    yield "harness", "strict-c11", PIL_DIR / "stubs" / "power_distribution_stub.c"
    for rel in prog.firmware:
        yield "controller", "firmware", tree / rel


def _compile_flags(flavour: str, tree: Path | None) -> list[str]:
    inc = ["-I", str(PIL_DIR), "-I", str(PIL_DIR / "adapters"), "-I", str(PIL_DIR / "stubs"),
           "-I", str(CORE_DIR)]
    fw = [str(tree / d) for d in FIRMWARE_INCLUDES] if tree else []
    if flavour == "firmware":
        return [*FIRMWARE_FLAGS, *inc, *(f"-I{d}" for d in fw)]
    std = "-std=c99" if flavour == "strict-c99" else "-std=c11"
    return [std, *STRICT_WARNINGS, *inc, *(x for d in fw for x in ("-isystem", d))]


def _stack_chain(ci_files: list[Path], entry: str) -> tuple[int, tuple[str, ...]]:
    """Deepest static stack from ``entry`` over GCC's ``-fcallgraph-info=su`` graphs.

    Returns the bytes of the deepest chain and the callees without a stack figure
    (library functions); recursion is not expected and raises :class:`PilError`.
    """
    own: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    node = re.compile(r'node: \{ title: "([^"]+)" label: "[^"]*\\n(\d+) bytes \((\w+)')
    edge = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
    for ci in ci_files:
        text = ci.read_text()
        for name, size, _kind in node.findall(text):
            own[name] = int(size)
        for a, b in edge.findall(text):
            calls.setdefault(a, set()).add(b)
    external: set[str] = set()

    def depth(fn: str, path: tuple[str, ...]) -> int:
        if fn in path:
            raise PilError(f"recursion through {fn}: no static stack bound")
        if fn not in own:
            external.add(fn)
            return 0
        return own[fn] + max((depth(c, (*path, fn)) for c in calls.get(fn, ())), default=0)

    return depth(entry, ()), tuple(sorted(external))


def build(program: str, opt: str, out: Path) -> Image:
    """Build the harness ``program`` (a :data:`PROGRAMS` key) at ``opt`` into ``out``.

    The target build uses the firmware's CPU flags with ``opt`` ("-O2" or "-Os"),
    ``-fstack-usage`` and ``-fcallgraph-info=su``; the host build is the same program
    with ``pil_host.c`` at ``-O2``, linked with glibc's libm and, where possible, with
    newlib's (module docstring).  Every psta file with ``-Werror``, the firmware's with
    the firmware's own flags (``-Werror`` included).
    """
    if program not in PROGRAMS:
        raise PilError(f"program {program!r}: allowed {sorted(PROGRAMS)}")
    if opt not in OPT_LEVELS:
        raise PilError(f"opt {opt!r}: allowed {OPT_LEVELS}")
    exe = tools()
    prog = PROGRAMS[program]
    tree = firmware_tree() if prog.firmware else None
    out.mkdir(parents=True, exist_ok=True)
    cross = [exe["arm-none-eabi-gcc"], *CPU_FLAGS, opt, *MATH_FLAGS, "-g",
             "-ffunction-sections", "-fdata-sections"]
    objs, host_objs, own = [], [], []
    for i, (role, flavour, src) in enumerate(_sources(prog, tree)):
        flags = _compile_flags(flavour, tree)
        obj = out / f"{i:02d}-{src.stem}.o"
        _run([*cross, "-fstack-usage", "-fcallgraph-info=su", *flags, "-c", str(src), "-o",
              str(obj)], out, f"cross-compiling {src.name}")
        hobj = out / f"{i:02d}-{src.stem}.host.o"
        _run([exe["cc"], *HOST_FLAGS, *flags, "-c", str(src), "-o", str(hobj)], out,
             f"compiling {src.name} for the host")
        objs.append(obj)
        host_objs.append(hobj)
        if role == "controller":
            own.append(obj)
    for src in (PIL_DIR / "pil_target.c", PIL_DIR / "startup.c", PIL_DIR / "pil_calib.S"):
        obj = out / f"target-{src.stem}.o"
        flags = [] if src.suffix == ".S" else ["-fstack-usage", "-fcallgraph-info=su",
                                               *_compile_flags("strict-c11", None)]
        _run([*cross, *flags, "-c", str(src), "-o", str(obj)], out,
             f"cross-compiling {src.name}")
        objs.append(obj)
    elf, host = out / f"{program}.elf", out / f"{program}.host"
    _run([*cross, "-nostartfiles", "--specs=nosys.specs", "-T", str(PIL_DIR / "link.ld"),
          "-Wl,--gc-sections", f"-Wl,-Map={elf}.map", *map(str, objs), "-lm", "-o", str(elf)],
         out, "linking the target image")
    hplat = out / "host-pil_host.o"
    _run([exe["cc"], "-O2", *_compile_flags("strict-c11", None), "-c",
          str(PIL_DIR / "pil_host.c"), "-o", str(hplat)], out, "compiling pil_host.c")
    _run([exe["cc"], *map(str, host_objs), str(hplat), "-lm", "-o", str(host)], out,
         "linking the host program")
    libm = _host_newlib_libm(exe["cc"])
    host_newlib = out / f"{program}.host-newlib" if libm else None
    if libm:
        _run([exe["cc"], *map(str, host_objs), str(hplat), *map(str, libm), "-lm", "-o",
              str(host_newlib)], out, "linking the host program with newlib's libm")
    stack, library = _stack_chain([o.with_suffix(".ci") for o in objs
                                   if o.with_suffix(".ci").is_file()], prog.entry)
    return Image(program, opt, elf, host, host_newlib, _flash_bytes(exe, elf),
                 _linked_bytes(Path(f"{elf}.map"), own), _symbol_bytes(exe, objs[1], prog.ram),
                 stack, library, _double_calls(exe, elf))


def _fma_flags() -> list[str] | None:
    """Flags that let the host fuse multiply-adds as the target's libm does (None: cannot)."""
    machine = platform.machine()
    if machine in ("aarch64", "arm64"):
        return []
    if machine == "x86_64":
        try:
            info = Path("/proc/cpuinfo").read_text()
        except OSError:
            return None
        return ["-mfma"] if re.search(r"^flags\s*:.*\bfma\b", info, re.M) else None
    return None


@functools.cache
def _host_newlib_libm(cc: str) -> tuple[Path, ...]:
    """:data:`NEWLIB_LIBM` compiled for the host once per process; empty without the source
    or FMA."""
    fma = _fma_flags()
    if fma is None or not NEWLIB_SOURCE.is_file():
        return ()
    out = Path(tempfile.mkdtemp(prefix="psta-newlib-libm-"))
    atexit.register(shutil.rmtree, out, ignore_errors=True)
    src = out / "src"
    wanted = {f"newlib/libm/{f}" for f in (*NEWLIB_LIBM, "common/fdlibm.h")}
    with tarfile.open(NEWLIB_SOURCE) as tar:
        for member in tar:
            rel = member.name.split("/", 1)[-1]
            if rel in wanted:
                member.name = rel
                tar.extract(member, src, filter="data")
    (src / "machine").mkdir(parents=True, exist_ok=True)
    # fdlibm.h reads the byte order from newlib's machine/ieeefp.h; the hosts are little endian
    (src / "machine" / "ieeefp.h").write_text("#define __IEEE_LITTLE_ENDIAN\n")
    objs = []
    for rel in NEWLIB_LIBM:
        obj = out / f"{Path(rel).stem}.o"
        _run([cc, "-O2", *fma, "-ffp-contract=fast", "-D_IEEE_LIBM", "-D__OBSOLETE_MATH=1",
              "-w", "-I", str(src), "-I", str(src / "newlib/libm/common"), "-c",
              str(src / "newlib/libm" / rel), "-o", str(obj)], out, f"compiling newlib's {rel}")
        objs.append(obj)
    return tuple(objs)


def _flash_bytes(exe: dict, elf: Path) -> int:
    text, data = _run([exe["arm-none-eabi-size"], str(elf)], elf.parent, "size").split(
        "\n")[1].split()[:2]
    return int(text) + int(data)


def _linked_bytes(map_file: Path, objects: list[Path]) -> int:
    """Bytes of code and constants the linker kept from ``objects`` (its map file)."""
    names = {str(o) for o in objects}
    sec = re.compile(r"^ (\.text\S*|\.rodata\S*)\s+0x[0-9a-f]+\s+(0x[0-9a-f]+)\s+(\S+)$"
                     r"|^ (\.text\S*|\.rodata\S*)\n\s+0x[0-9a-f]+\s+(0x[0-9a-f]+)\s+(\S+)$",
                     re.M)
    total = 0
    for m in sec.finditer(map_file.read_text()):
        size, obj = (m.group(2), m.group(3)) if m.group(1) else (m.group(5), m.group(6))
        if obj in names:
            total += int(size, 16)
    return total


def _symbol_bytes(exe: dict, obj: Path, names: tuple[str, ...]) -> int:
    """Total size of the named data symbols of ``obj`` (``nm -S``), bytes."""
    sizes = {}
    for line in _run([exe["arm-none-eabi-nm"], "-S", str(obj)], obj.parent, "nm").splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "bBdD":
            sizes[parts[3]] = int(parts[1], 16)
    missing = [n for n in names if n not in sizes]
    if missing:
        raise PilError(f"{obj.name}: no data symbol {', '.join(missing)}")
    return sum(sizes[n] for n in names)


def _double_calls(exe: dict, elf: Path) -> tuple[str, ...]:
    nm = _run([exe["arm-none-eabi-nm"], str(elf)], elf.parent, "nm")
    return tuple(sorted({line.split()[-1] for line in nm.splitlines()
                         if line.split()[-1].startswith("__aeabi_d")}))


class Flight(NamedTuple):
    """Recorded inputs of one replay: the period, the records and a parameter image."""

    dt: float  #: control period, s
    rows: np.ndarray  #: (n, 28) float32, :data:`INPUT_FIELDS` in order
    params: bytes = b""  #: the controller's parameter image (``bytes(c_params(...))``)

    @classmethod
    def pack(cls, dt: float, t, p, v, q, w, ref, params: bytes = b"") -> Flight:
        """A flight from arrays over the steps: ``t`` (n,) s; ``p``, ``v`` (n, 3) m, m/s,
        world; ``q`` (n, 4) body -> world ``(w, x, y, z)``; ``w`` (n, 3) rad/s, body; ``ref``
        a :class:`~psta.core.types.Reference` of (n, ...) arrays."""
        cols = dict(t=t, p=p, v=v, q=q, w=w, ref_p=ref.p, ref_v=ref.v, ref_a=ref.a,
                    ref_j=ref.j, ref_yaw=ref.yaw, ref_yaw_rate=ref.yaw_rate)
        n = len(np.asarray(t))
        rows = np.concatenate([np.asarray(cols[name], np.float64).reshape(n, width)
                               for name, width in INPUT_FIELDS], axis=1).astype(np.float32)
        return cls(float(dt), rows, bytes(params))


class Replay(NamedTuple):
    """What one program returned for a flight (per step)."""

    u: np.ndarray  #: (n, 8) float32 outputs (the adapter names them)
    flags: np.ndarray  #: (n,) uint32
    instructions: np.ndarray | None  #: (n,) int, instructions of the step call (target only)
    stack_bytes: np.ndarray | None  #: (n,) int, stack of the step call, bytes (target only)


def write_flight(path: Path, flight: Flight) -> None:
    """The harness's input file (format in ``firmware/pil/pil.h``)."""
    n, width = flight.rows.shape
    if width != sum(w for _, w in INPUT_FIELDS):
        raise PilError(f"flight rows: {width} columns; allowed: {sum(w for _, w in INPUT_FIELDS)}")
    head = b"PSTAPIL1" + struct.pack("<IIfI", n, width, flight.dt, len(flight.params))
    path.write_bytes(head + flight.params + np.ascontiguousarray(flight.rows, "<f4").tobytes())


def read_replay(path: Path) -> Replay:
    """Parse ``pil_out.bin``; on the target, convert ticks to instructions (module docstring)."""
    data = path.read_bytes()
    magic, n, n_out, counted, *cal = _OUT_HEAD.unpack_from(data)
    if magic != b"PSTAPILO" or n_out != OUTPUT_FIELDS:
        raise PilError(f"{path}: not a harness output file")
    words = np.frombuffer(data, "<u4", offset=_OUT_HEAD.size).reshape(n, _OUT_WORDS)
    u, flags = words[:, :OUTPUT_FIELDS].view("<f4").copy(), words[:, OUTPUT_FIELDS].copy()
    if not counted:
        return Replay(u, flags, None, None)
    count = lambda ticks: np.rint(np.asarray(ticks, float) / TICKS_PER_INSTRUCTION).astype(int)  # noqa: E731
    nop, short, long_, loop_span, nop_stack = cal
    if count(long_) - count(short) != 2 * loop_span:
        raise PilError(f"SysTick did not count instructions: the calibration loops differ by "
                       f"{(long_ - short) / TICKS_PER_INSTRUCTION:.3f} instructions at "
                       f"{TICKS_PER_INSTRUCTION:.3f} ticks each, expected {2 * loop_span}")
    instructions = count(words[:, OUTPUT_FIELDS + 1]) - count(nop) + 1  # pil_nop is one bx lr
    stack = words[:, OUTPUT_FIELDS + 2].astype(int) - int(nop_stack)
    return Replay(u, flags, instructions, stack)


def qemu_command(elf: Path) -> list[str]:
    """QEMU on the STM32F405 board with semihosting and the instruction-counting clock."""
    return [tools()["qemu-system-arm"], "-M", MACHINE, "-nographic", "-monitor", "none",
            "-serial", "none", "-semihosting-config", "enable=on,target=native",
            "-icount", f"shift={ICOUNT_SHIFT},align=off,sleep=off", "-kernel", str(elf)]


#: Where :func:`replay` runs a program.
RUNNERS = ("qemu", "host-newlib", "host-glibc")


def replay(image: Image, flight: Flight, workdir: Path, on: str = "qemu",
           timeout_s: float = 300.0) -> Replay:
    """Run ``flight`` through ``image`` in ``workdir``: on QEMU, or on the host with newlib's
    or glibc's libm (:data:`RUNNERS`)."""
    if on not in RUNNERS:
        raise PilError(f"on {on!r}: allowed {RUNNERS}")
    if on == "host-newlib" and image.host_newlib is None:
        raise PilUnavailableError(f"no host build with newlib's libm (needs {NEWLIB_SOURCE}, "
                                  "Debian's newlib-source, and a host with FMA)")
    workdir.mkdir(parents=True, exist_ok=True)
    write_flight(workdir / "pil_in.bin", flight)
    (workdir / "pil_out.bin").unlink(missing_ok=True)
    cmd = {"qemu": lambda: qemu_command(image.elf), "host-glibc": lambda: [str(image.host)],
           "host-newlib": lambda: [str(image.host_newlib)]}[on]()
    try:
        res = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True,
                             timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        raise PilError(f"{image.program} on {on}: no exit within {timeout_s} s") from exc
    if res.returncode != 0:
        raise PilError(f"{image.program} on {on}: exit {res.returncode}: "
                       f"{res.stdout}{res.stderr}".strip())
    return read_replay(workdir / "pil_out.bin")


def ulp_distance(a, b) -> np.ndarray:
    """Units in the last place between float32 arrays (0: bit for bit; NaN = NaN is 0)."""
    def ordered(x):
        i = np.asarray(x, np.float32).view(np.int32).astype(np.int64)
        return np.where(i < 0, -(i & 0x7FFFFFFF), i)

    a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
    d = np.abs(ordered(a) - ordered(b))
    return np.where(np.isnan(a) & np.isnan(b), 0, d)


class Profile(NamedTuple):
    """Where the counted calls spent their instructions (:func:`profile`)."""

    steps: int
    functions: dict[str, int]  #: instructions per function symbol, all steps together
    lines: dict[str, int]  #: instructions per source line (``file:line``, inlined code at its
    #: own line), all steps together


def profile(image: Image, flight: Flight, workdir: Path) -> Profile:
    """Instruction profile of the counted calls over ``flight`` (keep it a few steps long).

    QEMU runs one instruction per translation block (``-singlestep``) and logs each
    block it executes (``-d exec,nochain``) with its program counter and symbol; the
    instructions between the entry to ``pil_adapter_run`` and the return to ``timed``
    are counted per symbol and, through ``addr2line -i``, per source line.
    """
    workdir.mkdir(parents=True, exist_ok=True)
    write_flight(workdir / "pil_in.bin", flight)
    cmd = [*qemu_command(image.elf), "-singlestep", "-d", "exec,nochain", "-D", "/dev/stderr"]
    functions: dict[str, int] = {}
    pcs: dict[int, int] = {}
    inside, previous = False, ""
    trace = re.compile(r"^Trace \d+: \S+ \[[0-9a-f]+/([0-9a-f]+)/[^\]]*\] ?(\S*)")
    with subprocess.Popen(cmd, cwd=workdir, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True) as proc:
        for line in proc.stderr:
            m = trace.match(line)
            if not m:
                continue
            symbol = m.group(2)
            if symbol == "pil_adapter_run" and previous == "timed":
                inside = True
            elif symbol == "timed" and previous != "timed":
                inside = False
            previous = symbol
            if inside:
                functions[symbol] = functions.get(symbol, 0) + 1
                pc = int(m.group(1), 16)
                pcs[pc] = pcs.get(pc, 0) + 1
    if proc.returncode != 0:
        raise PilError(f"profiling {image.program} on QEMU: exit {proc.returncode}")
    lines: dict[str, int] = {}
    if pcs:
        order = sorted(pcs)
        out = _run([tools()["arm-none-eabi-addr2line"], "-e", str(image.elf), "-s",
                    *(hex(pc) for pc in order)], workdir, "addr2line").splitlines()
        for pc, where in zip(order, out, strict=True):
            lines[where] = lines.get(where, 0) + pcs[pc]
    return Profile(len(flight.rows), functions, lines)
