// Training kernels of train_path=fused (models/fused_ops.py). Activations are channel-last, (B, T, C) row-major, so
// one sample's T x C block is contiguous and every inner loop runs over channels. Per conv layer:
//   forward:  im2col (here), the GEMM (torch), then GroupNorm statistics + affine + activation (+ FiLM, + residual)
//             in one pass over the GEMM's output;
//   backward: the exact derivative of that pass in two passes over one sample's block (the group sums of the
//             first feed the second), the GEMM's backward (torch), col2im (here).
// Nothing is saved but the pre-norm GEMM output and the group statistics: the activation is recomputed backward.
// Plain C ABI, float32 and float64 (the latter for gradcheck), built by aermani/native_build.py, called via ctypes.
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

// per sample: the group means and 1 / sqrt(var + eps) (biased variance, as torch), two passes over the block;
// chan and m: C floats of scratch
template <class T>
void group_stats(const T* h, int64_t n_t, int64_t C, int64_t G, double eps, T* mean, T* rstd, T* chan, T* m) {
  const int64_t cg = C / G;
  const double count = double(n_t * cg);
  for (int64_t c = 0; c < C; ++c) chan[c] = 0;
  for (int64_t t = 0; t < n_t; ++t)
    for (int64_t c = 0; c < C; ++c) chan[c] += h[t * C + c];
  for (int64_t g = 0; g < G; ++g) {
    double s = 0;
    for (int64_t c = g * cg; c < (g + 1) * cg; ++c) s += chan[c];
    mean[g] = T(s / count);
  }
  for (int64_t g = 0; g < G; ++g)  // loops over (group, channel), not c / cg: an integer division per channel is
    for (int64_t c = g * cg; c < (g + 1) * cg; ++c) m[c] = mean[g], chan[c] = 0;  // the pass's cost again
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

// out = act(GN(h) * gamma + beta) [* (1 + film[:C]) + film[C:]] [+ res]; film (B, 2C), res like h
template <class T, int A, bool FILM, bool RES>
void gn_act_forward(const T* h, const T* gamma, const T* beta, const T* film, const T* res, T* out, T* mean,
                    T* rstd, int64_t B, int64_t n_t, int64_t C, int64_t G, double eps) {
  const int64_t cg = C / G, block = n_t * C;
  std::vector<T> mc(C), a(C), chan(C);
  for (int64_t i = 0; i < B; ++i) {
    const T* hb = h + i * block;
    T* ob = out + i * block;
    group_stats(hb, n_t, C, G, eps, mean + i * G, rstd + i * G, chan.data(), a.data());
    for (int64_t g = 0; g < G; ++g)
      for (int64_t c = g * cg; c < (g + 1) * cg; ++c) mc[c] = mean[i * G + g], a[c] = rstd[i * G + g] * gamma[c];
    const T* f = FILM ? film + i * 2 * C : nullptr;
    const T* rb = RES ? res + i * block : nullptr;
    for (int64_t t = 0; t < n_t; ++t)
      for (int64_t c = 0; c < C; ++c) {
        T v, dv;
        activate<T, A>((hb[t * C + c] - mc[c]) * a[c] + beta[c], v, dv);
        if (FILM) v = v * (T(1) + f[c]) + f[C + c];
        if (RES) v += rb[t * C + c];
        ob[t * C + c] = v;
      }
  }
}

// backward pass 1 over one sample: dL/dz (kept in dh), its per-channel sums plain and times xhat, and dfilm
template <class T, int A, bool FILM>
void pass1(const T* __restrict gb, const T* __restrict hb, const T* __restrict mc, const T* __restrict rc,
           const T* __restrict gamma, const T* __restrict beta, const T* __restrict f, T* __restrict df,
           T* __restrict sgz, T* __restrict sgzx, T* __restrict dhb, int64_t n_t, int64_t C) {
  for (int64_t t = 0; t < n_t; ++t)
    for (int64_t c = 0; c < C; ++c) {
      const T xhat = (hb[t * C + c] - mc[c]) * rc[c];
      T v, dv, g = gb[t * C + c];
      activate<T, A>(xhat * gamma[c] + beta[c], v, dv);
      if (FILM) {
        df[c] += g * v;
        df[C + c] += g;
        g *= T(1) + f[c];
      }
      const T gz = g * dv;
      sgz[c] += gz;
      sgzx[c] += gz * xhat;
      dhb[t * C + c] = gz;
    }
}

// Given gout = dL/dout: dh, and the parameter gradients summed over the batch (dgamma, dbeta, dbias: (C,)) and
// per sample (dfilm: (B, 2C)). The residual's gradient is gout itself (the caller passes it on).
template <class T, int A, bool FILM>
void gn_act_backward(const T* gout, const T* h, const T* gamma, const T* beta, const T* film, const T* mean,
                     const T* rstd, T* dh, T* dgamma, T* dbeta, T* dbias, T* dfilm, int64_t B, int64_t n_t, int64_t C,
                     int64_t G) {
  const int64_t cg = C / G, block = n_t * C;
  const double count = double(n_t * cg);
  std::vector<T> mc(C), rc(C), sgz(C), sgzx(C), p(C), q(C), r(C), sdh(C);
  std::vector<double> dg(C, 0.0), db(C, 0.0), dbi(C, 0.0);
  for (int64_t i = 0; i < B; ++i) {
    const T *hb = h + i * block, *gb = gout + i * block;
    T* dhb = dh + i * block;
    for (int64_t g = 0; g < G; ++g)
      for (int64_t c = g * cg; c < (g + 1) * cg; ++c) {
        mc[c] = mean[i * G + g], rc[c] = rstd[i * G + g];
        sgz[c] = sgzx[c] = sdh[c] = 0;
      }
    const T* f = FILM ? film + i * 2 * C : nullptr;
    T* df = FILM ? dfilm + i * 2 * C : nullptr;
    if (FILM)
      for (int64_t c = 0; c < 2 * C; ++c) df[c] = 0;
    pass1<T, A, FILM>(gb, hb, mc.data(), rc.data(), gamma, beta, f, df, sgz.data(), sgzx.data(), dhb, n_t, C);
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
    // pass 2
    for (int64_t t = 0; t < n_t; ++t)
      for (int64_t c = 0; c < C; ++c) {
        const T v = p[c] * dhb[t * C + c] + r[c] * (hb[t * C + c] - mc[c]) + q[c];
        dhb[t * C + c] = v;
        sdh[c] += v;
      }
    for (int64_t c = 0; c < C; ++c) dbi[c] += sdh[c];
  }
  for (int64_t c = 0; c < C; ++c) dgamma[c] = T(dg[c]), dbeta[c] = T(db[c]), dbias[c] = T(dbi[c]);
}

// cols (B, T_out, k*C), tap-major: cols[b, t, j*C + c] = x[b, t*stride + j*dilation - pad_left, c], 0 outside
template <class T>
void im2col(const T* x, T* cols, int64_t B, int64_t n_t, int64_t C, int64_t k, int64_t pad_left, int64_t stride,
            int64_t dilation, int64_t t_out) {
  for (int64_t b = 0; b < B; ++b)
    for (int64_t t = 0; t < t_out; ++t)
      for (int64_t j = 0; j < k; ++j) {
        const int64_t s = t * stride + j * dilation - pad_left;
        T* dst = cols + ((b * t_out + t) * k + j) * C;
        if (s >= 0 && s < n_t)
          std::memcpy(dst, x + (b * n_t + s) * C, C * sizeof(T));
        else
          std::memset(dst, 0, C * sizeof(T));
      }
}

// the adjoint: dx[b, s, c] = sum of the dcols entries im2col copied from x[b, s, c]
template <class T>
void col2im(const T* dcols, T* dx, int64_t B, int64_t n_t, int64_t C, int64_t k, int64_t pad_left, int64_t stride,
            int64_t dilation, int64_t t_out) {
  std::memset(dx, 0, B * n_t * C * sizeof(T));
  for (int64_t b = 0; b < B; ++b)
    for (int64_t t = 0; t < t_out; ++t)
      for (int64_t j = 0; j < k; ++j) {
        const int64_t s = t * stride + j * dilation - pad_left;
        if (s < 0 || s >= n_t) continue;
        const T* src = dcols + ((b * t_out + t) * k + j) * C;
        T* dst = dx + (b * n_t + s) * C;
        for (int64_t c = 0; c < C; ++c) dst[c] += src[c];
      }
}

template <class T, int A>
void forward_act(const T* h, const T* gamma, const T* beta, const T* film, const T* res, T* out, T* mean, T* rstd,
                 int64_t B, int64_t n_t, int64_t C, int64_t G, double eps) {
  auto run = film ? (res ? gn_act_forward<T, A, true, true> : gn_act_forward<T, A, true, false>)
                  : (res ? gn_act_forward<T, A, false, true> : gn_act_forward<T, A, false, false>);
  run(h, gamma, beta, film, res, out, mean, rstd, B, n_t, C, G, eps);
}

template <class T>
void forward(const T* h, const T* gamma, const T* beta, const T* film, const T* res, T* out, T* mean, T* rstd,
             int64_t B, int64_t n_t, int64_t C, int64_t G, double eps, int64_t act) {
  (act == TANH ? forward_act<T, TANH> : forward_act<T, MISH>)(h, gamma, beta, film, res, out, mean, rstd, B, n_t,
                                                              C, G, eps);
}

template <class T>
void backward(const T* gout, const T* h, const T* gamma, const T* beta, const T* film, const T* mean, const T* rstd,
              T* dh, T* dgamma, T* dbeta, T* dbias, T* dfilm, int64_t B, int64_t n_t, int64_t C, int64_t G,
              int64_t act) {
  auto run = act == TANH ? (film ? gn_act_backward<T, TANH, true> : gn_act_backward<T, TANH, false>)
                         : (film ? gn_act_backward<T, MISH, true> : gn_act_backward<T, MISH, false>);
  run(gout, h, gamma, beta, film, mean, rstd, dh, dgamma, dbeta, dbias, dfilm, B, n_t, C, G);
}

}  // namespace

