// The pair lists of sphjax.neighbors found directly (sphjax.native): a cell list and, for
// each particle a, the particles b > a of its own and the adjacent cells within the radius.
//
// Pairs come sorted by a, each once (i < j), in fixed-capacity lists padded with N: pairs
// of two INNER particles in the inner list, all others in the outer list; pairs with a
// SKIP particle, or of two excluded particles, nowhere. A list that overflows keeps its
// first pairs and reports its full count, so the caller sees the overflow.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;
using F64 = ffi::Buffer<ffi::F64>;
using S32 = ffi::Buffer<ffi::S32>;

namespace {

constexpr int32_t kSkip = 0, kInner = 2;  // sphjax.neighbors roles

// One axis of the cell grid: periodic over [0, period), or spanning the particles' range.
struct Axis {
  bool periodic;
  double lo, size, period;
  int64_t cells;

  Axis(const double* x, int64_t n, int64_t d, bool per, double period_, double radius)
      : periodic(per), lo(0.0), period(period_) {
    double hi = period_;
    if (!periodic) {
      lo = INFINITY;
      hi = -INFINITY;
      for (int64_t a = 0; a < n; ++a) {
        const double v = x[2 * a + d];
        if (std::isfinite(v)) lo = std::min(lo, v), hi = std::max(hi, v);
      }
      if (!(hi > lo)) lo = 0.0, hi = 1.0;
    }
    // cells at least one radius wide; at most 4096 of them (a stray particle far off)
    cells = std::clamp<int64_t>(static_cast<int64_t>((hi - lo) / radius), 1, 4096);
    size = (hi - lo) / static_cast<double>(cells);
  }

  int64_t cell(double v) const {
    if (periodic) v -= period * std::floor(v / period);
    const double c = (v - lo) / size;
    if (!(c > 0.0)) return 0;  // also NaN: such a particle pairs with nothing
    if (!(c < static_cast<double>(cells))) return cells - 1;  // also +inf
    return static_cast<int64_t>(c);
  }

  // the distinct cells next to c (c itself included)
  int neighbours(int64_t c, int64_t* out) const {
    int k = 0;
    for (int64_t d = -1; d <= 1; ++d) {
      int64_t m = c + d;
      if (periodic) m = ((m % cells) + cells) % cells;
      else if (m < 0 || m >= cells) continue;
      if (std::find(out, out + k, m) == out + k) out[k++] = m;
    }
    return k;
  }

  double wrap(double dr) const { return periodic ? dr - period * std::nearbyint(dr / period) : dr; }
};

ffi::Error FindPairsImpl(F64 x, S32 role, S32 exclude, ffi::ResultBuffer<ffi::S32> i,
                         ffi::ResultBuffer<ffi::S32> j, ffi::ResultBuffer<ffi::S32> i_in,
                         ffi::ResultBuffer<ffi::S32> j_in, ffi::ResultBuffer<ffi::S32> count,
                         double radius, int64_t periodic_x, int64_t periodic_y, double period_x,
                         double period_y) {
  const int64_t n = x.element_count() / 2;
  const double* p = x.typed_data();
  const int32_t* rl = role.element_count() ? role.typed_data() : nullptr;
  const int32_t* ex = exclude.element_count() ? exclude.typed_data() : nullptr;
  const Axis ax(p, n, 0, periodic_x, period_x, radius), ay(p, n, 1, periodic_y, period_y, radius);
  // counting sort of the particles by cell, in index order within a cell
  std::vector<int64_t> cell(n), start(ax.cells * ay.cells + 1, 0);
  for (int64_t a = 0; a < n; ++a) {
    cell[a] = ax.cell(p[2 * a]) * ay.cells + ay.cell(p[2 * a + 1]);
    ++start[cell[a] + 1];
  }
  for (size_t c = 1; c < start.size(); ++c) start[c] += start[c - 1];
  std::vector<int64_t> fill(start.begin(), start.end() - 1), order(n);
  for (int64_t a = 0; a < n; ++a) order[fill[cell[a]]++] = a;

  int32_t *oi = i->typed_data(), *oj = j->typed_data();
  int32_t *ii = i_in->typed_data(), *ij = j_in->typed_data();
  const int64_t cap = i->element_count(), cap_in = i_in->element_count();
  int64_t k = 0, k_in = 0;
  const double r2max = radius * radius;
  for (int64_t a = 0; a < n; ++a) {
    if (rl && rl[a] == kSkip) continue;
    int64_t cx[3], cy[3];
    const int nx = ax.neighbours(cell[a] / ay.cells, cx), ny = ay.neighbours(cell[a] % ay.cells, cy);
    for (int u = 0; u < nx; ++u) {
      for (int w = 0; w < ny; ++w) {
        const int64_t c = cx[u] * ay.cells + cy[w];
        for (int64_t s = start[c]; s < start[c + 1]; ++s) {
          const int64_t b = order[s];
          if (b <= a || (rl && rl[b] == kSkip) || (ex && ex[a] && ex[b])) continue;
          const double dx = ax.wrap(p[2 * a] - p[2 * b]), dy = ay.wrap(p[2 * a + 1] - p[2 * b + 1]);
          if (!(dx * dx + dy * dy < r2max)) continue;
          if (rl && rl[a] == kInner && rl[b] == kInner) {
            if (k_in < cap_in) ii[k_in] = a, ij[k_in] = b;
            ++k_in;
          } else {
            if (k < cap) oi[k] = a, oj[k] = b;
            ++k;
          }
        }
      }
    }
  }
  std::fill(oi + std::min(k, cap), oi + cap, n);
  std::fill(oj + std::min(k, cap), oj + cap, n);
  std::fill(ii + std::min(k_in, cap_in), ii + cap_in, n);
  std::fill(ij + std::min(k_in, cap_in), ij + cap_in, n);
  const int64_t big = INT32_MAX;
  count->typed_data()[0] = static_cast<int32_t>(std::min(k, big));
  count->typed_data()[1] = static_cast<int32_t>(std::min(k_in, big));
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(SphjaxFindPairs, FindPairsImpl,
                              ffi::Ffi::Bind()
                                  .Arg<F64>().Arg<S32>().Arg<S32>()
                                  .Ret<S32>().Ret<S32>().Ret<S32>().Ret<S32>().Ret<S32>()
                                  .Attr<double>("radius")
                                  .Attr<int64_t>("periodic_x").Attr<int64_t>("periodic_y")
                                  .Attr<double>("period_x").Attr<double>("period_y"));
