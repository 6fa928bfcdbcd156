// What the pair pass (pair_pass.cc) and its adjoint (pair_adjoint.cc) share: the fields a
// pair reads, the kernel, the geometry of a block of pairs, and the threads that share a list.
#pragma once

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <memory>
#include <thread>
#include <type_traits>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace sphjax {

namespace ffi = xla::ffi;
using F64 = ffi::Buffer<ffi::F64>;
using S32 = ffi::Buffer<ffi::S32>;

enum Flags : int64_t {
  kBoundaries = 1, kCorr = 2, kWalls = 4, kDiffusion = 8, kCorrectedContinuity = 16,
  kWendland = 32, kPeriodicX = 64, kPeriodicY = 128,
};

struct Tables {
  const double *x, *v, *rho, *inv_rho, *p_rho2, *m, *vol, *p, *source, *L, *lap, *d, *inv_d,
      *wall, *fluid, *grad_rho;
};

// the cotangents of the pass's sums (acc, drho, bsum, moment, grad_rho), read by its adjoint
struct Cotangents {
  const double *acc, *drho, *bsum, *moment, *grad;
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

struct Work;
// a pass over the outer pairs (i, j) and the inner pairs (i_in, j_in), adding into out
using Pass = void (*)(const Work& w, const int32_t* i, const int32_t* j, int64_t n,
                      const int32_t* i_in, const int32_t* j_in, int64_t n_in, double* out);

// The pairs (outer, then inner) in equal chunks, taken by whichever thread comes first; it
// outlives the call if a scheduled task starts late (and then finds nothing left to do).
struct Work {
  Tables t;
  Cotangents u;
  Consts c;
  Pass pass;
  const int32_t *i, *j, *i_in, *j_in;
  int64_t n, n_in, chunks, size, cells;
  std::vector<double> scratch;  // chunk q sums at q * cells
  std::atomic<int64_t> next{0}, done{0};

  void run(int64_t chunk) {
    double* o = scratch.data() + chunk * cells;
    const int64_t lo = chunk * size, hi = std::min(lo + size, n + n_in);
    const int64_t a = std::min(lo, n), b = std::min(hi, n);
    const int64_t a_in = std::max(lo, n) - n, b_in = std::max(hi, n) - n;
    pass(*this, i + a, j + a, b - a, i_in + a_in, j_in + a_in, b_in - a_in, o);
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

// The fields and the lists a pass reads, into w (its tables: the fields as they are and the
// quotients ``quo`` formed of them, which must outlive the pass).
inline void read(Work& w, const Quotients& quo, F64& x, F64& v, F64& rho, F64& p, F64& m,
                 F64& source, F64& L, F64& lap, F64& d, F64& wall, F64& fluid, F64& grad_rho,
                 S32& i, S32& j, S32& i_in, S32& j_in) {
  w.t = Tables{x.typed_data(),     v.typed_data(),       rho.typed_data(),
               quo.inv_rho.data(), quo.p_rho2.data(),    m.typed_data(),
               quo.vol.data(),     p.typed_data(),       data_or_null(source),
               data_or_null(L),    data_or_null(lap),    data_or_null(d),
               quo.inv_d.data(),   data_or_null(wall),   data_or_null(fluid),
               data_or_null(grad_rho)};
  w.i = i.typed_data();
  w.j = j.typed_data();
  w.i_in = i_in.typed_data();
  w.j_in = j_in.typed_data();
  w.n = i.element_count();
  w.n_in = i_in.element_count();
}

// The FFI binding of what a pass reads (``read``): the thread pool, the twelve fields of
// sphjax.native.FIELDS and the four lists; a handler adds its own arguments and results.
inline auto bind_fields() {
  return ffi::Ffi::Bind()
      .Ctx<ffi::ThreadPool>()
      .Arg<F64>().Arg<F64>().Arg<F64>().Arg<F64>()
      .Arg<F64>().Arg<F64>().Arg<F64>().Arg<F64>()
      .Arg<F64>().Arg<F64>().Arg<F64>().Arg<F64>()
      .Arg<S32>().Arg<S32>().Arg<S32>().Arg<S32>();
}

// Loop<WENDLAND, WALLS, BND, CORR, DIFF>::run(w, i, j, n, out) over the outer pairs with the
// scene's wall and boundary terms, then over the inner pairs without: the flags of w.c as
// template arguments, so that the terms a scene does not use are compiled out.
template <template <bool, bool, bool, bool, bool> class Loop>
void over_pairs(const Work& w, const int32_t* i, const int32_t* j, int64_t n,
                const int32_t* i_in, const int32_t* j_in, int64_t n_in, double* out) {
  auto with = [&](auto wendland, auto corr, auto diff) {
    constexpr bool W = decltype(wendland)::value, C = decltype(corr)::value;
    constexpr bool D = decltype(diff)::value;
    const bool walls = w.c.flags & kWalls, bnd = w.c.flags & kBoundaries;
    if (walls && bnd) Loop<W, true, true, C, D>::run(w, i, j, n, out);
    else if (walls) Loop<W, true, false, C, D>::run(w, i, j, n, out);
    else if (bnd) Loop<W, false, true, C, D>::run(w, i, j, n, out);
    else Loop<W, false, false, C, D>::run(w, i, j, n, out);
    Loop<W, false, false, C, D>::run(w, i_in, j_in, n_in, out);
  };
  auto kernel = [&](auto wendland) {
    const bool corr = w.c.flags & kCorr, diff = w.c.flags & kDiffusion;
    using T = std::true_type;
    using F = std::false_type;
    if (corr && diff) with(wendland, T{}, T{});
    else if (corr) with(wendland, T{}, F{});
    else if (diff) with(wendland, F{}, T{});
    else with(wendland, F{}, F{});
  };
  if (w.c.flags & kWendland) kernel(std::true_type{});
  else kernel(std::false_type{});
}

// The pass over the pairs, cut into chunks that the pool's threads take (a chunk's sums
// into a buffer of its own, ``cells`` wide); the buffers are added in a fixed order into the
// first, which is returned.
inline const double* run_chunks(ffi::ThreadPool& pool, const std::shared_ptr<Work>& w) {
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
  return sums;
}

}  // namespace sphjax
