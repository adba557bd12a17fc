"""Offscreen rendering of MuJoCo runs: frames, an MP4 video and a PNG still.

A run is replayed from its logged configurations: each frame sets ``qpos``
(base position and attitude, arm joint angles), runs the kinematics and
renders one camera: by default ``"path"``, a fixed camera that frames the
whole logged path (:func:`path_camera`), with the path flown so far drawn as
a trail; or any named camera of the model (``"track"`` follows the vehicle,
``"overview"`` is fixed and turns towards it).  No physics is stepped here.

OpenGL back end.  MuJoCo chooses its back end from ``MUJOCO_GL`` when the
``mujoco`` package is first imported, so :func:`select_gl_backend` runs before
that import in every psta module that imports ``mujoco``: a ``MUJOCO_GL``
set by the user is kept; otherwise ``egl`` is used when an EGL device display
can be initialised (probed with :mod:`ctypes`, without PyOpenGL), else
``osmesa`` when ``libOSMesa`` is present, else ``egl`` (rendering then fails
with MuJoCo's error).  The Debian packages ``libegl1``, ``libgl1-mesa-dri``
and ``libosmesa6`` (``scripts/setup-system.sh``) provide both back ends.

Videos are written with ``imageio`` + ``imageio-ffmpeg`` (H.264, yuv420p);
every output is written to a temporary sibling and renamed (atomic).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import itertools
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

_EGL_PLATFORM_DEVICE_EXT = 0x313F


def _egl_device_display_works() -> bool:
    """Whether an EGL device display can be initialised (what MuJoCo's EGL back end needs)."""
    try:
        lib = ctypes.CDLL("libEGL.so.1")
    except OSError:
        return False
    try:
        get_proc = lib.eglGetProcAddress
        get_proc.restype, get_proc.argtypes = ctypes.c_void_p, [ctypes.c_char_p]
        query_ptr = get_proc(b"eglQueryDevicesEXT")
        display_ptr = get_proc(b"eglGetPlatformDisplayEXT")
        if not query_ptr or not display_ptr:
            return False
        query = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
                                 ctypes.POINTER(ctypes.c_int))(query_ptr)
        get_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p,
                                       ctypes.c_void_p)(display_ptr)
        initialize, terminate = lib.eglInitialize, lib.eglTerminate
        initialize.restype = ctypes.c_uint
        initialize.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int),
                               ctypes.POINTER(ctypes.c_int)]
        terminate.restype, terminate.argtypes = ctypes.c_uint, [ctypes.c_void_p]
        devices, count = (ctypes.c_void_p * 8)(), ctypes.c_int(0)
        if not query(8, devices, ctypes.byref(count)):
            return False
        major, minor = ctypes.c_int(0), ctypes.c_int(0)
        for i in range(count.value):
            display = get_display(_EGL_PLATFORM_DEVICE_EXT, devices[i], None)
            if display and initialize(display, ctypes.byref(major), ctypes.byref(minor)):
                terminate(display)
                return True
    except (AttributeError, OSError, TypeError):
        return False
    return False


def _osmesa_present() -> bool:
    if ctypes.util.find_library("OSMesa"):
        return True
    for name in ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"):
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return False


def select_gl_backend() -> str:
    """Set ``MUJOCO_GL`` before ``mujoco`` is imported (module docstring) and return it.

    Returns
    -------
    str
        The back end in effect: the user's ``MUJOCO_GL``, else ``"egl"`` or
        ``"osmesa"``; ``""`` when ``mujoco`` was imported before any choice
        was made (its back end is then whatever it picked and cannot change).
    """
    chosen = os.environ.get("MUJOCO_GL")
    if chosen is not None:
        return chosen
    if "mujoco" in sys.modules:
        return ""
    backend = "egl" if _egl_device_display_works() else (
        "osmesa" if _osmesa_present() else "egl")
    os.environ["MUJOCO_GL"] = backend
    return backend


GL_BACKEND = select_gl_backend()

