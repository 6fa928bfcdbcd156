// The adjoint of the pair pass (pair_pass.cc): the cotangents of the per-particle fields the
// pass reads, from the cotangents of its sums (sphjax.native, reverse mode).
//
// One loop over the same pairs. Each pair recomputes its terms from the fields, as the pass
// does, then runs them backwards (the chain rule, term by term, in reverse order), adding
// the cotangents of the fields of a and b into their rows. Those of the quotients the pass
// forms once per particle (1 / rho, p / rho^2, V = m / rho, 1 / d) are kept in rows of their
// own and carried to rho, p, m and d at the end. The threads share the list as in the pass,
// each chunk into a buffer of its own, added in a fixed order.
#include "pair_common.h"

namespace ffi = xla::ffi;

namespace {

using namespace sphjax;

// the columns of a particle's cotangent row: the fields (wall aside, which only selects a
// branch) and the quotients the pass forms of them
enum Col : int64_t {
  cX = 0, cV = 2, cRho = 4, cP = 5, cM = 6, cSource = 7, cL = 8, cLap = 12, cD = 13,
  cFluid = 14, cGrad = 15, cInvRho = 17, cPRho2 = 18, cVol = 19, cInvD = 20, kCols = 21,
};

// (1/r) dF/dr of the kernel's F = (1/r) dW/dr (kernel in pair_common.h) for a block of pairs
// inside the support, without branches (a loop the compiler vectorises); 0 at r = 0, as in
// the XLA form, whose square root has a zero derivative there
template <bool WENDLAND>
inline void slopes(const Consts& c, const double* __restrict gr2, int64_t m,
                   double* __restrict gs) {
  for (int64_t e = 0; e < m; ++e) {
    const double r2 = gr2[e] > 0.0 ? gr2[e] : 1.0;
    const double r = std::sqrt(r2), q = std::min(r * c.inv_h, 2.0);
    double dfdq;
    if constexpr (WENDLAND) {
      const double s = 1.0 - 0.5 * q;
      dfdq = 7.5 * c.norm_f * s * s;
    } else {
      const double s = 2.0 - q, iq = 1.0 / std::max(q, 1.0);
      dfdq = q < 1.0 ? 2.25 * c.norm_f : c.norm_f * (1.5 * s + 0.75 * s * s * iq) * iq;
    }
    gs[e] = gr2[e] > 0.0 ? dfdq * c.inv_h / r : 0.0;
  }
}

template <bool WENDLAND, bool WALLS, bool BND, bool CORR, bool DIFF>
struct Adjoint {
  static void run(const Work& work, const int32_t* __restrict ii, const int32_t* __restrict jj,
                  int64_t n, double* __restrict out) {
    const Tables t = work.t;
    const Cotangents u = work.u;
    const Consts c = work.c;
    const bool cc = c.flags & kCorrectedContinuity;
    const double support2 = 4.0 * c.h * c.h;
    // the row of the current a, summed apart while its pairs run on (sorted by i)
    alignas(64) double row_a[kCols] = {0.0};
    int64_t row = n > 0 ? ii[0] : c.n;
    auto flush = [&]() {
      if (row >= c.n) return;
      double* o = out + kCols * row;
      for (int64_t q = 0; q < kCols; ++q) o[q] += row_a[q], row_a[q] = 0.0;
    };
    alignas(64) double gdx[kBlock], gdy[kBlock], gr2[kBlock], gw[kBlock], gf[kBlock];
    alignas(64) double gs[kBlock];
    for (int64_t e0 = 0; e0 < n; e0 += kBlock) {
      const int64_t m = std::min(kBlock, n - e0);
      geometry<WENDLAND>(t, c, ii + e0, jj + e0, m, gdx, gdy, gr2, gw, gf);
      slopes<WENDLAND>(c, gr2, m, gs);
      for (int64_t q = 0; q < m; ++q) {
        const int64_t a = ii[e0 + q], b = jj[e0 + q];
        if (a >= c.n || b >= c.n) continue;  // padding
        if (a != row) {
          flush();
          row = a;
        }
        if (gr2[q] >= support2) continue;  // beyond the kernel's support every term is zero
        pair(t, u, c, cc, a, b, gdx[q], gdy[q], gs[q], gw[q], gf[q], row_a, out + kCols * b);
      }
    }
    flush();
  }

