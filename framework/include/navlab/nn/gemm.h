// The matrix products of the neural-network core, behind one small interface
// so that a faster GEMM library can stand in for Eigen's own.
//
//   MatMul(a, trans_a, b, trans_b, c, accumulate):
//       c  = op(a) op(b)      (accumulate = false)
//       c += op(a) op(b)      (accumulate = true),   op(x) = x or x^T
//
// a, b, c are row-major Eigen objects with unit inner stride (Matrix, Map,
// Ref, a strided Map); their outer strides are passed on, so views into
// larger buffers need no copy.
//
// Backends (float only; double, used by the gradient checks, is always Eigen):
//   eigen   Eigen's own GEMM (about 50-65% of this CPU's FMA peak on the
//           DTQN's layer shapes).
//   onednn  oneDNN's dnnl_sgemm (AVX-512 kernels, about 90% of the peak);
//           built in when libdnnl-dev is found (CMake option NAVLAB_ONEDNN).
// The default is onednn when built in, else eigen; the environment variable
// NAVLAB_GEMM=eigen|onednn, read once at the first product, or
// SetGemmBackend() overrides it. The two give the same results up to float
// rounding (they sum in a different order); tests/nn_test.cc checks layers
// and whole networks against each other. Each is deterministic on its own:
// one thread, the same inputs give the same bits.
//
// oneDNN runs single-threaded in every thread that calls it (trials run one
// per core; see docs/PERFORMANCE.md). Like Eigen's, once warmed up it
// allocates nothing per product (the dtqn and drqn allocation tests count);
// the exception is the bf16 path below on oneDNN, whose matmul primitive
// builds a small argument map in every execution (a few small allocations
// per product, inside oneDNN 2.6).
//
// Precision (experimental bf16 path): in a thread whose GemmPrecision is
// kBf16 (set with ScopedGemmPrecision; the DQN agents' `precision = "bf16"`),
// float products with every dimension at least kBf16MinDim and at least
// kBf16MinProduct multiply-adds (m n k) round both operands to bfloat16
// (round to nearest even, 8 significant bits) and accumulate in float: each
// product of two bf16 values is exact in float, so only the inputs' rounding
// and the float sums differ from kFp32. Thin and small products stay fp32:
// the input layer over a few observation values, the Q head over a few
// actions (the Q-values whose small differences pick the action, as mixed
// precision training keeps the output layer in full precision), and one-row
// acting steps, whose weight operand would cost more to round than to
// multiply. They are a small part of the arithmetic. With oneDNN this runs
// its bf16 matmul (AVX512_BF16 instructions where the CPU has them, about
// twice the fp32 throughput; emulated on other AVX-512 CPUs); with Eigen, an
// fp32 product of the rounded operands, which is also the reference the
// tests hold oneDNN's bf16 path to. On a CPU where oneDNN has no bf16 matmul
// (AVX2 only), the oneDNN backend runs bf16 products on that reference path
// too (Bf16MatmulNative() says which), so an experiment with
// `precision = "bf16"` runs, with the same rounding, on every CPU. Double is
// never rounded.
#ifndef NAVLAB_NN_GEMM_H_
#define NAVLAB_NN_GEMM_H_

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "navlab/export.h"

