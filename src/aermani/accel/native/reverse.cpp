// One call of the tap-lowered model (accel/sampler/taps_core.py) as one C++ loop: the encoder, condition MLP and FiLM
// once, then the reverse process, each convolution an implicit GEMM over its taps with the bias fused, GroupNorm /
// Mish / FiLM / residual fused per row, the scheduler update; no framework dispatch per op, no allocation per
// call. Plain C ABI, no torch headers: built by accel/sampler/backends/native.py with the system C++ compiler and called
// through ctypes.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

// 16 floats: one AVX-512 register; the compiler splits it where vectors are narrower (AVX2, NEON)
constexpr int V = 16;
typedef float vf __attribute__((vector_size(V * 4)));
typedef int32_t vi __attribute__((vector_size(V * 4)));

template <class T> inline T loadv(const float* p) { T v; std::memcpy(&v, p, sizeof v); return v; }
template <class T> inline void storev(float* p, T v) { std::memcpy(p, &v, sizeof v); }
inline vf load(const float* p) { return loadv<vf>(p); }
inline void store(float* p, vf v) { storev(p, v); }
inline vf splat(float a) { return vf{} + a; }

// e^x for x <= 20 (callers clamp above); below -87 it returns e^-87 (~1.6e-38, still a normal float).
// 2^n e^r with |r| <= ln2/2, r's series to the 6th power: relative error ~2e-7, inside the sampler's 1e-5 contract
inline vf vexp(vf x) {
  x = x < -87.f ? splat(-87.f) : x;
  const vi n = __builtin_convertvector(x * 1.44269504f + 126.5f, vi) - 126;  // round(x / ln2), argument > 0
  const vf r = x - __builtin_convertvector(n, vf) * 0.693147181f;
  vf p = splat(1.f / 720);
  p = p * r + 1.f / 120; p = p * r + 1.f / 24; p = p * r + 1.f / 6; p = p * r + 0.5f; p = p * r + 1.f;
  p = p * r + 1.f;
  const vi bits = (n + 127) << 23;
  vf scale; std::memcpy(&scale, &bits, sizeof scale);
  return p * scale;
}

// mish(v) = v tanh(softplus(v)) = v n / (n + 2), n = e^v (e^v + 2): one exp; above 20 it is v to fp32
inline vf mish(vf v) {
  const vf e = vexp(v < 20.f ? v : splat(20.f)), n = e * (e + 2.f);
  return v > 20.f ? v : v * n / (n + 2.f);
}

// tanh(v) = 1 - 2 / (e^{2v} + 1); e^{2v} saturates harmlessly at e^20 (tanh = 1 to fp32)
inline vf vtanh(vf v) {
  const vf e = vexp(v < 10.f ? v + v : splat(20.f));
  return 1.f - 2.f / (e + 1.f);
}

enum Act { MISH, TANH };
template <Act A> inline vf act(vf v) { return A == MISH ? mish(v) : vtanh(v); }

// the last n < V floats of a row in and out of a vector (the other lanes read as zero and are not written)
inline vf load_n(const float* p, int n) { vf v = {}; std::memcpy(&v, p, n * sizeof(float)); return v; }
inline void store_n(float* p, vf v, int n) { std::memcpy(p, &v, n * sizeof(float)); }

void mish_inplace(float* y, int n) {  // the condition MLP's activations
  int c = 0;
  for (; c + V <= n; c += V) store(y + c, mish(load(y + c)));
  if (c < n) store_n(y + c, mish(load_n(y + c, n - c)), n - c);
}

typedef float vf8 __attribute__((vector_size(32)));  // 8 floats: a width's last 8 columns

