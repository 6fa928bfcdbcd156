// The fused pair pass of sphjax.fluid.pair_pass as one loop over the pairs (sphjax.native).
//
// The same arithmetic as the XLA pass, pair by pair, with the per-particle tables it builds
// (one padding row at index N). Each pair's contributions to b are scattered at once; those
// to a are summed in registers while the pairs of a run on (the lists are sorted by i).
// The terms a scene does not use are compiled out (template flags). A large list is cut
// into one chunk per thread of XLA's intra-op pool, each summed into a buffer of its own;
// the buffers are added in a fixed order, so a machine repeats its results bit for bit.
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
  int64_t flags, k, moment_at, grad_at;
  double h, nu, beta_max, diffusion, norm_w, norm_f, period_x, period_y;
};

inline double wrap(double dr, double period, bool periodic) {
  return periodic ? dr - period * std::nearbyint(dr / period) : dr;
}

// W and (1/r) dW/dr of the kernel at q = min(r / h, 2) (sphjax.kernels), without branches
inline void kernel(const Consts& c, double r2, double* w, double* f) {
  const double r = r2 > 0.0 ? std::sqrt(r2) : 0.0;
  const double q = std::min(r / c.h, 2.0);
  if (c.flags & kWendland) {
    const double s = 1.0 - 0.5 * q, s3 = s * s * s;
    *w = c.norm_w * (s3 * s) * (2.0 * q + 1.0);
    *f = -5.0 * c.norm_f * s3;
    return;
  }
  const double s = 2.0 - q;
  const bool in = q < 1.0;
  const double wi = 1.0 - 1.5 * q * q + 0.75 * q * q * q, wo = 0.25 * s * s * s;
  const double fi = -3.0 + 2.25 * q, fo = -0.75 * s * s / std::max(q, 1.0);
  *w = c.norm_w * (in ? wi : wo);
  *f = c.norm_f * (in ? fi : fo);
}

template <bool WALLS, bool BND, bool CORR, bool DIFF>
void pairs(const Tables& tab, const Consts& cst, const int32_t* __restrict ii,
           const int32_t* __restrict jj, int64_t n, double* __restrict out) {
  const Tables t = tab;
  const Consts c = cst;
  const int64_t k = c.k, mom = c.moment_at, gat = c.grad_at;
  const bool cc = c.flags & kCorrectedContinuity;
  const bool px = c.flags & kPeriodicX, py = c.flags & kPeriodicY;
  const double support2 = 4.0 * c.h * c.h;
  double acc[16] = {0.0};  // the sums of the current row a (pairs come sorted by a)
  int64_t row = n > 0 ? ii[0] : 0;
  auto flush = [&]() {
    double* o = out + k * row;
    for (int64_t q = 0; q < k; ++q) {
      o[q] += acc[q];
      acc[q] = 0.0;
    }
  };
  for (int64_t e = 0; e < n; ++e) {
    const int64_t a = ii[e], b = jj[e];
    if (a != row) {
      flush();
      row = a;
    }
    const double dx = wrap(t.x[2 * a] - t.x[2 * b], c.period_x, px);
    const double dy = wrap(t.x[2 * a + 1] - t.x[2 * b + 1], c.period_y, py);
    const double r2 = dx * dx + dy * dy;
    if (r2 >= support2) continue;  // beyond the kernel's support every term is zero
    double w, f;
    kernel(c, r2, &w, &f);
    const double gx = dx * f, gy = dy * f;
    double cx = gx, cy = gy;
    if constexpr (CORR) {
      const double* la = t.L + 4 * a;
      const double* lb = t.L + 4 * b;
      cx = 0.5 * (la[0] + lb[0]) * gx + 0.5 * (la[1] + lb[1]) * gy;
      cy = 0.5 * (la[2] + lb[2]) * gx + 0.5 * (la[3] + lb[3]) * gy;
    }
    const double pr = -(t.p_rho2[a] + t.p_rho2[b]);
    const double vax = t.v[2 * a], vay = t.v[2 * a + 1], vbx = t.v[2 * b], vby = t.v[2 * b + 1];
    double dvx = vax - vbx, dvy = vay - vby;
    const double sx = dvx, sy = dvy;
    if constexpr (WALLS) {
      const double wa = t.wall[a], wb = t.wall[b];
      const double ratio = wb > wa ? t.d[b] * t.inv_d[a] : (wa > wb ? t.d[a] * t.inv_d[b] : 0.0);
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
      acc[mom] += vol_b * mxx;
      acc[mom + 1] += vol_b * mxy;
      acc[mom + 2] += vol_b * myy;
      ob[mom] += vol_a * mxx;
      ob[mom + 1] += vol_a * mxy;
      ob[mom + 2] += vol_a * myy;
    }
    if constexpr (DIFF) {
      const double dr = rho_b - rho_a;
      acc[gat] += vol_b * dr * gx;
      acc[gat + 1] += vol_b * dr * gy;
      ob[gat] += vol_a * dr * gx;
      ob[gat + 1] += vol_a * dr * gy;
    }
  }
  if (n > 0) flush();
}

