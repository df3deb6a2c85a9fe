// navlab/nn/gemm.h: the GEMM backends against each other and against a
// double reference, and the experimental bf16 products.
#include "navlab/nn/gemm.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include "navlab/nn/tensor.h"
#include "testing/gemm_backend_guard.h"
#include "testing/gradient_check.h"

namespace navlab::nn {
namespace {

using test_support::MatrixD;
using test_support::RandomMatrix;

uint32_t Bits(float x) {
  uint32_t u;
  std::memcpy(&u, &x, sizeof u);
  return u;
}

float FromBits(uint32_t u) {
  float x;
  std::memcpy(&x, &u, sizeof x);
  return x;
}

// The float a bf16 value stands for.
float Widen(uint16_t h) { return FromBits(static_cast<uint32_t>(h) << 16); }

// Every GEMM backend built in gives Eigen's products to float rounding, on
// strided views, in all four transpose cases, with and without accumulation.
TEST(GemmTest, BackendsAgree) {
  if (!GemmBackendAvailable(GemmBackend::kOneDnn)) GTEST_SKIP() << "oneDNN not built in";
  Rng rng(22);
  const test_support::GemmBackendGuard guard;
  for (const bool ta : {false, true}) {
    for (const bool tb : {false, true}) {
      for (const bool acc : {false, true}) {
        const int m = 37, n = 50, k = 129;
        // operands as views into wider buffers (row strides > row lengths)
        Matrix<float> abuf = RandomMatrix(ta ? k : m, (ta ? m : k) + 3, rng).cast<float>();
        Matrix<float> bbuf = RandomMatrix(tb ? n : k, (tb ? k : n) + 5, rng).cast<float>();
        StridedMap<float> a(abuf.data(), ta ? k : m, ta ? m : k, Eigen::OuterStride<>(abuf.cols()));
        StridedMap<float> b(bbuf.data(), tb ? n : k, tb ? k : n, Eigen::OuterStride<>(bbuf.cols()));
        const Matrix<float> c0 = RandomMatrix(m, n + 2, rng).cast<float>();
        Matrix<float> c_eigen = c0, c_dnnl = c0;
        StridedMap<float> ce(c_eigen.data(), m, n, Eigen::OuterStride<>(n + 2));
        StridedMap<float> cd(c_dnnl.data(), m, n, Eigen::OuterStride<>(n + 2));
        SetGemmBackend(GemmBackend::kEigen);
        MatMul(a, ta, b, tb, ce, acc);
        SetGemmBackend(GemmBackend::kOneDnn);
        MatMul(a, ta, b, tb, cd, acc);
        SCOPED_TRACE(testing::Message() << "ta " << ta << " tb " << tb << " acc " << acc);
        EXPECT_LT((c_eigen - c_dnnl).cwiseAbs().maxCoeff(), 1e-5 * std::sqrt(k));
        // the padding columns are untouched
        EXPECT_EQ(c_dnnl.rightCols(2), c0.rightCols(2));
        // the product itself is right
        const MatrixD ad = a.cast<double>(), bd = b.cast<double>();
        MatrixD ref = (ta ? MatrixD(ad.transpose()) : ad) * (tb ? MatrixD(bd.transpose()) : bd);
        if (acc) ref += c0.leftCols(n).cast<double>();
        EXPECT_LT((cd.cast<double>() - ref).cwiseAbs().maxCoeff(), 1e-4);
      }
    }
  }
}

TEST(Bf16Test, RoundsToNearestEven) {
  EXPECT_EQ(RoundToBf16(1.0f), 0x3f80);
  EXPECT_EQ(RoundToBf16(-2.0f), 0xc000);
  EXPECT_EQ(RoundToBf16(0.0f), 0x0000);
  EXPECT_EQ(RoundToBf16(-0.0f), 0x8000);
  // 1 + 2^-8 lies halfway between 1 and 1 + 2^-7: to the even one, 1
  EXPECT_EQ(RoundToBf16(1.0f + 0x1p-8f), 0x3f80);
  // 1 + 3 2^-8 lies halfway between 1 + 2^-7 (odd) and 1 + 2^-6 (even)
  EXPECT_EQ(RoundToBf16(1.0f + 3 * 0x1p-8f), 0x3f82);
  // just above halfway rounds up, just below down
  EXPECT_EQ(RoundToBf16(1.0f + 0x1p-8f + 0x1p-20f), 0x3f81);
  EXPECT_EQ(RoundToBf16(1.0f + 0x1p-8f - 0x1p-20f), 0x3f80);
  // subnormal floats become zero of their sign (as AVX512_BF16's
  // conversion); the smallest normal float stays
  EXPECT_EQ(RoundToBf16(FromBits(0x00000001u)), 0x0000);
  EXPECT_EQ(RoundToBf16(FromBits(0x807fffffu)), 0x8000);
  EXPECT_EQ(RoundToBf16(std::numeric_limits<float>::min()), 0x0080);
  // the largest float rounds to infinity; infinities and NaNs stay
  EXPECT_EQ(RoundToBf16(std::numeric_limits<float>::max()), 0x7f80);
  EXPECT_EQ(RoundToBf16(std::numeric_limits<float>::infinity()), 0x7f80);
  EXPECT_EQ(RoundToBf16(-std::numeric_limits<float>::infinity()), 0xff80);
  EXPECT_TRUE(std::isnan(Widen(RoundToBf16(std::numeric_limits<float>::quiet_NaN()))));
  // a NaN whose payload lies in the dropped bits only (it would round to
  // infinity) stays a NaN
  EXPECT_TRUE(std::isnan(Widen(RoundToBf16(FromBits(0x7f800001u)))));
  EXPECT_TRUE(std::isnan(Widen(RoundToBf16(FromBits(0xff800001u)))));
  // relative error at most 2^-8 (8 significant bits) over a range of
  // magnitudes
  Rng rng(5);
  for (int i = 0; i < 10000; ++i) {
    const float x = static_cast<float>((rng.Uniform() - 0.5) * std::ldexp(1.0, i % 60 - 30));
    if (x == 0.0f) continue;
    const float r = Widen(RoundToBf16(x));
    ASSERT_LE(std::abs(r - x), std::ldexp(std::abs(x), -8)) << x;
    // and it is the nearest: the neighbours of r are no closer
    const float up = Widen(static_cast<uint16_t>((Bits(r) >> 16) + 1));
    const float down = Widen(static_cast<uint16_t>((Bits(r) >> 16) - 1));
    ASSERT_LE(std::abs(r - x), std::abs(up - x)) << x;
    ASSERT_LE(std::abs(r - x), std::abs(down - x)) << x;
  }
}

// Every backend's bf16 product is the product of the rounded operands,
// summed in float: checked against double on the rounded operands, on
// strided views, in all four transpose cases, with and without
// accumulation. It is also measurably not the fp32 product.
TEST(Bf16Test, ProductsOfTheRoundedOperandsOnEveryBackend) {
  const test_support::GemmBackendGuard guard;
  Rng rng(23);
  for (const GemmBackend backend : {GemmBackend::kEigen, GemmBackend::kOneDnn}) {
    if (!GemmBackendAvailable(backend)) continue;
    SetGemmBackend(backend);
    for (const bool ta : {false, true}) {
      for (const bool tb : {false, true}) {
        for (const bool acc : {false, true}) {
          SCOPED_TRACE(testing::Message() << GemmBackendName(backend) << " ta " << ta
                                          << " tb " << tb << " acc " << acc);
          const int m = 67, n = 50, k = 129;
          Matrix<float> abuf =
              RandomMatrix(ta ? k : m, (ta ? m : k) + 3, rng).cast<float>();
          Matrix<float> bbuf =
              RandomMatrix(tb ? n : k, (tb ? k : n) + 5, rng).cast<float>();
          StridedMap<float> a(abuf.data(), ta ? k : m, ta ? m : k,
                              Eigen::OuterStride<>(abuf.cols()));
          StridedMap<float> b(bbuf.data(), tb ? n : k, tb ? k : n,
                              Eigen::OuterStride<>(bbuf.cols()));
          const Matrix<float> c0 = RandomMatrix(m, n + 2, rng).cast<float>();
          Matrix<float> c = c0;
          Bf16Gemm(ta, tb, m, n, k, a.data(), abuf.cols(), b.data(), bbuf.cols(), acc,
                   c.data(), c.cols());
          EXPECT_EQ(c.rightCols(2), c0.rightCols(2));  // padding untouched
          auto round = [](const MatrixD& x) {
            return MatrixD(x.unaryExpr([](double v) {
              return static_cast<double>(Widen(RoundToBf16(static_cast<float>(v))));
            }));
          };
          const MatrixD ad = a.cast<double>(), bd = b.cast<double>();
          const MatrixD ar = round(ad), br = round(bd);
          auto product = [&](const MatrixD& x, const MatrixD& y) {
            MatrixD p = (ta ? MatrixD(x.transpose()) : x) * (tb ? MatrixD(y.transpose()) : y);
            if (acc) p += c0.leftCols(n).cast<double>();
            return p;
          };
          const MatrixD got = c.leftCols(n).cast<double>();
          // float sums of ~129 terms of size ~1: ~1e-5
          EXPECT_LT((got - product(ar, br)).cwiseAbs().maxCoeff(), 2e-5 * std::sqrt(k));
          // the unrounded product is off by the rounding (up to 2^-8 of each
          // operand): ~0.1 on these sums, far above float rounding
          const double off = (got - product(ad, bd)).cwiseAbs().maxCoeff();
          EXPECT_GT(off, 1e-2);
          EXPECT_LT(off, 0.5);
        }
      }
    }
  }
}

// MatMul rounds in a kBf16 scope only, and only the products RoundsToBf16
// selects: every dimension at least kBf16MinDim, at least kBf16MinProduct
// multiply-adds. The scope restores the precision it found.
TEST(Bf16Test, MatMulRoundsLargeProductsInABf16ScopeOnly) {
  EXPECT_TRUE(RoundsToBf16(64, 64, 64));     // exactly kBf16MinProduct
  EXPECT_FALSE(RoundsToBf16(64, 63, 64));    // one multiply-add short
  EXPECT_FALSE(RoundsToBf16(2880, 4, 128));  // the Q head (4 actions)
  EXPECT_FALSE(RoundsToBf16(2880, 128, 24)); // the input layer (24 values)
  EXPECT_FALSE(RoundsToBf16(1, 384, 128));   // a one-row acting step
  EXPECT_TRUE(RoundsToBf16(2880, 384, 128));
  Rng rng(24);
  const int m = 64, n = 64, k = 64;
  const Matrix<float> a = RandomMatrix(m, k, rng).cast<float>();
  const Matrix<float> b = RandomMatrix(k, n, rng).cast<float>();
  Matrix<float> fp32(m, n), bf16(m, n), direct(m, n);
  MatMul(a, false, b, false, fp32);
  EXPECT_EQ(ActiveGemmPrecision(), GemmPrecision::kFp32);
  {
    const ScopedGemmPrecision scope(GemmPrecision::kBf16);
    EXPECT_EQ(ActiveGemmPrecision(), GemmPrecision::kBf16);
    {
      const ScopedGemmPrecision inner(GemmPrecision::kFp32);
      EXPECT_EQ(ActiveGemmPrecision(), GemmPrecision::kFp32);
    }
    EXPECT_EQ(ActiveGemmPrecision(), GemmPrecision::kBf16);
    MatMul(a, false, b, false, bf16);
    // one column fewer: below the threshold, the fp32 product
    Matrix<float> small(m, n - 1), small_fp32(m, n - 1);
    MatMul(a, false, b.leftCols(n - 1), false, small);
    const ScopedGemmPrecision inner(GemmPrecision::kFp32);
    MatMul(a, false, b.leftCols(n - 1), false, small_fp32);
    EXPECT_EQ(small, small_fp32);
  }
  EXPECT_EQ(ActiveGemmPrecision(), GemmPrecision::kFp32);
  Bf16Gemm(false, false, m, n, k, a.data(), k, b.data(), n, false, direct.data(), n);
  EXPECT_EQ(bf16, direct);
  EXPECT_NE(bf16, fp32);
  EXPECT_LT((bf16 - fp32).cwiseAbs().maxCoeff(), 0.1);
  // double products never round
  const MatrixD ad = a.cast<double>(), bd = b.cast<double>();
  MatrixD d_fp(m, n), d_bf(m, n);
  MatMul(ad, false, bd, false, d_fp);
  {
    const ScopedGemmPrecision scope(GemmPrecision::kBf16);
    MatMul(ad, false, bd, false, d_bf);
  }
  EXPECT_EQ(d_fp, d_bf);
}

// A Bf16Operand stands in for rounding B in every product it holds, with
// the same bits, on every backend and in both uses of a weight (B and B^T);
// it is ignored where it does not hold B (another matrix, another shape,
// another backend, rounded in a kFp32 scope), and a stale copy is used as
// documented (Round again after an update).
TEST(Bf16Test, PreRoundedOperandGivesTheSameBits) {
  const test_support::GemmBackendGuard guard;
  Rng rng(25);
  const int m = 64, k = 128, n = 96;
  const Matrix<float> w = RandomMatrix(n, k, rng).cast<float>();  // [out, in]
  const Matrix<float> x = RandomMatrix(m, k, rng).cast<float>();
  const Matrix<float> dy = RandomMatrix(m, n, rng).cast<float>();
  for (const GemmBackend backend : {GemmBackend::kEigen, GemmBackend::kOneDnn}) {
    if (!GemmBackendAvailable(backend)) continue;
    SCOPED_TRACE(GemmBackendName(backend));
    SetGemmBackend(backend);
    const ScopedGemmPrecision scope(GemmPrecision::kBf16);
    Bf16Operand rounded;
    rounded.Round(w);
    EXPECT_TRUE(rounded.Holds(w.data(), n, k, k));
    EXPECT_FALSE(rounded.Holds(w.data(), k, n, n));
    EXPECT_FALSE(rounded.Holds(w.data(), n, k, 2 * k));  // another row stride
    EXPECT_FALSE(rounded.Holds(x.data(), n, k, k));
    Matrix<float> y(m, n), y_ref(m, n), dx(m, k), dx_ref(m, k);
    MatMul(x, false, w, true, y, false, &rounded);
    MatMul(x, false, w, true, y_ref);
    EXPECT_EQ(y, y_ref);
    MatMul(dy, false, w, false, dx, false, &rounded);
    MatMul(dy, false, w, false, dx_ref);
    EXPECT_EQ(dx, dx_ref);
    Matrix<float> fp32(m, n);
    {
      const ScopedGemmPrecision inner(GemmPrecision::kFp32);
      MatMul(x, false, w, true, fp32);
    }
    EXPECT_NE(y, fp32);  // the products above did round

    // not the matrix it was rounded from: rounds B itself
    const Matrix<float> w2 = RandomMatrix(n, k, rng).cast<float>();
    Matrix<float> y2(m, n), y2_ref(m, n);
    MatMul(x, false, w2, true, y2, false, &rounded);
    MatMul(x, false, w2, true, y2_ref);
    EXPECT_EQ(y2, y2_ref);

    // rounded in a kFp32 scope: holds nothing
    Bf16Operand unrounded;
    {
      const ScopedGemmPrecision inner(GemmPrecision::kFp32);
      unrounded.Round(w);
    }
    EXPECT_FALSE(unrounded.Holds(w.data(), n, k, k));

    // a stale copy is used: what Round()'s contract is about
    Matrix<float> changed = w;
    Bf16Operand of_changed;
    of_changed.Round(changed);
    changed *= 2.0f;
    Matrix<float> stale(m, n), fresh(m, n);
    MatMul(x, false, changed, true, stale, false, &of_changed);
    EXPECT_EQ(stale, y_ref);
    of_changed.Round(changed);
    MatMul(x, false, changed, true, fresh, false, &of_changed);
    EXPECT_EQ(fresh, 2.0f * y_ref);  // scaling by 2 is exact in bf16 and float
  }
  // rounded for one backend, used with the other: ignored
  if (GemmBackendAvailable(GemmBackend::kOneDnn)) {
    const ScopedGemmPrecision scope(GemmPrecision::kBf16);
    SetGemmBackend(GemmBackend::kOneDnn);
    Bf16Operand rounded;
    rounded.Round(w);
    SetGemmBackend(GemmBackend::kEigen);
    EXPECT_FALSE(rounded.Holds(w.data(), n, k, k));
  }
}

// Eigen's bf16 products are always the reference path; oneDNN's are its bf16
// matmul where this CPU has one (either way ProductsOfTheRoundedOperands...
// above holds them to the same bits).
TEST(Bf16Test, EigenNeverRunsANativeBf16Matmul) {
  const GemmBackend saved = ActiveGemmBackend();
  SetGemmBackend(GemmBackend::kEigen);
  EXPECT_FALSE(Bf16MatmulNative());
  SetGemmBackend(saved);
}

TEST(Bf16Test, NamesParse) {
  EXPECT_EQ(ParseGemmPrecision("fp32"), GemmPrecision::kFp32);
  EXPECT_EQ(ParseGemmPrecision("bf16"), GemmPrecision::kBf16);
  EXPECT_FALSE(ParseGemmPrecision("fp16").has_value());
  EXPECT_EQ(GemmPrecisionName(GemmPrecision::kBf16), "bf16");
}

}  // namespace
}  // namespace navlab::nn