// Rows of one convolution's output: y[r, n0 : n0 + NV*WT] = bias + sum_j rows[r][j] (C_in) @ W_j (C_in, ld),
// W_j = W + j*c_out, T a vector of WT floats. RT*NV accumulators stay in registers over all taps and channels.
template <class T, int RT, int NV>
void conv_tile(const float* const* rows, int k, int c_in, const float* W, int ldw, int c_out, int n0,
               const float* bias, float* y, int ldy) {
  constexpr int WT = sizeof(T) / sizeof(float);
  T acc[RT][NV];
  for (int i = 0; i < RT; ++i)
    for (int v = 0; v < NV; ++v) acc[i][v] = bias ? loadv<T>(bias + n0 + v * WT) : T{};
  for (int j = 0; j < k; ++j) {
    const float* x[RT];
    for (int i = 0; i < RT; ++i) x[i] = rows[i * k + j];
    const float* wj = W + (int64_t)j * c_out + n0;
    for (int q = 0; q < c_in; ++q) {
      T w[NV];
      for (int v = 0; v < NV; ++v) w[v] = loadv<T>(wj + (int64_t)q * ldw + v * WT);
      for (int i = 0; i < RT; ++i) {
        const float a = x[i][q];
        for (int v = 0; v < NV; ++v) acc[i][v] += a * w[v];
      }
    }
  }
  for (int i = 0; i < RT; ++i)
    for (int v = 0; v < NV; ++v) storev(y + (int64_t)i * ldy + n0 + v * WT, acc[i][v]);
}

// columns [n0, n1) of every row with plain loops: what is left of a width that is not a multiple of 8
void conv_cols_generic(const float* const* rows, int R, int k, int c_in, const float* W, int ldw, int c_out,
                       int n0, int n1, const float* bias, float* y) {
  for (int r = 0; r < R; ++r) {
    float* yr = y + (int64_t)r * c_out;
    for (int n = n0; n < n1; ++n) yr[n] = bias ? bias[n] : 0.f;
    for (int j = 0; j < k; ++j) {
      const float* x = rows[r * k + j];
      for (int q = 0; q < c_in; ++q)
        for (int n = n0; n < n1; ++n) yr[n] += x[q] * W[(int64_t)q * ldw + j * c_out + n];
    }
  }
}

template <class T, int NV, int RT>
void conv_rows_rt(const float* const* rows, int r, int k, int c_in, const float* W, int ldw, int c_out, int n0,
                  int n1, const float* bias, float* y) {
  for (int n = n0; n < n1; n += NV * (int)(sizeof(T) / sizeof(float)))
    conv_tile<T, RT, NV>(rows + (int64_t)r * k, k, c_in, W, ldw, c_out, n, bias, y + (int64_t)r * c_out, c_out);
}

// columns [n0, n1) (a multiple of the tile's width) of all R rows: tiles of TR rows, then one of the remainder
template <class T, int NV, int TR>
void conv_rows(const float* const* rows, int R, int k, int c_in, const float* W, int ldw, int c_out, int n0, int n1,
               const float* bias, float* y) {
  using Fn = void (*)(const float* const*, int, int, int, const float*, int, int, int, int, const float*, float*);
  static constexpr Fn by_rt[] = {nullptr,
                                 conv_rows_rt<T, NV, 1>, conv_rows_rt<T, NV, 2>, conv_rows_rt<T, NV, 3>,
                                 conv_rows_rt<T, NV, 4>, conv_rows_rt<T, NV, 5>, conv_rows_rt<T, NV, 6>,
                                 conv_rows_rt<T, NV, 7>, conv_rows_rt<T, NV, 8>, conv_rows_rt<T, NV, 9>,
                                 conv_rows_rt<T, NV, 10>, conv_rows_rt<T, NV, 11>, conv_rows_rt<T, NV, 12>};
  static_assert(TR <= 12, "tile rows");
  int r = 0;
  for (; r + TR <= R; r += TR) conv_rows_rt<T, NV, TR>(rows, r, k, c_in, W, ldw, c_out, n0, n1, bias, y);
  if (r < R) by_rt[R - r](rows, r, k, c_in, W, ldw, c_out, n0, n1, bias, y);
}

