// Per-pixel pieces of the render op shared by the CPU (csrc/cpu) and CUDA (csrc/cuda) kernels.
//
// render(image [B,C,H,W], disparity [B,1,H,W], baseline, fill_iters)
//   -> rendered [B,C,H,W] (image dtype, target-aligned), rendered_disparity [B,1,H,W] (disparity dtype,
//      target-aligned), hole [B,1,H,W] bool (target-aligned), valid [B,1,H,W] bool (source-aligned).
//
// * source pixel x with finite disparity d moves to t = floor((x - baseline*d) + 0.5), every step rounded to
//   float32 (both backends are compiled without floating-point contraction, so no fused multiply-add);
// * z-buffer key = (order-preserving bits of float32 d) << 32 | ~x: the largest disparity wins, then the
//   smallest x. Key 0 means "nothing landed" (every finite d maps to a key > 0);
// * fill level of a target pixel = chessboard distance to the nearest landed pixel (0 = landed), capped:
//   kUnfilled when it exceeds fill_iters. Pass k of the hole filling sets every level-k pixel to the mean of
//   its level-(k-1) neighbours (neighbour levels differ by at most 1, so these are exactly its neighbours that
//   were filled before pass k). Pixels left unfilled take the source pixel at the same location.
// * backward: the op is linear in image and disparity once the winners are fixed; the transposed hole
//   filling runs the passes in reverse as gathers (no atomics), then each winning source gathers its target.
//
// All tensors are contiguous; the plane of batch b starts at b*H*W (masks, disparity) or (b*C+c)*H*W.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>

#if defined(__CUDACC__)
#define PS_HD __host__ __device__ __forceinline__
#define PS_UNROLL _Pragma("unroll")
#else
#define PS_HD inline
#define PS_UNROLL
#endif

// Programmatic dependent launch (sm_90 and later; no-ops elsewhere and on the host): a kernel launched with
// cudaLaunchAttributeProgrammaticStreamSerialization may start once every block of the kernel before it has called
// pdl_launch_dependents (or ended), and pdl_wait returns once that kernel has ended and its writes are visible. A
// kernel calls pdl_launch_dependents at its start only where the next kernel waits before it reads anything.
#if defined(__CUDACC__)
__device__ __forceinline__ void pdl_launch_dependents() {
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 900
  asm volatile("griddepcontrol.launch_dependents;" ::: "memory");
#endif
}
__device__ __forceinline__ void pdl_wait() {
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 900
  asm volatile("griddepcontrol.wait;" ::: "memory");
#endif
}
#else
inline void pdl_launch_dependents() {}
inline void pdl_wait() {}
#endif

