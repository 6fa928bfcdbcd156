// The platelet springs of sphjax.platelets as one loop over the platelet pairs (sphjax.native),
// and its adjoint.
//
// The same arithmetic as the XLA pass (platelets.platelet_fns.forces), pair by pair: the
// adhesion and aggregation springs of paper Eqs. 6-7 with their activation rules, hard
// cutoffs or tapers of width w (platelets.taper). The pairs index the platelet subset
// (padded with its size); particle_of maps them to particle indices. The lists are small (a
// few thousand pairs), so one thread does them all.
//
// The adjoint takes the cotangents of the accelerations and activations back to the
// positions, the activations and the six parameters. An activation is a maximum, taken over
// the pairs' first particles and then over their second (two scatter-max passes in the XLA
// form); where several values attain it, its cotangent is shared equally among them, as
// jax shares the tangent of a scatter-max.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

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

// the cotangents of r, d and w from that of phi(r; d, w) (taper): phi = S(u), u = (d - r) / w
// inside the edge, where dS/du = 6 u (1 - u); nothing with a hard cutoff (w = 0)
inline void taper_back(double r, double d, double width, double sb, double* rb, double* db,
                       double* wb) {
  if (!(width > 0.0)) return;
  const double u = std::clamp((d - r) / width, 0.0, 1.0);
  const double ub = sb * 6.0 * u * (1.0 - u) / width;
  *db += ub;
  *rb -= ub;
  *wb -= ub * (d - r) / width;
}

// One platelet pair's geometry and the springs' rules.
struct Term {
  int64_t a, b;
  bool wall_a, wall_b, gate, adhesive;
  double dx, dy, r, s_ad, s_ag, src_a, src_b;  // src: what it offers a's and b's activation
};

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

using Result = ffi::ResultBuffer<ffi::F64>;