struct Conv {  // one convolution's taps: W (C_in, ld) with tap j at columns j*C_out
  int c_in = 0, c_out = 0, s_in = 0, s_out = 0, k = 0, ld = 0;
  const float *w = nullptr, *b = nullptr;
  std::vector<int64_t> src;  // (B*S_out, k): input row of each output row's tap, -1 = zero padding
  // index (k, S_out): the input position of tap j at output s, S_in = padding
  void plan_rows(int B, const int64_t* index) {
    src.resize((int64_t)B * s_out * k);
    for (int b = 0; b < B; ++b)
      for (int s = 0; s < s_out; ++s)
        for (int j = 0; j < k; ++j) {
          const int64_t i = index[(int64_t)j * s_out + s];
          src[((int64_t)b * s_out + s) * k + j] = i >= s_in ? -1 : (int64_t)b * s_in + i;
        }
  }
};

// y (B*S_out, C_out) = conv(x (B*S_in, C_in)) with weights w (ld columns) and bias (or none); ptrs: scratch
// for the row pointers (B*S_out*k), zero: a zero row (C_in)
void conv_with(const Conv& c, const float* w, const float* bias, int B, const float* x, float* y,
               const float** ptrs, const float* zero) {
  const int R = B * c.s_out, k = c.k;
  for (int64_t e = 0; e < (int64_t)R * k; ++e) ptrs[e] = c.src[e] < 0 ? zero : x + c.src[e] * c.c_in;
  // columns in the widest tiles that fit: 64, then 32, 16 and 8 at a time (about 24 accumulators each), the rest
  // (a width not a multiple of 8) with plain loops
  const int C = c.c_out, n64 = C - C % 64;
  int n = 0;
  auto cols = [&](auto tile, int width) {
    if (C - n < width) return;
    const int end = width == 64 ? n64 : n + width;
    tile(ptrs, R, k, c.c_in, w, c.ld, C, n, end, bias, y);
    n = end;
  };
  cols(conv_rows<vf, 4, 6>, 64);
  cols(conv_rows<vf, 2, 12>, 32);
  cols(conv_rows<vf, 1, 12>, 16);
  cols(conv_rows<vf8, 1, 12>, 8);
  if (n < C) conv_cols_generic(ptrs, R, k, c.c_in, w, c.ld, C, n, C, bias, y);
}

// in place on y (B, S, C): act(GroupNorm(y)) [* scale + shift] [+ res (+ res_bias)]; stats: 3*C scratch.
// Channels in full vectors, then a scalar tail (C % V).
template <Act A = MISH>
void norm_act(float* y, int B, int S, int C, int G, const float* gw, const float* gb, float eps,
              const float* scale, const float* shift, int film_ld, const float* res, const float* rb,
              float* stats) {
  const int cg = C / G, cv = C - C % V;
  const float inv_n = 1.f / ((float)S * cg);
  float *m = stats, *r = stats + C, *t = stats + 2 * C;
  // t[c] = sum_s y[s, c] (center == nullptr) or sum_s (y[s, c] - center[c])^2; then per group into out[c]
  auto group_stat = [&](const float* yb, const float* center, float* out, bool variance) {
    for (int c0 = 0; c0 < cv; c0 += V) {
      vf acc = {};
      if (center) {
        const vf mv = load(center + c0);
        for (int s = 0; s < S; ++s) { const vf d = load(yb + (int64_t)s * C + c0) - mv; acc += d * d; }
      } else {
        for (int s = 0; s < S; ++s) acc += load(yb + (int64_t)s * C + c0);
      }
      store(t + c0, acc);
    }
    for (int c = cv; c < C; ++c) {
      float acc = 0.f;
      for (int s = 0; s < S; ++s) {
        const float d = yb[(int64_t)s * C + c] - (center ? center[c] : 0.f);
        acc += center ? d * d : d;
      }
      t[c] = acc;
    }
    for (int g = 0; g < G; ++g) {
      float sum = 0.f;
      for (int c = g * cg; c < (g + 1) * cg; ++c) sum += t[c];
      const float v = variance ? 1.f / std::sqrt(sum * inv_n + eps) : sum * inv_n;
      for (int c = g * cg; c < (g + 1) * cg; ++c) out[c] = variance ? v * gw[c] : v;
    }
  };
  for (int b = 0; b < B; ++b) {
    float* yb = y + (int64_t)b * S * C;
    group_stat(yb, nullptr, m, false);
    group_stat(yb, m, r, true);  // two passes, like the reference: no cancellation in the variance
    const float* sc = scale ? scale + (int64_t)b * film_ld : nullptr;
    const float* sh = shift ? shift + (int64_t)b * film_ld : nullptr;
    for (int s = 0; s < S; ++s) {
      float* row = yb + (int64_t)s * C;
      const float* rr = res ? res + ((int64_t)b * S + s) * C : nullptr;
      auto apply = [&](int c0, auto ld, auto st) {
        vf v = act<A>((ld(row + c0) - ld(m + c0)) * ld(r + c0) + ld(gb + c0));
        if (sc) v = v * ld(sc + c0) + ld(sh + c0);
        if (rr) v += rb ? ld(rr + c0) + ld(rb + c0) : ld(rr + c0);
        st(row + c0, v);
      };
      for (int c0 = 0; c0 < cv; c0 += V) apply(c0, load, store);
      if (cv < C) apply(cv, [n = C - cv](const float* q) { return load_n(q, n); },
                        [n = C - cv](float* q, vf v) { store_n(q, v, n); });
    }
  }
}

