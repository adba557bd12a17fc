"""Relative pose error with ``evo`` on the exported TUM files.

The computation of ``evo_rpe tum reference.tum NAME/trajectory.tum
--pose_relation trans_part --delta D --delta_unit f``: translation part,
consecutive pairs ``delta`` frames apart (``all_pairs = False``), on the
*positions* of the two files: their orientations are set to the identity
before evo runs.  The reference has no roll and pitch, so with full poses a
15 deg tilt would rotate a 1.9 m displacement by 15 deg and the "error" would
be the tilt, not the tracking; on positions the RPE over ``delta`` is
``|e(t + delta) - e(t)|`` with ``e = p - p_d``.  The delta is given in
seconds and converted to frames at the log rate; the default 1 s is stated
in ``metrics.json`` as ``rpe_delta_s``.
"""

from __future__ import annotations

import numpy as np


def translation_rpe(reference_tum, estimate_tum, delta_s: float = 1.0, window=None) -> dict:
    """``{"rpe_trans_rmse_m", "rpe_trans_max_m", "rpe_trans_mean_m", "rpe_delta_s"}``.

    ``window = (t0, t1)`` restricts both trajectories to that time span first.
    """
    return translation_rpes(reference_tum, estimate_tum, [window], delta_s)[0]


def translation_rpes(reference_tum, estimate_tum, windows, delta_s: float = 1.0) -> list[dict]:
    """:func:`translation_rpe` of each window in ``windows`` (None: the whole files), the
    two files read once."""
    from evo.tools import file_interface

    ref, est = (file_interface.read_tum_trajectory_file(str(p))
                for p in (reference_tum, estimate_tum))
    return [_rpe(ref, est, delta_s, w) for w in windows]


def _rpe(ref_file, est_file, delta_s: float, window) -> dict:
    """:func:`translation_rpe` of the trajectories evo read from the two files."""
    from evo.core import metrics, sync
    from evo.core.trajectory import PoseTrajectory3D

    def positions(tr):
        n = len(tr.timestamps)
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        # the poses evo would make from these (identity rotations), made at once: evo builds
        # them one by one from the quaternions, most of an RPE's time
        poses = np.tile(np.eye(4), (n, 1, 1))
        poses[:, :3, 3] = tr.positions_xyz
        return PoseTrajectory3D(tr.positions_xyz, quat, tr.timestamps, poses_se3=list(poses))

    ref, est = positions(ref_file), positions(est_file)
    if window is not None:
        for tr in (ref, est):
            keep = np.flatnonzero((tr.timestamps >= window[0] - 1e-9)
                                  & (tr.timestamps <= window[1] + 1e-9))
            tr.reduce_to_ids(keep)
    ref, est = sync.associate_trajectories(ref, est)
    dt = float(np.median(np.diff(ref.timestamps)))
    span = float(ref.timestamps[-1] - ref.timestamps[0])
    frames = max(int(round(min(delta_s, span / 4.0) / dt)), 1)  # short windows: span / 4
    rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=frames,
                      delta_unit=metrics.Unit.frames, all_pairs=False)
    rpe.process_data((ref, est))
    stats = rpe.get_all_statistics()
    return {"rpe_trans_rmse_m": float(stats["rmse"]), "rpe_trans_max_m": float(stats["max"]),
            "rpe_trans_mean_m": float(stats["mean"]), "rpe_delta_s": frames * dt}
