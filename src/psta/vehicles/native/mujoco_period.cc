// One control period of MuJoCo as an XLA FFI call (psta.vehicles.mujoco_ffi).
//
// The host half of psta.vehicles.manipulator.ManipulatorPlant.advance, for
// programs that keep the whole closed loop compiled: set the state, then for
// each of the period's n MuJoCo steps write that step's rotor thrusts (N) and
// servo set points (rad) to their actuators and the base's external wrench
// (force N world, moment N m body, rotated to world at the step's current
// attitude as MuJoCo's xfrc_applied expects), and call mj_step.  Non-finite
// inputs or a MuJoCo warning that it reset or ignored something give an
// all-NaN state, as ManipulatorPlant._failed does.  It also copies the
// period's log row into a host array, so that the program's loop touches no
// large buffer (XLA:CPU then runs the loop body's kernels one after the other
// instead of handing them to its thread pool).
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include "mujoco/mujoco.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

bool AllFinite(const double* x, int64_t n) {
  for (int64_t i = 0; i < n; ++i) {
    if (!std::isfinite(x[i])) return false;
  }
  return true;
}

// handles: [mjModel*, mjData*, log row buffer (double*, or 0), its number of rows].
ffi::Error Period(ffi::Buffer<ffi::S64> handles, ffi::Buffer<ffi::F64> t0,
                  ffi::Buffer<ffi::F64> qpos, ffi::Buffer<ffi::F64> qvel,
                  ffi::Buffer<ffi::F64> thrust, ffi::Buffer<ffi::F64> setpoint,
                  ffi::Buffer<ffi::F64> wrench, ffi::Buffer<ffi::F64> row,
                  ffi::Buffer<ffi::S64> index, ffi::ResultBuffer<ffi::F64> qpos_out,
                  ffi::ResultBuffer<ffi::F64> qvel_out, ffi::Span<const int64_t> thrust_act,
                  ffi::Span<const int64_t> setpoint_act, int64_t body, int64_t quat_adr,
                  int64_t bad_warnings) {
  if (handles.element_count() != 4) {
    return ffi::Error::InvalidArgument("mujoco_period: handles must be [model, data, log, rows]");
  }
  const int64_t* h = handles.typed_data();
  if (!h[0] || !h[1]) return ffi::Error::InvalidArgument("mujoco_period: null model or data");
  const mjModel* m = reinterpret_cast<const mjModel*>(h[0]);
  mjData* d = reinterpret_cast<mjData*>(h[1]);
  const int64_t nq = m->nq, nv = m->nv;
  const int64_t na = thrust_act.size(), ns = setpoint_act.size();
  const int64_t n = na ? thrust.element_count() / na : 0;
  if (qpos.element_count() != nq || qvel.element_count() != nv || !na ||
      thrust.element_count() != n * na || setpoint.element_count() != n * ns ||
      wrench.element_count() != 6 * n) {
    return ffi::Error::InvalidArgument("mujoco_period: buffer sizes do not match the model");
  }
  // the log row of this period, into the host's (rows, row size) array
  const int64_t k = index.typed_data()[0], m_row = row.element_count();
  if (h[2] && k >= 0 && k < h[3]) {
    std::memcpy(reinterpret_cast<double*>(h[2]) + k * m_row, row.typed_data(),
                sizeof(double) * m_row);
  }
  double* q1 = qpos_out->typed_data();
  double* v1 = qvel_out->typed_data();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  if (!(AllFinite(qpos.typed_data(), nq) && AllFinite(qvel.typed_data(), nv) &&
        AllFinite(thrust.typed_data(), n * na) && AllFinite(setpoint.typed_data(), n * ns) &&
        AllFinite(wrench.typed_data(), 6 * n))) {
    for (int64_t i = 0; i < nq; ++i) q1[i] = nan;
    for (int64_t i = 0; i < nv; ++i) v1[i] = nan;
    return ffi::Error::Success();
  }
  for (int w = 0; w < mjNWARNING; ++w) {
    if (bad_warnings & (int64_t{1} << w)) d->warning[w].number = 0;
  }
  d->time = t0.typed_data()[0];
  std::memcpy(d->qpos, qpos.typed_data(), sizeof(double) * nq);
  std::memcpy(d->qvel, qvel.typed_data(), sizeof(double) * nv);
  mju_zero(d->ctrl, m->nu);
  mju_zero(d->qfrc_applied, nv);
  mju_zero(d->xfrc_applied, 6 * m->nbody);
  double* xfrc = d->xfrc_applied + 6 * body;
  for (int64_t i = 0; i < n; ++i) {
    for (int64_t j = 0; j < na; ++j) d->ctrl[thrust_act[j]] = thrust.typed_data()[i * na + j];
    for (int64_t j = 0; j < ns; ++j) {
      d->ctrl[setpoint_act[j]] = setpoint.typed_data()[i * ns + j];
    }
    const double* w = wrench.typed_data() + 6 * i;
    double R[9];
    mju_quat2Mat(R, d->qpos + quat_adr);
    mju_copy3(xfrc, w);
    mju_mulMatVec3(xfrc + 3, R, w + 3);
    mj_step(m, d);
  }
  bool bad = false;
  for (int w = 0; w < mjNWARNING; ++w) {
    if ((bad_warnings & (int64_t{1} << w)) && d->warning[w].number) bad = true;
  }
  for (int64_t i = 0; i < nq; ++i) q1[i] = bad ? nan : d->qpos[i];
  for (int64_t i = 0; i < nv; ++i) v1[i] = bad ? nan : d->qvel[i];
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(PstaMujocoPeriod, Period,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::S64>>()  // handles
                                  .Arg<ffi::Buffer<ffi::F64>>()  // t0
                                  .Arg<ffi::Buffer<ffi::F64>>()  // qpos
                                  .Arg<ffi::Buffer<ffi::F64>>()  // qvel
                                  .Arg<ffi::Buffer<ffi::F64>>()  // thrust (n, na)
                                  .Arg<ffi::Buffer<ffi::F64>>()  // setpoint (n, ns)
                                  .Arg<ffi::Buffer<ffi::F64>>()  // wrench (n, 6)
                                  .Arg<ffi::Buffer<ffi::F64>>()  // log row
                                  .Arg<ffi::Buffer<ffi::S64>>()  // its index
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Attr<ffi::Span<const int64_t>>("thrust_act")
                                  .Attr<ffi::Span<const int64_t>>("setpoint_act")
                                  .Attr<int64_t>("body")
                                  .Attr<int64_t>("quat_adr")
                                  .Attr<int64_t>("bad_warnings"));