struct Op {
  int type;  // 0 block, 1 push, 2 resample, 3 concat
  Conv conv1, conv2, proj;  // proj: the block's 1x1 residual projection (columns after conv1's taps)
  int projected = 0, groups = 0, film_off = 0;
  const float *b_res = nullptr, *g1w = nullptr, *g1b = nullptr, *g2w = nullptr, *g2b = nullptr;
};

// the plan stream's layout version: accel/sampler/backends/native.py's PLAN_VERSION writes the same layout
constexpr int64_t PLAN_VERSION = 2;

// Reads the plan stream; reading past either end is an error, never an out-of-bounds read
struct Reader {
  const int64_t* ints; int64_t n_ints; const float* const* ptrs; int64_t n_ptrs; int64_t i = 0, p = 0;
  void need(int64_t n) const {
    if (n < 0 || i + n > n_ints)
      throw std::runtime_error("plan stream ends at " + std::to_string(n_ints) + " ints, reading " +
                               std::to_string(n) + " more at " + std::to_string(i));
  }
  int64_t next() { need(1); return ints[i++]; }
  const float* ptr() {
    if (p >= n_ptrs) throw std::runtime_error("plan has " + std::to_string(n_ptrs) + " weight pointers, needs more");
    return ptrs[p++];
  }
  Conv conv(int B, int extra_columns = 0) {
    Conv c;
    c.c_in = next(); c.c_out = next(); c.s_in = next(); c.s_out = next(); c.k = next();
    c.ld = (c.k + extra_columns) * c.c_out;
    need((int64_t)c.k * c.s_out);
    c.plan_rows(B, ints + i);
    i += c.k * c.s_out;
    c.w = ptr(); c.b = ptr();
    return c;
  }
};

// a 1x1 conv over s positions (C_in -> C_out, W with ld columns)
Conv pointwise(int B, int s, int c_in, int c_out, const float* w, int ld, const float* b) {
  Conv c;
  c.c_in = c_in; c.c_out = c_out; c.s_in = c.s_out = s; c.k = 1; c.ld = ld; c.w = w; c.b = b;
  std::vector<int64_t> identity(s);
  for (int i = 0; i < s; ++i) identity[i] = i;
  c.plan_rows(B, identity.data());
  return c;
}

// The encoder (causal dilated convs, GroupNorm, tanh, pooled), the condition MLP and the FiLM matmul: once per call
struct Encoder {
  int groups = 1, mean_pool = 0;
  std::vector<Conv> convs;  // empty: a state-only model (the condition is the last frame alone)
  std::vector<const float*> gw, gb;
  Conv proj, mlp1, mlp2, film;  // linear layers as 1x1 convs over one position per sample
  const float* film_tab = nullptr;  // (n_steps, F): the timestep part of FiLM, +1 on the scales
};