from psta._extras import require  # noqa: E402
from psta.atomic import atomic_path  # noqa: E402

mujoco = require("mujoco", "psta's MuJoCo rendering")  # after the back-end choice on purpose


class RenderUnavailableError(ValueError):
    """MuJoCo cannot render offscreen with the OpenGL back end in effect (the message says
    which, and what to set)."""


def check_offscreen() -> None:
    """Render one 8 x 8 frame of an empty model, as a run's video would be rendered;
    :class:`RenderUnavailableError` naming ``MUJOCO_GL`` and its alternatives when MuJoCo
    cannot (no display for ``glfw``, no EGL device, no ``libOSMesa``)."""
    try:
        with warnings.catch_warnings():  # the back end's own warnings: the error says it
            warnings.simplefilter("ignore")
            model = mujoco.MjModel.from_xml_string("<mujoco/>")
            with mujoco.Renderer(model, height=8, width=8) as renderer:
                renderer.update_scene(mujoco.MjData(model))
                renderer.render()
    except Exception as exc:  # MuJoCo's FatalError, or the back end's own error
        raise RenderUnavailableError(
            f"MuJoCo cannot render offscreen with MUJOCO_GL={GL_BACKEND or '(its own)'!r}: "
            f"{exc}; set MUJOCO_GL=egl (an EGL device) or MUJOCO_GL=osmesa (libOSMesa, "
            "scripts/setup-system.sh installs both), or leave it unset for psta to choose"
            ) from exc


#: view direction of the ``"path"`` camera: azimuth and elevation, deg (MuJoCo's free camera)
PATH_VIEW_DEG = (-135.0, -30.0)
TRAIL_RGBA = (0.85, 0.1, 0.1, 1.0)  #: colour of the trail of the path flown
TRAIL_WIDTH = 0.003  #: trail width per metre of camera distance (about 2 px at 640 x 480)
VEHICLE_EXTENT_M = 0.5  #: room the vehicle and its arm need around the path, m
MAX_TRAIL_SEGMENTS = 400  #: the trail is subsampled to at most this many segments


def path_camera(model, points: np.ndarray, margin: float = 1.05):
    """A fixed free camera that sees every one of ``points`` (n, 3), m, world.

    It looks at the centre of their bounding box along :data:`PATH_VIEW_DEG`,
    from the distance at which the bounding sphere (the box's half diagonal plus
    half of :data:`VEHICLE_EXTENT_M`, times ``margin``: radius ``r``) fills the
    vertical field of view ``fovy`` of the model:
    :math:`d = r / \\sin(\\mathrm{fovy}/2)`.
    """
    pts = np.asarray(points, float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    radius = (0.5 * float(np.linalg.norm(hi - lo)) + 0.5 * VEHICLE_EXTENT_M) * margin
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = 0.5 * (lo + hi)
    cam.azimuth, cam.elevation = PATH_VIEW_DEG
    cam.distance = radius / np.sin(np.deg2rad(model.vis.global_.fovy) / 2.0)
    return cam


def _add_trail(scene, trail: np.ndarray, width: float) -> None:
    """Append the polyline ``trail`` (k, 3), subsampled to :data:`MAX_TRAIL_SEGMENTS`, to
    ``scene`` as capsules of diameter ``width`` (m), as many as fit."""
    step = max(1, -(-(len(trail) - 1) // MAX_TRAIL_SEGMENTS))
    trail = np.vstack([trail[:-1:step], trail[-1:]]) if len(trail) > 1 else trail
    for a, b in itertools.pairwise(trail):
        if scene.ngeom >= scene.maxgeom:
            return
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3),
                            np.eye(3).ravel(), np.asarray(TRAIL_RGBA, np.float32))
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, width, a, b)
        scene.ngeom += 1


