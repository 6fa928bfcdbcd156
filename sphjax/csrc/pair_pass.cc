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
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <memory>
#include <thread>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;
using F64 = ffi::Buffer<ffi::F64>;
using S32 = ffi::Buffer<ffi::S32>;

namespace {

enum Flags : int64_t {
  kBoundaries = 1, kCorr = 2, kWalls = 4, kDiffusion = 8, kCorrectedContinuity = 16,
  kWendland = 32, kPeriodicX = 64, kPeriodicY = 128,
};

struct Tables {
  const double *x, *v, *rho, *inv_rho, *p_rho2, *m, *vol, *p, *source, *L, *lap, *d, *inv_d,
      *wall, *fluid, *grad_rho;
};

struct Consts {
  int64_t flags, k, moment_at, grad_at, n;
  double h, inv_h, nu, beta_max, diffusion, norm_w, norm_f, period_x, period_y;
};

// W and (1/r) dW/dr of the kernel at q = min(r / h, 2) (sphjax.kernels), without branches;
// both are exactly 0 at and beyond the support
template <bool WENDLAND>
inline void kernel(const Consts& c, double r2, double* w, double* f) {
  const double r = std::sqrt(r2);
  const double q = std::min(r * c.inv_h, 2.0);
  if constexpr (WENDLAND) {
    const double s = 1.0 - 0.5 * q, s3 = s * s * s;
    *w = c.norm_w * (s3 * s) * (2.0 * q + 1.0);
    *f = -5.0 * c.norm_f * s3;
  } else {
    const double s = 2.0 - q;
    const bool in = q < 1.0;
    const double wi = 1.0 - 1.5 * q * q + 0.75 * q * q * q, wo = 0.25 * s * s * s;
    const double fi = -3.0 + 2.25 * q, fo = -0.75 * s * s / std::max(q, 1.0);
    *w = c.norm_w * (in ? wi : wo);
    *f = c.norm_f * (in ? fi : fo);
  }
}

constexpr int64_t kBlock = 64;  // pairs whose geometry is taken together

// The geometry of a block of pairs: x_ab, r^2, W and F, in a loop the compiler vectorises,
// so that the square roots and divisions of successive pairs overlap. Padding pairs read
// the last particle and are skipped later.
template <bool WENDLAND>
inline void geometry(const Tables& t, const Consts& c, const int32_t* __restrict ii,
                     const int32_t* __restrict jj, int64_t m, double* __restrict gdx,
                     double* __restrict gdy, double* __restrict gr2, double* __restrict gw,
                     double* __restrict gf) {
  // minimum image along a periodic axis: dr - L round(dr / L); 0 and 0 along the others
  const double lx = c.flags & kPeriodicX ? c.period_x : 0.0, ix = lx ? 1.0 / lx : 0.0;
  const double ly = c.flags & kPeriodicY ? c.period_y : 0.0, iy = ly ? 1.0 / ly : 0.0;
  const int32_t last = static_cast<int32_t>(c.n) - 1;
  for (int64_t q = 0; q < m; ++q) {
    const int32_t a = std::min(ii[q], last), b = std::min(jj[q], last);
    double dx = t.x[2 * a] - t.x[2 * b], dy = t.x[2 * a + 1] - t.x[2 * b + 1];
    dx -= lx * std::nearbyint(dx * ix);
    dy -= ly * std::nearbyint(dy * iy);
    const double r2 = dx * dx + dy * dy;
    kernel<WENDLAND>(c, r2, gw + q, gf + q);
    gdx[q] = dx;
    gdy[q] = dy;
    gr2[q] = r2;
  }
}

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

template <bool WENDLAND, bool CORR, bool DIFF>
void both(const Tables& t, const Consts& c, const int32_t* i, const int32_t* j, int64_t n,
          const int32_t* i_in, const int32_t* j_in, int64_t n_in, double* out) {
  const bool walls = c.flags & kWalls, bnd = c.flags & kBoundaries;
  if (walls && bnd) pairs<WENDLAND, true, true, CORR, DIFF>(t, c, i, j, n, out);
  else if (walls) pairs<WENDLAND, true, false, CORR, DIFF>(t, c, i, j, n, out);
  else if (bnd) pairs<WENDLAND, false, true, CORR, DIFF>(t, c, i, j, n, out);
  else pairs<WENDLAND, false, false, CORR, DIFF>(t, c, i, j, n, out);
  pairs<WENDLAND, false, false, CORR, DIFF>(t, c, i_in, j_in, n_in, out);
}

template <bool WENDLAND>
void dispatch_kernel(const Tables& t, const Consts& c, const int32_t* i, const int32_t* j,
                     int64_t n, const int32_t* i_in, const int32_t* j_in, int64_t n_in,
                     double* out) {
  const bool corr = c.flags & kCorr, diff = c.flags & kDiffusion;
  if (corr && diff) both<WENDLAND, true, true>(t, c, i, j, n, i_in, j_in, n_in, out);
  else if (corr) both<WENDLAND, true, false>(t, c, i, j, n, i_in, j_in, n_in, out);
  else if (diff) both<WENDLAND, false, true>(t, c, i, j, n, i_in, j_in, n_in, out);
  else both<WENDLAND, false, false>(t, c, i, j, n, i_in, j_in, n_in, out);
}

void dispatch(const Tables& t, const Consts& c, const int32_t* i, const int32_t* j, int64_t n,
              const int32_t* i_in, const int32_t* j_in, int64_t n_in, double* out) {
  if (c.flags & kWendland) dispatch_kernel<true>(t, c, i, j, n, i_in, j_in, n_in, out);
  else dispatch_kernel<false>(t, c, i, j, n, i_in, j_in, n_in, out);
}

// The pairs (outer, then inner) in equal chunks, taken by whichever thread comes first; it
// outlives the call if a scheduled task starts late (and then finds nothing left to do).
struct Work {
  Tables t;
  Consts c;
  const int32_t *i, *j, *i_in, *j_in;
  int64_t n, n_in, chunks, size, cells;
  std::vector<double> scratch;  // chunk q sums at q * cells
  std::atomic<int64_t> next{0}, done{0};