  static void pair(const Tables& t, const Cotangents& u, const Consts& c, bool cc, int64_t a,
                   int64_t b, double dx, double dy, double slope, double w, double f,
                   double* __restrict oa, double* __restrict ob) {
    // the pair's terms, as the pass forms them
    const double gx = dx * f, gy = dy * f;
    double l0 = 1.0, l1 = 0.0, l2 = 0.0, l3 = 1.0, cx = gx, cy = gy;
    if constexpr (CORR) {
      const double *la = t.L + 4 * a, *lb = t.L + 4 * b;
      l0 = 0.5 * (la[0] + lb[0]);
      l1 = 0.5 * (la[1] + lb[1]);
      l2 = 0.5 * (la[2] + lb[2]);
      l3 = 0.5 * (la[3] + lb[3]);
      cx = l0 * gx + l1 * gy;
      cy = l2 * gx + l3 * gy;
    }
    const double pr = -(t.p_rho2[a] + t.p_rho2[b]);
    const double vax = t.v[2 * a], vay = t.v[2 * a + 1];
    const double vbx = t.v[2 * b], vby = t.v[2 * b + 1];
    const double dvx = vax - vbx, dvy = vay - vby;
    double beta = 1.0, dbeta = 0.0;  // beta and d beta / d ratio
    int side = 0;                    // ratio = d_b / d_a (1), d_a / d_b (2), none (0)
    if constexpr (WALLS) {
      const double wa = t.wall[a], wb = t.wall[b];
      double ratio = 0.0;
      if (wb > wa) side = 1, ratio = t.d[b] * t.inv_d[a];
      else if (wa > wb) side = 2, ratio = t.d[a] * t.inv_d[b];
      const double raw = 1.0 + ratio;
      beta = std::min(raw, c.beta_max);
      dbeta = raw < c.beta_max ? 1.0 : (raw == c.beta_max ? 0.5 : 0.0);  // jnp.minimum's
    }
    const double nu_rho = c.nu * (t.inv_rho[a] + t.inv_rho[b]);
    const double lap = CORR ? 0.5 * (t.lap[a] + t.lap[b]) : 1.0;
    const double visc = nu_rho * f * lap;
    const double fx = pr * cx + visc * beta * dvx, fy = pr * cy + visc * beta * dvy;
    const double ex = cc ? cx : gx, ey = cc ? cy : gy;
    const double s = dvx * ex + dvy * ey;
    const double rho_a = t.rho[a], rho_b = t.rho[b], vol_a = t.vol[a], vol_b = t.vol[b];
    double spread = 0.0, gap = 0.0, coef = 0.0;
    const double *ga = nullptr, *gb = nullptr;
    if constexpr (DIFF) {
      ga = t.grad_rho + 2 * a;
      gb = t.grad_rho + 2 * b;
      gap = 2.0 * (rho_b - rho_a) + (ga[0] + gb[0]) * dx + (ga[1] + gb[1]) * dy;
      coef = c.diffusion * t.fluid[a] * t.fluid[b];
      spread = coef * gap * f;
    }
    const double div_a = rho_a * s - spread, div_b = rho_b * s + spread;

    // backwards: acc_a += m_b f, acc_b -= m_a f
    const double *Aa = u.acc + 2 * a, *Ab = u.acc + 2 * b;
    const double ma = t.m[a], mb = t.m[b];
    const double fxb = mb * Aa[0] - ma * Ab[0], fyb = mb * Aa[1] - ma * Ab[1];
    ob[cM] += fx * Aa[0] + fy * Aa[1];
    oa[cM] -= fx * Ab[0] + fy * Ab[1];
    // drho_a += V_b div_a, drho_b += V_a div_b
    const double Ra = u.drho[a], Rb = u.drho[b];
    const double div_ab = vol_b * Ra, div_bb = vol_a * Rb;
    ob[cVol] += div_a * Ra;
    oa[cVol] += div_b * Rb;
    // div_a = rho_a s - spread, div_b = rho_b s + spread
    const double sb = rho_a * div_ab + rho_b * div_bb;
    oa[cRho] += s * div_ab;
    ob[cRho] += s * div_bb;
    double dxb = 0.0, dyb = 0.0, Fb = 0.0, Wb = 0.0;    // of x_ab, F, W
    double gxb = 0.0, gyb = 0.0, cxb = 0.0, cyb = 0.0;  // of grad W, its corrected form
    // s = dv . e
    double dvxb = sb * ex, dvyb = sb * ey;
    if (cc) cxb += sb * dvx, cyb += sb * dvy;
    else gxb += sb * dvx, gyb += sb * dvy;
    if constexpr (DIFF) {  // spread = coef gap F
      const double spb = div_bb - div_ab;
      const double gapb = spb * coef * f;
      Fb += spb * coef * gap;
      oa[cFluid] += spb * c.diffusion * t.fluid[b] * gap * f;
      ob[cFluid] += spb * c.diffusion * t.fluid[a] * gap * f;
      ob[cRho] += 2.0 * gapb;
      oa[cRho] -= 2.0 * gapb;
      oa[cGrad] += gapb * dx;
      oa[cGrad + 1] += gapb * dy;
      ob[cGrad] += gapb * dx;
      ob[cGrad + 1] += gapb * dy;
      dxb += gapb * (ga[0] + gb[0]);
      dyb += gapb * (ga[1] + gb[1]);
    }
    // f = pr c + visc beta dv
    const double prb = fxb * cx + fyb * cy;
    cxb += pr * fxb;
    cyb += pr * fyb;
    const double viscb = beta * (fxb * dvx + fyb * dvy);
    dvxb += visc * beta * fxb;
    dvyb += visc * beta * fyb;
    if constexpr (WALLS) {
      const double ratiob = dbeta * visc * (fxb * dvx + fyb * dvy);
      if (side == 1) {
        ob[cD] += ratiob * t.inv_d[a];
        oa[cInvD] += ratiob * t.d[b];
      } else if (side == 2) {
        oa[cD] += ratiob * t.inv_d[b];
        ob[cInvD] += ratiob * t.d[a];
      }
    }
    // visc = nu (1 / rho_a + 1 / rho_b) F lap, pr = -(p_a / rho_a^2 + p_b / rho_b^2)
    const double inv_rhob = viscb * c.nu * f * lap;
    oa[cInvRho] += inv_rhob;
    ob[cInvRho] += inv_rhob;
    Fb += viscb * nu_rho * lap;
    if constexpr (CORR) {
      const double lapb = 0.5 * viscb * nu_rho * f;
      oa[cLap] += lapb;
      ob[cLap] += lapb;
    }
    oa[cPRho2] -= prb;
    ob[cPRho2] -= prb;
    if constexpr (BND) {  // a receives W src_b [1, p_b, rho_b x_ab, v_b], b W src_a [.., -..]
      const double *Ba = u.bsum + 6 * a, *Bb = u.bsum + 6 * b;
      const double src_a = t.source[a], src_b = t.source[b];
      const double w_b = w * src_b, w_a = w * src_a;
      const double wbb = Ba[0] + Ba[1] * t.p[b] + (Ba[2] * dx + Ba[3] * dy) * rho_b +
                         Ba[4] * vbx + Ba[5] * vby;
      ob[cP] += w_b * Ba[1];
      ob[cRho] += w_b * (Ba[2] * dx + Ba[3] * dy);
      dxb += w_b * rho_b * Ba[2];
      dyb += w_b * rho_b * Ba[3];
      ob[cV] += w_b * Ba[4];
      ob[cV + 1] += w_b * Ba[5];
      const double wab = Bb[0] + Bb[1] * t.p[a] - (Bb[2] * dx + Bb[3] * dy) * rho_a +
                         Bb[4] * vax + Bb[5] * vay;
      oa[cP] += w_a * Bb[1];
      oa[cRho] -= w_a * (Bb[2] * dx + Bb[3] * dy);
      dxb -= w_a * rho_a * Bb[2];
      dyb -= w_a * rho_a * Bb[3];
      oa[cV] += w_a * Bb[4];
      oa[cV + 1] += w_a * Bb[5];
      Wb += wbb * src_b + wab * src_a;
      ob[cSource] += wbb * w;
      oa[cSource] += wab * w;
    }
    if constexpr (CORR) {  // moment_a += V_b M, moment_b += V_a M, M = -F [x^2, x y, y^2]
      const double *Ma = u.moment + 3 * a, *Mb = u.moment + 3 * b;
      const double m0 = -f * dx * dx, m1 = -f * dx * dy, m2 = -f * dy * dy;
      ob[cVol] += m0 * Ma[0] + m1 * Ma[1] + m2 * Ma[2];
      oa[cVol] += m0 * Mb[0] + m1 * Mb[1] + m2 * Mb[2];
      const double m0b = vol_b * Ma[0] + vol_a * Mb[0];
      const double m1b = vol_b * Ma[1] + vol_a * Mb[1];
      const double m2b = vol_b * Ma[2] + vol_a * Mb[2];
      Fb -= m0b * dx * dx + m1b * dx * dy + m2b * dy * dy;
      dxb -= f * (2.0 * m0b * dx + m1b * dy);
      dyb -= f * (m1b * dx + 2.0 * m2b * dy);
    }
    if constexpr (DIFF) {  // grad_a += V_b (rho_b - rho_a) grad W, grad_b += V_a (..) grad W
      const double *Ga = u.grad + 2 * a, *Gb = u.grad + 2 * b;
      const double dr = rho_b - rho_a;
      const double vx = vol_b * Ga[0] + vol_a * Gb[0], vy = vol_b * Ga[1] + vol_a * Gb[1];
      gxb += dr * vx;
      gyb += dr * vy;
      const double drb = gx * vx + gy * vy;
      ob[cVol] += dr * (gx * Ga[0] + gy * Ga[1]);
      oa[cVol] += dr * (gx * Gb[0] + gy * Gb[1]);
      ob[cRho] += drb;
      oa[cRho] -= drb;
    }
    // c = (L_a + L_b) / 2 grad W
    if constexpr (CORR) {
      gxb += l0 * cxb + l2 * cyb;
      gyb += l1 * cxb + l3 * cyb;
      const double lb[4] = {0.5 * cxb * gx, 0.5 * cxb * gy, 0.5 * cyb * gx, 0.5 * cyb * gy};
      for (int64_t e = 0; e < 4; ++e) {
        oa[cL + e] += lb[e];
        ob[cL + e] += lb[e];
      }
    } else {
      gxb += cxb;
      gyb += cyb;
    }
    // grad W = x_ab F; W and F are functions of r: dW/dr = r F, dF/dr = r slope
    dxb += gxb * f;
    dyb += gyb * f;
    Fb += gxb * dx + gyb * dy;
    const double radial = Wb * f + Fb * slope;
    dxb += radial * dx;
    dyb += radial * dy;
    oa[cX] += dxb;
    oa[cX + 1] += dyb;
    ob[cX] -= dxb;
    ob[cX + 1] -= dyb;
    oa[cV] += dvxb;
    oa[cV + 1] += dvyb;
    ob[cV] -= dvxb;
    ob[cV + 1] -= dvyb;
  }
};

using Result = ffi::ResultBuffer<ffi::F64>;

ffi::Error PairAdjointImpl(ffi::ThreadPool pool, F64 x, F64 v, F64 rho, F64 p, F64 m,
                           F64 source, F64 L, F64 lap, F64 d, F64 wall, F64 fluid, F64 grad_rho,
                           S32 i, S32 j, S32 i_in, S32 j_in, F64 acc_ct, F64 drho_ct,
                           F64 bsum_ct, F64 moment_ct, F64 grad_ct, Result x_ct, Result v_ct,
                           Result rho_ct, Result p_ct, Result m_ct, Result source_ct,
                           Result L_ct, Result lap_ct, Result d_ct, Result wall_ct,
                           Result fluid_ct, Result grad_rho_ct, int64_t flags, double h,
                           double nu, double beta_max, double diffusion, double norm_w,
                           double norm_f, double period_x, double period_y) {
  const int64_t n = rho.element_count();
  auto w = std::make_shared<Work>();
  const Quotients quo(n, rho.typed_data(), p.typed_data(), m.typed_data(), data_or_null(d));
  read(*w, quo, x, v, rho, p, m, source, L, lap, d, wall, fluid, grad_rho, i, j, i_in,
       j_in);
  w->u = Cotangents{acc_ct.typed_data(), drho_ct.typed_data(), data_or_null(bsum_ct),
                    data_or_null(moment_ct), data_or_null(grad_ct)};
  w->c = Consts{flags, kCols, 0,        0,         n,      h,      1.0 / h,  nu,
                beta_max, diffusion, norm_w, norm_f, period_x, period_y};
  w->cells = n * kCols;
  w->pass = over_pairs<Adjoint>;
  const double* sums = run_chunks(pool, w);
  // the quotients' cotangents carried to the fields: d(1/rho) = -d rho / rho^2, ...
  const double *pr = rho.typed_data(), *pp = p.typed_data(), *pm = m.typed_data();
  const double* pd = data_or_null(d);
  auto field = [&](Result& res, int64_t at, int64_t width) {
    if (!res->element_count()) return;
    double* o = res->typed_data();
    for (int64_t a = 0; a < n; ++a)
      for (int64_t q = 0; q < width; ++q) o[width * a + q] = sums[kCols * a + at + q];
  };
  field(x_ct, cX, 2);
  field(v_ct, cV, 2);
  field(source_ct, cSource, 1);
  field(L_ct, cL, 4);
  field(lap_ct, cLap, 1);
  field(fluid_ct, cFluid, 1);
  field(grad_rho_ct, cGrad, 2);
  if (wall_ct->element_count()) std::fill_n(wall_ct->typed_data(), n, 0.0);
  double *orho = rho_ct->typed_data(), *op = p_ct->typed_data(), *om = m_ct->typed_data();
  double* od = d_ct->element_count() ? d_ct->typed_data() : nullptr;
  for (int64_t a = 0; a < n; ++a) {
    const double* s = sums + kCols * a;
    const double ir = 1.0 / pr[a];
    const double inv_rhob = s[cInvRho] + 2.0 * pp[a] * ir * s[cPRho2] + pm[a] * s[cVol];
    orho[a] = s[cRho] - ir * ir * inv_rhob;
    op[a] = s[cP] + ir * ir * s[cPRho2];
    om[a] = s[cM] + ir * s[cVol];
    if (od) od[a] = s[cD] - s[cInvD] / (pd[a] * pd[a]);
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(SphjaxPairAdjoint, PairAdjointImpl,
                              bind_fields()
                                  .Arg<F64>().Arg<F64>().Arg<F64>().Arg<F64>().Arg<F64>()
                                  .Ret<F64>().Ret<F64>().Ret<F64>().Ret<F64>()
                                  .Ret<F64>().Ret<F64>().Ret<F64>().Ret<F64>()
                                  .Ret<F64>().Ret<F64>().Ret<F64>().Ret<F64>()
                                  .Attr<int64_t>("flags")
                                  .Attr<double>("h").Attr<double>("nu")
                                  .Attr<double>("beta_max").Attr<double>("diffusion")
                                  .Attr<double>("norm_w").Attr<double>("norm_f")
                                  .Attr<double>("period_x").Attr<double>("period_y"));