def replay_qpos(plant, p, R, q_arm=None, t=None) -> np.ndarray:
    """Model configurations ``(n, nq)`` of a ``ManipulatorPlant`` from logged poses and angles.

    Parameters
    ----------
    plant : ManipulatorPlant
        Its model and arm schedule.
    p : (n, 3) array_like
        Base position, m, world.
    R : (n, 3, 3) array_like
        Base attitude, body -> world.
    q_arm : (n, 6) array_like, optional
        Arm joint angles j1..j6, rad; default: the plant's set points at ``t``.
    t : (n,) array_like, optional
        Log times, s (needed when ``q_arm`` is not given).
    """
    p, R = np.atleast_2d(np.asarray(p, dtype=float)), np.asarray(R, dtype=float)
    R = R.reshape(-1, 3, 3)
    if q_arm is None:
        if t is None:
            raise ValueError("replay_qpos needs q_arm (rad) or t (s) for the arm set points")
        q_arm = plant.arm_setpoint(np.atleast_1d(np.asarray(t, dtype=float)))
    q_arm = np.atleast_2d(np.asarray(q_arm, dtype=float))
    out = np.tile(np.asarray(plant.model.qpos0, dtype=float), (len(p), 1))
    quat = np.zeros(4)
    for k in range(len(p)):
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R[k]).reshape(9))
        out[k, 0:3], out[k, 3:7] = p[k], quat
        out[k, plant.arm_qpos_adr] = q_arm[k]
    return out


def render_frames(model, qpos: np.ndarray, *, width: int = 640, height: int = 480,
                  camera="track", trails: Sequence[np.ndarray] | None = None
                  ) -> list[np.ndarray]:
    """Render one frame per configuration.

    Parameters
    ----------
    model : mujoco.MjModel
        The model (e.g. ``ManipulatorPlant.model``).
    qpos : (n, nq) array_like
        Configurations to show: for the manipulator, base position (m, world),
        attitude quaternion ``(w, x, y, z)`` (body -> world) and the six arm
        joint angles (rad); see :func:`replay_qpos`.
    width, height : int
        Frame size, pixels; at most the model's offscreen buffer
        (``visual/global offwidth x offheight``).
    camera : str or mujoco.MjvCamera
        Name of a camera of the model (``"track"`` follows the vehicle,
        ``"overview"`` is fixed in the world and turns towards it), or a free
        camera (:func:`path_camera`).
    trails : sequence of (k, 3) arrays, optional
        One polyline per frame (m, world), drawn as a trail (e.g. the path flown
        up to that frame).

    Returns
    -------
    list of (height, width, 3) uint8 arrays
        RGB frames.
    """
    qpos = np.atleast_2d(np.asarray(qpos, dtype=float))
    if qpos.shape[1] != model.nq:
        raise ValueError(f"render: qpos must have {model.nq} columns, got shape {qpos.shape}")
    if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
        raise ValueError(f"render: {width}x{height} exceeds the model's offscreen buffer "
                         f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}")
    if trails is not None and len(trails) != len(qpos):
        raise ValueError(f"render: trails must have one polyline per frame ({len(qpos)}), "
                         f"got {len(trails)}")
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, height=height, width=width)
    frames = []
    try:
        for i, q in enumerate(qpos):
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_camlight(model, data)
            renderer.update_scene(data, camera=camera)
            if trails is not None:
                width = TRAIL_WIDTH * (camera.distance if isinstance(camera, mujoco.MjvCamera)
                                       else 4.0)  # a named camera: as from 4 m
                _add_trail(renderer.scene, np.asarray(trails[i], float).reshape(-1, 3), width)
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    return frames


def frame_times(t: np.ndarray, fps: float) -> np.ndarray:
    """Indices into the log times ``t`` (s) nearest to a ``fps`` frame clock from ``t[0]``."""
    t = np.asarray(t, dtype=float)
    clock = np.arange(t[0], t[-1] + 0.5 / fps, 1.0 / fps)
    idx = np.clip(np.searchsorted(t, clock), 0, len(t) - 1)
    prev = np.clip(idx - 1, 0, len(t) - 1)
    return np.where(np.abs(t[prev] - clock) <= np.abs(t[idx] - clock), prev, idx)