struct Plan {
  int B = 0, S = 0, hd = 0, n_steps = 0, F = 0, need_eps = 0, final_groups = 0, L1 = 0, frame_dim = 0;
  float clip = 0.f, eps = 0.f;
  Encoder enc;
  std::vector<int64_t> noise_index;  // per step: which draw of noise[1:] it adds (-1: none)
  const float *sigma = nullptr, *b_out_k = nullptr;
  std::vector<Op> ops;
  Conv final_conv, head;  // head: the output 1x1 conv, its weights per step
  const float *fgw, *fgb, *w_out_k, *w_q_k, *b_q_k, *w_out, *b_out, *coef;
  std::vector<float> a, h, tmp, res, u, zero, stats;  // all sized at creation: no allocation while running
  std::vector<float> e1, e2, cond_in, c1, c2, film_c, film_i;
  std::vector<std::vector<float>> skips;
  std::vector<size_t> pushed;  // ops whose skip buffer holds a live skip, last on top
  std::vector<const float*> ptrs;
};

Conv linear(Reader& rd, int B) {  // ints: c_in, c_out; ptrs: W (c_in, c_out), b
  const int c_in = rd.next(), c_out = rd.next();
  const float* w = rd.ptr();
  return pointwise(B, 1, c_in, c_out, w, c_out, rd.ptr());
}

// frames (B, L1, frame_dim) -> P.film_c (B, F): the condition part of every block's FiLM
void encode(Plan& P, const float* frames) {
  Encoder& E = P.enc;
  const int B = P.B, L1 = P.L1, fd = P.frame_dim;
  const float** ptrs = P.ptrs.data();
  const float* zero = P.zero.data();
  auto run = [&](const Conv& c, const float* in, float* out) { conv_with(c, c.w, c.b, B, in, out, ptrs, zero); };
  float* cin = P.cond_in.data();
  const int width = E.convs.empty() ? fd : fd + E.proj.c_out;
  for (int b = 0; b < B; ++b) {  // [last frame, r_t]
    const float* last = frames + ((int64_t)b * L1 + L1 - 1) * fd;
    std::copy(last, last + fd, cin + (int64_t)b * width);
  }
  if (!E.convs.empty()) {
    const float* h = frames;
    float *y = P.e1.data(), *spare = P.e2.data();
    int c = fd;
    for (size_t j = 0; j < E.convs.size(); ++j) {
      run(E.convs[j], h, y);
      c = E.convs[j].c_out;
      norm_act<TANH>(y, B, L1, c, E.groups, E.gw[j], E.gb[j], P.eps, nullptr, nullptr, 0, nullptr, nullptr,
                     P.stats.data());
      h = y;
      std::swap(y, spare);
    }
    float* pooled = y;  // the buffer h is not in
    for (int b = 0; b < B; ++b) {
      const float* hb = h + (int64_t)b * L1 * c;
      float* pb = pooled + (int64_t)b * c;
      if (E.mean_pool) {
        std::fill(pb, pb + c, 0.f);
        for (int t = 0; t < L1; ++t)
          for (int q = 0; q < c; ++q) pb[q] += hb[(int64_t)t * c + q];
        for (int q = 0; q < c; ++q) pb[q] /= (float)L1;
      } else {
        std::copy(hb + (int64_t)(L1 - 1) * c, hb + (int64_t)L1 * c, pb);
      }
    }
    run(E.proj, pooled, P.c1.data());
    for (int b = 0; b < B; ++b)
      std::copy(P.c1.data() + (int64_t)b * E.proj.c_out, P.c1.data() + (int64_t)(b + 1) * E.proj.c_out,
                cin + (int64_t)b * width + fd);
  }
  run(E.mlp1, cin, P.c1.data());
  mish_inplace(P.c1.data(), B * E.mlp1.c_out);
  run(E.mlp2, P.c1.data(), P.c2.data());
  mish_inplace(P.c2.data(), B * E.mlp2.c_out);
  run(E.film, P.c2.data(), P.film_c.data());
}

