// Training kernels of train_path=fused (accel/layers/fused.py). Activations are channel-last, (B, T, C) row-major, so
// one sample's T x C block is contiguous and every inner loop runs over channels. Per conv layer:
//   forward:  the conv's product (in place below, or im2col here + torch.mm), then the conv bias, GroupNorm, affine,
//             activation (+ FiLM, + residual) in one pass per sample over the GEMM's output (the statistics read
//             the sample's block twice while it is in cache);
//   backward: the exact derivative of that pass in two passes over one sample's block (the group sums of the
//             first feed the second), the product's two gradients (in place, or torch.mm + col2im).
// Saved for the backward pass: the pre-norm GEMM output, the group statistics and the activation's derivative (and
// its value where FiLM follows), all written by the forward pass, so the backward pass evaluates no exp.
// Also an elementwise Mish writing its derivative (the condition MLP). The batch is split over the caller's thread
// count. Plain C ABI, float32 and float64 (the latter for gradcheck; the in-place products are float32 only, tested
// against the reference layers), built by aermani/accel/build.py, called via ctypes.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

namespace {

// e^x as 2^n e^r, n = round(x / ln 2), |r| <= ln2 / 2, r's Taylor series to the 6th power (relative error ~2e-7).
// Branch-free arithmetic only, so loops calling it vectorize (std::exp does not without -ffast-math).
inline float exp_approx(float x) {
  x = x < -87.f ? -87.f : x;
  x = x > 88.f ? 88.f : x;
  const float n = (x * 1.44269504f + 12582912.f) - 12582912.f;  // 1.5 * 2^23: round to nearest
  const float r = (x - n * 0.693359375f) + n * 2.12194440e-4f;   // ln 2 in two parts, exact first product
  float p = 1.f / 720;
  p = p * r + 1.f / 120;
  p = p * r + 1.f / 24;
  p = p * r + 1.f / 6;
  p = p * r + 0.5f;
  p = p * r + 1.f;
  p = p * r + 1.f;
  const int32_t bits = (static_cast<int32_t>(n) + 127) << 23;
  float scale;
  std::memcpy(&scale, &bits, sizeof scale);
  return p * scale;
}
inline double exp_approx(double x) { return std::exp(x); }  // float64 is for checking, not for speed

enum Act { MISH = 0, TANH = 1 };

// the activation's value a and derivative da at z
template <class T, int A> inline void activate(T z, T& a, T& da) {
  if (A == MISH) {  // z tanh(softplus z) = z n / (n + 2), n = e (e + 2), e = e^z; above 20, n / (n + 2) = 1 in fp32
    const T e = exp_approx(z < T(20) ? z : T(20)), r = T(1) / (e * (e + T(2)) + T(2));
    a = z * (T(1) - T(2) * r);
    da = (T(1) - T(2) * r) + T(4) * z * e * (e + T(1)) * r * r;
  } else {  // tanh z = 1 - 2 / (e^{2z} + 1); e^{2z} saturates harmlessly at e^40
    const T e = exp_approx(z < T(20) ? z + z : T(40));
    a = T(1) - T(2) / (e + T(1));
    da = T(1) - a * a;
  }
}

// CC: the channel count when known at compile time (the models' 32 and 64: whole-row vector loops, no remainder
// or aliasing checks per row), 0 for any other, read from the argument

// per sample: the group means and 1 / sqrt(var + eps) (biased variance, as torch) of h + bias (the conv's bias,
// added here rather than by the GEMM), two passes over the block; chan and m: C floats of scratch
template <class T, int CC>
void group_stats(const T* __restrict h, const T* __restrict bias, int64_t n_t, int64_t C_, int64_t G, double eps,
                 T* __restrict mean, T* __restrict rstd, T* __restrict chan, T* __restrict m) {
  const int64_t C = CC ? CC : C_, cg = C / G;
  const double count = double(n_t * cg);
  for (int64_t c = 0; c < C; ++c) chan[c] = 0;
  for (int64_t t = 0; t < n_t; ++t)
    for (int64_t c = 0; c < C; ++c) chan[c] += h[t * C + c];
  for (int64_t g = 0; g < G; ++g) {
    double s = 0;
    for (int64_t c = g * cg; c < (g + 1) * cg; ++c) s += chan[c] + double(n_t) * bias[c];
    mean[g] = T(s / count);
  }
  for (int64_t g = 0; g < G; ++g)  // loops over (group, channel), not c / cg: an integer division per channel is
    for (int64_t c = g * cg; c < (g + 1) * cg; ++c) m[c] = mean[g] - bias[c], chan[c] = 0;  // the pass's cost again
  for (int64_t t = 0; t < n_t; ++t)
    for (int64_t c = 0; c < C; ++c) {
      const T d = h[t * C + c] - m[c];
      chan[c] += d * d;
    }
  for (int64_t g = 0; g < G; ++g) {
    double s = 0;
    for (int64_t c = g * cg; c < (g + 1) * cg; ++c) s += chan[c];
    rstd[g] = T(1.0 / std::sqrt(s / count + eps));
  }
}

// one sample's rows: out = act(z) [* (1 + f[:C]) + f[C:]] [+ res], z = (h - mc) rstd gamma + beta (mc: the group
// mean less the conv's bias); the activation's derivative to dact and, with FiLM, its value to act (for backward)
template <class T, int A, bool FILM, bool RES, int CC>
void forward_rows(const T* __restrict h, const T* __restrict mc, const T* __restrict a, const T* __restrict beta,
                  const T* __restrict f, const T* __restrict res, T* __restrict out, T* __restrict act,
                  T* __restrict dact, int64_t n_t, int64_t C_) {
  const int64_t C = CC ? CC : C_;
  for (int64_t t = 0; t < n_t; ++t)
    for (int64_t c = 0; c < C; ++c) {
      T v, dv;
      activate<T, A>((h[t * C + c] - mc[c]) * a[c] + beta[c], v, dv);
      dact[t * C + c] = dv;
      if (FILM) act[t * C + c] = v, v = v * (T(1) + f[c]) + f[C + c];
      if (RES) v += res[t * C + c];
      out[t * C + c] = v;
    }
}

template <class T, int A, bool FILM, bool RES, int CC>
void gn_act_forward(const T* h, const T* bias, const T* gamma, const T* beta, const T* film, const T* res, T* out,
                    T* act, T* dact, T* mean, T* rstd, int64_t B, int64_t n_t, int64_t C, int64_t G, double eps) {
  const int64_t cg = C / G, block = n_t * C;
  std::vector<T> mc(C), a(C), chan(C);
  for (int64_t i = 0; i < B; ++i) {
    const int64_t o = i * block;
    group_stats<T, CC>(h + o, bias, n_t, C, G, eps, mean + i * G, rstd + i * G, chan.data(), a.data());
    for (int64_t g = 0; g < G; ++g)
      for (int64_t c = g * cg; c < (g + 1) * cg; ++c)
        mc[c] = mean[i * G + g] - bias[c], a[c] = rstd[i * G + g] * gamma[c];
    forward_rows<T, A, FILM, RES, CC>(h + o, mc.data(), a.data(), beta, FILM ? film + i * 2 * C : nullptr,
                                      RES ? res + o : nullptr, out + o, FILM ? act + o : nullptr, dact + o, n_t, C);
  }
}

// backward pass 1 over one sample: dL/dz (kept in dh), its per-channel sums plain and times xhat, and dfilm
template <class T, bool FILM, int CC>
void backward_rows1(const T* __restrict gout, const T* __restrict h, const T* __restrict act, const T* __restrict dact,
                    const T* __restrict mc, const T* __restrict rc, const T* __restrict f, T* __restrict df,
                    T* __restrict sgz, T* __restrict sgzx, T* __restrict dh, int64_t n_t, int64_t C_) {
  const int64_t C = CC ? CC : C_;
  for (int64_t t = 0; t < n_t; ++t)
    for (int64_t c = 0; c < C; ++c) {
      T g = gout[t * C + c];
      if (FILM) {
        df[c] += g * act[t * C + c];
        df[C + c] += g;
        g *= T(1) + f[c];
      }
      const T gz = g * dact[t * C + c], xhat = (h[t * C + c] - mc[c]) * rc[c];
      sgz[c] += gz;
      sgzx[c] += gz * xhat;
      dh[t * C + c] = gz;
    }
}

// pass 2: dh = p gz + r (h - mean) + q, per channel (p, q, r) from the group sums; sdh: dbias's share
template <class T, int CC>
void backward_rows2(const T* __restrict h, const T* __restrict mc, const T* __restrict p, const T* __restrict q,
                    const T* __restrict r, T* __restrict dh, T* __restrict sdh, int64_t n_t, int64_t C_) {
  const int64_t C = CC ? CC : C_;
  for (int64_t t = 0; t < n_t; ++t)
    for (int64_t c = 0; c < C; ++c) {
      const T v = p[c] * dh[t * C + c] + r[c] * (h[t * C + c] - mc[c]) + q[c];
      dh[t * C + c] = v;
      sdh[c] += v;
    }
}

// Given gout = dL/dout: dh, and the parameter gradients summed over the batch (dgamma, dbeta, dbias: (C,)) and
// per sample (dfilm: (B, 2C)). The residual's gradient is gout itself (the caller passes it on).
template <class T, bool FILM, int CC>
void gn_act_backward(const T* gout, const T* h, const T* act, const T* dact, const T* bias, const T* gamma,
                     const T* film, const T* mean, const T* rstd, T* dh, T* dgamma, T* dbeta, T* dbias, T* dfilm,
                     int64_t B, int64_t n_t, int64_t C, int64_t G) {
  const int64_t cg = C / G, block = n_t * C;
  const double count = double(n_t * cg);
  std::vector<T> mc(C), rc(C), sgz(C), sgzx(C), p(C), q(C), r(C), sdh(C);
  std::vector<double> dg(C, 0.0), db(C, 0.0), dbi(C, 0.0);
  for (int64_t i = 0; i < B; ++i) {
    const int64_t o = i * block;
    for (int64_t g = 0; g < G; ++g)
      for (int64_t c = g * cg; c < (g + 1) * cg; ++c) {
        mc[c] = mean[i * G + g] - bias[c], rc[c] = rstd[i * G + g];
        sgz[c] = sgzx[c] = sdh[c] = 0;
      }
    T* df = FILM ? dfilm + i * 2 * C : nullptr;
    if (FILM)
      for (int64_t c = 0; c < 2 * C; ++c) df[c] = 0;
    backward_rows1<T, FILM, CC>(gout + o, h + o, FILM ? act + o : nullptr, dact + o, mc.data(), rc.data(),
                                FILM ? film + i * 2 * C : nullptr, df, sgz.data(), sgzx.data(), dh + o, n_t, C);
    // through the normalization: dh = rstd (gamma gz - mean_g(gamma gz) - xhat mean_g(gamma gz xhat))
    for (int64_t g = 0; g < G; ++g) {
      double m1 = 0, m2 = 0;
      for (int64_t c = g * cg; c < (g + 1) * cg; ++c) m1 += gamma[c] * sgz[c], m2 += gamma[c] * sgzx[c];
      m1 /= count, m2 /= count;
      for (int64_t c = g * cg; c < (g + 1) * cg; ++c) {
        const double s = rstd[i * G + g];
        p[c] = T(s * gamma[c]), r[c] = T(-s * s * m2), q[c] = T(-s * m1);
      }
    }
    for (int64_t c = 0; c < C; ++c) dg[c] += sgzx[c], db[c] += sgz[c];
    backward_rows2<T, CC>(h + o, mc.data(), p.data(), q.data(), r.data(), dh + o, sdh.data(), n_t, C);
    for (int64_t c = 0; c < C; ++c) dbi[c] += sdh[c];
  }
  for (int64_t c = 0; c < C; ++c) dgamma[c] = T(dg[c]), dbeta[c] = T(db[c]), dbias[c] = T(dbi[c]);
}

template <class T> inline void add_rows(T* __restrict dst, const T* __restrict src, int64_t n) {
  for (int64_t i = 0; i < n; ++i) dst[i] += src[i];
}

// The taps of output step t that fall inside the sequence, j in [lo, hi); tap j reads row s0 + j*dilation.
inline void valid_taps(int64_t t, int64_t n_t, int64_t k, int64_t pad_left, int64_t stride, int64_t dilation,
                       int64_t& s0, int64_t& lo, int64_t& hi) {
  s0 = t * stride - pad_left;
  lo = s0 >= 0 ? 0 : (-s0 + dilation - 1) / dilation;
  hi = s0 >= n_t ? 0 : std::min(k, (n_t - 1 - s0) / dilation + 1);
  hi = std::max(hi, lo);
}

// cols (B, T_out, k*C), tap-major: cols[b, t, j*C + c] = x[b, t*stride + j*dilation - pad_left, c], 0 outside.
// Undilated, a row's valid taps are consecutive rows of x: one copy per output row, not one per tap.
template <class T>
void im2col(const T* x, T* cols, int64_t B, int64_t n_t, int64_t C, int64_t k, int64_t pad_left, int64_t stride,
            int64_t dilation, int64_t t_out) {
  for (int64_t b = 0; b < B; ++b)
    for (int64_t t = 0; t < t_out; ++t) {
      int64_t s0, lo, hi;
      valid_taps(t, n_t, k, pad_left, stride, dilation, s0, lo, hi);
      T* dst = cols + (b * t_out + t) * k * C;
      std::memset(dst, 0, lo * C * sizeof(T));
      if (dilation == 1 && hi > lo)
        std::memcpy(dst + lo * C, x + (b * n_t + s0 + lo) * C, (hi - lo) * C * sizeof(T));
      else
        for (int64_t j = lo; j < hi; ++j)
          std::memcpy(dst + j * C, x + (b * n_t + s0 + j * dilation) * C, C * sizeof(T));
      std::memset(dst + hi * C, 0, (k - hi) * C * sizeof(T));
    }
}

// the adjoint: dx[b, s, c] = sum of the dcols entries im2col copied from x[b, s, c]
template <class T>
void col2im(const T* dcols, T* dx, int64_t B, int64_t n_t, int64_t C, int64_t k, int64_t pad_left, int64_t stride,
            int64_t dilation, int64_t t_out) {
  std::memset(dx, 0, B * n_t * C * sizeof(T));
  for (int64_t b = 0; b < B; ++b)
    for (int64_t t = 0; t < t_out; ++t) {
      int64_t s0, lo, hi;
      valid_taps(t, n_t, k, pad_left, stride, dilation, s0, lo, hi);
      const T* src = dcols + (b * t_out + t) * k * C;
      if (dilation == 1 && hi > lo)
        add_rows(dx + (b * n_t + s0 + lo) * C, src + lo * C, (hi - lo) * C);
      else
        for (int64_t j = lo; j < hi; ++j) add_rows(dx + (b * n_t + s0 + j * dilation) * C, src + j * C, C);
    }
}

// Convolutions of the fused layers (float32, stride 1, C_in and C_out multiples of 32) without im2col buffers: the
// products read the input rows of each tap in place, as register tiles of RT rows x 32 columns accumulated over
// all taps and channels. At these shapes such tiles reach MKL's rate (docs/profile_training.md); other layers take
// im2col + torch.mm.
typedef float v16 __attribute__((vector_size(64)));

// out[r, n0 : n0 + 32] = sum_j sum_q rows[r*k + j][q] * w[j*w_j + q*w_q + n0 : ... + 32], r < RT
template <int RT>
void tile32(const float* const* rows, int64_t k, int64_t inner, const float* w, int64_t w_j, int64_t w_q, int64_t n0,
            float* out, int64_t ld_out) {
  v16 acc[RT][2] = {};
  for (int64_t j = 0; j < k; ++j)
    for (int64_t q = 0; q < inner; ++q) {
      v16 b0, b1;
      std::memcpy(&b0, w + j * w_j + q * w_q + n0, 64);
      std::memcpy(&b1, w + j * w_j + q * w_q + n0 + 16, 64);
      for (int r = 0; r < RT; ++r) {
        const float a = rows[r * k + j][q];
        acc[r][0] += a * b0;
        acc[r][1] += a * b1;
      }
    }
  for (int r = 0; r < RT; ++r) {
    std::memcpy(out + r * ld_out + n0, &acc[r][0], 64);
    std::memcpy(out + r * ld_out + n0 + 16, &acc[r][1], 64);
  }
}

constexpr int RT = 6;

// rows [r0, r1) of the flattened (B*T_src -> B*T_dst) map: dst row (b, s) reads, for tap j, src row
// (b, s + offset + j*step) (a zero row outside), times w; tiles run across sample boundaries, so short sequences
// fill them too
void tap_product(const float* src, int64_t t_src, int64_t inner, const float* w, int64_t w_j, int64_t w_q,
                 float* dst, int64_t t_dst, int64_t width, int64_t k, int64_t offset, int64_t step, int64_t r0,
                 int64_t r1) {
  const std::vector<float> zero(inner, 0.f);
  std::vector<const float*> rows(RT * k);
  for (; r0 < r1; r0 += RT) {
    const int64_t n = std::min<int64_t>(RT, r1 - r0);
    for (int64_t r = 0; r < n; ++r) {
      const int64_t b = (r0 + r) / t_dst, s = (r0 + r) % t_dst;
      for (int64_t j = 0; j < k; ++j) {
        const int64_t t = s + offset + j * step;
        rows[r * k + j] = t >= 0 && t < t_src ? src + (b * t_src + t) * inner : zero.data();
      }
    }
    float* out = dst + r0 * width;
    for (int64_t n0 = 0; n0 < width; n0 += 32) {
      if (n == RT) {
        tile32<RT>(rows.data(), k, inner, w, w_j, w_q, n0, out, width);
      } else {
        for (int64_t r = 0; r < n; ++r)
          tile32<1>(rows.data() + r * k, k, inner, w, w_j, w_q, n0, out + r * width, width);
      }
    }
  }
}

// the weight gradient's share of rows [r0, r1) of dh: dw[o, j*C_in + i] += sum_r dh[r, o] x[tap j of r, i], tiles
// of 4 output channels x 32 input channels
void weight_grad(const float* dh, const float* x, float* dw, int64_t n_t, int64_t c_in, int64_t c_out, int64_t k,
                 int64_t pad_left, int64_t dilation, int64_t t_out, int64_t r0, int64_t r1) {
  constexpr int RO = 4;
  const std::vector<float> zero(c_in, 0.f);
  std::vector<const float*> rows(r1 - r0);
  for (int64_t j = 0; j < k; ++j) {
    for (int64_t r = r0; r < r1; ++r) {
      const int64_t b = r / t_out, s = r % t_out + j * dilation - pad_left;
      rows[r - r0] = s >= 0 && s < n_t ? x + (b * n_t + s) * c_in : zero.data();
    }
    for (int64_t o = 0; o < c_out; o += RO)
      for (int64_t i0 = 0; i0 < c_in; i0 += 32) {
        v16 acc[RO][2] = {};
        for (int64_t r = r0; r < r1; ++r) {
          v16 b0, b1;
          std::memcpy(&b0, rows[r - r0] + i0, 64);
          std::memcpy(&b1, rows[r - r0] + i0 + 16, 64);
          for (int q = 0; q < RO; ++q) {
            const float a = dh[r * c_out + o + q];
            acc[q][0] += a * b0;
            acc[q][1] += a * b1;
          }
        }
        for (int q = 0; q < RO; ++q) {
          float* out = dw + (o + q) * k * c_in + j * c_in + i0;
          for (int v = 0; v < 16; ++v) out[v] += acc[q][0][v], out[16 + v] += acc[q][1][v];
        }
      }
  }
}

template <class T, int A, bool FILM, bool RES>
void forward_flags(const T* h, const T* bias, const T* gamma, const T* beta, const T* film, const T* res, T* out,
                   T* act, T* dact, T* mean, T* rstd, int64_t B, int64_t n_t, int64_t C, int64_t G, double eps) {
  auto run = C == 32 ? gn_act_forward<T, A, FILM, RES, 32>
             : C == 64 ? gn_act_forward<T, A, FILM, RES, 64> : gn_act_forward<T, A, FILM, RES, 0>;
  run(h, bias, gamma, beta, film, res, out, act, dact, mean, rstd, B, n_t, C, G, eps);
}

template <class T, int A>
void forward_act(const T* h, const T* bias, const T* gamma, const T* beta, const T* film, const T* res, T* out, T* act,
                 T* dact, T* mean, T* rstd, int64_t B, int64_t n_t, int64_t C, int64_t G, double eps) {
  auto run = film ? (res ? forward_flags<T, A, true, true> : forward_flags<T, A, true, false>)
                  : (res ? forward_flags<T, A, false, true> : forward_flags<T, A, false, false>);
  run(h, bias, gamma, beta, film, res, out, act, dact, mean, rstd, B, n_t, C, G, eps);
}

template <class T>
void forward(const T* h, const T* bias, const T* gamma, const T* beta, const T* film, const T* res, T* out, T* act,
             T* dact, T* mean, T* rstd, int64_t B, int64_t n_t, int64_t C, int64_t G, double eps, int64_t kind) {
  (kind == TANH ? forward_act<T, TANH> : forward_act<T, MISH>)(h, bias, gamma, beta, film, res, out, act, dact, mean,
                                                               rstd, B, n_t, C, G, eps);
}

template <class T, bool FILM>
void backward_film(const T* gout, const T* h, const T* act, const T* dact, const T* bias, const T* gamma, const T* film,
                   const T* mean, const T* rstd, T* dh, T* dgamma, T* dbeta, T* dbias, T* dfilm, int64_t B, int64_t n_t,
                   int64_t C, int64_t G) {
  auto run = C == 32 ? gn_act_backward<T, FILM, 32> : C == 64 ? gn_act_backward<T, FILM, 64>
                                                               : gn_act_backward<T, FILM, 0>;
  run(gout, h, act, dact, bias, gamma, film, mean, rstd, dh, dgamma, dbeta, dbias, dfilm, B, n_t, C, G);
}

template <class T>
void backward(const T* gout, const T* h, const T* act, const T* dact, const T* bias, const T* gamma, const T* film,
              const T* mean, const T* rstd, T* dh, T* dgamma, T* dbeta, T* dbias, T* dfilm, int64_t B, int64_t n_t,
              int64_t C, int64_t G) {
  (film ? backward_film<T, true> : backward_film<T, false>)(gout, h, act, dact, bias, gamma, film, mean, rstd, dh,
                                                            dgamma, dbeta, dbias, dfilm, B, n_t, C, G);
}

// The batch split into `threads` parts run side by side (samples are independent but for the parameter gradients'
// sums, which each part keeps apart until the join); fn(b0, b1, part). The parts run on OpenMP's thread pool, which
// is torch's own (this library is built with -fopenmp and loaded into a process where torch's libgomp.so.1 is
// already loaded, so the soname resolves to it): threads started per call, or a second pool, would wait for the
// cores torch's spinning workers hold. Small batches run on the calling thread, and so does everything where the
// compiler has no OpenMP (the pragma is then ignored; the parts and their sums stay the same).
inline int64_t parts(int64_t B, int64_t threads, int64_t work) {
  return std::max<int64_t>(1, std::min<int64_t>({threads, B, work / 16384 + 1}));
}

template <class F> void parallel_for(int64_t B, int64_t threads, int64_t work, F fn) {
  threads = parts(B, threads, work);
  if (threads == 1) return fn(0, B, 0);
#pragma omp parallel for num_threads(threads) schedule(static, 1)
  for (int64_t p = 0; p < threads; ++p) fn(B * p / threads, B * (p + 1) / threads, p);
}

template <class T>
void forward_parallel(const T* h, const T* bias, const T* gamma, const T* beta, const T* film, const T* res, T* out,
                      T* act, T* dact, T* mean, T* rstd, int64_t B, int64_t n_t, int64_t C, int64_t G, double eps,
                      int64_t kind, int64_t threads) {
  const int64_t block = n_t * C;
  parallel_for(B, threads, B * block, [=](int64_t b0, int64_t b1, int64_t) {
    const int64_t o = b0 * block;
    forward<T>(h + o, bias, gamma, beta, film ? film + b0 * 2 * C : nullptr, res ? res + o : nullptr, out + o,
               act ? act + o : nullptr, dact + o, mean + b0 * G, rstd + b0 * G, b1 - b0, n_t, C, G, eps, kind);
  });
}

template <class T>
void backward_parallel(const T* gout, const T* h, const T* act, const T* dact, const T* bias, const T* gamma,
                       const T* film, const T* mean, const T* rstd, T* dh, T* dgamma, T* dbeta, T* dbias, T* dfilm,
                       int64_t B, int64_t n_t, int64_t C, int64_t G, int64_t threads) {
  const int64_t block = n_t * C;
  const int64_t used = parts(B, threads, B * block);
  std::vector<T> part(3 * C * used);  // each part's (dgamma, dbeta, dbias)
  parallel_for(B, threads, B * block, [&, block](int64_t b0, int64_t b1, int64_t p) {
    const int64_t o = b0 * block;
    T* mine = part.data() + 3 * C * p;
    backward<T>(gout + o, h + o, act ? act + o : nullptr, dact + o, bias, gamma, film ? film + b0 * 2 * C : nullptr,
                mean + b0 * G, rstd + b0 * G, dh + o, mine, mine + C, mine + 2 * C,
                dfilm ? dfilm + b0 * 2 * C : nullptr, b1 - b0, n_t, C, G);
  });
  for (int64_t c = 0; c < 3 * C; ++c) {
    double s = 0;
    for (int64_t p = 0; p < used; ++p) s += part[3 * C * p + c];
    (c < C ? dgamma : c < 2 * C ? dbeta : dbias)[c % C] = T(s);
  }
}

template <class T, bool ADJOINT>
void cols_parallel(const T* in, T* out, int64_t B, int64_t n_t, int64_t C, int64_t k, int64_t pad_left, int64_t stride,
                   int64_t dilation, int64_t t_out, int64_t threads) {
  parallel_for(B, threads, B * t_out * k * C, [=](int64_t b0, int64_t b1, int64_t) {
    if (ADJOINT)
      col2im<T>(in + b0 * t_out * k * C, out + b0 * n_t * C, b1 - b0, n_t, C, k, pad_left, stride, dilation, t_out);
    else
      im2col<T>(in + b0 * n_t * C, out + b0 * t_out * k * C, b1 - b0, n_t, C, k, pad_left, stride, dilation, t_out);
  });
}

// h (B*T', C_out) = conv(x) without bias; w2t: the tap-major weight transposed, (k*C_in, C_out)
void conv_forward(const float* x, const float* w2t, float* h, int64_t B, int64_t n_t, int64_t c_in, int64_t c_out,
                  int64_t k, int64_t pad_left, int64_t dilation, int64_t t_out, int64_t threads) {
  parallel_for(B, threads, B * t_out * c_out, [=](int64_t b0, int64_t b1, int64_t) {
    tap_product(x, n_t, c_in, w2t, c_in * c_out, c_out, h, t_out, c_out, k, -pad_left, dilation, b0 * t_out,
                b1 * t_out);
  });
}

// dx (B*T, C_in) from dh (B*T', C_out): input step s gets tap j from output step s + pad - j*d; w2 (C_out, k*C_in)
void conv_dx(const float* dh, const float* w2, float* dx, int64_t B, int64_t n_t, int64_t c_in, int64_t c_out,
             int64_t k, int64_t pad_left, int64_t dilation, int64_t t_out, int64_t threads) {
  // tap j' = k-1-j in tap_product's order: offset pad - (k-1)*d, step +d, weights of tap k-1-j'
  parallel_for(B, threads, B * n_t * c_in, [=](int64_t b0, int64_t b1, int64_t) {
    tap_product(dh, t_out, c_out, w2 + (k - 1) * c_in, -c_in, k * c_in, dx, n_t, c_in, k,
                pad_left - (k - 1) * dilation, dilation, b0 * n_t, b1 * n_t);
  });
}

// dw2 (C_out, k*C_in) = dh^T @ im2col(x), each thread's rows summed into its own buffer, then added in order
void conv_dw(const float* dh, const float* x, float* dw, int64_t B, int64_t n_t, int64_t c_in, int64_t c_out,
             int64_t k, int64_t pad_left, int64_t dilation, int64_t t_out, int64_t threads) {
  const int64_t size = c_out * k * c_in, used = parts(B, threads, B * t_out * c_out);
  std::vector<float> part(size * (used - 1), 0.f);
  std::memset(dw, 0, size * sizeof(float));
  parallel_for(B, threads, B * t_out * c_out, [&](int64_t b0, int64_t b1, int64_t p) {
    weight_grad(dh, x, p ? part.data() + (p - 1) * size : dw, n_t, c_in, c_out, k, pad_left, dilation, t_out,
                b0 * t_out, b1 * t_out);
  });
  for (int64_t p = 1; p < used; ++p)
    for (int64_t e = 0; e < size; ++e) dw[e] += part[(p - 1) * size + e];
}

template <class T> void mish_rows(const T* __restrict x, T* __restrict out, T* __restrict dact, int64_t n) {
  for (int64_t i = 0; i < n; ++i) activate<T, MISH>(x[i], out[i], dact[i]);
}

// GPT-2's tanh-approximate GELU, 0.5 x (1 + tanh u) with u = sqrt(2/pi) (x + 0.044715 x^3), written as x s with
// s = sigmoid(2u) = 1 / (1 + e^{-2u}) (the same function: 0.5 (1 + tanh u) = sigmoid(2u)), and its derivative
// s + x s (1 - s) 2 u'(x). -2u is capped at 80, where s is already below float32's smallest normal times x.
template <class T> void gelu_tanh_rows(const T* __restrict x, T* __restrict out, T* __restrict dact, int64_t n) {
  const T c = T(0.7978845608028654), k = T(0.044715);
  for (int64_t i = 0; i < n; ++i) {
    const T v = x[i], v2 = v * v;
    const T m2u = T(-2) * c * v * (T(1) + k * v2);
    const T s = T(1) / (T(1) + exp_approx(m2u < T(80) ? m2u : T(80)));
    out[i] = v * s;
    dact[i] = s + v * s * (T(1) - s) * T(2) * c * (T(1) + T(3) * k * v2);
  }
}

}  // namespace