// one exported symbol per kernel and dtype; pointers are contiguous arrays of that dtype, film / res may be null
#define AERMANI_TRAIN_OPS(T, SUFFIX)                                                                                \
  extern "C" void aermani_gn_act_forward_##SUFFIX(const T* h, const T* gamma, const T* beta, const T* film,         \
                                                  const T* res, T* out, T* mean, T* rstd, int64_t B, int64_t n_t,   \
                                                  int64_t C, int64_t G, double eps, int64_t act) {                  \
    forward<T>(h, gamma, beta, film, res, out, mean, rstd, B, n_t, C, G, eps, act);                                 \
  }                                                                                                                 \
  extern "C" void aermani_gn_act_backward_##SUFFIX(const T* gout, const T* h, const T* gamma, const T* beta,       \
                                                   const T* film, const T* mean, const T* rstd, T* dh, T* dgamma,   \
                                                   T* dbeta, T* dbias, T* dfilm, int64_t B, int64_t n_t, int64_t C, \
                                                   int64_t G, int64_t act) {                                        \
    backward<T>(gout, h, gamma, beta, film, mean, rstd, dh, dgamma, dbeta, dbias, dfilm, B, n_t, C, G, act);        \
  }                                                                                                                 \
  extern "C" void aermani_im2col_##SUFFIX(const T* x, T* cols, int64_t B, int64_t n_t, int64_t C, int64_t k,       \
                                          int64_t pad_left, int64_t stride, int64_t dilation, int64_t t_out) {      \
    im2col<T>(x, cols, B, n_t, C, k, pad_left, stride, dilation, t_out);                                            \
  }                                                                                                                 \
  extern "C" void aermani_col2im_##SUFFIX(const T* dcols, T* dx, int64_t B, int64_t n_t, int64_t C, int64_t k,     \
                                          int64_t pad_left, int64_t stride, int64_t dilation, int64_t t_out) {      \
    col2im<T>(dcols, dx, B, n_t, C, k, pad_left, stride, dilation, t_out);                                          \
  }

AERMANI_TRAIN_OPS(float, f32)
AERMANI_TRAIN_OPS(double, f64)