  void run(int64_t chunk) {
    double* o = scratch.data() + chunk * cells;
    const int64_t lo = chunk * size, hi = std::min(lo + size, n + n_in);
    const int64_t a = std::min(lo, n), b = std::min(hi, n);
    const int64_t a_in = std::max(lo, n) - n, b_in = std::max(hi, n) - n;
    dispatch(t, c, i + a, j + a, b - a, i_in + a_in, j_in + a_in, b_in - a_in, o);
  }

  void drain() {
    for (int64_t k; (k = next.fetch_add(1)) < chunks;) {
      run(k);
      done.fetch_add(1, std::memory_order_release);
    }
  }
};

constexpr int64_t kMinChunk = 16384;  // pairs; below this one thread is faster
constexpr int64_t kMaxChunks = 8;

// The quotients of each particle that its pairs read, formed once.
struct Quotients {
  std::vector<double> inv_rho, p_rho2, vol, inv_d;

  Quotients(int64_t n, const double* rho, const double* p, const double* m, const double* d)
      : inv_rho(n), p_rho2(n), vol(n), inv_d(d ? n : 0) {
    for (int64_t a = 0; a < n; ++a) {
      const double r = 1.0 / rho[a];
      inv_rho[a] = r;
      p_rho2[a] = p[a] * r * r;
      vol[a] = m[a] * r;
    }
    for (int64_t a = 0; d && a < n; ++a) inv_d[a] = 1.0 / d[a];
  }
};

inline const double* data_or_null(F64& b) {
  return b.element_count() ? b.typed_data() : nullptr;
}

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
  w->t = Tables{x.typed_data(),      v.typed_data(),        rho.typed_data(),
                quo.inv_rho.data(),  quo.p_rho2.data(),     m.typed_data(),
                quo.vol.data(),      p.typed_data(),        data_or_null(source),
                data_or_null(L),     data_or_null(lap),     data_or_null(d),
                quo.inv_d.data(),    data_or_null(wall),    data_or_null(fluid),
                data_or_null(grad_rho)};
  w->c = Consts{flags, k,  moment_at, grad_at,  n,      h,      1.0 / h,  nu,
                beta_max, diffusion, norm_w, norm_f, period_x, period_y};
  w->i = i.typed_data();
  w->j = j.typed_data();
  w->i_in = i_in.typed_data();
  w->j_in = j_in.typed_data();
  w->n = i.element_count();
  w->n_in = i_in.element_count();
  w->cells = n * k;
  const int64_t total = w->n + w->n_in;
  const int64_t threads = std::max<int64_t>(1, pool.num_threads());
  w->chunks = std::clamp<int64_t>(std::min(threads, total / kMinChunk), 1, kMaxChunks);
  w->size = (total + w->chunks - 1) / w->chunks;
  w->scratch.assign(w->chunks * w->cells, 0.0);
  for (int64_t q = 1; q < w->chunks; ++q) pool.Schedule([w] { w->drain(); });
  w->drain();
  while (w->done.load(std::memory_order_acquire) < w->chunks) std::this_thread::yield();
  double* sums = w->scratch.data();
  for (int64_t q = 1; q < w->chunks; ++q) {
    const double* part = sums + q * w->cells;
    for (int64_t e = 0; e < w->cells; ++e) sums[e] += part[e];
  }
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
                              ffi::Ffi::Bind()
                                  .Ctx<ffi::ThreadPool>()
                                  .Arg<F64>().Arg<F64>().Arg<F64>().Arg<F64>()
                                  .Arg<F64>().Arg<F64>().Arg<F64>().Arg<F64>()
                                  .Arg<F64>().Arg<F64>().Arg<F64>().Arg<F64>()
                                  .Arg<S32>().Arg<S32>().Arg<S32>().Arg<S32>()
                                  .Ret<F64>().Ret<F64>().Ret<F64>().Ret<F64>().Ret<F64>()
                                  .Attr<int64_t>("flags").Attr<int64_t>("k")
                                  .Attr<int64_t>("moment_at").Attr<int64_t>("grad_at")
                                  .Attr<double>("h").Attr<double>("nu")
                                  .Attr<double>("beta_max").Attr<double>("diffusion")
                                  .Attr<double>("norm_w").Attr<double>("norm_f")
                                  .Attr<double>("period_x").Attr<double>("period_y"));