// one exported symbol per kernel and dtype; pointers are contiguous arrays of that dtype, film / res may be null
#define AERMANI_TRAIN_OPS(T, SUFFIX)                                                                                \
  extern "C" void aermani_gn_act_forward_##SUFFIX(const T* h, const T* bias, const T* gamma, const T* beta,       \
                                                  const T* film, const T* res, T* out, T* act, T* dact, T* mean,    \
                                                  T* rstd, int64_t B, int64_t n_t, int64_t C, int64_t G,            \
                                                  double eps, int64_t kind, int64_t threads) {                      \
    forward_parallel<T>(h, bias, gamma, beta, film, res, out, act, dact, mean, rstd, B, n_t, C, G, eps, kind,       \
                        threads);                                                                                   \
  }                                                                                                                 \
  extern "C" void aermani_gn_act_backward_##SUFFIX(const T* gout, const T* h, const T* act, const T* dact,         \
                                                   const T* bias, const T* gamma, const T* film, const T* mean,     \
                                                   const T* rstd, T* dh, T* dgamma, T* dbeta, T* dbias, T* dfilm,   \
                                                   int64_t B, int64_t n_t, int64_t C, int64_t G, int64_t threads) { \
    backward_parallel<T>(gout, h, act, dact, bias, gamma, film, mean, rstd, dh, dgamma, dbeta, dbias, dfilm, B, n_t, \
                         C, G, threads);                                                                            \
  }                                                                                                                 \
  extern "C" void aermani_im2col_##SUFFIX(const T* x, T* cols, int64_t B, int64_t n_t, int64_t C, int64_t k,       \
                                          int64_t pad_left, int64_t stride, int64_t dilation, int64_t t_out,        \
                                          int64_t threads) {                                                        \
    cols_parallel<T, false>(x, cols, B, n_t, C, k, pad_left, stride, dilation, t_out, threads);                     \
  }                                                                                                                 \
  extern "C" void aermani_col2im_##SUFFIX(const T* dcols, T* dx, int64_t B, int64_t n_t, int64_t C, int64_t k,     \
                                          int64_t pad_left, int64_t stride, int64_t dilation, int64_t t_out,        \
                                          int64_t threads) {                                                        \
    cols_parallel<T, true>(dcols, dx, B, n_t, C, k, pad_left, stride, dilation, t_out, threads);                    \
  }                                                                                                                 \
  extern "C" void aermani_mish_##SUFFIX(const T* x, T* out, T* dact, int64_t n) { mish_rows<T>(x, out, dact, n); } \
  extern "C" void aermani_gelu_tanh_##SUFFIX(const T* x, T* out, T* dact, int64_t n) {                             \
    gelu_tanh_rows<T>(x, out, dact, n);                                                                             \
  }

AERMANI_TRAIN_OPS(float, f32)
AERMANI_TRAIN_OPS(double, f64)

#define AERMANI_CONV_F32(NAME, A, W, OUT)                                                                           \
  extern "C" void aermani_##NAME##_f32(const float* A, const float* W, float* OUT, int64_t B, int64_t n_t,         \
                                       int64_t c_in, int64_t c_out, int64_t k, int64_t pad_left, int64_t dilation, \
                                       int64_t t_out, int64_t threads) {                                           \
    NAME(A, W, OUT, B, n_t, c_in, c_out, k, pad_left, dilation, t_out, threads);                                   \
  }
AERMANI_CONV_F32(conv_forward, x, w2t, h)
AERMANI_CONV_F32(conv_dx, dh, w2, dx)
AERMANI_CONV_F32(conv_dw, dh, x, dw)