ffi::Error SpringsAdjointImpl(F64 x, S32 kind, F64 act, S32 particle_of, S32 is_wall, S32 ii,
                              S32 jj, F64 spring_params, F64 acc_ct, F64 act_ct, Result x_bar,
                              Result act_bar, Result params_bar, int64_t periodic_x,
                              int64_t periodic_y, double period_x, double period_y) {
  if (spring_params.element_count() != 6)
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "springs: 6 parameters expected");
  const double *px = x.typed_data(), *pa = act.typed_data(), *p = spring_params.typed_data();
  const double *ab = acc_ct.typed_data(), *yb = act_ct.typed_data();
  const int32_t *k = kind.typed_data(), *g = particle_of.typed_data(), *wl = is_wall.typed_data();
  const int32_t *i = ii.typed_data(), *j = jj.typed_data();
  const double K_ad = p[0], K_ag = p[1], d_ad = p[2], d_ag = p[3], r0 = p[4], w = p[5];
  const int64_t n = act.element_count(), subset = particle_of.element_count() - 1;
  double *xb = x_bar->typed_data(), *actb = act_bar->typed_data(), *pb = params_bar->typed_data();
  std::fill(xb, xb + 2 * n, 0.0);
  std::fill(pb, pb + 6, 0.0);
  // the forward terms, and the activation after the first pass (mid) and the second (out)
  std::vector<Term> terms;
  terms.reserve(ii.element_count());
  std::vector<double> mid(pa, pa + n);
  for (int64_t e = 0; e < ii.element_count(); ++e) {
    const int32_t si = i[e], sj = j[e];
    if (si >= subset || sj >= subset) continue;
    Term t;
    t.a = g[si];
    t.b = g[sj];
    t.wall_a = wl[si];
    t.wall_b = wl[sj];
    t.dx = wrap(px[2 * t.b] - px[2 * t.a], period_x, periodic_x);
    t.dy = wrap(px[2 * t.b + 1] - px[2 * t.a + 1], period_y, periodic_y);
    const double r2 = t.dx * t.dx + t.dy * t.dy;
    t.r = r2 > 0.0 ? std::sqrt(r2) : 0.0;
    t.s_ad = taper(t.r, d_ad, w);
    t.s_ag = taper(t.r, d_ag, w);
    t.adhesive = t.wall_a != t.wall_b;
    const bool live_a = k[t.a] == kFluid, live_b = k[t.b] == kFluid;
    t.gate = t.adhesive ? (t.wall_a ? live_b : live_a) : (live_a && live_b);
    t.src_a = t.gate ? (t.adhesive ? t.s_ad : pa[t.b] * t.s_ag) : 0.0;
    t.src_b = t.gate ? (t.adhesive ? t.s_ad : pa[t.a] * t.s_ag) : 0.0;
    if (!t.wall_a) mid[t.a] = std::max(mid[t.a], t.src_a);
    terms.push_back(t);
  }
  std::vector<double> out(mid);
  for (const Term& t : terms)
    if (!t.wall_b) out[t.b] = std::max(out[t.b], t.src_b);
  // how many offers attain each maximum, in either pass
  std::vector<int64_t> k1(n, 0), k2(n, 0);
  for (const Term& t : terms) {
    if (!t.wall_a && t.src_a == mid[t.a]) ++k1[t.a];
    if (!t.wall_b && t.src_b == out[t.b]) ++k2[t.b];
  }
  // the second pass backwards, then the first: a share to the value kept, if it attains
  // the maximum, and one to each offer that does
  std::vector<double> midb(n);
  for (int64_t a = 0; a < n; ++a) {
    midb[a] = mid[a] == out[a] ? yb[a] / (k2[a] + 1) : 0.0;
    actb[a] = pa[a] == mid[a] ? midb[a] / (k1[a] + 1) : 0.0;
  }
  auto share = [](double y, bool kept, int64_t count) { return y / (kept ? count + 1 : count); };
  for (const Term& t : terms) {
    if (!t.gate) continue;  // its offers are constant zeros, its spring is off
    const int64_t a = t.a, b = t.b;
    const double srcb_a =
        !t.wall_a && t.src_a == mid[a] ? share(midb[a], pa[a] == mid[a], k1[a]) : 0.0;
    const double srcb_b =
        !t.wall_b && t.src_b == out[b] ? share(yb[b], mid[b] == out[b], k2[b]) : 0.0;
    double s_adb = 0.0, s_agb = 0.0, rb = 0.0, dxb = 0.0, dyb = 0.0;
    if (t.adhesive) {
      s_adb += srcb_a + srcb_b;
    } else {
      actb[b] += srcb_a * t.s_ag;
      actb[a] += srcb_b * t.s_ag;
      s_agb += srcb_a * pa[b] + srcb_b * pa[a];
    }
    // the spring: acc_a += f, acc_b -= f, f = k (r - r0) unit
    const double cx = (t.wall_a ? 0.0 : ab[2 * a]) - (t.wall_b ? 0.0 : ab[2 * b]);
    const double cy = (t.wall_a ? 0.0 : ab[2 * a + 1]) - (t.wall_b ? 0.0 : ab[2 * b + 1]);
    const double rr = t.r > 0.0 ? t.r : 1.0;
    const double ux = t.dx / rr, uy = t.dy / rr;
    const double either = 1.0 - (1.0 - pa[a]) * (1.0 - pa[b]);
    const double spring = t.adhesive ? K_ad * t.s_ad : K_ag * t.s_ag * either;
    const double proj = cx * ux + cy * uy;
    const double kb = proj * (t.r - r0);
    rb += spring * proj;
    pb[4] -= spring * proj;
    const double uxb = spring * (t.r - r0) * cx / rr, uyb = spring * (t.r - r0) * cy / rr;
    dxb += uxb;
    dyb += uyb;
    if (t.r > 0.0) rb -= (uxb * t.dx + uyb * t.dy) / t.r;
    if (t.adhesive) {
      pb[0] += kb * t.s_ad;
      s_adb += kb * K_ad;
    } else {
      pb[1] += kb * t.s_ag * either;
      s_agb += kb * K_ag * either;
      const double eb = kb * K_ag * t.s_ag;
      actb[a] += eb * (1.0 - pa[b]);
      actb[b] += eb * (1.0 - pa[a]);
    }
    taper_back(t.r, d_ad, w, s_adb, &rb, pb + 2, pb + 5);
    taper_back(t.r, d_ag, w, s_agb, &rb, pb + 3, pb + 5);
    if (t.r > 0.0) {
      dxb += rb * t.dx / t.r;
      dyb += rb * t.dy / t.r;
    }
    xb[2 * b] += dxb;
    xb[2 * b + 1] += dyb;
    xb[2 * a] -= dxb;
    xb[2 * a + 1] -= dyb;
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

XLA_FFI_DEFINE_HANDLER_SYMBOL(SphjaxSpringsAdjoint, SpringsAdjointImpl,
                              ffi::Ffi::Bind()
                                  .Arg<F64>().Arg<S32>().Arg<F64>().Arg<S32>()
                                  .Arg<S32>().Arg<S32>().Arg<S32>().Arg<F64>()
                                  .Arg<F64>().Arg<F64>()
                                  .Ret<F64>().Ret<F64>().Ret<F64>()
                                  .Attr<int64_t>("periodic_x").Attr<int64_t>("periodic_y")
                                  .Attr<double>("period_x").Attr<double>("period_y"));
