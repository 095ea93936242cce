// The tap-lowered reverse process (runtime/taps_core.py) as one C++ loop: small GEMMs and the fused
// tap-sum / GroupNorm / Mish / FiLM kernels written out, no framework dispatch per op. Plain C ABI, no torch
// headers: built by runtime/native_core.py with the system C++ compiler and called through ctypes.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace {

// y (R, N) = x (R, K) @ W (K, N), all row-major. Tiles of 4 rows x 64 columns accumulate in registers
// (16 vector accumulators); the edges fall back to a plain loop.
void gemm(const float* __restrict x, int R, int K, const float* __restrict W, int N, float* __restrict y) {
  constexpr int RT = 8, NT = 32;
  const int r_main = R - R % RT, n_main = N - N % NT;
  for (int r = 0; r < r_main; r += RT)
    for (int n0 = 0; n0 < n_main; n0 += NT) {
      float acc[RT][NT] = {};
      for (int k = 0; k < K; ++k) {
        const float* w = W + (int64_t)k * N + n0;
#pragma GCC unroll 8
        for (int i = 0; i < RT; ++i) {
          const float a = x[(int64_t)(r + i) * K + k];
          for (int j = 0; j < NT; ++j) acc[i][j] += a * w[j];
        }
      }
      for (int i = 0; i < RT; ++i) std::copy(acc[i], acc[i] + NT, y + (int64_t)(r + i) * N + n0);
    }
  auto edge = [&](int r0, int r1, int n0, int n1) {
    for (int r = r0; r < r1; ++r) {
      float* yr = y + (int64_t)r * N;
      std::fill(yr + n0, yr + n1, 0.f);
      for (int k = 0; k < K; ++k) {
        const float a = x[(int64_t)r * K + k];
        const float* w = W + (int64_t)k * N;
        for (int n = n0; n < n1; ++n) yr[n] += a * w[n];
      }
    }
  };
  if (n_main < N) edge(0, r_main, n_main, N);
  if (r_main < R) edge(r_main, R, 0, N);
}

// y (B, S_out, C) = bias + sum_j z[b, index[j, s], j*C : (j+1)*C]; z rows have ld columns; index S_in = zero
void tap_sum(const float* z, int B, int S_in, int ld, int k, int C, const int64_t* index, int S_out,
             const float* bias, float* y) {
  for (int b = 0; b < B; ++b)
    for (int s = 0; s < S_out; ++s) {
      float* yo = y + ((int64_t)b * S_out + s) * C;
      std::copy(bias, bias + C, yo);
      for (int j = 0; j < k; ++j) {
        const int64_t i = index[(int64_t)j * S_out + s];
        if (i >= S_in) continue;
        const float* zi = z + ((int64_t)b * S_in + i) * ld + (int64_t)j * C;
        for (int c = 0; c < C; ++c) yo[c] += zi[c];
      }
    }
}

// in place on y (B, S, C): mish(GroupNorm(y)) [* scale + shift] [+ res (+ res_bias)]; each pass a plain loop
// over channels so the compiler vectorizes it (Mish as x n / (n + 2), n = e^x (e^x + 2): one exp)
void norm_act(float* y, int B, int S, int C, int G, const float* gw, const float* gb, float eps,
              const float* scale, const float* shift, int film_ld, const float* res, int res_ld, const float* rb) {
  const int cg = C / G;
  const float inv_n = 1.f / ((float)S * cg);
  static thread_local std::vector<float> m, r, acc;  // grown once, then reused: no allocation per step
  if ((int)m.size() < C) { m.resize(C); r.resize(C); acc.resize(C); }
  for (int b = 0; b < B; ++b) {
    float* yb = y + (int64_t)b * S * C;
    std::fill(acc.begin(), acc.begin() + C, 0.f);
    for (int s = 0; s < S; ++s)
      for (int c = 0; c < C; ++c) acc[c] += yb[(int64_t)s * C + c];
    for (int g = 0; g < G; ++g) {
      float t = 0.f;
      for (int c = g * cg; c < (g + 1) * cg; ++c) t += acc[c];
      for (int c = g * cg; c < (g + 1) * cg; ++c) m[c] = t * inv_n;
    }
    std::fill(acc.begin(), acc.begin() + C, 0.f);
    for (int s = 0; s < S; ++s)
      for (int c = 0; c < C; ++c) {
        const float d = yb[(int64_t)s * C + c] - m[c];
        acc[c] += d * d;
      }
    for (int g = 0; g < G; ++g) {
      float t = 0.f;
      for (int c = g * cg; c < (g + 1) * cg; ++c) t += acc[c];
      const float rstd = 1.f / std::sqrt(t * inv_n + eps);
      for (int c = g * cg; c < (g + 1) * cg; ++c) r[c] = rstd * gw[c];
    }
    const float* sc = scale ? scale + (int64_t)b * film_ld : nullptr;
    const float* sh = shift ? shift + (int64_t)b * film_ld : nullptr;
    for (int s = 0; s < S; ++s) {
      float* __restrict row = yb + (int64_t)s * C;
      for (int c = 0; c < C; ++c) {
        const float v = (row[c] - m[c]) * r[c] + gb[c];
        const float e = std::exp(std::min(v, 20.f)), n = e * (e + 2.f);
        row[c] = v > 20.f ? v : v * n / (n + 2.f);
      }
      if (sc)
        for (int c = 0; c < C; ++c) row[c] = row[c] * sc[c] + sh[c];
      if (res) {
        const float* rr = res + ((int64_t)b * S + s) * res_ld;
        for (int c = 0; c < C; ++c) row[c] += rr[c];
        if (rb)
          for (int c = 0; c < C; ++c) row[c] += rb[c];
      }
    }
  }
}

