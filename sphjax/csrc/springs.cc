// The platelet springs of sphjax.platelets as one loop over the platelet pairs (sphjax.native).
//
// The same arithmetic as the XLA pass (platelets.platelet_fns.forces), pair by pair: the
// adhesion and aggregation springs of paper Eqs. 6-7 with their activation rules, hard
// cutoffs or tapers of width w (platelets.taper). The pairs index the platelet subset
// (padded with its size); particle_of maps them to particle indices. The lists are small (a
// few thousand pairs), so one thread does them all.
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;
using F64 = ffi::Buffer<ffi::F64>;
using S32 = ffi::Buffer<ffi::S32>;

namespace {

constexpr int32_t kFluid = 0;  // sphjax.state.FLUID

inline double wrap(double dr, double period, bool periodic) {
  return periodic ? dr - period * std::nearbyint(dr / period) : dr;
}

// phi(r), the indicator of r <= d tapered over width w > 0 (platelets.taper): 1 for
// r <= d - w, S(u) = u^2 (3 - 2 u) with u = (d - r) / w on the edge, 0 for r >= d; w = 0
// gives the hard indicator
inline double taper(double r, double d, double width) {
  if (!(width > 0.0)) return r <= d ? 1.0 : 0.0;
  const double u = std::clamp((d - r) / width, 0.0, 1.0);
  return u * u * (3.0 - 2.0 * u);
}

ffi::Error SpringsImpl(F64 x, S32 kind, F64 act, S32 particle_of, S32 is_wall, S32 ii, S32 jj,
                       F64 spring_params, ffi::ResultBuffer<ffi::F64> acc_out,
                       ffi::ResultBuffer<ffi::F64> act_out, int64_t periodic_x,
                       int64_t periodic_y, double period_x, double period_y) {
  if (spring_params.element_count() != 6)
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "springs: 6 parameters expected");
  const double *px = x.typed_data(), *pa = act.typed_data(), *p = spring_params.typed_data();
  const int32_t *k = kind.typed_data(), *g = particle_of.typed_data(), *wl = is_wall.typed_data();
  const int32_t *i = ii.typed_data(), *j = jj.typed_data();
  const double K_ad = p[0], K_ag = p[1], d_ad = p[2], d_ag = p[3], r0 = p[4], w = p[5];
  const int64_t n = act.element_count(), subset = particle_of.element_count() - 1;
  double* acc = acc_out->typed_data();
  double* out = act_out->typed_data();
  std::fill(acc, acc + 2 * n, 0.0);
  std::copy(pa, pa + n, out);
  for (int64_t e = 0; e < ii.element_count(); ++e) {
    const int32_t si = i[e], sj = j[e];
    if (si >= subset || sj >= subset) continue;  // padding: every term is zero
    const int64_t a = g[si], b = g[sj];
    const bool wall_a = wl[si], wall_b = wl[sj];
    const double dx = wrap(px[2 * b] - px[2 * a], period_x, periodic_x);
    const double dy = wrap(px[2 * b + 1] - px[2 * a + 1], period_y, periodic_y);
    const double r2 = dx * dx + dy * dy, r = r2 > 0.0 ? std::sqrt(r2) : 0.0;
    const double rr = r > 0.0 ? r : 1.0;
    const bool live_a = k[a] == kFluid, live_b = k[b] == kFluid;
    const double act_a = pa[a], act_b = pa[b];
    const double s_ad = taper(r, d_ad, w), s_ag = taper(r, d_ag, w);
    const bool adhesive = wall_a != wall_b;  // exactly one end is the injured wall
    const bool gate = adhesive ? (wall_a ? live_b : live_a) : (live_a && live_b);
    if (!gate) continue;
    const double either = 1.0 - (1.0 - act_a) * (1.0 - act_b);
    const double spring = adhesive ? K_ad * s_ad : K_ag * s_ag * either;
    const double fx = spring * (r - r0) * (dx / rr), fy = spring * (r - r0) * (dy / rr);
    if (!wall_a) {
      acc[2 * a] += fx;
      acc[2 * a + 1] += fy;
      out[a] = std::max(out[a], adhesive ? s_ad : act_b * s_ag);
    }
    if (!wall_b) {
      acc[2 * b] -= fx;
      acc[2 * b + 1] -= fy;
      out[b] = std::max(out[b], adhesive ? s_ad : act_a * s_ag);
    }
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(SphjaxSprings, SpringsImpl,
                              ffi::Ffi::Bind()
                                  .Arg<F64>().Arg<S32>().Arg<F64>().Arg<S32>()
                                  .Arg<S32>().Arg<S32>().Arg<S32>().Arg<F64>()
                                  .Ret<F64>().Ret<F64>()
                                  .Attr<int64_t>("periodic_x").Attr<int64_t>("periodic_y")
                                  .Attr<double>("period_x").Attr<double>("period_y"));