namespace navlab::nn {

enum class GemmBackend { kEigen, kOneDnn };
enum class GemmPrecision { kFp32, kBf16 };

// The backend products use now.
NAVLAB_API GemmBackend ActiveGemmBackend();
// Switches the backend for every thread. Throws navlab::Error if it is not
// built in.
NAVLAB_API void SetGemmBackend(GemmBackend backend);
NAVLAB_API bool GemmBackendAvailable(GemmBackend backend);
NAVLAB_API std::string_view GemmBackendName(GemmBackend backend);
NAVLAB_API std::optional<GemmBackend> ParseGemmBackend(std::string_view name);
// The active backend with its library version, e.g. "onednn 2.6.3".
NAVLAB_API std::string GemmBackendDescription();

// The oneDNN call (row-major, C = alpha op(A) op(B) + beta C). Only valid when
// GemmBackendAvailable(kOneDnn).
NAVLAB_API void OneDnnSgemm(bool trans_a, bool trans_b, Eigen::Index m, Eigen::Index n,
                 Eigen::Index k, float alpha, const float* a, Eigen::Index lda,
                 const float* b, Eigen::Index ldb, float beta, float* c,
                 Eigen::Index ldc);

inline constexpr Eigen::Index kBf16MinDim = 32;
inline constexpr Eigen::Index kBf16MinProduct = Eigen::Index{1} << 18;

// Whether a kBf16 thread rounds the m x k by k x n product.
constexpr bool RoundsToBf16(Eigen::Index m, Eigen::Index n, Eigen::Index k) {
  return m >= kBf16MinDim && n >= kBf16MinDim && k >= kBf16MinDim &&
         m * n * k >= kBf16MinProduct;
}

// The calling thread's precision of float products (kFp32 unless a
// ScopedGemmPrecision is alive in it).
NAVLAB_API GemmPrecision ActiveGemmPrecision();
NAVLAB_API std::string_view GemmPrecisionName(GemmPrecision precision);
NAVLAB_API std::optional<GemmPrecision> ParseGemmPrecision(std::string_view name);

// Sets the calling thread's precision for its lifetime, then restores the
// previous one.
class NAVLAB_API ScopedGemmPrecision {
 public:
  explicit ScopedGemmPrecision(GemmPrecision precision);
  ~ScopedGemmPrecision();
  ScopedGemmPrecision(const ScopedGemmPrecision&) = delete;
  ScopedGemmPrecision& operator=(const ScopedGemmPrecision&) = delete;

 private:
  GemmPrecision saved_;
};

// x rounded to the nearest bfloat16 (ties to even; subnormal floats to zero
// of their sign, as AVX512_BF16's conversion does; NaN stays NaN), as the
// upper 16 bits of a float.
NAVLAB_API uint16_t RoundToBf16(float x);

// Whether the calling thread's bf16 products run oneDNN's bf16 matmul (the
// oneDNN backend on a CPU that has one) rather than Eigen's fp32 products of
// the rounded operands.
NAVLAB_API bool Bf16MatmulNative();

// A weight that many products in a row multiply by (the recurrent weight
// over the steps of one pass), rounded to bf16 once instead of once per
// product. Round() it before the products and pass it to MatMul with the
// same matrix; in a kFp32 thread Round() only records the matrix. The copy
// is not updated when the matrix changes: Round() again after every update.
// Reuse one object across passes (its buffer grows, then stays).
class NAVLAB_API Bf16Operand {
 public:
  // Rounds the rows x cols matrix at `x` (row stride ld) if the calling
  // thread's precision is kBf16.
  void Round(const float* x, Eigen::Index rows, Eigen::Index cols, Eigen::Index ld);
  template <typename M>
  void Round(const M& x) {
    Round(x.data(), x.rows(), x.cols(), x.outerStride());
  }
  // Whether it holds the bf16 copy of the rows x cols matrix at `x` (row
  // stride ld) for the active backend (what Bf16Gemm checks before using it).
  bool Holds(const float* x, Eigen::Index rows, Eigen::Index cols, Eigen::Index ld) const;
  // The copy, densely packed (row stride cols): bf16 bits for oneDNN, the
  // same values as floats for Eigen.
  const uint16_t* bits() const { return bits_.data(); }
  const float* widened() const { return widened_.data(); }