struct Conv {  // taps of one convolution: W (C_in, k*C_out [+ C_out]), index (k, S_out)
  int c_in, c_out, s_in, s_out, k;
  const float *w, *b;
  std::vector<int64_t> index;
};

struct Op {
  int type;  // 0 block, 1 push, 2 resample, 3 concat
  Conv conv1, conv2;
  int projected = 0, groups = 0, film_off = 0;
  const float *b_res = nullptr, *g1w = nullptr, *g1b = nullptr, *g2w = nullptr, *g2b = nullptr;
};

struct Plan {
  int B, S, hd, n_steps, F, need_eps;
  float clip, eps;
  std::vector<Op> ops;
  Conv final_conv;
  int final_groups;
  const float *fgw, *fgb, *w_out_k, *w_q_k, *b_q_k, *w_out, *b_out, *coef;
  std::vector<float> z, a, h, tmp, u;
  std::vector<std::vector<float>> skips;
};

struct Reader {
  const int64_t* ints; const float* const* ptrs; int i = 0, p = 0;
  int64_t next() { return ints[i++]; }
  const float* ptr() { return ptrs[p++]; }
  Conv conv() {
    Conv c;
    c.c_in = next(); c.c_out = next(); c.s_in = next(); c.s_out = next(); c.k = next();
    c.index.assign(ints + i, ints + i + (int64_t)c.k * c.s_out); i += c.k * c.s_out;
    c.w = ptr(); c.b = ptr();
    return c;
  }
};

// one conv: z = x @ W (ld columns), y = tap_sum(z[:, :, :k*C_out]) + b
void conv(const Conv& c, int B, const float* x, int ld, std::vector<float>& z, float* y) {
  gemm(x, B * c.s_in, c.c_in, c.w, ld, z.data());
  tap_sum(z.data(), B, c.s_in, ld, c.k, c.c_out, c.index.data(), c.s_out, c.b, y);
}

}  // namespace