def write_video(path, frames: Sequence[np.ndarray], fps: float = 30.0) -> Path:
    """Write RGB ``frames`` as an H.264 MP4 at ``fps`` frames per second (atomic).

    Frame sizes should be multiples of 16 pixels (else ffmpeg resizes them).
    """
    import warnings

    import imageio.v2 as imageio

    path = Path(path)
    # imageio starts ffmpeg with subprocess, whose fork is followed by an exec at once;
    # JAX's at-fork warning (a deadlock of a forked child that keeps running Python) does
    # not apply to it, so it is silenced around the writer and only there
    with atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called",
                                category=RuntimeWarning)
        writer = imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=float(fps),
                                    codec="libx264", pixelformat="yuv420p", quality=7,
                                    macro_block_size=16, ffmpeg_log_level="error")
        try:
            for frame in frames:
                writer.append_data(np.asarray(frame, dtype=np.uint8))
        finally:
            writer.close()
    return path


def write_still(path, frame: np.ndarray) -> Path:
    """Write one RGB frame as a PNG (atomic)."""
    import imageio.v3 as iio

    path = Path(path)
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, np.asarray(frame, dtype=np.uint8), extension=".png")
    return path


def render_run(plant, t, p, R, q_arm=None, *, video_path=None, still_path=None,
               fps: float = 30.0, width: int = 640, height: int = 480, camera: str = "path",
               still_time: float | None = None) -> dict:
    """Replay a logged run of a ``ManipulatorPlant`` as an MP4 and/or a PNG still.

    Parameters
    ----------
    plant : ManipulatorPlant
        The plant the run used (its model and arm schedule).
    t : (n,) array_like
        Log times, s.
    p : (n, 3) array_like
        Base position (the base body origin), m, world.
    R : (n, 3, 3) array_like
        Base attitude, body -> world.
    q_arm : (n, 6) array_like, optional
        Arm joint angles, rad; default: the plant's commanded set points at
        ``t`` (the servo errors, about 0.01 rad, are not visible).
    video_path, still_path : path, optional
        Outputs to write (MP4, PNG).
    fps : float
        Video frame rate, frames/s; frames are the log samples nearest to it.
    width, height : int
        Frame size, pixels.
    camera : str
        ``"path"`` (default): a fixed camera framing the whole path
        (:func:`path_camera`), the path flown so far drawn as a trail; or a
        camera name of the model.
    still_time : float, optional
        Time of the still, s (default: the middle of the run).

    Returns
    -------
    dict
        ``{"video": Path | None, "still": Path | None, "frames": int}``.
    """
    t = np.asarray(t, dtype=float)
    p = np.asarray(p, dtype=float)
    on_path = camera == "path"
    cam = path_camera(plant.model, p) if on_path else camera
    out = {"video": None, "still": None, "frames": 0}
    if video_path is not None:
        idx = frame_times(t, fps)
        qpos = replay_qpos(plant, p[idx], np.asarray(R)[idx],
                           None if q_arm is None else np.asarray(q_arm)[idx], t[idx])
        trails = [p[idx[:i + 1]] for i in range(len(idx))] if on_path else None
        frames = render_frames(plant.model, qpos, width=width, height=height, camera=cam,
                               trails=trails)
        out["video"], out["frames"] = write_video(video_path, frames, fps), len(frames)
    if still_path is not None:
        ts = 0.5 * (t[0] + t[-1]) if still_time is None else float(still_time)
        k = int(np.argmin(np.abs(t - ts)))
        qpos = replay_qpos(plant, p[k:k + 1], np.asarray(R)[k:k + 1],
                           None if q_arm is None else np.asarray(q_arm)[k:k + 1], t[k:k + 1])
        frame = render_frames(plant.model, qpos, width=width, height=height, camera=cam,
                              trails=[p[:k + 1]] if on_path else None)[0]
        out["still"] = write_still(still_path, frame)
    return out