std::unique_ptr<Plan> build_plan(Reader& rd, float clip, float eps) {
  auto P = std::make_unique<Plan>();
  const int B = rd.next();
  P->B = B; P->S = rd.next(); P->hd = rd.next(); P->n_steps = rd.next(); P->F = rd.next();
  P->need_eps = rd.next(); P->L1 = rd.next(); P->frame_dim = rd.next();
  P->clip = clip; P->eps = eps;
  int64_t cmax = std::max(P->hd, P->frame_dim), n_ptrs = 0;
  auto sized = [&](const Conv& cv) {
    cmax = std::max({cmax, (int64_t)cv.c_in, (int64_t)cv.c_out});
    n_ptrs = std::max(n_ptrs, (int64_t)cv.src.size());
  };
  Encoder& E = P->enc;
  const int n_layers = rd.next();
  E.groups = rd.next(); E.mean_pool = rd.next();
  for (int j = 0; j < n_layers; ++j) {
    E.convs.push_back(rd.conv(B));
    sized(E.convs.back());
    E.gw.push_back(rd.ptr()); E.gb.push_back(rd.ptr());
  }
  if (n_layers) { E.proj = linear(rd, B); sized(E.proj); }
  E.mlp1 = linear(rd, B); E.mlp2 = linear(rd, B); E.film = linear(rd, B);
  sized(E.mlp1); sized(E.mlp2); sized(E.film);
  E.film_tab = rd.ptr();
  rd.need(P->n_steps);
  P->noise_index.assign(rd.ints + rd.i, rd.ints + rd.i + P->n_steps); rd.i += P->n_steps;
  P->sigma = rd.ptr(); P->b_out_k = rd.ptr();
  const int n_ops = rd.next();
  std::vector<int64_t> skip_width;
  int s = P->S, c = P->hd;
  for (int o = 0; o < n_ops; ++o) {
    Op op; op.type = rd.next();
    if (op.type == 0) {
      op.projected = rd.next(); op.groups = rd.next(); op.film_off = rd.next();
      op.conv1 = rd.conv(B, op.projected); op.conv2 = rd.conv(B);
      if (op.projected) {
        op.b_res = rd.ptr();
        const Conv& c1 = op.conv1;
        op.proj = pointwise(B, s, c1.c_in, c1.c_out, c1.w + (int64_t)c1.k * c1.c_out, c1.ld, nullptr);
      }
      op.g1w = rd.ptr(); op.g1b = rd.ptr(); op.g2w = rd.ptr(); op.g2b = rd.ptr();
      sized(op.conv1); sized(op.conv2);
      c = op.conv1.c_out;
    } else if (op.type == 1) {
      skip_width.push_back((int64_t)s * c);
      P->skips.resize(P->ops.size() + 1);  // indexed by op: this push's buffer, exactly its size
      P->skips[o].resize((int64_t)B * s * c);
    } else if (op.type == 2) {
      op.conv1 = rd.conv(B);
      sized(op.conv1);
      c = op.conv1.c_out; s = op.conv1.s_out;
    } else {
      c += (int)(skip_width.back() / s);
      skip_width.pop_back();
      cmax = std::max(cmax, (int64_t)c);
    }
    P->ops.push_back(std::move(op));
  }
  P->final_groups = rd.next();
  P->final_conv = rd.conv(B);
  sized(P->final_conv);
  P->fgw = rd.ptr(); P->fgb = rd.ptr();
  P->w_out_k = rd.ptr(); P->w_q_k = rd.ptr(); P->b_q_k = rd.ptr(); P->w_out = rd.ptr(); P->b_out = rd.ptr();
  P->coef = rd.ptr();
  P->head = pointwise(B, P->S, P->final_conv.c_out, P->hd, nullptr, P->hd, nullptr);
  sized(P->head);
  const int64_t rows = (int64_t)B * std::max(P->S, P->L1);
  for (auto* buf : {&P->a, &P->h, &P->tmp, &P->res, &P->e1, &P->e2}) buf->resize(rows * cmax);
  for (auto* buf : {&P->cond_in, &P->c1, &P->c2}) buf->resize((int64_t)B * cmax);
  P->film_c.resize((int64_t)B * P->F); P->film_i.resize((int64_t)B * P->F);
  P->u.resize(rows * P->hd * 2);
  P->zero.assign(cmax, 0.f);
  P->stats.resize(3 * cmax);
  P->ptrs.resize(n_ptrs);
  P->skips.resize(P->ops.size());
  P->pushed.reserve(P->ops.size());
  return P;
}

}  // namespace

