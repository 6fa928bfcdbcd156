// The fused pair pass of sphjax.fluid.pair_pass as one loop over the pairs (sphjax.native).
//
// The same arithmetic as the XLA pass, pair by pair. It takes the per-particle fields as
// they are and forms the quotients a pair needs (1 / rho, p / rho^2, V = m / rho, 1 / d)
// once per particle; padding pairs (index N) are skipped. Each pair's contributions to b
// are scattered at once; those to a are summed in registers while the pairs of a run on
// (the lists are sorted by i). The terms a scene does not use are compiled out (template
// flags). A large list is cut into one chunk per thread of XLA's intra-op pool, each summed
// into a buffer of its own; the buffers are added in a fixed order, so a machine repeats
// its results bit for bit. The column sums are returned as the pass's separate rates.
#include "pair_common.h"

namespace ffi = xla::ffi;

namespace {

using namespace sphjax;

// Accumulator slots of the current row a: acc (2), drho, bsum (6), moment (3), grad_rho (2);
// constant, so that they live in registers; flush maps them to the output's columns.
enum Slot : int64_t { kMoment = 9, kGrad = 12, kSlots = 14 };

template <bool WENDLAND, bool WALLS, bool BND, bool CORR, bool DIFF>
void pairs(const Tables& tab, const Consts& cst, const int32_t* __restrict ii,
           const int32_t* __restrict jj, int64_t n, double* __restrict out) {
  const Tables t = tab;
  const Consts c = cst;
  const int64_t k = c.k, moment_at = c.moment_at, grad_at = c.grad_at;
  const bool cc = c.flags & kCorrectedContinuity;
  const double support2 = 4.0 * c.h * c.h;
  double acc[kSlots] = {0.0};  // the sums of the current row a (pairs come sorted by a)
  // the row being summed; a list (or chunk) of padding pairs alone has none, and flushes
  // nothing (the sums hold rows 0 .. N-1 only)
  int64_t row = n > 0 ? ii[0] : c.n;
  auto flush = [&]() {
    if (row >= c.n) return;
    double* o = out + k * row;
    for (int64_t q = 0; q < 3; ++q) o[q] += acc[q];
    if constexpr (BND)
      for (int64_t q = 3; q < 9; ++q) o[q] += acc[q];
    if constexpr (CORR)
      for (int64_t q = 0; q < 3; ++q) o[moment_at + q] += acc[kMoment + q];
    if constexpr (DIFF)
      for (int64_t q = 0; q < 2; ++q) o[grad_at + q] += acc[kGrad + q];
    for (double& v : acc) v = 0.0;
  };
  alignas(64) double gdx[kBlock], gdy[kBlock], gr2[kBlock], gw[kBlock], gf[kBlock];
  for (int64_t e0 = 0; e0 < n; e0 += kBlock) {
    const int64_t m = std::min(kBlock, n - e0);
    geometry<WENDLAND>(t, c, ii + e0, jj + e0, m, gdx, gdy, gr2, gw, gf);
    for (int64_t q = 0; q < m; ++q) {
      const int64_t a = ii[e0 + q], b = jj[e0 + q];
      if (a >= c.n || b >= c.n) continue;  // padding
      if (a != row) {
        flush();
        row = a;
      }
      if (gr2[q] >= support2) continue;  // beyond the kernel's support every term is zero
      const double dx = gdx[q], dy = gdy[q], w = gw[q], f = gf[q];
      const double gx = dx * f, gy = dy * f;
      double cx = gx, cy = gy;
      if constexpr (CORR) {
        const double* la = t.L + 4 * a;
        const double* lb = t.L + 4 * b;
        cx = 0.5 * (la[0] + lb[0]) * gx + 0.5 * (la[1] + lb[1]) * gy;
        cy = 0.5 * (la[2] + lb[2]) * gx + 0.5 * (la[3] + lb[3]) * gy;
      }
      const double pr = -(t.p_rho2[a] + t.p_rho2[b]);
      const double vax = t.v[2 * a], vay = t.v[2 * a + 1];
      const double vbx = t.v[2 * b], vby = t.v[2 * b + 1];
      double dvx = vax - vbx, dvy = vay - vby;
      const double sx = dvx, sy = dvy;
      if constexpr (WALLS) {
        const double wa = t.wall[a], wb = t.wall[b];
        const double ratio =
            wb > wa ? t.d[b] * t.inv_d[a] : (wa > wb ? t.d[a] * t.inv_d[b] : 0.0);
        const double beta = std::min(1.0 + ratio, c.beta_max);
        dvx *= beta;
        dvy *= beta;
      }
      double visc = c.nu * (t.inv_rho[a] + t.inv_rho[b]) * f;
      if constexpr (CORR) visc *= 0.5 * (t.lap[a] + t.lap[b]);
      const double fx = pr * cx + visc * dvx, fy = pr * cy + visc * dvy;
      const double s = sx * (cc ? cx : gx) + sy * (cc ? cy : gy);
      const double rho_a = t.rho[a], rho_b = t.rho[b], vol_a = t.vol[a], vol_b = t.vol[b];
      double div_a = rho_a * s, div_b = rho_b * s;
      if constexpr (DIFF) {
        const double* ga = t.grad_rho + 2 * a;
        const double* gb = t.grad_rho + 2 * b;
        const double g_ab = (ga[0] + gb[0]) * dx + (ga[1] + gb[1]) * dy;
        const double spread =
            c.diffusion * t.fluid[a] * t.fluid[b] * (2.0 * (rho_b - rho_a) + g_ab) * f;
        div_a -= spread;
        div_b += spread;
      }
      double* ob = out + k * b;
      const double ma = t.m[a], mb = t.m[b];
      acc[0] += mb * fx;
      acc[1] += mb * fy;
      acc[2] += vol_b * div_a;
      ob[0] -= ma * fx;
      ob[1] -= ma * fy;
      ob[2] += vol_a * div_b;
      if constexpr (BND) {
        const double wb = w * t.source[b], wa = w * t.source[a];
        acc[3] += wb;
        acc[4] += wb * t.p[b];
        acc[5] += wb * rho_b * dx;
        acc[6] += wb * rho_b * dy;
        acc[7] += wb * vbx;
        acc[8] += wb * vby;
        ob[3] += wa;
        ob[4] += wa * t.p[a];
        ob[5] -= wa * rho_a * dx;
        ob[6] -= wa * rho_a * dy;
        ob[7] += wa * vax;
        ob[8] += wa * vay;
      }
      if constexpr (CORR) {
        const double mxx = -f * dx * dx, mxy = -f * dx * dy, myy = -f * dy * dy;
        acc[kMoment] += vol_b * mxx;
        acc[kMoment + 1] += vol_b * mxy;
        acc[kMoment + 2] += vol_b * myy;
        ob[moment_at] += vol_a * mxx;
        ob[moment_at + 1] += vol_a * mxy;
        ob[moment_at + 2] += vol_a * myy;
      }
      if constexpr (DIFF) {
        const double dr = rho_b - rho_a;
        acc[kGrad] += vol_b * dr * gx;
        acc[kGrad + 1] += vol_b * dr * gy;
        ob[grad_at] += vol_a * dr * gx;
        ob[grad_at + 1] += vol_a * dr * gy;
      }
    }
  }
  flush();
}

template <bool WENDLAND, bool WALLS, bool BND, bool CORR, bool DIFF>
struct Sums {
  static void run(const Work& w, const int32_t* i, const int32_t* j, int64_t n, double* out) {
    pairs<WENDLAND, WALLS, BND, CORR, DIFF>(w.t, w.c, i, j, n, out);
  }
};

ffi::Error PairPassImpl(ffi::ThreadPool pool, F64 x, F64 v, F64 rho, F64 p, F64 m, F64 source,
                        F64 L, F64 lap, F64 d, F64 wall, F64 fluid, F64 grad_rho, S32 i, S32 j,
                        S32 i_in, S32 j_in, ffi::ResultBuffer<ffi::F64> acc,
                        ffi::ResultBuffer<ffi::F64> drho, ffi::ResultBuffer<ffi::F64> bsum,
                        ffi::ResultBuffer<ffi::F64> moment, ffi::ResultBuffer<ffi::F64> grad,
                        int64_t flags, int64_t k, int64_t moment_at, int64_t grad_at, double h,
                        double nu, double beta_max, double diffusion, double norm_w,
                        double norm_f, double period_x, double period_y) {
  if (k > 16) return ffi::Error(ffi::ErrorCode::kInvalidArgument, "pair pass: k > 16 columns");
  const int64_t n = rho.element_count();
  auto w = std::make_shared<Work>();
  const Quotients quo(n, rho.typed_data(), p.typed_data(), m.typed_data(), data_or_null(d));
  read(*w, quo, x, v, rho, p, m, source, L, lap, d, wall, fluid, grad_rho, i, j, i_in,
       j_in);
  w->c = Consts{flags, k,  moment_at, grad_at,  n,      h,      1.0 / h,  nu,
                beta_max, diffusion, norm_w, norm_f, period_x, period_y};
  w->cells = n * k;
  w->pass = over_pairs<Sums>;
  const double* sums = run_chunks(pool, w);
  // the columns: acc (2), drho, [bsum (6)], [moment (3)], [grad_rho (2)]
  auto columns = [&](ffi::ResultBuffer<ffi::F64>& res, int64_t at, int64_t width) {
    double* o = res->typed_data();
    if (!res->element_count()) return;
    for (int64_t a = 0; a < n; ++a)
      for (int64_t q = 0; q < width; ++q) o[width * a + q] = sums[k * a + at + q];
  };
  columns(acc, 0, 2);
  columns(drho, 2, 1);
  columns(bsum, 3, 6);
  columns(moment, moment_at, 3);
  columns(grad, grad_at, 2);
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(SphjaxPairPass, PairPassImpl,
                              bind_fields()
                                  .Ret<F64>().Ret<F64>().Ret<F64>().Ret<F64>().Ret<F64>()
                                  .Attr<int64_t>("flags").Attr<int64_t>("k")
                                  .Attr<int64_t>("moment_at").Attr<int64_t>("grad_at")
                                  .Attr<double>("h").Attr<double>("nu")
                                  .Attr<double>("beta_max").Attr<double>("diffusion")
                                  .Attr<double>("norm_w").Attr<double>("norm_f")
                                  .Attr<double>("period_x").Attr<double>("period_y"));