extern "C" {

void* aermani_plan_create(const int64_t* ints, const float* const* ptrs, float clip, float eps) {
  Reader rd{ints, ptrs};
  auto* P = new Plan;
  P->B = rd.next(); P->S = rd.next(); P->hd = rd.next(); P->n_steps = rd.next(); P->F = rd.next();
  P->need_eps = rd.next();
  P->clip = clip; P->eps = eps;
  const int n_ops = rd.next();
  int64_t biggest = 0;
  for (int o = 0; o < n_ops; ++o) {
    Op op; op.type = rd.next();
    if (op.type == 0) {
      op.projected = rd.next(); op.groups = rd.next(); op.film_off = rd.next();
      op.conv1 = rd.conv(); op.conv2 = rd.conv();
      if (op.projected) op.b_res = rd.ptr();
      op.g1w = rd.ptr(); op.g1b = rd.ptr(); op.g2w = rd.ptr(); op.g2b = rd.ptr();
      biggest = std::max(biggest, (int64_t)op.conv1.s_in * (op.conv1.k + op.projected) * op.conv1.c_out);
      biggest = std::max(biggest, (int64_t)op.conv2.s_in * op.conv2.k * op.conv2.c_out);
    } else if (op.type == 2) {
      op.conv1 = rd.conv();
      biggest = std::max(biggest, (int64_t)op.conv1.s_in * op.conv1.k * op.conv1.c_out);
    }
    P->ops.push_back(std::move(op));
  }
  P->final_groups = rd.next();
  P->final_conv = rd.conv();
  P->fgw = rd.ptr(); P->fgb = rd.ptr();
  P->w_out_k = rd.ptr(); P->w_q_k = rd.ptr(); P->b_q_k = rd.ptr(); P->w_out = rd.ptr(); P->b_out = rd.ptr();
  P->coef = rd.ptr();
  biggest = std::max(biggest, (int64_t)P->final_conv.s_in * P->final_conv.k * P->final_conv.c_out);
  int64_t cmax = P->final_conv.c_in;
  for (auto& op : P->ops) if (op.type == 0 || op.type == 2) cmax = std::max({cmax, (int64_t)op.conv1.c_in, (int64_t)op.conv1.c_out});
  const int64_t rows = (int64_t)P->B * P->S;
  P->z.resize(P->B * biggest);
  P->a.resize(rows * 2 * cmax); P->h.resize(rows * 2 * cmax); P->tmp.resize(rows * 2 * cmax);
  P->u.resize(rows * P->hd * 2);
  P->skips.resize(P->ops.size());
  return P;
}

void aermani_plan_destroy(void* p) { delete static_cast<Plan*>(p); }

// x (B*S, hd) in/out: H^K in, H^final out; zt (n_steps, B*S, hd); film (n_steps, B, F); runs `steps` steps
void aermani_plan_run(void* p, float* x, const float* zt, const float* film, int steps) {
  Plan& P = *static_cast<Plan*>(p);
  const int B = P.B, hd = P.hd;
  const int64_t rows = (int64_t)B * P.S;
  std::vector<float>*h = &P.h, *a = &P.a, *t = &P.tmp;
  for (int i = 0; i < steps; ++i) {
    std::copy(x, x + rows * hd, h->data());
    int c = hd, s = P.S, n_skip = 0;
    const float* fi = film + (int64_t)i * B * P.F;
    for (const Op& op : P.ops) {
      if (op.type == 0) {
        const Conv &c1 = op.conv1, &c2 = op.conv2;
        const int co = c1.c_out, ld1 = (c1.k + op.projected) * co;
        conv(c1, B, h->data(), ld1, P.z, a->data());
        // the residual stays in h: h itself, or (h consumed by conv1) the projection's columns of z, moved out
        // before conv2 reuses z
        if (op.projected) {
          const float* proj = P.z.data() + (int64_t)c1.k * co;
          for (int64_t r = 0; r < (int64_t)B * s; ++r)
            std::copy(proj + r * ld1, proj + r * ld1 + co, h->data() + r * co);
        }
        norm_act(a->data(), B, s, co, op.groups, op.g1w, op.g1b, P.eps, fi + op.film_off, fi + op.film_off + co,
                 P.F, nullptr, 0, nullptr);
        conv(c2, B, a->data(), c2.k * co, P.z, t->data());
        norm_act(t->data(), B, s, co, op.groups, op.g2w, op.g2b, P.eps, nullptr, nullptr, 0, h->data(), co,
                 op.b_res);
        std::swap(h, t);
        c = co;
      } else if (op.type == 1) {
        P.skips[n_skip++].assign(h->data(), h->data() + (int64_t)B * s * c);
      } else if (op.type == 2) {
        const Conv& r = op.conv1;
        conv(r, B, h->data(), r.k * r.c_out, P.z, a->data());
        std::swap(h, a);
        c = r.c_out; s = r.s_out;
      } else {  // concat [h, skip] along channels
        const std::vector<float>& sk = P.skips[--n_skip];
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
    conv(fc, B, h->data(), fc.k * fc.c_out, P.z, a->data());
    norm_act(a->data(), B, s, fc.c_out, P.final_groups, P.fgw, P.fgb, P.eps, nullptr, nullptr, 0, nullptr, 0, nullptr);
    const float* co = P.coef + (int64_t)i * 5;  // A, p, c0, c1, ce
    const float* z = zt + (int64_t)i * rows * hd;
    float* u = P.u.data();
    const int cf = fc.c_out;
    if (P.clip > 0.f) {
      gemm(a->data(), rows, cf, P.w_q_k + (int64_t)i * cf * hd, hd, u);
      if (P.need_eps) gemm(a->data(), rows, cf, P.w_out, hd, u + rows * hd);
      const float* bq = P.b_q_k + (int64_t)i * hd;
      for (int64_t r = 0; r < rows; ++r)
        for (int d = 0; d < hd; ++d) {
          const int64_t e = r * hd + d;
          const float x0 = std::min(std::max(u[e] + bq[d] + co[1] * x[e], -P.clip), P.clip);
          float xn = z[e] + co[3] * x[e] + co[2] * x0;
          if (P.need_eps) xn += co[4] * (u[rows * hd + e] + P.b_out[d]);
          x[e] = xn;
        }
    } else {
      gemm(a->data(), rows, cf, P.w_out_k + (int64_t)i * cf * hd, hd, u);
      for (int64_t e = 0; e < rows * hd; ++e) x[e] = z[e] + co[0] * x[e] + u[e];
    }
  }
}

}  // extern "C"