extern "C" {

int64_t aermani_plan_version() { return PLAN_VERSION; }

// ints (n_ints) / ptrs (n_ptrs): the layout accel/sampler/backends/native.py writes ([version, length], header, encoder,
// noise table, U-Net ops, final, head). A stream of another version or length, or one not read to its end, is
// refused: nullptr, with the reason in err (err_len bytes).
void* aermani_plan_create(const int64_t* ints, int64_t n_ints, const float* const* ptrs, int64_t n_ptrs, float clip,
                          float eps, char* err, int64_t err_len) {
  try {
    if (n_ints < 2 || ints[0] != PLAN_VERSION || ints[1] != n_ints)
      throw std::runtime_error("plan stream must start [version " + std::to_string(PLAN_VERSION) + ", length " +
                               std::to_string(n_ints) + "], got [" + (n_ints > 0 ? std::to_string(ints[0]) : "") +
                               ", " + (n_ints > 1 ? std::to_string(ints[1]) : "") + "]");
    Reader rd{ints, n_ints, ptrs, n_ptrs, 2, 0};
    std::unique_ptr<Plan> plan = build_plan(rd, clip, eps);
    if (rd.i != n_ints || rd.p != n_ptrs)
      throw std::runtime_error("plan stream has " + std::to_string(n_ints) + " ints and " + std::to_string(n_ptrs) +
                               " pointers, the layout read " + std::to_string(rd.i) + " and " + std::to_string(rd.p));
    return plan.release();
  } catch (const std::exception& e) {
    if (err && err_len > 0) std::snprintf(err, (size_t)err_len, "%s", e.what());
    return nullptr;
  }
}

void aermani_plan_destroy(void* p) { delete static_cast<Plan*>(p); }

// frames (B, L1, frame_dim); noise: draw d of this part at noise + d * noise_stride, each (B*S, hd);
// x (B*S, hd) out: H after `steps` denoising steps from H^K = draw 0
void aermani_plan_run(void* p, const float* frames, const float* noise, int64_t noise_stride, float* x,
                      int steps) {
  Plan& P = *static_cast<Plan*>(p);
  const int B = P.B, hd = P.hd;
  const int64_t rows = (int64_t)B * P.S;
  const float* zero = P.zero.data();
  const float** ptrs = P.ptrs.data();
  float* stats = P.stats.data();
  auto conv = [&](const Conv& cv, const float* in, float* out) {
    conv_with(cv, cv.w, cv.b, B, in, out, ptrs, zero);
  };
  encode(P, frames);
  std::copy(noise, noise + rows * hd, x);
  std::vector<float>*h = &P.h, *a = &P.a, *t = &P.tmp;
  for (int i = 0; i < steps; ++i) {
    std::copy(x, x + rows * hd, h->data());
    int c = hd, s = P.S;
    P.pushed.clear();
    float* fi = P.film_i.data();
    const float* tab = P.enc.film_tab + (int64_t)i * P.F;  // this step's FiLM: its timestep row + the condition's
    for (int b = 0; b < B; ++b)
      for (int f = 0; f < P.F; ++f) fi[(int64_t)b * P.F + f] = tab[f] + P.film_c[(int64_t)b * P.F + f];
    for (size_t o = 0; o < P.ops.size(); ++o) {
      const Op& op = P.ops[o];
      if (op.type == 0) {
        const int co = op.conv1.c_out;
        conv(op.conv1, h->data(), a->data());
        const float* res = h->data();
        if (op.projected) {  // the residual through its 1x1 projection, before conv2 overwrites anything
          conv(op.proj, h->data(), P.res.data());
          res = P.res.data();
        }
        norm_act(a->data(), B, s, co, op.groups, op.g1w, op.g1b, P.eps, fi + op.film_off, fi + op.film_off + co,
                 P.F, nullptr, nullptr, stats);
        conv(op.conv2, a->data(), t->data());
        norm_act(t->data(), B, s, co, op.groups, op.g2w, op.g2b, P.eps, nullptr, nullptr, 0, res, op.b_res, stats);
        std::swap(h, t);
        c = co;
      } else if (op.type == 1) {
        std::copy(h->data(), h->data() + (int64_t)B * s * c, P.skips[o].data());
        P.pushed.push_back(o);
      } else if (op.type == 2) {
        conv(op.conv1, h->data(), a->data());
        std::swap(h, a);
        c = op.conv1.c_out; s = op.conv1.s_out;
      } else {  // concat [h, skip] along channels
        const std::vector<float>& sk = P.skips[P.pushed.back()];
        P.pushed.pop_back();
        const int c2 = (int)(sk.size() / ((int64_t)B * s));
        for (int64_t r = 0; r < (int64_t)B * s; ++r) {
          std::copy(h->data() + r * c, h->data() + (r + 1) * c, a->data() + r * (c + c2));
          std::copy(sk.data() + r * c2, sk.data() + (r + 1) * c2, a->data() + r * (c + c2) + c);
        }
        std::swap(h, a);
        c += c2;
      }
    }
    const Conv& fc = P.final_conv;
    conv(fc, h->data(), a->data());
    norm_act(a->data(), B, s, fc.c_out, P.final_groups, P.fgw, P.fgb, P.eps, nullptr, nullptr, 0, nullptr, nullptr,
             stats);
    const float* co = P.coef + (int64_t)i * 5;  // A, p, c0, c1, ce
    // the step's additive noise: sigma_i times its draw (none on the last steps), + B_i b_out when unclipped
    const int64_t draw = P.noise_index[i];
    const float* z = draw < 0 ? nullptr : noise + (1 + draw) * noise_stride;
    const float sg = P.sigma[i];
    float* u = P.u.data();
    const int cf = fc.c_out;
    if (P.clip > 0.f) {  // x0 = clip(W_q a + b_q + p x), x' = c1 x + c0 x0 [+ ce eps] + sigma z
      conv_with(P.head, P.w_q_k + (int64_t)i * cf * hd, P.b_q_k + (int64_t)i * hd, B, a->data(), u, ptrs, zero);
      if (P.need_eps) conv_with(P.head, P.w_out, P.b_out, B, a->data(), u + rows * hd, ptrs, zero);
      for (int64_t e = 0; e < rows * hd; ++e) {
        const float x0 = std::min(std::max(u[e] + co[1] * x[e], -P.clip), P.clip);
        float xn = co[3] * x[e] + co[2] * x0;
        if (z) xn += sg * z[e];
        if (P.need_eps) xn += co[4] * u[rows * hd + e];
        x[e] = xn;
      }
    } else {  // x' = A x + W_k a + B_k b_out + sigma z (the scheduler's constants folded into W_k, B_k)
      conv_with(P.head, P.w_out_k + (int64_t)i * cf * hd, P.b_out_k + (int64_t)i * hd, B, a->data(), u, ptrs, zero);
      for (int64_t e = 0; e < rows * hd; ++e) x[e] = co[0] * x[e] + u[e] + (z ? sg * z[e] : 0.f);
    }
  }
}

}  // extern "C"