namespace pseudostereo {

constexpr uint8_t kUnfilled = 255;
// Largest number of fill passes representable in the uint8 level map (255 = unfilled).
constexpr int kMaxFillIters = 254;

// The 8 neighbours, in a fixed order (row-major, centre skipped); constant-folded in unrolled loops.
PS_HD int nb_dy(int i) { return i < 3 ? -1 : (i < 5 ? 0 : 1); }
PS_HD int nb_dx(int i) { return (i == 0 || i == 3 || i == 5) ? -1 : ((i == 1 || i == 6) ? 0 : 1); }

PS_HD uint32_t float_bits(float v) {
#if defined(__CUDA_ARCH__)
  return __float_as_uint(v);
#else
  uint32_t u;
  std::memcpy(&u, &v, sizeof(u));
  return u;
#endif
}

// Target column of source column x, or -1 when the pixel is dropped (non-finite or out of [0, W)).
// floor(v) lies in [0, W) exactly when v does (W is an integer), and for v >= 0 the integer conversion is the
// floor; the comparisons are done in float before any cast ((int)NaN is undefined). Needs W <= 2^24.
PS_HD int64_t target_column(int64_t x, float baseline, float d, int64_t W) {
  const float shift = baseline * d;
  const float v = (static_cast<float>(x) - shift) + 0.5f;
  if (!(v >= 0.0f) || !(v < static_cast<float>(W))) return -1;  // also true for NaN
  return static_cast<int64_t>(v);
}

// Order-preserving map of a float32 to uint32; -0 is mapped like +0.
PS_HD uint32_t orderable(float d) {
  const uint32_t u = float_bits(d + 0.0f);
  return (u & 0x80000000u) ? ~u : (u | 0x80000000u);
}

PS_HD uint64_t zkey(float d, int64_t x) {
  return (static_cast<uint64_t>(orderable(d)) << 32) | static_cast<uint64_t>(~static_cast<uint32_t>(x));
}

PS_HD int64_t key_source(uint64_t key) {
  return static_cast<int64_t>(~static_cast<uint32_t>(key & 0xffffffffull));
}

// Chessboard distance from (y, x) to the nearest non-hole pixel of the plane, or kUnfilled beyond F.
PS_HD uint8_t fill_level(const bool* hole, int64_t H, int64_t W, int64_t y, int64_t x, int F) {
  if (!hole[y * W + x]) return 0;
  for (int r = 1; r <= F; ++r) {
    const int64_t y0 = y - r, y1 = y + r, x0 = x - r, x1 = x + r;
    const int64_t xa = x0 < 0 ? 0 : x0, xb = x1 >= W ? W - 1 : x1;
    const int64_t ya = y0 < 0 ? 0 : y0, yb = y1 >= H ? H - 1 : y1;
    if (y0 >= 0)
      for (int64_t xx = xa; xx <= xb; ++xx)
        if (!hole[y0 * W + xx]) return static_cast<uint8_t>(r);
    if (y1 < H)
      for (int64_t xx = xa; xx <= xb; ++xx)
        if (!hole[y1 * W + xx]) return static_cast<uint8_t>(r);
    if (x0 >= 0)
      for (int64_t yy = ya; yy <= yb; ++yy)
        if (!hole[yy * W + x0]) return static_cast<uint8_t>(r);
    if (x1 < W)
      for (int64_t yy = ya; yy <= yb; ++yy)
        if (!hole[yy * W + x1]) return static_cast<uint8_t>(r);
    if (y0 < 0 && y1 >= H && x0 < 0 && x1 >= W) break;  // the ring has left the image on every side
  }
  return kUnfilled;
}

// The same levels in two separable steps (the CUDA term kernels), with independent loads and no early exit:
// row_distance gives each pixel the distance to the nearest landed pixel of its own row, capped at F + 1 (0 when
// landed); level_from_rows takes the minimum over the rows y - F .. y + F of max(|dy|, that distance), which is
// the chessboard distance, and kUnfilled beyond F (the CPU kernel's levels are computed the same way, from its
// row lists).
// row_distance_if takes the row as a predicate on its columns (the CUDA splat asks its z-buffer keys).
template <typename IsHole>
PS_HD uint8_t row_distance_if(const IsHole& is_hole, int64_t W, int64_t x, int F) {
  if (!is_hole(x)) return 0;
  int d = F + 1;
  for (int r = F; r >= 1; --r)
    if ((x - r >= 0 && !is_hole(x - r)) || (x + r < W && !is_hole(x + r))) d = r;
  return static_cast<uint8_t>(d);
}

PS_HD uint8_t row_distance(const bool* hole, int64_t W, int64_t y, int64_t x, int F) {
  const bool* row = hole + y * W;
  return row_distance_if([row](int64_t i) { return row[i]; }, W, x, F);
}

PS_HD uint8_t level_from_rows(const uint8_t* hd, int64_t H, int64_t W, int64_t y, int64_t x, int F) {
  if (hd[y * W + x] == 0) return 0;
  int best = F + 1;
  for (int dy = -F; dy <= F; ++dy) {
    const int64_t yy = y + dy;
    if (yy < 0 || yy >= H) continue;
    const int ady = dy < 0 ? -dy : dy;
    const int h = hd[yy * W + x];
    const int v = h > ady ? h : ady;
    if (v < best) best = v;
  }
  return best > F ? kUnfilled : static_cast<uint8_t>(best);
}

// Bit i set when neighbour i of (y, x) is inside the plane and has the given level.
PS_HD uint32_t neighbours_with_level(const uint8_t* level, int64_t H, int64_t W, int64_t y, int64_t x,
                                     uint8_t want) {
  uint32_t mask = 0;
PS_UNROLL
  for (int i = 0; i < 8; ++i) {
    const int64_t yy = y + nb_dy(i), xx = x + nb_dx(i);
    if (yy >= 0 && yy < H && xx >= 0 && xx < W && level[yy * W + xx] == want) mask |= (1u << i);
  }
  return mask;
}

// Bit i set when neighbour i of (y, x) is inside the plane and landed (no hole): its level-0 neighbours, read
// from the hole mask.
PS_HD uint32_t neighbours_landed(const bool* hole, int64_t H, int64_t W, int64_t y, int64_t x) {
  uint32_t mask = 0;
PS_UNROLL
  for (int i = 0; i < 8; ++i) {
    const int64_t yy = y + nb_dy(i), xx = x + nb_dx(i);
    if (yy >= 0 && yy < H && xx >= 0 && xx < W && !hole[yy * W + xx]) mask |= (1u << i);
  }
  return mask;
}

PS_HD int popcount8(uint32_t m) {
#if defined(__CUDA_ARCH__)
  return __popc(m & 0xffu);  // one POPC; the loop below was 16 instructions a call on sm_90
#else
  int n = 0;
PS_UNROLL
  for (int i = 0; i < 8; ++i) n += (m >> i) & 1u;
  return n;
#endif
}

// Loads of the level map. The CUDA forward passes update it in place while neighbours read it: a byte written
// in the same pass reads as kUnfilled or k, never below k, so the result is the same either way; those loads
// and stores are volatile (CUDA) or relaxed atomics (host code) to say so. The CPU kernel computes the whole
// map before the passes, so there it is only read.
struct LevelLoad {
  PS_HD uint8_t operator()(const uint8_t* p) const {
#if defined(__CUDA_ARCH__)
    return *static_cast<const volatile uint8_t*>(p);
#elif defined(__GNUC__)
    return __atomic_load_n(p, __ATOMIC_RELAXED);
#else
    return *p;
#endif
  }
};

PS_HD void level_store(uint8_t* p, uint8_t v) {
#if defined(__CUDA_ARCH__)
  *static_cast<volatile uint8_t*>(p) = v;
#elif defined(__GNUC__)
  __atomic_store_n(p, v, __ATOMIC_RELAXED);
#else
  *p = v;
#endif
}

// Bit i set when neighbour i of (y, x) is inside the plane and its level is below `k` (filled before pass k).
PS_HD uint32_t neighbours_below(const uint8_t* level, int64_t H, int64_t W, int64_t y, int64_t x, int k) {
  const LevelLoad load;
  uint32_t mask = 0;
  PS_UNROLL
  for (int i = 0; i < 8; ++i) {
    const int64_t yy = y + nb_dy(i), xx = x + nb_dx(i);
    if (yy >= 0 && yy < H && xx >= 0 && xx < W && load(level + yy * W + xx) < k) mask |= (1u << i);
  }
  return mask;
}

// Sum in acc_t of v at the neighbours of p selected by `mask`, in neighbour order from 0 (every backend's
// order; the fill passes, forward and transposed, and the gather all add this way).
// neighbour_sum_rows reads the plane through row(yy), a pointer to its row yy (the CUDA band kernels keep some
// rows in scratch of their own), at the neighbours of (y, x).
template <typename acc_t, typename Row>
PS_HD acc_t neighbour_sum_rows(const Row& row, int64_t y, int64_t x, uint32_t mask) {
  acc_t s = acc_t(0);
  PS_UNROLL
  for (int i = 0; i < 8; ++i)
    if ((mask >> i) & 1u) s += static_cast<acc_t>(row(y + nb_dy(i))[x + nb_dx(i)]);
  return s;
}

template <typename acc_t, typename T>
PS_HD acc_t neighbour_sum(const T* v, int64_t W, int64_t p, uint32_t mask) {
  return neighbour_sum_rows<acc_t>([v, W, p](int64_t dy) { return v + p + dy * W; }, 0, 0, mask);
}

// Forward hole filling at pixel p of one plane of `values` (C channels, plane stride HW): the mean of the
// neighbours selected by `mask` (non-empty), accumulated in acc_t and stored in scalar_t.
template <typename scalar_t, typename acc_t>
PS_HD void fill_mean(scalar_t* values, int64_t C, int64_t HW, int64_t W, int64_t p, uint32_t mask) {
  const acc_t n = static_cast<acc_t>(popcount8(mask));
  for (int64_t c = 0; c < C; ++c)
    values[c * HW + p] = static_cast<scalar_t>(neighbour_sum<acc_t>(values + c * HW, W, p, mask) / n);
}

template <typename scalar_t>
PS_HD void copy_pixel(scalar_t* dst, const scalar_t* src, int64_t C, int64_t HW, int64_t p) {
  for (int64_t c = 0; c < C; ++c) dst[c * HW + p] = src[c * HW + p];
}

// Backward pass k (run for k = F .. 1) at a level-(k-1) pixel p: E[p] = sum over level-k neighbours q of
// (grad[q] + E[q]) / n_q, where n_q is the number of level-(k-1) neighbours of q (those it averaged).
// eflag[q] != 0 marks pixels whose E was written (by an earlier backward pass); this pass marks p.
template <typename scalar_t, typename acc_t>
PS_HD void fill_backward_pixel(const scalar_t* grad, acc_t* extra, int64_t C, int64_t HW, const uint8_t* level,
                               uint8_t* eflag, int64_t H, int64_t W, int64_t y, int64_t x, int k) {
  const int64_t p = y * W + x;
  if (level[p] != k - 1) return;
  const uint32_t m = neighbours_with_level(level, H, W, y, x, static_cast<uint8_t>(k));
  if (m == 0) return;
  acc_t w[8];
  bool e[8];
  PS_UNROLL
  for (int i = 0; i < 8; ++i) {
    w[i] = acc_t(0);
    e[i] = false;
    if ((m >> i) & 1u) {
      const int64_t yy = y + nb_dy(i), xx = x + nb_dx(i);
      w[i] = acc_t(1) / static_cast<acc_t>(
                            popcount8(neighbours_with_level(level, H, W, yy, xx, static_cast<uint8_t>(k - 1))));
      e[i] = eflag[yy * W + xx] != 0;
    }
  }
  for (int64_t c = 0; c < C; ++c) {
    const scalar_t* g = grad + c * HW;
    const acc_t* ex = extra + c * HW;
    acc_t s = acc_t(0);
    PS_UNROLL
    for (int i = 0; i < 8; ++i) {
      if ((m >> i) & 1u) {
        const int64_t q = p + nb_dy(i) * W + nb_dx(i);
        acc_t gq = static_cast<acc_t>(g[q]);
        if (e[i]) gq += ex[q];
        s += gq * w[i];
      }
    }
    extra[c * HW + p] = s;
  }
  eflag[p] = 1;
}

// The transposed filling in "term" form (the CUDA kernels of PSEUDOSTEREO_CUDA_FILL=term): pass k (k = F .. 1)
// visits the level-k pixels q only and stores T[q] = (grad[q] + E[q]) / n_q, where E[q] = the sum of T over q's
// level-(k+1) neighbours (in neighbour order) and n_q = q's number of level-(k-1) neighbours.
// fill_backward_pixel computes, at each level-(k-1) pixel, the sum of the same terms in the same order with the
// same operations, so E is bitwise the same; but each term is computed once, by its own pixel, instead of once
// per neighbour, and a pass has work only at the pixels of its level. T is stored in the extra-gradient buffer
// at q (a hole; the gather reads that buffer only at landed pixels otherwise).
template <typename scalar_t, typename acc_t>
PS_HD void fill_backward_term(const scalar_t* grad, acc_t* term, int64_t C, int64_t HW, const uint8_t* level,
                              int64_t H, int64_t W, int64_t y, int64_t x, int k, int F) {
  const int64_t p = y * W + x;
  const uint32_t below = neighbours_with_level(level, H, W, y, x, static_cast<uint8_t>(k - 1));
  const uint32_t above = k < F ? neighbours_with_level(level, H, W, y, x, static_cast<uint8_t>(k + 1)) : 0u;
  const acc_t w = acc_t(1) / static_cast<acc_t>(popcount8(below));
  for (int64_t c = 0; c < C; ++c) {
    acc_t g = static_cast<acc_t>(grad[c * HW + p]);
    if (above != 0u) g += neighbour_sum<acc_t>(term + c * HW, W, p, above);
    term[c * HW + p] = g * w;
  }
}

// The final gather's sum at a source pixel, in this order (every backend): its target's gradient gq when it won,
// plus the target's extra gradient eq when it has one, plus the gradient gp at its own position when that
// position was left unfilled and took the source pixel.
template <typename acc_t>
PS_HD acc_t gather_sum(bool won, acc_t gq, bool ext, acc_t eq, bool fallback, acc_t gp) {
  acc_t s = acc_t(0);
  if (won) {
    s = gq;
    if (ext) s += eq;
  }
  if (fallback) s += gp;
  return s;
}

// Final backward gather at source pixel p = (y, x): a winning source (t >= 0) receives the total gradient of
// its target t; an unfilled target at p itself (filled from the source) adds its own gradient.
template <typename scalar_t, typename acc_t>
PS_HD void gather_backward_pixel(const scalar_t* grad, const acc_t* extra, scalar_t* out, int64_t C, int64_t HW,
                                 const uint8_t* level, const uint8_t* eflag, int64_t W, int64_t y, int64_t x,
                                 int64_t t, int F) {
  const int64_t p = y * W + x;
  const int64_t q = y * W + t;
  const bool won = t >= 0;
  const bool fallback = F > 0 && level[p] == kUnfilled;
  const bool ext = won && eflag[q] != 0;
  for (int64_t c = 0; c < C; ++c) {
    const acc_t gq = won ? static_cast<acc_t>(grad[c * HW + q]) : acc_t(0);
    const acc_t eq = ext ? extra[c * HW + q] : acc_t(0);
    const acc_t gp = fallback ? static_cast<acc_t>(grad[c * HW + p]) : acc_t(0);
    out[c * HW + p] = static_cast<scalar_t>(gather_sum(won, gq, ext, eq, fallback, gp));
  }
}

// The final gather after fill_backward_term: as gather_backward_pixel, with the target's extra gradient summed
// here from the terms of its level-1 neighbours (the sum fill_backward_pixel's pass 1 would have stored).
template <typename scalar_t, typename acc_t>
PS_HD void gather_backward_term_pixel(const scalar_t* grad, const acc_t* term, scalar_t* out, int64_t C, int64_t HW,
                                      const uint8_t* level, int64_t H, int64_t W, int64_t y, int64_t x, int64_t t,
                                      int F) {
  const int64_t p = y * W + x;
  const int64_t q = y * W + t;
  const bool won = t >= 0;
  const bool fallback = F > 0 && level[p] == kUnfilled;
  const uint32_t m = won && F > 0 ? neighbours_with_level(level, H, W, y, t, 1) : 0u;
  const bool ext = m != 0u;
  for (int64_t c = 0; c < C; ++c) {
    const acc_t gq = won ? static_cast<acc_t>(grad[c * HW + q]) : acc_t(0);
    const acc_t eq = ext ? neighbour_sum<acc_t>(term + c * HW, W, q, m) : acc_t(0);
    const acc_t gp = fallback ? static_cast<acc_t>(grad[c * HW + p]) : acc_t(0);
    out[c * HW + p] = static_cast<scalar_t>(gather_sum(won, gq, ext, eq, fallback, gp));
  }
}

}  // namespace pseudostereo