 private:
  const float* source_ = nullptr;
  Eigen::Index rows_ = 0, cols_ = 0, ld_ = 0;
  int backend_ = -1;               // the GemmBackend it was rounded for; -1: none
  std::vector<uint16_t> bits_;     // oneDNN: the bf16 values, densely packed
  std::vector<float> widened_;     // Eigen: the same values as floats
};

// What a layer passes as MatMul's b_rounded for its products of `rows`-row
// blocks by `weight` ([out, in], used as weight^T or weight): `rounded`,
// after rounding `weight` into it, when the calling thread's precision is
// kBf16 and those products round (RoundsToBf16); else nullptr, without
// rounding (a one-row acting step would pay more for the weight than for
// the product). The GRU and the LSTM call it once per pass for their
// recurrent weight.
template <typename M>
const Bf16Operand* RoundedForRows(const M& weight, Eigen::Index rows, Bf16Operand& rounded) {
  if constexpr (std::is_same_v<typename M::Scalar, float>) {
    if (ActiveGemmPrecision() != GemmPrecision::kBf16 ||
        !RoundsToBf16(rows, weight.rows(), weight.cols())) {
      return nullptr;
    }
    rounded.Round(weight);
    return &rounded;
  } else {
    return nullptr;
  }
}

// The bf16 product (row-major, C = op(A) op(B) + beta C, beta 0 or 1) with
// the active backend; what MatMul calls in a kBf16 thread for the products
// RoundsToBf16 selects. With `b_rounded` holding B (Bf16Operand::Holds),
// its copy stands in for rounding B; the bits are the same.
NAVLAB_API void Bf16Gemm(bool trans_a, bool trans_b, Eigen::Index m, Eigen::Index n,
                         Eigen::Index k, const float* a, Eigen::Index lda, const float* b,
                         Eigen::Index ldb, bool accumulate, float* c, Eigen::Index ldc,
                         const Bf16Operand* b_rounded = nullptr);

namespace internal {

template <typename A, typename B, typename C>
void EigenMatMul(const A& a, bool trans_a, const B& b, bool trans_b, C& c,
                 bool accumulate) {
  if (!trans_a && !trans_b) {
    if (accumulate) c.noalias() += a * b; else c.noalias() = a * b;
  } else if (!trans_a && trans_b) {
    if (accumulate) c.noalias() += a * b.transpose(); else c.noalias() = a * b.transpose();
  } else if (trans_a && !trans_b) {
    if (accumulate) c.noalias() += a.transpose() * b; else c.noalias() = a.transpose() * b;
  } else {
    if (accumulate) {
      c.noalias() += a.transpose() * b.transpose();
    } else {
      c.noalias() = a.transpose() * b.transpose();
    }
  }
}

}  // namespace internal

// b_rounded: b's Bf16Operand, if the caller keeps one (float only).
template <typename A, typename B, typename C>
void MatMul(const A& a, bool trans_a, const B& b, bool trans_b, C&& c,
            bool accumulate = false, const Bf16Operand* b_rounded = nullptr) {
  using Scalar = typename std::decay_t<C>::Scalar;
  static_assert(std::is_same_v<Scalar, typename A::Scalar> &&
                std::is_same_v<Scalar, typename B::Scalar>);
  if constexpr (std::is_same_v<Scalar, float>) {
    const Eigen::Index k = trans_a ? a.rows() : a.cols();
    if (ActiveGemmPrecision() == GemmPrecision::kBf16 && RoundsToBf16(c.rows(), c.cols(), k)) {
      Bf16Gemm(trans_a, trans_b, c.rows(), c.cols(), k, a.data(), a.outerStride(), b.data(),
               b.outerStride(), accumulate, c.data(), c.outerStride(), b_rounded);
      return;
    }
    if (ActiveGemmBackend() == GemmBackend::kOneDnn) {
      OneDnnSgemm(trans_a, trans_b, c.rows(), c.cols(), k, 1.0f, a.data(), a.outerStride(),
                  b.data(), b.outerStride(), accumulate ? 1.0f : 0.0f, c.data(),
                  c.outerStride());
      return;
    }
  }
  (void)b_rounded;
  internal::EigenMatMul(a, trans_a, b, trans_b, c, accumulate);
}

}  // namespace navlab::nn

#endif  // NAVLAB_NN_GEMM_H_