template <bool CORR, bool DIFF>
void both(const Tables& t, const Consts& c, const int32_t* i, const int32_t* j, int64_t n,
          const int32_t* i_in, const int32_t* j_in, int64_t n_in, double* out) {
  const bool walls = c.flags & kWalls, bnd = c.flags & kBoundaries;
  if (walls && bnd) pairs<true, true, CORR, DIFF>(t, c, i, j, n, out);
  else if (walls) pairs<true, false, CORR, DIFF>(t, c, i, j, n, out);
  else if (bnd) pairs<false, true, CORR, DIFF>(t, c, i, j, n, out);
  else pairs<false, false, CORR, DIFF>(t, c, i, j, n, out);
  pairs<false, false, CORR, DIFF>(t, c, i_in, j_in, n_in, out);
}

void dispatch(const Tables& t, const Consts& c, const int32_t* i, const int32_t* j, int64_t n,
              const int32_t* i_in, const int32_t* j_in, int64_t n_in, double* out) {
  const bool corr = c.flags & kCorr, diff = c.flags & kDiffusion;
  if (corr && diff) both<true, true>(t, c, i, j, n, i_in, j_in, n_in, out);
  else if (corr) both<true, false>(t, c, i, j, n, i_in, j_in, n_in, out);
  else if (diff) both<false, true>(t, c, i, j, n, i_in, j_in, n_in, out);
  else both<false, false>(t, c, i, j, n, i_in, j_in, n_in, out);
}

// The pairs (outer, then inner) in equal chunks, taken by whichever thread comes first; it
// outlives the call if a scheduled task starts late (and then finds nothing left to do).
struct Work {
  Tables t;
  Consts c;
  const int32_t *i, *j, *i_in, *j_in;
  int64_t n, n_in, chunks, size, cells;
  double* out;                  // chunk 0 sums here
  std::vector<double> scratch;  // chunks 1, 2, ... sum here
  std::atomic<int64_t> next{0}, done{0};

  void run(int64_t chunk) {
    double* o = chunk == 0 ? out : scratch.data() + (chunk - 1) * cells;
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

ffi::Error PairPassImpl(ffi::ThreadPool pool, F64 x, F64 v, F64 rho, F64 inv_rho, F64 p_rho2,
                        F64 m, F64 vol, F64 p, F64 source, F64 L, F64 lap, F64 d, F64 inv_d,
                        F64 wall, F64 fluid, F64 grad_rho, S32 i, S32 j, S32 i_in, S32 j_in,
                        ffi::ResultBuffer<ffi::F64> out, int64_t flags, int64_t k,
                        int64_t moment_at, int64_t grad_at, double h, double nu,
                        double beta_max, double diffusion, double norm_w, double norm_f,
                        double period_x, double period_y) {
  if (k > 16) return ffi::Error(ffi::ErrorCode::kInvalidArgument, "pair pass: k > 16 columns");
  auto w = std::make_shared<Work>();
  w->t = Tables{x.typed_data(),      v.typed_data(),      rho.typed_data(),   inv_rho.typed_data(),
                p_rho2.typed_data(), m.typed_data(),      vol.typed_data(),   p.typed_data(),
                source.typed_data(), L.typed_data(),      lap.typed_data(),   d.typed_data(),
                inv_d.typed_data(),  wall.typed_data(),   fluid.typed_data(), grad_rho.typed_data()};
  w->c = Consts{flags, k,  moment_at, grad_at, h,        nu,
                beta_max, diffusion, norm_w, norm_f, period_x, period_y};
  w->i = i.typed_data();
  w->j = j.typed_data();
  w->i_in = i_in.typed_data();
  w->j_in = j_in.typed_data();
  w->n = i.element_count();
  w->n_in = i_in.element_count();
  w->cells = out->element_count();
  w->out = out->typed_data();
  const int64_t total = w->n + w->n_in;
  const int64_t threads = std::max<int64_t>(1, pool.num_threads());
  w->chunks = std::clamp<int64_t>(std::min(threads, total / kMinChunk), 1, kMaxChunks);
  w->size = (total + w->chunks - 1) / w->chunks;
  std::memset(w->out, 0, sizeof(double) * w->cells);
  w->scratch.assign((w->chunks - 1) * w->cells, 0.0);
  for (int64_t q = 1; q < w->chunks; ++q) pool.Schedule([w] { w->drain(); });
  w->drain();
  while (w->done.load(std::memory_order_acquire) < w->chunks) std::this_thread::yield();
  for (int64_t q = 1; q < w->chunks; ++q) {
    const double* part = w->scratch.data() + (q - 1) * w->cells;
    for (int64_t e = 0; e < w->cells; ++e) w->out[e] += part[e];
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(SphjaxPairPass, PairPassImpl,
                              ffi::Ffi::Bind()
                                  .Ctx<ffi::ThreadPool>()
                                  .Arg<F64>().Arg<F64>().Arg<F64>().Arg<F64>()
                                  .Arg<F64>().Arg<F64>().Arg<F64>().Arg<F64>()
                                  .Arg<F64>().Arg<F64>().Arg<F64>().Arg<F64>()
                                  .Arg<F64>().Arg<F64>().Arg<F64>().Arg<F64>()
                                  .Arg<S32>().Arg<S32>().Arg<S32>().Arg<S32>()
                                  .Ret<F64>()
                                  .Attr<int64_t>("flags").Attr<int64_t>("k")
                                  .Attr<int64_t>("moment_at").Attr<int64_t>("grad_at")
                                  .Attr<double>("h").Attr<double>("nu")
                                  .Attr<double>("beta_max").Attr<double>("diffusion")
                                  .Attr<double>("norm_w").Attr<double>("norm_f")
                                  .Attr<double>("period_x").Attr<double>("period_y"));
